"""Coverage of the 68 % Allan-deviation intervals, by Monte Carlo (enough runs for +-5 %).

    python bench/bench_allan_ci.py [--runs 2000] [--n 8192]

White rate noise and rate random walk; every octave tau up to a tenth of the record.
With 2000 runs the standard error of a coverage is about 1 %.
"""

from __future__ import annotations

import argparse

import numpy as np

from gyro_allan.core.allan import allan_deviation
from gyro_allan.core.model import NoiseModel
from gyro_allan.core.simulate import simulate


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--runs", type=int, default=2000)
    ap.add_argument("--n", type=int, default=8192)
    args = ap.parse_args()
    cases = {"white rate (N)": NoiseModel({"angle_random_walk": 1e-3}),
             "rate random walk (K)": NoiseModel({"rate_random_walk": 1e-4})}
    worst = 0.0
    for label, truth in cases.items():
        rng = np.random.default_rng(2026)
        hits = None
        for _ in range(args.runs):
            res = allan_deviation(simulate(truth, args.n / 10.0, 10.0, rng), 10.0, "octave")
            keep = res.m <= args.n // 10
            true = truth.adev(res.tau_s[keep])
            inside = (res.adev_lo[keep] <= true) & (true <= res.adev_hi[keep])
            hits = inside.astype(int) if hits is None else hits + inside
        cover = hits / args.runs
        worst = max(worst, float(np.max(np.abs(cover - 0.68))))
        print(f"{label}: m = {res.m[keep].tolist()}")
        print("  coverage: " + " ".join(f"{c:.3f}" for c in cover))
    print(f"worst |coverage - 0.68| = {worst:.3f} ({'within' if worst <= 0.05 else 'OUTSIDE'} +-0.05)")


if __name__ == "__main__":
    main()
