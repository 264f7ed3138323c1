"""The compiled loops (gyro_allan/core/_kernels.c) against the numba kernels they replaced.

    python bench/bench_kernels.py [--baseline 0c9f970] [--rounds 3] [--out bench/results]

The baseline revision (the last with numba kernels, extracted with git archive) and this
tree each run in their own fresh processes, alternating ``--rounds`` times (this host's
speed drifts, so only runs interleaved in time compare). Each process reports:
- start-up: importing the module that holds the Allan kernel and its first call on a
  small record (numba: its import, the kernel's decorators and the load from its on-disk
  cache, filled by an untimed process first; C: the extension's import);
- the Allan sums of one axis with ``second_difference_sums`` (every tau, pieces of the
  record on a thread pool of both cores), at 3 h · 200 Hz (2.16 M samples, the log:10 grid)
  and 10 h · 1 kHz (36 M samples), and the overlapping kernel on one thread at 3 h;
- the lag-1 power sums and the smallest step over 36 M samples, and the second-order
  ramp filter over 1 M steps.
Each timing is the best of 3 calls in the process; the table gives the median over the
rounds, and the largest difference between the two sides' results relative to the largest
result (summation order). Writes kernels.{md,json}.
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
import json, sys, time
t0 = time.perf_counter()
try:
    from gyro_allan.core.kernels import overlapping_sums, lag1_power_sums, smallest_step, second_order_run
except ImportError:                                  # the numba revision: the same kernels, private
    from gyro_allan.core.allan import _overlapping_sums as overlapping_sums
    from gyro_allan.core.allan import _lag1_power_sums as lag1_power_sums, _smallest_step as smallest_step
    from gyro_allan.core.simulate import _second_order_run as second_order_run
import numpy as np
overlapping_sums(np.zeros(64), np.ones(1, dtype=np.int64), 0, 62)
startup = time.perf_counter() - t0
from gyro_allan.core.allan import angle_from_rate, second_difference_sums, tau_grid
from gyro_allan.core.simulate import SecondOrderStep

def best(f, *a):
    times = []
    for _ in range(3):
        t = time.perf_counter(); r = f(*a); times.append(time.perf_counter() - t)
    return min(times), r

rng = np.random.default_rng(1)
out = {"startup_s": startup}
vals = {}
for name, n, rate in (("3h_200Hz", 3 * 3600 * 200, 200.0), ("10h_1kHz", 10 * 3600 * 1000, 1000.0)):
    x = angle_from_rate(rng.standard_normal(n))
    ms = tau_grid("log:10", n, rate)
    out[f"allan_{name}_s"], (s, _) = best(second_difference_sums, x, ms)
    vals[f"allan_{name}"] = s.tolist()
    if name == "3h_200Hz":
        out["overlapping_one_thread_3h_s"], _ = best(overlapping_sums, x, ms, 0, x.size)
    del x
y = rng.standard_normal(36_000_000)
out["lag1_power_sums_36M_s"], r = best(lag1_power_sums, y, 1.0)
vals["lag1"] = [float(v) for v in r]
out["smallest_step_36M_s"], r = best(smallest_step, y, 1.0)
vals["step"] = [float(r)]
del y
step = SecondOrderStep.build(1e-3, 0.01, 2e-6)
z = rng.standard_normal((1_000_000, 3))
out["second_order_run_1M_s"], r = best(second_order_run, step.phi, step.chol, np.zeros(2), z, step.n_sub)
vals["ramp"] = r[::1000].tolist()
print(json.dumps({"times": out, "values": vals}))
"""

ROWS = (("startup_s", "start-up: import + first call"),
        ("allan_3h_200Hz_s", "Allan sums, one axis, 3 h 200 Hz (both cores)"),
        ("allan_10h_1kHz_s", "Allan sums, one axis, 10 h 1 kHz (both cores)"),
        ("overlapping_one_thread_3h_s", "overlapping kernel, 3 h, one thread"),
        ("lag1_power_sums_36M_s", "lag-1 power sums, 36 M samples"),
        ("smallest_step_36M_s", "smallest step, 36 M samples"),
        ("second_order_run_1M_s", "second-order ramp filter, 1 M steps"))


def run(tree: Path) -> dict:
    env = {**os.environ, "PYTHONPATH": str(tree), "OPENBLAS_NUM_THREADS": "1"}
    out = subprocess.run([sys.executable, "-c", CHILD], capture_output=True, text=True, env=env,
                         cwd=tempfile.gettempdir())
    if out.returncode != 0:
        raise SystemExit(f"{tree}: {out.stderr.strip()[-600:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--baseline", default="0c9f970")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--out", default=str(HERE / "results"))
    args = ap.parse_args()
    rev, head, dirty = revisions(args.baseline)
    t0 = time.perf_counter()
    runs, values = alternating(rev, args.rounds, run, warm=True)      # warm: numba's cache, the pages
    med = {name: {k: float(np.median([r[k] for r in rs])) for k, _ in ROWS} for name, rs in runs.items()}
    diff = {}
    for k in values["current"]:
        a = np.array(values["baseline"][k])
        b = np.array(values["current"][k])
        diff[k] = float(np.max(np.abs(b - a)) / max(float(np.max(np.abs(a))), 1e-300))
    lines = [f"# Compiled loops against numba (`python bench/bench_kernels.py --baseline {args.baseline} "
             f"--rounds {args.rounds}`)", "",
             f"Baseline {rev} (numba {_numba_version()} kernels, on-disk cache) against {head}"
             f"{' + uncommitted changes' if dirty else ''} (gyro_allan/core/_kernels.c), {args.rounds} rounds of "
             f"alternating fresh processes, {os.cpu_count()} cores; medians over the rounds of each process' best "
             "of 3 calls.", "",
             "| what | numba (baseline) | C (current) | current / baseline |", "|---|---|---|---|"]
    for k, label in ROWS:
        b, c = med["baseline"][k], med["current"][k]
        lines.append(f"| {label} | {b:.4f} s | {c:.4f} s | {c / b:.2f} |")
    lines += ["", "Largest difference between the two sides' results, relative to the largest result: "
              + ", ".join(f"{k} {v:.1e}" for k, v in diff.items()), "",
              f"{time.perf_counter() - t0:.0f} s in all."]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "kernels.md").write_text("\n".join(lines) + "\n")
    (out / "kernels.json").write_text(json.dumps({"baseline": rev, "current": head, "dirty": dirty, "medians_s": med,
                                                  "max_rel_diff": diff, "runs": runs}, indent=1) + "\n")
    print("\n".join(lines))


def _numba_version() -> str:
    try:
        import numba
    except ImportError:
        return "?"
    return numba.__version__


if __name__ == "__main__":
    main()
