"""Allan deviation speed and memory against allantools.oadev (the baseline), same run.

    python bench/bench_allan.py [--sizes 1e6,1e7,4e7] [--grids octave,log:10]

Each job runs in its own process; memory is the peak RSS the job adds on top of the
input samples. Ratios are allantools / ours for time, ours / allantools for memory.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent


def job(impl: str, n: float, grid: str) -> dict:
    out = subprocess.run([sys.executable, str(HERE / "_measure.py"), impl, str(n), grid],
                         capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--sizes", default="1e6,1e7,4e7")
    ap.add_argument("--grids", default="octave,log:10")
    args = ap.parse_args()
    print("| samples | grid | taus | gyro_allan time (s) | allantools time (s) | speed-up | "
          "gyro_allan peak (MB) | allantools peak (MB) | memory ratio |")
    print("|---|---|---|---|---|---|---|---|---|")
    for n in [float(s) for s in args.sizes.split(",")]:
        for grid in args.grids.split(","):
            ours = job("gyro_allan", n, grid)
            base = job("allantools", n, grid)
            assert abs(ours["adev0"] / base["adev0"] - 1) < 1e-9
            print(f"| {n:.0e} | {grid} | {ours['n_taus']} | {ours['time_s']:.2f} | {base['time_s']:.2f} | "
                  f"{base['time_s'] / ours['time_s']:.1f}x | {ours['peak_mb']:.0f} | {base['peak_mb']:.0f} | "
                  f"{ours['peak_mb'] / base['peak_mb']:.2f} |", flush=True)


if __name__ == "__main__":
    main()
