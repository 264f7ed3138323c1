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

For the cases whose every term has a closed-form generalised covariance of the angle (N,
K and the Markov term; not B), the exact Gaussian covariance of the estimates is computed
too (exact_covariance, Isserlis' theorem over every pair of Allan differences, seconds per
case), so a gap between model and Monte Carlo is told apart from the estimates' non-Gaussian
tails: the eigenvalues of the model's whitened exact covariance, and per tau its sd ratio.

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


def _generalised_covariance(name: str, t: np.ndarray, param: float | None) -> np.ndarray | None:
    """C(t) of the angle for a unit coefficient, t in s (Matheron 1973; the fourth difference
    reproduces each term's AVAR, IEEE Std 952 C.1): N -|t|/2, K |t|^3/12, and a unit-variance
    first-order Gauss-Markov rate averaged over each sample, as simulate draws it,
    -T^2 (|t|/T - 1 + e^(-|t|/T)) (minus half its angle increments' variance, IEEE Std 952
    C.6); None for a term without one here (B, Q, R, S)."""
    a = np.abs(t)
    if name == "angle_random_walk":
        return -a / 2.0
    if name == "rate_random_walk":
        return a**3 / 12.0
    if name.startswith("markov"):
        return -param * param * (a / param + np.expm1(-a / param))
    return None


def difference_covariance(truth, h: np.ndarray, m_i: int, m_j: int, dt: float) -> np.ndarray:
    """c_ij(h): covariance of the Allan differences d_i(k) at m_i and d_j(k + h) at m_j of
    truth's noise, sum_ab w_a w_b C((h + b m_j - a m_i) dt) / (2 m_i m_j dt^2) with
    w = (1, -2, 1) (Greenhall & Riley 2003 eq. 8); c_ii(0) is the AVAR at m_i."""
    w = (1.0, -2.0, 1.0)
    c = np.zeros(h.size)
    for a in range(3):
        for b in range(3):
            t = (h + b * m_j - a * m_i) * dt
            c += w[a] * w[b] * sum(truth.coefficients[n] ** 2 * _generalised_covariance(n, t, truth.parameters.get(n))
                                   for n in truth.names)
    return c / (2.0 * m_i * m_j * dt * dt)


def exact_covariance(truth, res) -> np.ndarray | None:
    """Gaussian covariance of the overlapping octave AVAR estimates of one gap-free record
    (Isserlis' theorem): cov_ij = 2 / (M_i M_j) sum_h count_ij(h) c_ij(h)^2 over the lags h
    between the Allan differences (difference_covariance), count_ij(h) the pairs inside the
    record. Exact, with no power-law or many-averages step; None when a term has no
    closed-form C or the record has gaps."""
    ms, segs, _ = res.grid_key
    if len(segs) != 1 or any(_generalised_covariance(n, np.zeros(1), truth.parameters.get(n)) is None
                             for n in truth.names):
        return None
    dt = 1.0 / res.sample_rate_hz
    # beyond the kernels' support a Markov term's tail falls as e^(-|t|/T): below 1e-17 at 40 T
    reach = int(40.0 * max([truth.parameters[n] for n in truth.names if n.startswith("markov")] + [0.0]) / dt)
    m = np.array(ms)
    count = segs[0] - 2 * m
    cov = np.zeros((m.size, m.size))
    for i in range(m.size):
        for j in range(i, m.size):
            lim = 2 * (m[i] + m[j]) + reach + 2
            h = np.arange(max(-(count[i] - 1), -lim), min(count[j] - 1, lim) + 1)
            c = difference_covariance(truth, h, int(m[i]), int(m[j]), dt)
            pairs = np.minimum(count[i] - 1, count[j] - 1 - h) - np.maximum(0, -h) + 1
            cov[i, j] = cov[j, i] = 2.0 / (count[i] * count[j]) * np.sum(np.maximum(pairs, 0) * c * c)
    return cov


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
    chol = np.linalg.cholesky(cov)
    w = np.linalg.solve(chol, (avars - model).T)
    ev = np.linalg.eigvalsh(np.cov(w))
    runs, p = avars.shape[0], model.size
    exact = None if ramp_cross else exact_covariance(truth, res)
    extra = {}
    if exact is not None:
        sd_x = np.sqrt(np.diag(exact))
        white = np.linalg.solve(chol, np.linalg.solve(chol, exact).T)
        ev_x = np.linalg.eigvalsh((white + white.T) / 2.0)
        extra = {"sd_ratio_exact_model": (sd_x / sd_m).tolist(), "sd_ratio_mc_exact": (sd_e / sd_x).tolist(),
                 "rho_next_exact": (np.diag(exact, 1) / (sd_x[:-1] * sd_x[1:])).tolist(),
                 "exact_eig_min": float(ev_x[0]), "exact_eig_max": float(ev_x[-1])}
    return {**extra, "case": case + (" (ramp cross term)" if ramp_cross else ""), "hours": hours, "runs": runs,
            "tau_s": res.tau_s.tolist(),
            "mean_over_model": (avars.mean(axis=0) / model).tolist(),
            "sd_ratio": (sd_e / sd_m).tolist(), "rho_next_model": rho_m.tolist(), "rho_next_mc": rho_e.tolist(),
            "whitened_mean_square": float(np.mean(w**2)),
            "whitened_mean_square_se": float(np.std(np.mean(w**2, axis=0)) / np.sqrt(runs)),
            "eig_min": float(ev[0]), "eig_max": float(ev[-1]),
            "mp_edges": [(1 - np.sqrt(p / runs)) ** 2, (1 + np.sqrt(p / runs)) ** 2]}


def markdown(rows: list[dict], head: str) -> str:
    lines = [head, "", "| case | length | runs | mean w² (1 if right) | eigenvalues of cov(w): min / max | "
             "Gaussian edges (Marchenko-Pastur) | sd ratio MC / model: range over taus | "
             "exact Gaussian covariance whitened by the model's: eigenvalues min / max |",
             "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        sd = np.array(r["sd_ratio"])
        exact = f"{r['exact_eig_min']:.2f} / {r['exact_eig_max']:.2f}" if "exact_eig_min" in r else "—"
        lines.append(f"| {r['case']} | {r['hours'] * 60:.0f} min | {r['runs']} | "
                     f"{r['whitened_mean_square']:.3f} ± {r['whitened_mean_square_se']:.3f} | "
                     f"{r['eig_min']:.2f} / {r['eig_max']:.2f} | {r['mp_edges'][0]:.2f} / {r['mp_edges'][1]:.2f} | "
                     f"{sd.min():.2f}–{sd.max():.2f} | {exact} |")
    for r in rows:
        has = "sd_ratio_exact_model" in r
        lines += ["", f"{r['case']} {r['hours'] * 60:.0f} min, per tau:", "",
                  "| tau (s) | mean / model | sd MC / model | corr. with next tau: model | MC |"
                  + (" sd exact / model | sd MC / exact | corr. with next tau: exact |" if has else ""),
                  "|---|---|---|---|---|" + ("---|---|---|" if has else "")]
        for i, t in enumerate(r["tau_s"]):
            last = i >= len(r["rho_next_model"])
            nxt = "— | —" if last else f"{r['rho_next_model'][i]:.3f} | {r['rho_next_mc'][i]:.3f}"
            line = f"| {t:.4g} | {r['mean_over_model'][i]:.3f} | {r['sd_ratio'][i]:.3f} | {nxt} |"
            if has:
                line += (f" {r['sd_ratio_exact_model'][i]:.3f} | {r['sd_ratio_mc_exact'][i]:.3f} | "
                         + ("— |" if last else f"{r['rho_next_exact'][i]:.3f} |"))
            lines.append(line)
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
