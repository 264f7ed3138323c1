"""The recorder's live curve: its cost at 1 kHz on 6 axes, and where stop_when stops.

    python bench/bench_live.py cost [--hours 1] [--fit-period-s 60]
    python bench/bench_live.py stop [--recordings 50] [--seed-base 20000] [--workers 2]

cost: 6 axes of white + flicker noise at 1 kHz fed in 1 s batches (what one flush brings)
through gyro_allan.progress.LiveAxes, refitted every fit-period-s of sensor time
(progress.evaluate: six fits and the plans), timed by process CPU time against the sensor
time it covers. Baseline, same run: one batch octave allan_deviation of each whole axis
(what the analysis does once at the end).

stop: Monte Carlo of the adaptive stop (numpy default_rng(seed), seeds seed-base ...): the
CRM100 model at 100 Hz with stop_when bias_instability:3 %, refits every 20 s of sensor
time, as the recorder does; reported: the stop length against the planned one (the graph
test's band is 0.7 ... 1.4) and how often the stopped recording's B is within 3 % of the
truth (stopping at the first reported half-width below the target is optional stopping: it
is measured here, not assumed to be 68 %).
"""

from __future__ import annotations

import os

# one BLAS thread per process: two pool workers with two spinning OpenBLAS threads each on
# two cores ran 3x slower (measured)
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from gyro_allan.core.allan import allan_deviation
from gyro_allan.core.model import NoiseModel
from gyro_allan.core.plan import required_duration
from gyro_allan.core.simulate import simulate
from gyro_allan.crm100 import crm100_truth
from gyro_allan.progress import LiveAxes, evaluate, plot

AXES6 = [("gyro", a) for a in "xyz"] + [("accel", a) for a in "xyz"]


def cost(hours: float, fit_period_s: float) -> None:
    rate = 1000.0
    n = int(hours * 3600 * rate)
    model = NoiseModel({"angle_random_walk": 1e-4, "bias_instability": 1e-5})
    rng = np.random.default_rng(1)
    data = np.column_stack([simulate(model, hours * 3600, rate, rng) for _ in range(6)])
    live = LiveAxes(AXES6, {"bias_instability": 0.03}, fit_period_s)
    stamps = 10**18 + 10**6 * np.arange(n, dtype=np.int64)
    still = np.zeros(1000, bool)
    t_feed = t_fit = 0.0
    fits = 0
    tmp = tempfile.mkdtemp()
    for a in range(0, n, 1000):
        c0 = time.process_time()
        live.feed(stamps[a:a + 1000], data[a:a + 1000, :3], data[a:a + 1000, 3:], still[:min(1000, n - a)], 1e6)
        c1 = time.process_time()
        t_feed += c1 - c0
        if live.due():
            snap = live.snapshot()
            doc, fitted = evaluate(snap, live.targets, live.n_samples / rate, 3600.0 * hours)
            plot(Path(tmp) / "live_allan.png", snap, fitted, "live")      # as the recorder draws it
            t_fit += time.process_time() - c1
            fits += 1
    c0 = time.process_time()
    batch = [allan_deviation(data[:, k], rate, "octave") for k in range(6)]
    t_batch = time.process_time() - c0
    exact_err, approx_err = 0.0, 0.0
    for (q, a), b in zip(AXES6, batch):
        r = live.curves[LiveAxes.key(q, a)].result()
        rel = np.abs(r.adev / b.adev[:r.adev.size] - 1)
        exact = r.m <= live.exact_m
        exact_err = max(exact_err, float(rel[exact].max()))
        approx_err = max(approx_err, float(rel[~exact].max()) if (~exact).any() else 0.0)
    sensor_s = n / rate
    mem = sum(c.memory_floats for c in live.curves.values()) * 8 / 2**20
    print(f"cost (`python bench/bench_live.py cost --hours {hours:g} --fit-period-s {fit_period_s:g}`):")
    print("| part | CPU s | per s of sensor time | share of one core |")
    print("|---|---|---|---|")
    print(f"| live curves, 6 axes at 1 kHz ({n} samples each) | {t_feed:.1f} | {1e3 * t_feed / sensor_s:.2f} ms "
          f"| {100 * t_feed / sensor_s:.2f} % |")
    print(f"| refits ({fits} x 6 axes), plans and live_allan.png | {t_fit:.1f} | {1e3 * t_fit / sensor_s:.2f} ms | "
          f"{100 * t_fit / sensor_s:.2f} % |")
    print(f"| together | {t_feed + t_fit:.1f} | {1e3 * (t_feed + t_fit) / sensor_s:.2f} ms | "
          f"{100 * (t_feed + t_fit) / sensor_s:.2f} % |")
    print(f"| baseline: batch octave ADEV of the 6 whole axes, once | {t_batch:.1f} | | |")
    print(f"live memory: {mem:.1f} MiB for 6 axes")
    print(f"live against batch at the end: max relative difference {exact_err:.1e} at the exact taus "
          f"(m <= {live.exact_m}), {approx_err:.1e} at the decimated ones")


def one_stop(seed: int) -> tuple[float, float, float]:
    """(stop length / planned, relative B error at the stop, planned s) of one adaptive recording."""
    truth, rate = crm100_truth(), 100.0
    planned = required_duration(truth, rate, "bias_instability", 0.03)
    y = simulate(truth, 3 * planned, rate, np.random.default_rng(seed))
    live = LiveAxes([("gyro", "z")], {"bias_instability": 0.03}, 20.0)
    stamps = 10**18 + 10**7 * np.arange(y.size, dtype=np.int64)
    g = np.zeros((100, 3))
    for a in range(0, y.size, 100):
        g[:, 2] = y[a:a + 100]
        live.feed(stamps[a:a + 100], g, g, np.zeros(100, bool), 1e7)
        if live.due():
            recorded = live.n_samples / rate
            doc, fits = evaluate(live.snapshot(), live.targets, recorded, 3 * planned)
            if doc["targets_reached"]:
                b = fits["gyro_z"].estimates["bias_instability"].value
                return recorded / planned, abs(b / truth.coefficients["bias_instability"] - 1), planned
    return float("inf"), float("inf"), planned


def stop(recordings: int, seed_base: int, workers: int) -> None:
    seeds = list(range(seed_base, seed_base + recordings))
    with ProcessPoolExecutor(workers) as pool:
        out = []
        for seed, r in zip(seeds, pool.map(one_stop, seeds)):
            out.append(r)
            print(f"seed {seed}: stop / planned {r[0]:.2f}, B error {100 * r[1]:.2f} %", flush=True)
    ratio = np.array([r for r, _, _ in out])
    err = np.array([e for _, e, _ in out])
    print(f"adaptive stop (`python bench/bench_live.py stop --recordings {recordings} --seed-base {seed_base}`): "
          f"CRM100 at 100 Hz, stop_when bias_instability:3%, planned {out[0][2] / 60:.1f} min")
    print(f"- stop length / planned: median {np.median(ratio):.2f}, 5-95 % {np.percentile(ratio, 5):.2f}-"
          f"{np.percentile(ratio, 95):.2f}; within 0.7-1.4: {100 * np.mean((ratio >= 0.7) & (ratio <= 1.4)):.0f} %; "
          f"never stopped within 3x the plan: {int(np.sum(~np.isfinite(ratio)))}")
    print(f"- B within 3 % of the truth at the stop: {100 * np.mean(err <= 0.03):.0f} % of {recordings}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="what", required=True)
    c = sub.add_parser("cost")
    c.add_argument("--hours", type=float, default=1.0)
    c.add_argument("--fit-period-s", type=float, default=60.0)
    s = sub.add_parser("stop")
    s.add_argument("--recordings", type=int, default=50)
    s.add_argument("--seed-base", type=int, default=20_000)
    s.add_argument("--workers", type=int, default=2)
    a = ap.parse_args()
    if a.what == "cost":
        cost(a.hours, a.fit_period_s)
    else:
        stop(a.recordings, a.seed_base, a.workers)


if __name__ == "__main__":
    main()
