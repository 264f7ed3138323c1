"""Records with gaps: the pooled-segment Allan curve and fit against the same record whole.

    python bench/bench_segments.py [--seeds 200] [--seed-base 1000]

Monte Carlo (numpy default_rng(seed), seeds seed-base .. seed-base + seeds - 1): the CRM100
model (N = 0.2209 deg/sqrt(h), B = 24.47 deg/h), 1 h at 100 Hz, cut by 5 gaps of 2 s at
random places (as five recorder restarts would). Reported, gapped against whole:
- the share of seeds where the pooled curve agrees with the whole record's within the pooled
  68 % half-width at every tau up to 1/8 of the longest piece;
- the 68 % coverage of the truth by N and B, gapped and whole (nominal 68 %);
- the median relative half-width of N and B, gapped and whole (what the lost data cost);
- the share of seeds where the longest stretch alone (the analysis before) covers the truth.
The tests' thresholds (test_allan_segments.py) were set on seeds 100..219; report on fresh ones.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from gyro_allan.core.allan import allan_deviation
from gyro_allan.core.fit import fit_noise_model
from gyro_allan.core.simulate import simulate
from gyro_allan.crm100 import crm100_truth

RATE_HZ = 100.0


def one(seed: int, truth) -> dict:
    y = simulate(truth, 3600.0, RATE_HZ, np.random.default_rng(seed))
    rng = np.random.default_rng(seed + 10**6)
    starts = np.sort(rng.choice(np.arange(1000, y.size - 1000), 5, replace=False))
    edges, a = [], 0
    for s in starts:
        if s > a:
            edges.append((a, int(s)))
        a = int(s) + 200                 # 2 s missing
    edges.append((a, y.size))
    segs = [(a, b) for a, b in edges if b > a]
    whole = allan_deviation(y, RATE_HZ, "octave")
    cut = allan_deviation(y, RATE_HZ, "octave", segments=segs)
    k = int(np.searchsorted(cut.m, max(b - a for a, b in segs) // 8, side="right"))
    half = (cut.adev_hi - cut.adev_lo) / (2.0 * cut.adev)
    agree = bool(np.all(np.abs(cut.adev[:k] / whole.adev[:k] - 1.0) < half[:k]))
    longest = max(segs, key=lambda ab: ab[1] - ab[0])
    out = {"agree": agree}
    for label, res in (("whole", whole), ("cut", cut),
                       ("longest", allan_deviation(y[longest[0]:longest[1]], RATE_HZ, "octave"))):
        fit = fit_noise_model(res)
        for term in ("angle_random_walk", "bias_instability"):
            t = fit.estimates.get(term)
            value = truth.coefficients[term]
            out[f"{label}.{term}.cover"] = bool(t and t.ci68[0] <= value <= t.ci68[1])
            out[f"{label}.{term}.half"] = (t.ci68[1] - t.ci68[0]) / (2 * t.value) if t else float("nan")
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=200)
    ap.add_argument("--seed-base", type=int, default=1000)
    args = ap.parse_args()
    truth = crm100_truth()
    t0 = time.perf_counter()
    rows = [one(s, truth) for s in range(args.seed_base, args.seed_base + args.seeds)]
    n = len(rows)
    print(f"{n} seeds ({args.seed_base}..{args.seed_base + n - 1}), 1 h CRM100 at 100 Hz, 5 gaps of 2 s; "
          f"{time.perf_counter() - t0:.0f} s (`python bench/bench_segments.py --seeds {args.seeds} "
          f"--seed-base {args.seed_base}`)\n")
    print(f"pooled curve within its 68 % half-width of the whole record's, every tau to 1/8 of the longest "
          f"piece: {np.mean([r['agree'] for r in rows]):.1%}\n")
    print("| record | N covers truth | B covers truth | N half-width (median) | B half-width (median) |")
    print("|---|---|---|---|---|")
    for label, name in (("whole", "whole, gap-free"), ("cut", "5 gaps, segments pooled"),
                        ("longest", "5 gaps, longest stretch only (before)")):
        cov = [np.mean([r[f"{label}.{t}.cover"] for r in rows]) for t in ("angle_random_walk", "bias_instability")]
        half = [np.nanmedian([r[f"{label}.{t}.half"] for r in rows]) for t in ("angle_random_walk", "bias_instability")]
        print(f"| {name} | {cov[0]:.1%} | {cov[1]:.1%} | {half[0]:.2%} | {half[1]:.2%} |")


if __name__ == "__main__":
    main()
