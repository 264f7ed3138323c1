"""The 3 h end-to-end analysis at two revisions, in alternating runs: is a change faster?

    python bench/bench_end_to_end_ab.py --baseline REV [--runs 8] [--workdir DIR] [--long [--long-runs 3]]

This host's speed drifts by up to 2x within an hour, so two revisions compare only in runs
interleaved in time. The baseline revision is checked out into a git worktree under
--workdir; this tree is the candidate. Each run is ``gyro-allan analyze BAG --axes all``
(the installed entry point, with PYTHONPATH set to the tree, so both revisions run from
source; a tree with compiled loops, gyro_allan/core/_kernels.c, has them built in place
first, one with numba kernels fills its own numba cache) on bench_end_to_end's 3 h sqlite3
and mcap bags (generated there if absent), one untimed run per tree first. --long adds
bench_end_to_end's 10 h, 1 kHz mcap bag (13 GB; the 3 h bags evicted from the page cache
first, this one read through before each run, the share of it then cached reported).
Writes end_to_end_ab.{md,json} into --out (bench/results).
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

from bench_end_to_end import _cached_fraction, _cpu_times, _evict, _exe, _read_all, _steal, make_bag
from bench_selection_speed import build_in_place

ROOT = Path(__file__).resolve().parents[1]


def _rev(tree: Path) -> str:
    return subprocess.run(["git", "-C", str(tree), "rev-parse", "--short", "HEAD"], capture_output=True,
                          text=True, check=True).stdout.strip()


def _run(tree: Path, bag: Path, out: Path) -> tuple[float, float]:
    """Wall time (s) and steal of one analysis from the source in tree."""
    import os
    import time

    env = dict(os.environ, PYTHONPATH=str(tree), MPLBACKEND="Agg")
    before = _cpu_times()
    t = time.perf_counter()
    r = subprocess.run([_exe(), "analyze", str(bag), "--axes", "all", "--out", str(out)], env=env,
                       capture_output=True, text=True)
    wall = time.perf_counter() - t
    if r.returncode != 0:
        raise SystemExit(f"{tree}: analyze {bag} failed: {r.stderr.strip()[-400:]}")
    return wall, _steal(before, _cpu_times())


def _long(args, trees: dict[str, Path]) -> dict:
    """The 10 h bag: before each run the bag is read through (its 13 GB share the page cache
    with nothing else of this bench's), the trees in alternating order."""
    bag = args.workdir / "e2e_10h_mcap"
    if not bag.exists():
        make_bag(bag, 10.0, 1000.0, "mcap", seed=17)         # bench_end_to_end's part_long
    for storage in ("sqlite3", "mcap"):
        for f in (args.workdir / f"e2e_3h_{storage}").iterdir():
            _evict(f)
    walls: dict[str, list[float]] = {k: [] for k in trees}
    steals, cached = [], []
    for i in range(args.long_runs):
        order = list(trees.items()) if i % 2 == 0 else list(trees.items())[::-1]
        for k, tree in order:
            _read_all(bag)
            cached.append(_cached_fraction(bag))
            w, st = _run(tree, bag, args.workdir / "ab_out")
            walls[k].append(w)
            steals.append(st)
    d = {"walls_s": walls, "median_s": {k: statistics.median(v) for k, v in walls.items()},
         "steal_median": statistics.median(steals), "cached_min": min(cached)}
    print("10 h", d["median_s"], f"cached >= {min(cached):.0%}", flush=True)
    return d


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--baseline", required=True, help="the revision to compare this tree against")
    ap.add_argument("--runs", type=int, default=8)
    ap.add_argument("--workdir", type=Path, default=Path(tempfile.gettempdir()) / "gyro_allan_e2e")
    ap.add_argument("--out", type=Path, default=ROOT / "bench" / "results")
    ap.add_argument("--long", action="store_true", help="also the 10 h, 1 kHz mcap bag")
    ap.add_argument("--long-runs", type=int, default=3)
    args = ap.parse_args()
    args.workdir.mkdir(parents=True, exist_ok=True)
    base = args.workdir / "ab_baseline"
    if base.exists():
        subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(base)], check=True)
    subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", "-q", str(base), args.baseline],
                   check=True)
    trees = {"baseline": base, "candidate": ROOT}
    for tree in trees.values():
        build_in_place(tree)
    revs = {k: _rev(t) for k, t in trees.items()}
    dirty = subprocess.run(["git", "-C", str(ROOT), "status", "--porcelain", "--untracked-files=no"],
                           capture_output=True, text=True).stdout.strip()
    if dirty:
        revs["candidate"] += " + uncommitted changes"
    doc = {"command": " ".join(["python bench/bench_end_to_end_ab.py", *sys.argv[1:]]), "revisions": revs,
           "storage": {}}
    try:
        for storage in ("sqlite3", "mcap"):
            bag = args.workdir / f"e2e_3h_{storage}"
            if not bag.exists():
                make_bag(bag, 3.0, 200.0, storage, seed=16)
            for tree in trees.values():
                _run(tree, bag, args.workdir / "ab_out")          # caches: numba's, the bag's pages
            walls: dict[str, list[float]] = {k: [] for k in trees}
            steals: list[float] = []
            for _ in range(args.runs):
                for k, tree in trees.items():
                    w, st = _run(tree, bag, args.workdir / "ab_out")
                    walls[k].append(w)
                    steals.append(st)
            doc["storage"][storage] = {"walls_s": walls, "median_s": {k: statistics.median(v) for k, v in walls.items()},
                                       "steal_median": statistics.median(steals)}
            print(storage, doc["storage"][storage]["median_s"], flush=True)
        if args.long:
            doc["storage"]["mcap, 10 h 1 kHz"] = _long(args, trees)
    finally:
        subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(base)], check=False)
    lines = [f"# End to end A/B (`{doc['command']}`)", "",
             f"3 h at 200 Hz, 6 axes (bench_end_to_end's bags), `gyro-allan analyze BAG --axes all`, {args.runs} "
             f"alternating runs per revision; baseline {revs['baseline']}, candidate {revs['candidate']}."
             + (f" 10 h at 1 kHz, 6 axes (36 M messages, mcap): {args.long_runs} runs per revision, each after "
                f"reading the bag through (then at least {doc['storage']['mcap, 10 h 1 kHz']['cached_min']:.0%} of "
                "it in the page cache, mincore)." if args.long else ""), "",
             "| storage | baseline median (s) | candidate median (s) | candidate / baseline | runs, baseline | "
             "runs, candidate | steal |", "|---|---|---|---|---|---|---|"]
    for storage, d in doc["storage"].items():
        m = d["median_s"]
        lines.append(f"| {storage} | {m['baseline']:.2f} | {m['candidate']:.2f} | {m['candidate'] / m['baseline']:.2f} | "
                     + " ".join(f"{w:.2f}" for w in sorted(d["walls_s"]["baseline"])) + " | "
                     + " ".join(f"{w:.2f}" for w in sorted(d["walls_s"]["candidate"])) + f" | {d['steal_median']:.0%} |")
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "end_to_end_ab.md").write_text("\n".join(lines) + "\n")
    (args.out / "end_to_end_ab.json").write_text(json.dumps(doc, indent=2) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
