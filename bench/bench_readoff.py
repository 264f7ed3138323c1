"""The classic slope read-off (fit.readoff) against the same read-off taken anywhere on the curve.

    python bench/bench_readoff.py [--seeds 100] [--seed-base 20000] [--jobs 2] [--out bench/results/readoff.md]

The very recordings of bench_fit_accuracy.py (its cases, lengths and seed scheme, so the
baseline column reproduces that bench's "readoff" rows), each on its log:10 Allan curve:

- readoff: this package's read-off (IEEE Std 952 fig. C.8): Q and N in the first stretch
  at their slope of the curve's first descent, K and R after that descent;
- baseline "anywhere": the read-off before that restriction, each term where the local
  slope is nearest its own anywhere on the curve (written out below).

Per case, length and true term: median, 90th-percentile and RMS relative error over the
runs that read it, and the share of runs that read nothing (no slope within 0.15 of the
term's). No threshold was chosen here: the tolerance is fit.readoff's, unchanged.
"""

from __future__ import annotations

import argparse
import math
import multiprocessing as mp
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_fit_accuracy import CASES, SYM, recording  # noqa: E402  (the same recordings)

from gyro_allan.core.allan import allan_deviation  # noqa: E402
from gyro_allan.core.fit import _local_slopes, readoff  # noqa: E402
from gyro_allan.core.model import FLICKER_ADEV_FACTOR, TERM_BY_NAME, TERM_NAMES  # noqa: E402


def readoff_anywhere(res, tolerance: float = 0.15) -> dict[str, float | None]:
    """The baseline: each sloped term read where the local slope is nearest its own on the whole curve."""
    slopes = _local_slopes(res)
    out: dict[str, float | None] = {}
    for term in (TERM_BY_NAME[n] for n in TERM_NAMES):
        if term.name == "bias_instability":
            out[term.name] = float(np.min(res.adev) / FLICKER_ADEV_FACTOR)
            continue
        i = int(np.argmin(np.abs(slopes - term.slope)))
        out[term.name] = (None if abs(slopes[i] - term.slope) > tolerance else
                          float(res.adev[i]) / math.sqrt(float(term.basis(np.array([res.tau_s[i]]))[0])))
    return out


def one_run(task: tuple[str, float, int]) -> dict:
    case, hours, seed = task
    y, rate = recording(case, hours, seed)           # bench_fit_accuracy's recordings
    res = allan_deviation(y, rate, "log:10", with_octaves=True)
    return {"case": case, "hours": hours, "readoff": readoff(res)[0], "anywhere": readoff_anywhere(res)}


def rows(runs: list[dict]) -> list[str]:
    out = ["| case | length | term | readoff: median abs err | 90 % | RMS | none read "
           "| anywhere (baseline): median abs err | 90 % | RMS | none read |",
           "|---|---|---|---|---|---|---|---|---|---|---|"]
    for case, (truth, _, lengths) in CASES.items():
        for hours in lengths:
            sub = [r for r in runs if r["case"] == case and r["hours"] == hours]
            for name, tv in truth.coefficients.items():
                if name not in TERM_NAMES:
                    continue
                cells = []
                for method in ("readoff", "anywhere"):
                    vals = [r[method][name] for r in sub]
                    err = np.array([v / tv - 1.0 for v in vals if v is not None])
                    none = 1.0 - err.size / len(sub)
                    cells += ([f"{100 * np.median(np.abs(err)):.2f} %", f"{100 * np.percentile(np.abs(err), 90):.2f} %",
                               f"{100 * np.sqrt(np.mean(err ** 2)):.2f} %"] if err.size else ["—"] * 3)
                    cells.append(f"{100 * none:.0f} %")
                out.append(f"| {case} | {hours * 60:.0f} min | {SYM[name]} | " + " | ".join(cells) + " |")
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=100)
    ap.add_argument("--seed-base", type=int, default=20000)
    ap.add_argument("--jobs", type=int, default=mp.cpu_count())
    ap.add_argument("--out", type=Path, default=Path(__file__).resolve().parent / "results" / "readoff.md")
    args = ap.parse_args()
    tasks = [(case, h, s) for case, (_, _, lengths) in CASES.items() for h in lengths
             for s in range(args.seed_base, args.seed_base + args.seeds)]
    t0 = time.perf_counter()
    with mp.get_context("spawn").Pool(args.jobs) as pool:
        runs = pool.map(one_run, sorted(tasks, key=lambda t: -t[1]), chunksize=1)
    wall = time.perf_counter() - t0
    text = "\n".join([f"# Slope read-off (`python bench/bench_readoff.py --seeds {args.seeds} --seed-base "
                      f"{args.seed_base}`)", "",
                      f"{len(runs)} recordings, bench_fit_accuracy.py's, seeds {args.seed_base}-"
                      f"{args.seed_base + args.seeds - 1} per row; {wall:.0f} s on {args.jobs} processes.", ""]
                     + rows(runs)) + "\n"
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text)
    print(text)


if __name__ == "__main__":
    main()
