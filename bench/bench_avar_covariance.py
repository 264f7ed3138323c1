"""The fit's AVAR covariance model against the Monte-Carlo scatter of the estimates.

    python bench/bench_avar_covariance.py [--cases N+M:1,N+B:1,N+K:1] [--runs 600]
        [--seed-base 80000] [--jobs 2] [--out bench/results]

The GLS weights, chi-square gate, likelihood and every 68 % interval of core/fit.py rest on
fit.avar_covariance: the covariance of the octave AVAR estimates for a given model. Here it
is evaluated at each case's truth (bench_fit_accuracy.CASES, the same recordings for the
same seeds) and set against the sample covariance of --runs recordings' estimates:

- per tau: mean estimate / model AVAR, Monte-Carlo sd / modelled sd, and the correlation with
  the next tau, modelled and measured;
- with a rate ramp, twice: as the fit's weights take it (a random walk's chi-square share,
  which overstates the deterministic ramp's scatter on purpose: fit.coefficient_covariance)
  and with its cross term with the noise (ramp_cross, the sandwich interval's covariance);
- whitened by the model's Cholesky factor L (w = L^-1 (avar - model)), the residuals'
  covariance should be the identity: the mean of w^2 over taus and runs (1 for a right
  model), and the extreme eigenvalues of their sample covariance against the edges of the
  Marchenko-Pastur law for Gaussian vectors, (1 -+ sqrt(p / runs))^2 (Marchenko & Pastur
  1967): the estimates' chi-square tails at the long taus widen the spread, so cases whose
  covariance is exact (the power-law terms: Greenhall & Riley's sums) are the comparison.

Writes avar_covariance.json and avar_covariance.md into --out.
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse
import json
import multiprocessing as mp
import time
from pathlib import Path

import numpy as np

from bench_fit_accuracy import CASES, recording
from bench_selection_speed import revisions
from gyro_allan.core.allan import allan_deviation
from gyro_allan.core.fit import _model_stats, avar_covariance
from gyro_allan.core.model import avar_basis

HERE = Path(__file__).resolve().parent


def octave_avar(task: tuple[str, float, int]) -> tuple[np.ndarray, object]:
    """One recording's octave AVAR (the grid the fit uses) and its Allan result, whose grid
    (taus, segments) is every seed's: the caller keeps the first."""
    case, hours, seed = task
    y, rate = recording(case, hours, seed)
    res = allan_deviation(y, rate, "log:10", with_octaves=True).octave()
    return res.avar, res


def check(case: str, hours: float, avars: np.ndarray, res, ramp_cross: bool = False) -> dict:
    """ramp_cross: a rate ramp's AVAR scatter as its cross term with the noise (the sandwich
    interval's covariance), not as the random walk's chi-square share the fit's weights give it."""
    truth = CASES[case][0]
    names, params = truth.names, truth.parameters
    c2 = np.array([truth.coefficients[n] ** 2 for n in names])
    g = avar_basis(res.tau_s, names, params)
    model = g @ c2
    edf, shares = _model_stats(c2, names, res, params, g, ramp_cross=ramp_cross)
    cov = avar_covariance(model, edf, shares, names, res, 0.0, params, c2, ramp_cross=ramp_cross)
    emp = np.cov(avars.T)
    sd_m, sd_e = np.sqrt(np.diag(cov)), np.sqrt(np.diag(emp))
    rho_m = np.diag(cov, 1) / (sd_m[:-1] * sd_m[1:])
    rho_e = np.diag(emp, 1) / (sd_e[:-1] * sd_e[1:])
    w = np.linalg.solve(np.linalg.cholesky(cov), (avars - model).T)
    ev = np.linalg.eigvalsh(np.cov(w))
    runs, p = avars.shape[0], model.size
    return {"case": case + (" (ramp cross term)" if ramp_cross else ""), "hours": hours, "runs": runs,
            "tau_s": res.tau_s.tolist(),
            "mean_over_model": (avars.mean(axis=0) / model).tolist(),
            "sd_ratio": (sd_e / sd_m).tolist(), "rho_next_model": rho_m.tolist(), "rho_next_mc": rho_e.tolist(),
            "whitened_mean_square": float(np.mean(w**2)),
            "whitened_mean_square_se": float(np.std(np.mean(w**2, axis=0)) / np.sqrt(runs)),
            "eig_min": float(ev[0]), "eig_max": float(ev[-1]),
            "mp_edges": [(1 - np.sqrt(p / runs)) ** 2, (1 + np.sqrt(p / runs)) ** 2]}


def markdown(rows: list[dict], head: str) -> str:
    lines = [head, "", "| case | length | runs | mean w² (1 if right) | eigenvalues of cov(w): min / max | "
             "Gaussian edges (Marchenko-Pastur) | sd ratio MC / model: range over taus |",
             "|---|---|---|---|---|---|---|"]
    for r in rows:
        sd = np.array(r["sd_ratio"])
        lines.append(f"| {r['case']} | {r['hours'] * 60:.0f} min | {r['runs']} | "
                     f"{r['whitened_mean_square']:.3f} ± {r['whitened_mean_square_se']:.3f} | "
                     f"{r['eig_min']:.2f} / {r['eig_max']:.2f} | {r['mp_edges'][0]:.2f} / {r['mp_edges'][1]:.2f} | "
                     f"{sd.min():.2f}–{sd.max():.2f} |")
    for r in rows:
        lines += ["", f"{r['case']} {r['hours'] * 60:.0f} min, per tau:", "",
                  "| tau (s) | mean / model | sd MC / model | corr. with next tau: model | MC |",
                  "|---|---|---|---|---|"]
        for i, t in enumerate(r["tau_s"]):
            nxt = (f"{r['rho_next_model'][i]:.3f} | {r['rho_next_mc'][i]:.3f}" if i < len(r["rho_next_model"])
                   else "— | —")
            lines.append(f"| {t:.4g} | {r['mean_over_model'][i]:.3f} | {r['sd_ratio'][i]:.3f} | {nxt} |")
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cases", default="N+M:1,N+B:1,N+K:1,N+B+S:1,N+B+R:1")
    ap.add_argument("--runs", type=int, default=600)
    ap.add_argument("--seed-base", type=int, default=80000)
    ap.add_argument("--jobs", type=int, default=mp.cpu_count())
    ap.add_argument("--out", default=str(HERE / "results"))
    args = ap.parse_args()
    cases = [(c.split(":")[0], float(c.split(":")[1])) for c in args.cases.split(",")]
    t0 = time.perf_counter()
    rows = []
    with mp.Pool(args.jobs) as pool:
        for case, hours in cases:
            got = pool.map(octave_avar, [(case, hours, s) for s in range(args.seed_base, args.seed_base + args.runs)])
            avars = np.array([a for a, _ in got])
            rows.append(check(case, hours, avars, got[0][1]))
            if "rate_ramp" in CASES[case][0].names:
                rows.append(check(case, hours, avars, got[0][1], ramp_cross=True))
    wall = time.perf_counter() - t0
    _, commit, dirty = revisions("HEAD")
    commit += " with uncommitted changes to the package" if dirty else ""
    head = (f"# The AVAR covariance model against Monte Carlo (`python bench/bench_avar_covariance.py "
            f"--cases {args.cases} --runs {args.runs} --seed-base {args.seed_base}`, at {commit}, {wall:.0f} s)")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "avar_covariance.json").write_text(json.dumps({"commit": commit, "seed_base": args.seed_base,
                                                          "wall_s": wall, "rows": rows}, indent=1))
    text = markdown(rows, head)
    (out / "avar_covariance.md").write_text(text)
    print(text.split("\n\n")[1])
    print(f"wrote {out}/avar_covariance.{{md,json}}")


if __name__ == "__main__":
    main()
