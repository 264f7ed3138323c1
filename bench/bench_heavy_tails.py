"""N's interval when the white noise is heavy-tailed: coverage with and without the kurtosis term.

    python bench/bench_heavy_tails.py [--seeds 100] [--seed-base 1000] [--minutes 60] [--jobs 2]
                                      [--out bench/results/heavy_tails.md]

Monte Carlo: the CRM100 model (N + B) at 100 Hz, its white noise drawn from a contaminated
normal (a share p of the samples s times wider, the same variance N^2 fs in all) or a
Student t, fitted by fit_noise_model on the octave curve. Per case: the 68 % coverage of N
by the interval the fit reports (the AVAR covariance plus the white noise's fourth cumulant,
fit.heavy_tail_covariance) against the baseline measured on the same fits, the Gaussian
interval from the GLS covariance alone (what every earlier version reported); the scatter
of N against the intervals' half-width; the share of runs that state heavy tails; and what
the kurtosis pass costs against the Allan curve. Then the real Xsens MTi-G record
(../shared/data), cut into ten stretches: the scatter of their N against the half-width
each claims. HEAVY_TAIL_STATED (1.1) was set from the Gaussian scatter of the kurtosis
estimate (theory, no seeds); the formulas have no tuned constant. Report seeds 1000..
"""

from __future__ import annotations

import argparse
import math
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from gyro_allan.core.allan import STEP_PROBE, allan_deviation
from gyro_allan.core.kernels import lag1_power_sums, smallest_step
from gyro_allan.core.fit import fit_noise_model, term_interval
from gyro_allan.core.model import NoiseModel
from gyro_allan.core.simulate import Simulator
from gyro_allan.crm100 import crm100_truth

FS_HZ = 100.0
#: (label, kind, p or nu, s)
CASES = [("Gaussian", "mix", 0.0, 1.0), ("Student t, 5 dof (kurtosis 6)", "t", 5.0, 0.0),
         ("0.1 % of samples 10x wider (kurtosis 24)", "mix", 0.001, 10.0),
         ("1 % of samples 10x wider (kurtosis 73)", "mix", 0.01, 10.0),
         ("0.01 % of samples 30x wider (kurtosis 204)", "mix", 0.0001, 30.0)]
DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "xsens_mtig_gyro_x.npz"


def white(rng: np.random.Generator, n: int, sd: float, kind: str, a: float, s: float) -> np.ndarray:
    """White noise of standard deviation sd, heavy-tailed as the case says."""
    if kind == "t":
        return rng.standard_t(a, n) * sd / math.sqrt(a / (a - 2.0))
    w = rng.standard_normal(n) * (sd / math.sqrt(a * s * s + 1.0 - a))
    w[rng.random(n) < a] *= s
    return w


def one(job: tuple) -> dict:
    seed, case, minutes = job
    _, kind, a, s = case
    truth = crm100_truth()
    n_true = truth.coefficients["angle_random_walk"]
    rng = np.random.default_rng(seed)
    n = int(minutes * 60 * FS_HZ)
    y = white(rng, n, n_true * math.sqrt(FS_HZ), kind, a, s)
    y += Simulator(NoiseModel({"bias_instability": truth.coefficients["bias_instability"]}), FS_HZ, rng).generate(n)
    t0 = time.perf_counter()
    res = allan_deviation(y, FS_HZ, "octave")
    t_allan = time.perf_counter() - t0
    t0 = time.perf_counter()
    lag1_power_sums(y, 1.0)
    smallest_step(y[:STEP_PROBE + 1], 1.0)
    t_kurt = time.perf_counter() - t0
    fit = fit_noise_model(res)
    e = fit.estimates.get("angle_random_walk")
    if e is None:
        return {"kept": False}
    sel = fit.selection.chosen
    i = sel.names.index("angle_random_walk")
    k = fit.internal_scale
    glo, ghi = term_interval(float(sel.gls.c2[i]), float(sel.gls.cov[i, i]))
    return {"kept": True, "err": e.value / n_true - 1, "cover": e.ci68[0] <= n_true <= e.ci68[1],
            "cover_gauss": glo * k <= n_true <= ghi * k, "half": (e.ci68[1] - e.ci68[0]) / 2 / e.value,
            "half_gauss": (ghi - glo) / 2 / math.sqrt(float(sel.gls.c2[i])), "kurt": res.white_excess_kurtosis,
            "stated": fit.heavy_tail_statement is not None, "t_allan": t_allan, "t_kurt": t_kurt}


def xsens_rows() -> list[str]:
    if not DATA.exists():
        return [f"(no {DATA}: the real-record check was not run)"]
    g = np.asarray(np.load(DATA)["gyro"], float)
    k = 10
    n = g.size // k
    vals, half, half_g = [], [], []
    for j in range(k):
        fit = fit_noise_model(allan_deviation(g[j * n:(j + 1) * n], FS_HZ, "octave"))
        e = fit.estimates["angle_random_walk"]
        vals.append(e.value)
        half.append((e.ci68[1] - e.ci68[0]) / 2 / e.value)
        half_g.append(half[-1] / fit.heavy_tail_widening)
    vals = np.array(vals)
    scatter = vals.std(ddof=1) / vals.mean()
    whole = fit_noise_model(allan_deviation(g, FS_HZ, "octave"))
    return ["| record | stretches | N scatter between stretches (sd) | median half-width claimed: with the kurtosis term "
            "| Gaussian (before) | excess kurtosis of the whole record |",
            "|---|---|---|---|---|---|",
            f"| Xsens MTi-G x, 83 min at 100 Hz | {k} x {n / FS_HZ / 60:.1f} min | {scatter:.2%} | "
            f"{np.median(half):.2%} | {np.median(half_g):.2%} | {whole.allan.white_excess_kurtosis:.3g} |"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=100)
    ap.add_argument("--seed-base", type=int, default=1000)
    ap.add_argument("--minutes", type=float, default=60.0)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "heavy_tails.md")
    args = ap.parse_args()
    seeds = range(args.seed_base, args.seed_base + args.seeds)
    lines = ["# N's 68 % interval under heavy-tailed white noise", "",
             f"`python bench/bench_heavy_tails.py --seeds {args.seeds} --seed-base {args.seed_base} "
             f"--minutes {args.minutes:g}`: CRM100 N + B, 100 Hz, {args.minutes:g} min, seeds "
             f"{seeds.start}..{seeds.stop - 1} (a recording per seed and case). Baseline: the Gaussian interval "
             f"(GLS covariance alone) on the same fits. Coverage has a standard error of "
             f"{math.sqrt(0.68 * 0.32 / args.seeds):.1%} at this count.", "",
             "| white noise | N kept | coverage 68 %: reported | coverage 68 %: Gaussian (before) | sd of N error "
             "| median half-width: reported | Gaussian | median excess kurtosis | heavy tails stated | kurtosis and step pass, share of the Allan curve time |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    with ProcessPoolExecutor(args.jobs) as pool:
        for case in CASES:
            runs = list(pool.map(one, [(s, case, args.minutes) for s in seeds]))
            kept = [r for r in runs if r["kept"]]
            err = np.array([r["err"] for r in kept])
            med = lambda key: float(np.median([r[key] for r in kept]))   # noqa: E731
            cost = float(np.median([r["t_kurt"] / r["t_allan"] for r in kept]))
            lines.append(f"| {case[0]} | {len(kept)}/{len(runs)} | {np.mean([r['cover'] for r in kept]):.0%} | "
                         f"{np.mean([r['cover_gauss'] for r in kept]):.0%} | {err.std():.2%} | {med('half'):.2%} | "
                         f"{med('half_gauss'):.2%} | {med('kurt'):.3g} | {np.mean([r['stated'] for r in kept]):.0%} | "
                         f"{cost:.1%} |")
            print(lines[-1], flush=True)
    lines += ["", *xsens_rows(), ""]
    args.out.write_text("\n".join(lines))
    print("\n".join(lines[-4:]))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
