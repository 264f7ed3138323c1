"""Calibration of `gyro-allan plan`: the length it asks for against what recordings of that length give.

    python bench/bench_plan.py [--recordings 50] [--seed-base 10000] [--workers 2] [--out FILE.md]
    python bench/bench_plan.py --plan-only      # each case's plan and its time, no Monte Carlo

For each model and target, core.plan.required_duration gives a length; Monte Carlo
recordings of exactly that length (core.simulate.simulate, numpy default_rng(seed) for
seeds seed-base .. seed-base + recordings - 1, a fresh block per case) go through the
analysis' own path (allan_deviation log:10 with the octaves, fit_noise_model on the octave
grid). Reported per case: the planned length, the median half-width the fits report for
the term relative to the target (1.00 = as planned; the goal is 0.85 ... 1.15), the share
of recordings whose estimate is within +-target of the truth (the goal is 68 +- 5 %), and
how often the fit left the term out (counted as outside, half-width infinite).
The models: the CRM100 (the seed's N = 0.2209 deg/sqrt(h), B = 24.47 deg/h) at 100 Hz, and
an N + K model (Kalibr's example gyro, N = 1.6968e-4 rad/s/sqrt(Hz), K = 1.9393e-5
rad/s^2/sqrt(Hz)) at 200 Hz. test/core/test_plan.py checks a smaller run on other seeds.
"""

from __future__ import annotations

import os

# one BLAS thread per process: two pool workers with two spinning OpenBLAS threads each on
# two cores ran 3x slower (measured)
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import math
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from gyro_allan.core.allan import allan_deviation
from gyro_allan.core.fit import fit_noise_model
from gyro_allan.core.model import NoiseModel
from gyro_allan.core.plan import required_duration
from gyro_allan.core.simulate import simulate
from gyro_allan.crm100 import crm100_truth

NK = NoiseModel({"angle_random_walk": 1.6968e-4, "rate_random_walk": 1.9393e-5})
#: (label, model, rate Hz, [(term, target), ...])
CASES = [
    ("CRM100", crm100_truth(), 100.0, [("bias_instability", 0.05), ("bias_instability", 0.03),
                                       ("bias_instability", 0.02), ("bias_instability", 0.01),
                                       ("angle_random_walk", 0.005), ("angle_random_walk", 0.0025)]),
    ("N+K", NK, 200.0, [("rate_random_walk", 0.2), ("rate_random_walk", 0.1), ("rate_random_walk", 0.05),
                        ("angle_random_walk", 0.005), ("angle_random_walk", 0.0025)]),
]


def one_recording(model: NoiseModel, rate_hz: float, duration_s: float, term: str, seed: int) -> tuple[float, float]:
    """(reported relative half-width, relative error) of term in one recording; (inf, inf) if left out."""
    y = simulate(model, duration_s, rate_hz, np.random.default_rng(seed))
    res = allan_deviation(y, rate_hz, "log:10", with_octaves=True).octave()
    est = fit_noise_model(res).estimates.get(term)
    if est is None:
        return math.inf, math.inf
    truth = model.coefficients[term]
    return (est.ci68[1] - est.ci68[0]) / (2.0 * est.value), abs(est.value / truth - 1.0)


def calibrate(model: NoiseModel, rate_hz: float, term: str, target: float, seeds: list[int],
              pool: ProcessPoolExecutor | None) -> dict:
    """One case: planned length, and the Monte Carlo half-widths and errors at that length."""
    t0 = time.perf_counter()
    duration = required_duration(model, rate_hz, term, target)
    t_plan = time.perf_counter() - t0
    args = [(model, rate_hz, duration, term, s) for s in seeds]
    if pool is None:
        out = [one_recording(*a) for a in args]
    else:
        out = list(pool.map(one_recording, *zip(*args)))
    half = np.array([h for h, _ in out])
    err = np.array([e for _, e in out])
    return {"duration_s": duration, "plan_s": t_plan, "median_half_ratio": float(np.median(half) / target),
            "inside": float(np.mean(err <= target)), "left_out": int(np.sum(~np.isfinite(half))),
            "n": len(seeds)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--recordings", type=int, default=50)
    ap.add_argument("--seed-base", type=int, default=10_000)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default="")
    ap.add_argument("--plan-only", action="store_true", help="time each plan (in a warm process), no recordings")
    a = ap.parse_args()
    if a.plan_only:
        required_duration(NK, 200.0, "rate_random_walk", 0.5)  # imports and caches warm
        for label, model, rate, targets in CASES:
            for term, target in targets:
                t0 = time.perf_counter()
                d = required_duration(model, rate, term, target)
                print(f"{label} @ {rate:g} Hz | {term} to {100 * target:g} %: {d:.0f} s, "
                      f"planned in {1e3 * (time.perf_counter() - t0):.0f} ms")
        return
    lines = [f"Planner calibration: `python bench/bench_plan.py --recordings {a.recordings} "
             f"--seed-base {a.seed_base}` ({a.recordings} recordings per case, fresh seeds per case)", "",
             "| model | term | target | planned length | median reported half-width / target | "
             "inside +-target | term left out | plan time |",
             "|---|---|---|---|---|---|---|---|"]
    t_all = time.perf_counter()
    base = a.seed_base
    with ProcessPoolExecutor(a.workers) if a.workers > 1 else _Null() as pool:
        for label, model, rate, targets in CASES:
            for term, target in targets:
                seeds = list(range(base, base + a.recordings))
                base += a.recordings
                r = calibrate(model, rate, term, target, seeds, pool)
                d = r["duration_s"]
                length = f"{d / 3600:.3g} h" if d >= 3600 else f"{d / 60:.3g} min"
                lines.append(f"| {label} @ {rate:g} Hz | {term} | {100 * target:g} % | {length} | "
                             f"{r['median_half_ratio']:.2f} | {100 * r['inside']:.0f} % | {r['left_out']} | "
                             f"{1e3 * r['plan_s']:.0f} ms |")
                print(lines[-1], flush=True)
    lines += ["", f"total {time.perf_counter() - t_all:.0f} s"]
    text = "\n".join(lines) + "\n"
    print(text)
    if a.out:
        with open(a.out, "w") as fh:
            fh.write(text)


class _Null:
    def __enter__(self):
        return None

    def __exit__(self, *exc):
        return False


if __name__ == "__main__":
    main()
