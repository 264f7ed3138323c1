"""How the rate ramp's weighting and prior trade K's omission against R's, on tuning seeds.

    python bench/bench_ramp_prior.py --tree DIR [--label NAME] [--seeds 100] [--seed-base 0]
        [--jobs 2] [--out bench/results]

DIR is a checkout of gyro_allan (this one, or `git worktree add /tmp/wt 8f566fe`, the commit
whose weights took the ramp's AVAR covariance as deterministic, fit._ramp_cross). On the
same recordings (bench_fit_accuracy's N+K at 20 min, 40 min and 1 h, and its 10 h N+K+R and
N+B+K+R rows, seeds [seed, length_s, 0, 952]) it runs that tree's select_model once, keeps
every eligible subset's BIC, and re-ranks them with an extra rate-ramp prior delta added to
PRIOR_PENALTY's: the share of records where K is omitted and R kept (N+K), and where R is
omitted (the 10 h rows), per delta. Appends a table per tree to ramp_prior.md in --out.
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse
import multiprocessing as mp
import sys
import time
from pathlib import Path

import numpy as np

ROWS = (("N+K", 1 / 3), ("N+K", 2 / 3), ("N+K", 1.0), ("N+K+R", 10.0), ("N+B+K+R", 10.0))
DELTAS = (0, 1, 2, 3, 4, 6, 8)
SYMBOL = {"quantization": "Q", "angle_random_walk": "N", "bias_instability": "B", "rate_random_walk": "K",
          "rate_ramp": "R"}


def _init(tree: str) -> None:
    sys.path[:0] = [tree, str(Path(tree) / "bench")]


def one_run(task: tuple[str, float, int]) -> list[tuple[frozenset[str], float]]:
    """Every eligible subset's symbols and BIC for one recording (the tree's select_model)."""
    from bench_fit_accuracy import CASES
    from gyro_allan.core.allan import allan_deviation
    from gyro_allan.core.fit import select_model
    from gyro_allan.core.simulate import simulate
    case, hours, seed = task
    truth, rate, _ = CASES[case]
    y = simulate(truth, hours * 3600.0, rate, np.random.default_rng([seed, int(round(hours * 3600)), 0, 952]))
    sel = select_model(allan_deviation(y, rate, "octave"))
    ok = [s for s in sel.subsets if s.identifiable]
    eligible = [s for s in ok if s.fits] or ok
    return [(frozenset(SYMBOL.get(n, n) for n in s.names), s.score) for s in eligible]


def table(label: str, runs: dict[tuple[str, float], list]) -> str:
    head = " | ".join(f"{c} {60 * h:.0f} min: K omitted / R kept" if c == "N+K" else f"{c} {h:.0f} h: R omitted"
                      for c, h in ROWS)
    lines = [f"{label}:", "", f"| extra R prior | {head} |", "|---" * (len(ROWS) + 1) + "|"]
    for d in DELTAS:
        cells = []
        for key in ROWS:
            wins = [min(e, key=lambda s: s[1] + d * ("R" in s[0]))[0] for e in runs[key]]
            n = len(wins)
            if key[0] == "N+K":
                cells.append(f"{100 * sum('K' not in w for w in wins) / n:.0f} / {100 * sum('R' in w for w in wins) / n:.0f} %")
            else:
                cells.append(f"{100 * sum('R' not in w for w in wins) / n:.0f} %")
        lines.append(f"| {d} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--tree", required=True, help="a gyro_allan checkout whose select_model is measured")
    ap.add_argument("--label", default=None, help="the table's title (default: the tree's path)")
    ap.add_argument("--seeds", type=int, default=100)
    ap.add_argument("--seed-base", type=int, default=0)
    ap.add_argument("--jobs", type=int, default=mp.cpu_count())
    ap.add_argument("--out", default="bench/results")
    args = ap.parse_args()
    tree = str(Path(args.tree).resolve())
    tasks = [(c, h, s) for c, h in ROWS for s in range(args.seed_base, args.seed_base + args.seeds)]
    t0 = time.perf_counter()
    with mp.get_context("spawn").Pool(args.jobs, initializer=_init, initargs=(tree,)) as pool:
        got = pool.map(one_run, tasks, chunksize=1)
    runs: dict[tuple[str, float], list] = {key: [] for key in ROWS}
    for (c, h, _), eligible in zip(tasks, got):
        runs[(c, h)].append(eligible)
    text = table(f"{args.label or tree}, seeds {args.seed_base}..{args.seed_base + args.seeds - 1}", runs)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    with open(out / "ramp_prior.md", "a") as f:
        f.write(text + "\n\n")
    print(text)
    print(f"{len(tasks)} recordings in {time.perf_counter() - t0:.0f} s; appended to {out}/ramp_prior.md")


if __name__ == "__main__":
    main()
