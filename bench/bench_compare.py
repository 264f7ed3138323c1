"""Error against run time of the two noise models: Allan-coefficient model and ARMA.

    python bench/bench_compare.py [--seeds 3] [--out bench/results]

CRM100-like recordings (N = 0.2209 deg/sqrt(h), B = 24.4691 deg/h, 1 h at 100 Hz), each a
new seed. For the Allan model: simulation length 1x and 4x the record. For ARMA: orders
(1,1), (2,1), (2,2), each fitted after block-averaging to at most 10k / 40k / 160k samples,
simulation 1x. Each reproduced term is identified with the same Allan fit and compared
with the truth; the table gives the median |relative error| over seeds and the median
model-fit and simulation time. Writes compare_runtime.md into --out.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from gyro_allan.compare import identify
from gyro_allan.core.arma import fit_arma, simulate_arma
from gyro_allan.core.simulate import simulate
from gyro_allan.crm100 import crm100_truth

TERMS = ("angle_random_walk", "bias_instability")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--out", default="bench/results")
    args = ap.parse_args()
    truth = crm100_truth()
    rows: dict[str, list[dict]] = {}

    def record(key: str, fit, t_fit: float, t_sim: float) -> None:
        err = {n: (fit.estimates[n].value / truth.coefficients[n] - 1.0) if n in fit.estimates else None
               for n in TERMS}
        rows.setdefault(key, []).append({"err": err, "fit_s": t_fit, "sim_s": t_sim})

    for seed in range(args.seeds):
        y = simulate(truth, 3600.0, 100.0, np.random.default_rng([seed, 1]))
        _, raw, t_raw = identify(y, 100.0)
        record("raw data (reference)", raw, t_raw, 0.0)
        for factor in (1, 4):
            t0 = time.perf_counter()
            sim = simulate(raw.model, factor * 3600.0, 100.0, np.random.default_rng([seed, 2, factor]))
            t_sim = time.perf_counter() - t0
            record(f"Allan model, simulation {factor}x", identify(sim, 100.0)[1], t_raw, t_sim)
        for order in ((1, 1), (2, 1), (2, 2)):
            for max_samples in (10_000, 40_000, 160_000):
                arma = fit_arma(y, 100.0, orders=(order,), max_samples=max_samples)
                t0 = time.perf_counter()
                sim = simulate_arma(arma, 3600.0, np.random.default_rng([seed, 3]))
                t_sim = time.perf_counter() - t0
                record(f"ARMA{order}, fit on <= {max_samples // 1000}k samples ({arma.sample_rate_hz:.3g} Hz)",
                       identify(sim, arma.sample_rate_hz)[1], arma.fit_time_s, t_sim)
        print(f"seed {seed} done", flush=True)

    lines = ["| model | median abs err N | median abs err B | N omitted | model fit time | simulation time |",
             "|---|---|---|---|---|---|"]
    for key, runs in rows.items():
        cells = []
        for n in TERMS:
            e = [abs(r["err"][n]) for r in runs if r["err"][n] is not None]
            cells.append(f"{100 * np.median(e):.2f} %" if e else "—")
        omitted = sum(r["err"]["angle_random_walk"] is None for r in runs)
        lines.append(f"| {key} | {cells[0]} | {cells[1]} | {omitted}/{len(runs)} | "
                     f"{np.median([r['fit_s'] for r in runs]):.2f} s | {np.median([r['sim_s'] for r in runs]):.2f} s |")
    table = "\n".join(lines)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "compare_runtime.md").write_text(
        f"CRM100-like, 1 h at 100 Hz, {args.seeds} seeds; errors against the truth.\n\n" + table + "\n")
    print(table)


if __name__ == "__main__":
    main()
