"""Accuracy of the noise-term identification against recording length and compute time.

    python bench/bench_fit_accuracy.py [--seeds 100] [--jobs 2] [--quick] [--out bench/results]

Monte Carlo on synthetic data with known truth (gyro_allan.core.simulate), every seed a
new recording. Methods, all on the same Allan curve (log:10 grid plus its octave taus):

- allan-gls: this package (fit_noise_model: iterated GLS on the octave AVAR with the
  correlation between taus, term selection, 68 % intervals);
- allan-wls-indep: the same fit with independent weights (correlated=False), to show why
  the correlation is needed for honest intervals; no selection, the true terms are given;
- readoff: the classic IEEE 952 slope read-off (fit.readoff);
- lsq-log: unweighted least squares of log ADEV on all five terms (scipy least_squares),
  as imu_utils does.

Per case, duration and method: median, 90th-percentile and RMS relative error of each true
term, coverage of the 68 % intervals, how often a term is wrongly kept or wrongly omitted,
and the compute time per recording. Writes fit_accuracy.json, fit_accuracy.md and
fit_accuracy.png into --out.
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing as mp
import time
from pathlib import Path

import numpy as np
from scipy.optimize import least_squares

from gyro_allan.core.allan import allan_deviation
from gyro_allan.core.fit import fit_noise_model, gls_fit, readoff
from gyro_allan.core.model import TERM_NAMES, NoiseModel, avar_basis
from gyro_allan.core.simulate import simulate
from gyro_allan.crm100 import crm100_truth

CASES: dict[str, tuple[NoiseModel, float, tuple[float, ...]]] = {
    # name: (truth, sample rate Hz, durations h)
    "crm100": (crm100_truth(), 100.0, (0.5, 1.0, 3.0, 10.0)),
    "kalibr": (NoiseModel({"angle_random_walk": 1e-3, "rate_random_walk": 2e-5}), 200.0, (1.0, 3.0)),
    "quantization": (NoiseModel({"quantization": 2e-5, "angle_random_walk": 1e-4}), 100.0, (1.0,)),
    "rate_ramp": (NoiseModel({"angle_random_walk": 6.4e-5, "bias_instability": 1.19e-4,
                              "rate_ramp": 1e-6}), 100.0, (1.0,)),
}
METHODS = ("allan-gls", "allan-wls-indep", "readoff", "lsq-log")


def lsq_log(res) -> dict[str, float]:
    """Unweighted least squares of log ADEV on all five terms (imu_utils' approach)."""
    g = avar_basis(res.tau_s, TERM_NAMES)
    target = np.log(res.adev)

    def resid(p: np.ndarray) -> np.ndarray:
        return 0.5 * np.log(g @ np.exp(2.0 * p)) - target

    # start every term at the level where it alone would explain the smallest ADEV
    p0 = np.log(np.min(res.adev) / np.sqrt(np.max(g, axis=0)))
    sol = least_squares(resid, p0, method="trf")
    return {n: float(math.exp(v)) for n, v in zip(TERM_NAMES, sol.x)}


def one_run(task: tuple[str, float, int]) -> dict:
    case, hours, seed = task
    truth, rate, _ = CASES[case]
    y = simulate(truth, hours * 3600.0, rate, np.random.default_rng([seed, int(hours * 10), len(case)]))
    t0 = time.perf_counter()
    res = allan_deviation(y, rate, "log:10", with_octaves=True)
    t_allan = time.perf_counter() - t0
    octave = res.octave()
    out: dict = {"case": case, "hours": hours, "seed": seed, "allan_s": t_allan, "methods": {}}

    t0 = time.perf_counter()
    fit = fit_noise_model(octave)
    out["methods"]["allan-gls"] = {"time_s": time.perf_counter() - t0,
                                   "values": {n: e.value for n, e in fit.estimates.items()},
                                   "ci68": {n: list(e.ci68) for n, e in fit.estimates.items()}}
    t0 = time.perf_counter()
    indep = gls_fit(octave, truth.names, correlated=False)
    c2, cov = indep.c2, indep.cov
    se = np.sqrt(np.maximum(np.diag(cov), 0.0))
    out["methods"]["allan-wls-indep"] = {
        "time_s": time.perf_counter() - t0,
        "values": {n: math.sqrt(v) for n, v in zip(truth.names, c2)},
        "ci68": {n: [math.sqrt(max(v - s, 0.0)), math.sqrt(v + s)] for n, v, s in zip(truth.names, c2, se)}}
    t0 = time.perf_counter()
    ro, _ = readoff(res)
    out["methods"]["readoff"] = {"time_s": time.perf_counter() - t0,
                                 "values": {n: v for n, v in ro.items() if v is not None}}
    t0 = time.perf_counter()
    values = lsq_log(res)
    out["methods"]["lsq-log"] = {"time_s": time.perf_counter() - t0, "values": values}
    return out


def summarise(runs: list[dict]) -> list[dict]:
    rows = []
    keys = sorted({(r["case"], r["hours"]) for r in runs}, key=lambda k: (list(CASES).index(k[0]), k[1]))
    for case, hours in keys:
        truth = CASES[case][0]
        sub = [r for r in runs if r["case"] == case and r["hours"] == hours]
        for method in METHODS:
            row = {"case": case, "hours": hours, "method": method, "runs": len(sub),
                   "time_s": float(np.median([r["allan_s"] + r["methods"][method]["time_s"] for r in sub])),
                   "terms": {}}
            for name in TERM_NAMES:
                values = [r["methods"][method]["values"].get(name) for r in sub]
                kept = np.array([v is not None for v in values])
                if name not in truth.coefficients:
                    row["terms"][name] = {"wrongly_kept": float(kept.mean())}
                    continue
                tv = truth.coefficients[name]
                err = np.array([v / tv - 1.0 for v in values if v is not None])
                entry = {"wrongly_omitted": float(1.0 - kept.mean())}
                if err.size:
                    entry.update(median_abs=float(np.median(np.abs(err))),
                                 p90_abs=float(np.percentile(np.abs(err), 90)),
                                 rms=float(np.sqrt(np.mean(err**2))))
                cis = [r["methods"][method].get("ci68", {}).get(name) for r in sub]
                cis = [c for c in cis if c is not None]
                if cis:
                    entry["coverage68"] = float(np.mean([lo <= tv <= hi for lo, hi in cis]))
                row["terms"][name] = entry
            rows.append(row)
    return rows


def markdown(rows: list[dict]) -> str:
    sym = {"quantization": "Q", "angle_random_walk": "N", "bias_instability": "B",
           "rate_random_walk": "K", "rate_ramp": "R"}
    lines = ["| case | length | method | term | median abs err | 90 % abs err | RMS err | coverage 68 % "
             "| wrongly omitted | time per run |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for row in rows:
        for name, e in row["terms"].items():
            if "wrongly_kept" in e:
                continue
            def pct(k: str) -> str:
                return f"{100 * e[k]:.2f} %" if k in e else "—"
            lines.append(f"| {row['case']} | {row['hours']:g} h | {row['method']} | {sym[name]} | "
                         f"{pct('median_abs')} | {pct('p90_abs')} | {pct('rms')} | {pct('coverage68')} | "
                         f"{100 * e['wrongly_omitted']:.0f} % | {row['time_s']:.3f} s |")
    lines += ["", "| case | length | method | wrongly kept (share of runs) |", "|---|---|---|---|"]
    for row in rows:
        kept = ", ".join(f"{sym[n]} {100 * e['wrongly_kept']:.0f} %" for n, e in row["terms"].items()
                         if "wrongly_kept" in e)
        lines.append(f"| {row['case']} | {row['hours']:g} h | {row['method']} | {kept or '—'} |")
    return "\n".join(lines)


def targets(rows: list[dict]) -> list[str]:
    """The issue's targets at 3 h CRM100-like, checked."""
    get = {(r["case"], r["hours"], r["method"]): r for r in rows}
    ours, ro = get.get(("crm100", 3.0, "allan-gls")), get.get(("crm100", 3.0, "readoff"))
    if ours is None or ro is None:
        return []
    n, b = ours["terms"]["angle_random_walk"], ours["terms"]["bias_instability"]
    out = [f"median |err| N = {100 * n['median_abs']:.2f} % (target <= 2 %): {'met' if n['median_abs'] <= 0.02 else 'MISSED'}",
           f"median |err| B = {100 * b['median_abs']:.2f} % (target <= 10 %): {'met' if b['median_abs'] <= 0.10 else 'MISSED'}"]
    for name, e in (("N", n), ("B", b)):
        c = e["coverage68"]
        out.append(f"coverage {name} = {100 * c:.1f} % (target 68 +- 5 %): {'met' if abs(c - 0.68) <= 0.05 else 'MISSED'}")
    for name, key in (("N", "angle_random_walk"), ("B", "bias_instability")):
        ratio = ro["terms"][key]["rms"] / ours["terms"][key]["rms"]
        out.append(f"RMS err {name}: read-off / allan-gls = {ratio:.1f}x (target >= 2x): {'met' if ratio >= 2 else 'MISSED'}")
    return out


def plot(rows: list[dict], path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    styles = {"allan-gls": "o-", "allan-wls-indep": "s:", "readoff": "^--", "lsq-log": "v-."}
    for key, label in (("angle_random_walk", "N"), ("bias_instability", "B")):
        for method in METHODS:
            sub = [r for r in rows if r["case"] == "crm100" and r["method"] == method
                   and "median_abs" in r["terms"][key]]
            if not sub:
                continue
            h = [r["hours"] for r in sub]
            e = [100 * r["terms"][key]["median_abs"] for r in sub]
            t = [r["time_s"] for r in sub]
            axes[0].loglog(h, e, styles[method], label=f"{label} {method}")
            axes[1].loglog(t, e, styles[method], label=f"{label} {method}")
    axes[0].set_xlabel("recording length (h)")
    axes[1].set_xlabel("compute time per recording (s): Allan curve + fit")
    for ax in axes:
        ax.set_ylabel("median |relative error| (%)")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend(fontsize=7, ncol=2)
    fig.suptitle("CRM100-like (N = 0.2209 deg/sqrt(h), B = 24.4691 deg/h, 100 Hz): error against length and run time")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=100)
    ap.add_argument("--jobs", type=int, default=mp.cpu_count())
    ap.add_argument("--quick", action="store_true", help="crm100 at 1 h only (a smoke run)")
    ap.add_argument("--only", help="one case and length, e.g. crm100:3 (for a tighter coverage estimate)")
    ap.add_argument("--out", default="bench/results")
    args = ap.parse_args()
    tasks = [(case, h, s) for case, (_, _, hours) in CASES.items() for h in hours
             for s in range(args.seeds) if not args.quick or (case == "crm100" and h == 1.0)]
    if args.only:
        name, hours = args.only.split(":")
        tasks = [t for t in tasks if t[0] == name and t[1] == float(hours)]
    t0 = time.perf_counter()
    with mp.get_context("spawn").Pool(args.jobs) as pool:
        runs = pool.map(one_run, sorted(tasks, key=lambda t: -t[1]), chunksize=1)
    wall = time.perf_counter() - t0
    rows = summarise(runs)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    table = markdown(rows)
    checks = targets(rows)
    (out / "fit_accuracy.md").write_text(table + "\n\n" + "\n".join(f"- {c}" for c in checks) + "\n")
    (out / "fit_accuracy.json").write_text(json.dumps({"seeds": args.seeds, "wall_s": wall, "rows": rows}, indent=1))
    plot(rows, out / "fit_accuracy.png")
    print(table)
    print()
    for c in checks:
        print(c)
    print(f"{len(runs)} recordings in {wall:.0f} s on {args.jobs} processes; wrote {out}/fit_accuracy.{{md,json,png}}")


if __name__ == "__main__":
    main()
