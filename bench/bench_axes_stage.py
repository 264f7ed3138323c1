"""The in-memory stages of a 10 h, 1 kHz, 6-axis analysis at two revisions, alternating.

    python bench/bench_axes_stage.py [--baseline 1cbdcf6] [--rounds 3] [--hours 10] [--out bench/results]

What ``gyro-allan analyze`` does once a bag is decoded, without the bag: each fresh process
(the baseline revision extracted with git archive, or this tree; they alternate, since
this host's speed drifts) builds the same series (white rate noise plus rate random walk
on every axis, 1 kHz, seed 5; the timing check on its stamps, untimed) and times
- the motion check of a bag's read (``recording.find_motion`` on the three gyro axes);
- the six axes' Allan curves, selections, fits and output files
  (``analysis.analyze_series``, no plot), and within it the Allan curves' own time
  (the per-axis ``timing_s.allan`` of its model.json files, summed).
The table gives the median over the rounds and the current / baseline ratio, and checks
that both revisions wrote the same models (the largest relative difference of any
coefficient). Writes axes_stage.{md,json}.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from bench_selection_speed import alternating, revisions

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent

CHILD = r"""
import json, sys, tempfile, time
from pathlib import Path
import numpy as np
from gyro_allan.analysis import analyze_series
from gyro_allan.io.bag import ImuSeries
from gyro_allan.io.timing import check_timing
from gyro_allan.recording import find_motion

hours = float(sys.argv[1])
rate, n = 1000.0, int(round(float(sys.argv[1]) * 3600 * 1000))
rng = np.random.default_rng(5)
cols = np.empty((n, 6), order="F")                     # a bag's column-major samples
for k in range(6):
    cols[:, k] = 1e-3 * np.sqrt(rate) * rng.standard_normal(n)
    cols[:, k] += np.cumsum(rng.standard_normal(n)) * (2e-5 / np.sqrt(rate))
stamp = 1_700_000_000_000_000_000 + np.arange(n, dtype=np.int64) * 1_000_000
gyro, accel = cols[:, :3], cols[:, 3:]
stamp, gyro, accel, timing = check_timing(stamp, gyro, accel, source="bench")
out = {}
t = time.perf_counter(); find_motion(stamp, gyro, rate); out["motion_check_s"] = time.perf_counter() - t
series = ImuSeries("/imu/data_raw", "imu", np.zeros(0, np.int64), gyro, accel, rate, "header", timing)
axes = [(q, a) for q in ("gyro", "accel") for a in "xyz"]
with tempfile.TemporaryDirectory() as d:
    t = time.perf_counter(); analyze_series(series, axes, Path(d) / "out", plot=False)
    out["axes_stage_s"] = time.perf_counter() - t
    models = {f"{q}_{a}": json.loads((Path(d) / "out" / f"{q}_{a}" / "model.json").read_text()) for q, a in axes}
out["allan_curves_s"] = sum(m["timing_s"]["allan"] for m in models.values())
values = {k: {t: v["value"] for t, v in m["terms"].items()} for k, m in models.items()}
print(json.dumps({"times": out, "values": values}))
"""

ROWS = (("motion_check_s", "motion check of the read (find_motion, 3 gyro axes)"),
        ("axes_stage_s", "six axes: curves, selections, fits, outputs (analyze_series, no plot)"),
        ("allan_curves_s", "of which the six Allan curves"))


def run(tree: Path, hours: float) -> dict:
    env = {**os.environ, "PYTHONPATH": str(tree), "MPLBACKEND": "Agg"}
    out = subprocess.run([sys.executable, "-c", CHILD, str(hours)], capture_output=True, text=True, env=env,
                         cwd=tempfile.gettempdir())
    if out.returncode != 0:
        raise SystemExit(f"{tree}: {out.stderr.strip()[-800:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def _largest_difference(a: dict, b: dict) -> float:
    worst = 0.0
    for axis, coefs in a.items():
        for name, v in coefs.items():
            w = b[axis].get(name)
            worst = max(worst, float("inf") if w is None else abs(v - w) / max(abs(w), 1e-300))
        worst = max(worst, float("inf") if set(coefs) != set(b[axis]) else 0.0)
    return worst


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--baseline", default="1cbdcf6")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--hours", type=float, default=10.0)
    ap.add_argument("--out", default=str(HERE / "results"))
    args = ap.parse_args()
    rev, head, dirty = revisions(args.baseline)
    t0 = time.perf_counter()
    runs, values = alternating(rev, args.rounds, lambda tree: run(tree, args.hours))
    med = {name: {k: float(np.median([r[k] for r in rs])) for k, _ in ROWS} for name, rs in runs.items()}
    diff = _largest_difference(values["current"], values["baseline"])
    lines = [f"# In-memory stages of the analysis (`python bench/bench_axes_stage.py --baseline {args.baseline} "
             f"--rounds {args.rounds} --hours {args.hours:g}`)", "",
             f"{args.hours:g} h at 1 kHz, 6 axes (white rate noise + rate random walk), built in memory; baseline "
             f"{rev} against {head}{' + uncommitted changes' if dirty else ''}, {args.rounds} rounds of "
             f"alternating fresh processes, {os.cpu_count()} cores; medians over the rounds.", "",
             "| stage | baseline | current | current / baseline | runs, baseline | runs, current |",
             "|---|---|---|---|---|---|"]
    for k, label in ROWS:
        b, c = med["baseline"][k], med["current"][k]
        lines.append(f"| {label} | {b:.2f} s | {c:.2f} s | {c / b:.2f} | "
                     + " ".join(f"{r[k]:.2f}" for r in runs["baseline"]) + " | "
                     + " ".join(f"{r[k]:.2f}" for r in runs["current"]) + " |")
    lines += ["", f"Largest relative difference between the two revisions' coefficients: {diff:.1e}", "",
              f"{time.perf_counter() - t0:.0f} s in all."]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "axes_stage.md").write_text("\n".join(lines) + "\n")
    (out / "axes_stage.json").write_text(json.dumps({"baseline": rev, "current": head, "dirty": dirty,
                                                     "runs": runs, "median": med, "coefficient_difference": diff},
                                                    indent=2) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
