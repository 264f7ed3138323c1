"""Sample rate, gaps and kept samples from stamps that jitter or come from a coarse clock.

    python bench/bench_timing.py [--seeds 5-9] [--minutes 10] [--out bench/results/timing.md]

Monte Carlo of io.timing.check_timing on generated stamps: a uniform sample clock (random
phase), uniform +-jitter periods of stamp jitter, floored to a stamp clock of ``tick``
(1 ns: none), a share ``loss`` of messages lost at random. Per case and seed: the rate's
relative error, gaps found over loss runs, the share of the gaps within max(2, 16 ticks)
samples of a loss, samples kept, how the period was found (check_timing's nominal_from:
"index", the stamps' slope on their sample index; "locked phase", the phase of their sample
clock (locked_period); "phase steps", the slope between the
gaps phase_gaps finds). Baselines in the same run: the median positive step with every
repeated stamp dropped (the rule for stamps on a clock's grid), and for jittered stamps
phase_step_period (the rule before the sample index), their rates' errors.
The thresholds of test/io/test_timing.py were chosen on seeds 0-4; report on fresh ones.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from gyro_allan.io.timing import FROM_INDEX, FROM_LOCK, FROM_MEDIAN, check_timing, jittered_nominal, nominal_step, phase_step_period

#: (rate Hz, stamp tick ns, jitter periods, share lost[, "fifo": arrival latency of mean jitter])
CASES = [(400, 1, 0.3, 0.001), (400, 1, 0.6, 0.001), (400, 1, 0.3, 0.01), (400, 1_000_000, 0.0, 0.001),
         (2000, 1_000_000, 0.0, 0.001), (2000, 1_000_000, 0.3, 0.001), (1000, 4_000_000, 0.2, 0.001),
         (200, 15_625_000, 0.3, 0.001), (1000, 10_000_000, 0.2, 0.001),
         (200, 1, 0.3, 0.05), (400, 1, 0.4, 0.05), (400, 1, 0.3, 0.2), (400, 1_000_000, 0.0, 0.05),
         (400, 1, 0.6, 0.01), (400, 1, 0.6, 0.05), (200, 15_625_000, 0.3, 0.01), (200, 15_625_000, 0.3, 0.05),
         (400, 1, 0.1, 0.02, "fifo"), (400, 1, 0.25, 0.02, "fifo"), (400, 1, 1.0, 0.0, "fifo")]


def stamps(seed: int, rate_hz: float, tick_ns: int, jitter: float, loss: float, minutes: float,
           fifo: bool = False):
    """(stamps ns, sample index as float, loss runs). fifo: stamped on arrival through a queue,
    t_k = max(t_(k-1), sample time + latency), latency exponential with mean ``jitter`` periods."""
    rng = np.random.default_rng(seed)
    n = int(rate_hz * 60 * minutes)
    period = 1e9 / rate_hz
    k = np.arange(n)
    late = rng.exponential(jitter, n) if fifo else rng.uniform(-jitter, jitter, n)
    t = (k * period + rng.uniform(0, 1e9) + late * period).astype(np.int64)
    st = 1_700_000_000_000_000_000 + t // tick_ns * tick_ns
    kept = rng.random(n) >= loss
    st = np.maximum.accumulate(st[kept]) if fifo else st[kept]
    return st, k[kept].astype(float), int(np.sum(np.diff(k[kept]) > 1))


def one(seed: int, case: tuple, minutes: float) -> dict:
    rate, tick, jitter, loss, *fifo = case
    st, idx, runs = stamps(seed, rate, tick, jitter, loss, minutes, bool(fifo))
    t0 = time.perf_counter()
    _, kept, tm = check_timing(st, idx)
    elapsed = time.perf_counter() - t0
    true = np.flatnonzero(np.diff(idx) > 1)
    found = np.array([b - 1 for a, b in tm["segments"][:-1]], np.int64)
    near = max(2.0, 16 * tick * rate / 1e9)
    if found.size and true.size:
        pos = np.searchsorted(true, found).clip(1, true.size - 1)
        off = np.minimum(np.abs(true[pos] - found), np.abs(true[pos - 1] - found))
        placed = float(np.mean(off <= near))
    else:
        placed = float("nan")
    base = nominal_step(np.unique(st))
    windowed = jittered_nominal(st, nominal_step(st))
    steps = phase_step_period(st, windowed)[0] if windowed else float("nan")
    how = {FROM_INDEX: "index", FROM_LOCK: "locked phase", FROM_MEDIAN: "median"}.get(tm["nominal_from"], "phase steps")
    return {"rate_err": 1e9 / tm["nominal_step_ns"] / rate - 1, "gaps": tm["gaps"] / max(runs, 1),
            "placed": placed, "kept": kept.size == idx.size and np.array_equal(kept, idx),
            "base_err": 1e9 / base / rate - 1, "steps_err": 1e9 / steps / rate - 1, "how": how, "s": elapsed}


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", default="5-9")
    p.add_argument("--minutes", type=float, default=10.0)
    p.add_argument("--out", default="bench/results/timing.md")
    a = p.parse_args(argv)
    lo, hi = (int(x) for x in a.seeds.split("-"))
    rows = ["| rate Hz | stamp tick | jitter (periods) | lost | max \\|rate error\\| | gaps / loss runs | "
            "gaps near a loss (min) | every sample kept | period from | baseline: median step, repeats dropped | "
            "baseline: phase steps | s per run |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for case in CASES:
        r = [one(s, case, a.minutes) for s in range(lo, hi + 1)]
        rate, tick, jitter, loss, *fifo = case
        g = [x["gaps"] for x in r]
        spread = f"latency {jitter:g} (queue)" if fifo else f"±{jitter:g}"
        rows.append(f"| {rate} | {'none' if tick == 1 else f'{tick * 1e-6:g} ms'} | {spread} | {loss:.1%} | "
                    f"{max(abs(x['rate_err']) for x in r):.1e} | {min(g):.3f}–{max(g):.3f} | "
                    f"{min(x['placed'] for x in r):.3f} | {all(x['kept'] for x in r)} | "
                    f"{', '.join(sorted({x['how'] for x in r}))} | {max(abs(x['base_err']) for x in r):.2g} | "
                    f"{max(abs(x['steps_err']) for x in r):.2g} | {np.mean([x['s'] for x in r]):.2f} |")
        print(rows[-1], flush=True)
    text = (f"# Stamps to sample rate and gaps (bench/bench_timing.py)\n\n"
            f"`python bench/bench_timing.py --seeds {a.seeds} --minutes {a.minutes:g}`: seeds {lo}–{hi}, "
            f"{a.minutes:g} min per run. \"near\": within max(2, 16 ticks) samples.\n\n" + "\n".join(rows) + "\n")
    Path(a.out).write_text(text)
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
