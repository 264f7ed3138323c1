"""Time of the whole model selection per curve against a named baseline revision, same run.

    python bench/bench_selection_speed.py [--baseline a4cb5b3] [--curves 5] [--rounds 3]
        [--out bench/results]

The machine's speed drifts (the same loop took 0.9-1.7 s within a minute on this host), so an
absolute time from another day says little: this bench times this tree's fit_noise_model
and the baseline revision's (extracted with git archive) on the same curves, each in its own
process, alternating baseline and current ``--rounds`` times. The curves are 1 h recordings
of bench_fit_accuracy's N+M and N+B+S truths (no IEEE subset fits them, so the Markov and
sinusoid terms are tried) and its N+K truth (the IEEE subsets only), seeds 0..curves-1.
Each process warms up on its first curve, then times every curve once. The baseline must
choose the same model on the IEEE-only curves (checked). Writes selection_speed.{md,json}.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tarfile
import tempfile
import time
from io import BytesIO
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
CASES = ("N+M", "N+B+S", "N+K")

CHILD = r"""
import json, sys, time
import numpy as np
sys.path.insert(0, sys.argv[1])
from bench_fit_accuracy import CASES
from gyro_allan.core.allan import allan_deviation
from gyro_allan.core.fit import fit_noise_model
from gyro_allan.core.simulate import simulate
out = {}
for case in sys.argv[3].split(","):
    truth, rate, _ = CASES[case]
    curves = [allan_deviation(simulate(truth, 3600.0, rate, np.random.default_rng([s, 3600, 7])), rate,
                              "log:10", with_octaves=True).octave() for s in range(int(sys.argv[2]))]
    fit_noise_model(curves[0])
    times, labels = [], []
    for c in curves:
        t0 = time.perf_counter()
        f = fit_noise_model(c)
        times.append(time.perf_counter() - t0)
        labels.append(f.selection.chosen.label)
    out[case] = {"times_s": times, "chosen": labels}
print(json.dumps(out))
"""


def baseline_tree(rev: str, into: Path) -> Path:
    """The baseline revision's gyro_allan package (and setup.py), extracted with git archive;
    a revision with compiled loops (gyro_allan/core/_kernels.c) has them built in place."""
    blob = subprocess.run(["git", "-C", str(ROOT), "archive", rev, "gyro_allan", "setup.py"], capture_output=True,
                          check=True).stdout
    with tarfile.open(fileobj=BytesIO(blob)) as tar:
        tar.extractall(into, filter="data")
    build_in_place(into)
    return into


def revisions(baseline: str) -> tuple[str, str, bool]:
    """The baseline's and HEAD's short hashes, and whether this tree's package (gyro_allan,
    setup.py) has uncommitted changes: what a bench against a named revision reports."""
    git = ["git", "-C", str(ROOT)]

    def short(rev: str) -> str:
        return subprocess.run([*git, "rev-parse", "--short", rev], capture_output=True, text=True,
                              check=True).stdout.strip()

    dirty = bool(subprocess.run([*git, "status", "--porcelain", "gyro_allan", "setup.py"], capture_output=True,
                                text=True, check=True).stdout.strip())
    return short(baseline), short("HEAD"), dirty


def alternating(rev: str, rounds: int, run, warm: bool = False) -> tuple[dict[str, list[dict]], dict[str, dict]]:
    """run(tree) -> {"times": ..., "values": ...} for the baseline revision (extracted with
    baseline_tree) and this tree, alternating for ``rounds`` (after one untimed run of each
    when warm): each side's times per round, and its last values."""
    runs: dict[str, list[dict]] = {"baseline": [], "current": []}
    values: dict[str, dict] = {}
    with tempfile.TemporaryDirectory() as tmp:
        trees = {"baseline": baseline_tree(rev, Path(tmp)), "current": ROOT}
        for tree in trees.values() if warm else ():
            run(tree)
        for _ in range(rounds):
            for name, tree in trees.items():
                got = run(tree)
                runs[name].append(got["times"])
                values[name] = got["values"]
    return runs, values


def build_in_place(tree: Path) -> None:
    """A source tree with compiled loops (gyro_allan/core/_kernels.c) gets them built beside
    their source, so that PYTHONPATH=tree imports them; a tree with numba kernels needs nothing."""
    if (tree / "gyro_allan" / "core" / "_kernels.c").exists():
        subprocess.run([sys.executable, "setup.py", "-q", "build_ext", "--inplace"], cwd=tree, check=True,
                       stdout=subprocess.DEVNULL)


def run(tree: Path, curves: int) -> dict:
    env = {**os.environ, "PYTHONPATH": str(tree), "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
    out = subprocess.run([sys.executable, "-c", CHILD, str(HERE), str(curves), ",".join(CASES)],
                         capture_output=True, text=True, check=True, env=env, cwd=tempfile.gettempdir())
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--baseline", default="a4cb5b3")
    ap.add_argument("--curves", type=int, default=5)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--out", default=str(HERE / "results"))
    args = ap.parse_args()
    rev, head, dirty = revisions(args.baseline)
    times: dict[str, dict[str, list[float]]] = {"baseline": {c: [] for c in CASES},
                                                 "current": {c: [] for c in CASES}}
    chosen: dict[str, dict[str, list[str]]] = {}
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        base = baseline_tree(rev, Path(tmp))
        for _ in range(args.rounds):
            for name, tree in (("baseline", base), ("current", ROOT)):
                got = run(tree, args.curves)
                for c in CASES:
                    times[name][c] += got[c]["times_s"]
                chosen[name] = {c: got[c]["chosen"] for c in CASES}
    assert chosen["baseline"]["N+K"] == chosen["current"]["N+K"], chosen
    rows = []
    for c in CASES:
        b, n = float(np.median(times["baseline"][c])), float(np.median(times["current"][c]))
        rows.append({"case": c, "baseline_median_s": b, "current_median_s": n, "speedup": b / n,
                     "chosen_baseline": chosen["baseline"][c], "chosen_current": chosen["current"][c]})
    lines = [f"Whole selection (fit_noise_model) per 1-h curve: baseline {rev} against {head}"
             f"{' + uncommitted changes' if dirty else ''}, {args.curves} curves x {args.rounds} rounds "
             "each, alternating processes in the same run (`python bench/bench_selection_speed.py`).", "",
             "| curve | baseline median | current median | speed-up | chosen (current) |", "|---|---|---|---|---|"]
    for r in rows:
        kinds = sorted(set(r["chosen_current"]))
        lines.append(f"| {r['case']} | {r['baseline_median_s']:.3f} s | {r['current_median_s']:.3f} s | "
                     f"{r['speedup']:.2f}x | {', '.join(kinds)} |")
    lines += ["", f"{time.perf_counter() - t0:.0f} s in all."]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "selection_speed.md").write_text("\n".join(lines) + "\n")
    (out / "selection_speed.json").write_text(json.dumps({"baseline": rev, "current": head, "dirty": dirty,
                                                          "rows": rows, "times_s": times}, indent=1))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
