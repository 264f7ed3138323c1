"""Accuracy of the noise-term identification against recording length and compute time.

    python bench/bench_fit_accuracy.py [--seeds 100] [--seed-base 20000] [--jobs 2] [--quick]
        [--only CASE:HOURS] [--out bench/results]
    python bench/bench_fit_accuracy.py --render DIR   # a saved run's tables and targets again, runs nothing

Monte Carlo on synthetic data with known truth (gyro_allan.core.simulate), every seed a
new recording. Thresholds were chosen on --seed-base 0; the tables report --seed-base
20000 (fresh seeds; 10000 was used up by earlier rounds). Methods, all on the same Allan curve (log:10 grid plus its octave taus):

- allan-gls: this package (fit_noise_model: iterated GLS on the octave AVAR with the
  correlation between taus, term selection, 68 % intervals);
- allan-wls-indep: the same fit with independent weights (correlated=False), to show why
  the correlation is needed for honest intervals; no selection, the true terms are given;
- readoff: the classic IEEE 952 slope read-off (fit.readoff);
- lsq-log: unweighted least squares of log ADEV on all five terms (scipy least_squares),
  as imu_utils does.

Per case, duration and method: median, 90th-percentile and RMS relative error of each true
term (over the runs that kept it), coverage of the 68 % intervals, how often a term is
wrongly kept or wrongly omitted, and the compute time per recording. For allan-gls also:
whether each true term is "dominant" (carries >= 3x the AVAR of all other terms together at
two neighbouring octave taus, i.e. over one octave), how often a model with chi2/dof > 3
appeared without the "no subset fits" statement, and the time of the whole 31-subset
selection. The real ADIS16405 axes (../shared/data) have no truth: their rows give the
chosen model and whether it passes the closed-loop band. Writes fit_accuracy.json,
fit_accuracy.md and fit_accuracy.png into --out.
"""

from __future__ import annotations

import os

# one BLAS thread per worker: the fit's small matrices gain nothing from threads, and two
# processes' idle BLAS threads spinning on two cores would inflate the measured fit times
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse
import json
import math
import multiprocessing as mp
import time
from collections import Counter
from pathlib import Path

import numpy as np
from scipy.optimize import least_squares
from scipy.stats import binom, chi2

from gyro_allan.core.allan import allan_deviation
from gyro_allan.core.fit import closed_loop_fraction, fit_noise_model, gls_fit, readoff, select_model, term_interval
from gyro_allan.core.model import ALL_TERM_NAMES, TERM_NAMES, NoiseModel, avar_basis
from gyro_allan.core.simulate import simulate
from gyro_allan.crm100 import crm100_truth

_N, _B = crm100_truth().coefficients["angle_random_walk"], crm100_truth().coefficients["bias_instability"]
CASES: dict[str, tuple[NoiseModel, float, tuple[float, ...]]] = {
    # name: (truth, sample rate Hz, durations h)
    "N+K": (NoiseModel({"angle_random_walk": 1e-3, "rate_random_walk": 2e-5}), 200.0, (1 / 3, 2 / 3, 1.0, 3.0)),
    "N+B": (crm100_truth(), 100.0, (0.5, 1.0, 3.0)),
    "N+B+K": (NoiseModel({"angle_random_walk": _N, "bias_instability": _B, "rate_random_walk": 2e-5}),
              100.0, (3.0,)),
    "Q+N": (NoiseModel({"quantization": 2e-5, "angle_random_walk": 1e-4}), 100.0, (1.0,)),
    "N+K+R": (NoiseModel({"angle_random_walk": 1e-3, "rate_random_walk": 4e-5, "rate_ramp": 8e-7}),
              200.0, (10.0,)),
    "N+B+K+R": (NoiseModel({"angle_random_walk": 3e-5, "bias_instability": _B, "rate_random_walk": 3e-5,
                            "rate_ramp": 6e-7}), 100.0, (10.0,)),
    "N+B+R": (NoiseModel({"angle_random_walk": 6.4e-5, "bias_instability": 1.19e-4, "rate_ramp": 1e-6}),
              100.0, (1.0,)),
    # the annex-C terms: a Markov hump (T_c = 30 s) over white noise; a 0.05 Hz sinusoid on N + B
    "N+M": (NoiseModel({"angle_random_walk": 1e-4, "markov_1": 3e-4}, parameters={"markov_1": 30.0}),
            100.0, (1.0,)),
    "N+B+S": (NoiseModel({"angle_random_walk": _N, "bias_instability": _B, "sinusoid": 4e-4},
                         parameters={"sinusoid": 0.05}), 100.0, (1.0,)),
}
#: a true term is "dominant" when it carries this many times the AVAR of the others ...
DOMINANCE_RATIO = 3.0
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


def dominant_terms(truth: NoiseModel, tau_s: np.ndarray) -> dict[str, bool]:
    """Per true term: >= DOMINANCE_RATIO x the other terms' AVAR at two neighbouring octave taus."""
    out = {}
    for name in truth.names:
        own = truth.coefficients[name] ** 2 * avar_basis(tau_s, (name,), truth.parameters)[:, 0]
        rest = truth.avar(tau_s) - own
        ok = own >= DOMINANCE_RATIO * rest
        out[name] = bool(np.any(ok[1:] & ok[:-1]))
    return out


def recording(case: str, hours: float, seed: int) -> tuple[np.ndarray, float]:
    """One recording of a case (its samples and rate), the same for every bench that asks."""
    truth, rate, _ = CASES[case]
    return simulate(truth, hours * 3600.0, rate,
                    np.random.default_rng([seed, int(round(hours * 3600)), list(CASES).index(case), 952])), rate


def one_run(task: tuple[str, float, int]) -> dict:
    case, hours, seed = task
    truth = CASES[case][0]
    y, rate = recording(case, hours, seed)
    t0 = time.perf_counter()
    res = allan_deviation(y, rate, "log:10", with_octaves=True)
    t_allan = time.perf_counter() - t0
    octave = res.octave()
    out: dict = {"case": case, "hours": hours, "seed": seed, "allan_s": t_allan, "methods": {}}

    t0 = time.perf_counter()
    select_model(octave, parametric=False)
    t_ieee = time.perf_counter() - t0
    t0 = time.perf_counter()
    fit = fit_noise_model(octave)
    sel = fit.selection
    out["methods"]["allan-gls"] = {"time_s": time.perf_counter() - t0, "ieee_selection_s": t_ieee,
                                   "values": {n: e.value for n, e in fit.estimates.items()},
                                   "ci68": {n: list(e.ci68) for n, e in fit.estimates.items()},
                                   "params": {n: e.param for n, e in fit.estimates.items() if e.param},
                                   "param_ci68": {n: list(e.param_ci68) for n, e in fit.estimates.items()
                                                  if e.param}}
    out["selection"] = {"chosen": sel.chosen.label, "runner_up": sel.runner_up.label if sel.runner_up else None,
                        "true_subset": set(sel.chosen.names) == set(truth.names),
                        "fits": sel.fits, "statement": sel.statement is not None,
                        "chi2_per_dof": fit.chi2_per_dof}
    out["dominant"] = dominant_terms(truth, octave.tau_s)
    t0 = time.perf_counter()
    indep = gls_fit(octave, truth.names, correlated=False, params=truth.parameters)
    c2, cov = indep.c2, indep.cov
    se = np.sqrt(np.maximum(np.diag(cov), 0.0))
    out["methods"]["allan-wls-indep"] = {
        "time_s": time.perf_counter() - t0,
        "values": {n: math.sqrt(v) for n, v in zip(truth.names, c2)},
        "ci68": {n: list(term_interval(float(v), float(s) ** 2)) for n, v, s in zip(truth.names, c2, se)}}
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
            if method == "allan-gls":
                chosen = Counter(r["selection"]["chosen"] for r in sub)
                row["chosen"] = dict(chosen.most_common())
                row["selection_time_s"] = float(np.median([r["methods"][method]["time_s"] for r in sub]))
                row["ieee_selection_time_s"] = float(np.median([r["methods"][method]["ieee_selection_s"]
                                                                for r in sub]))
                row["no_fit_statement"] = float(np.mean([r["selection"]["statement"] for r in sub]))
                row["misfit_without_statement"] = float(np.mean(
                    [r["selection"]["chi2_per_dof"] > 3 and not r["selection"]["statement"] for r in sub]))
            for name in ALL_TERM_NAMES:
                if method != "allan-gls" and name not in TERM_NAMES:
                    continue
                values = [r["methods"][method]["values"].get(name) for r in sub]
                kept = np.array([v is not None for v in values])
                if name not in truth.coefficients:
                    row["terms"][name] = {"wrongly_kept": float(kept.mean())}
                    continue
                tv = truth.coefficients[name]
                err = np.array([v / tv - 1.0 for v in values if v is not None])
                entry = {"wrongly_omitted": float(1.0 - kept.mean()), "dominant": sub[0]["dominant"][name]}
                if err.size:
                    entry.update(median_abs=float(np.median(np.abs(err))),
                                 p90_abs=float(np.percentile(np.abs(err), 90)),
                                 rms=float(np.sqrt(np.mean(err**2))))
                cis = [r["methods"][method].get("ci68", {}).get(name) for r in sub]
                cis = [c for c in cis if c is not None]
                if cis:
                    entry["coverage68"] = float(np.mean([lo <= tv <= hi for lo, hi in cis]))
                    entry["coverage_runs"] = len(cis)
                if method == "allan-gls" and "true_subset" in sub[0]["selection"]:
                    # the same coverage split by whether the chosen subset is the truth's: a
                    # wrongly kept or dropped term moves the others' values (and intervals) with it
                    for key, want in (("true_subset", True), ("other_subset", False)):
                        hit = [lo <= tv <= hi for r in sub if r["selection"]["true_subset"] is want
                               for lo, hi in [r["methods"][method]["ci68"].get(name, (math.nan, math.nan))]
                               if not math.isnan(lo)]
                        entry[f"coverage_runs_{key}"] = len(hit)
                        if hit:
                            entry[f"coverage68_{key}"] = float(np.mean(hit))
                if name in truth.parameters and method == "allan-gls":
                    pv = truth.parameters[name]
                    got = [(r["methods"][method]["params"][name], r["methods"][method]["param_ci68"][name])
                           for r in sub if name in r["methods"][method]["params"]]
                    if got:
                        entry["param_median_abs"] = float(np.median([abs(v / pv - 1) for v, _ in got]))
                        entry["param_coverage68"] = float(np.mean([c[0] <= pv <= c[1] for _, c in got]))
                        true = [c[0] <= pv <= c[1] for r in sub if r["selection"].get("true_subset")
                                for c in [r["methods"][method]["param_ci68"].get(name)] if c is not None]
                        if true:
                            entry["param_coverage68_true_subset"] = float(np.mean(true))
                row["terms"][name] = entry
            rows.append(row)
    return rows


SYM = {"quantization": "Q", "angle_random_walk": "N", "bias_instability": "B",
       "rate_random_walk": "K", "rate_ramp": "R", "markov_1": "M1", "markov_2": "M2", "sinusoid": "S"}


def _pct(e: dict, k: str, digits: int = 2) -> str:
    return f"{100 * e[k]:.{digits}f} %" if k in e else "—"


def markdown(rows: list[dict], real: list[dict]) -> str:
    """The selection table (allan-gls) first, then every method, then the real axes."""
    lines = ["| truth | length | term | dominant | omitted | median abs err | 90 % abs err | coverage 68 % "
             "| absent terms kept | chosen (share of runs) | chi2/dof > 3 unannounced "
             "| selection time: 31 IEEE subsets / with Markov and sinusoid tries |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for row in (r for r in rows if r["method"] == "allan-gls"):
        n = row["runs"]
        kept = ", ".join(f"{SYM[k]} {100 * e['wrongly_kept']:.0f} %" for k, e in row["terms"].items()
                         if "wrongly_kept" in e)
        chosen = ", ".join(f"{k} {100 * v / n:.0f} %" for k, v in list(row["chosen"].items())[:3])
        first = True
        for name, e in row["terms"].items():
            if "wrongly_kept" in e:
                continue
            lines.append(f"| {row['case'] if first else ''} | {row['hours'] * 60:.0f} min | {SYM[name]} | "
                         f"{'yes' if e['dominant'] else 'no'} | {_pct(e, 'wrongly_omitted', 0)} | "
                         f"{_pct(e, 'median_abs')} | {_pct(e, 'p90_abs')} | {_pct(e, 'coverage68', 0)} | "
                         + (f"{kept} | {chosen} | {_pct(row, 'misfit_without_statement', 0)} | "
                            f"{row['ieee_selection_time_s']:.3f} s / {row['selection_time_s']:.2f} s |"
                            if first else "| | | |"))
            first = False
    lines += ["", "| case | length | method | term | median abs err | 90 % abs err | RMS err | coverage 68 % "
              "| wrongly omitted | time per run |", "|---|---|---|---|---|---|---|---|---|---|"]
    for row in rows:
        for name, e in row["terms"].items():
            if "wrongly_kept" in e:
                continue
            lines.append(f"| {row['case']} | {row['hours'] * 60:.0f} min | {row['method']} | {SYM[name]} | "
                         f"{_pct(e, 'median_abs')} | {_pct(e, 'p90_abs')} | {_pct(e, 'rms')} | "
                         f"{_pct(e, 'coverage68')} | {_pct(e, 'wrongly_omitted', 0)} | {row['time_s']:.3f} s |")
    if real:
        lines += ["", "| real recording | axis | chosen | runner-up | a subset fits | closed-loop band |",
                  "|---|---|---|---|---|---|"]
        for r in real:
            lines.append(f"| {r['recording']} | {r['axis']} | {r['chosen']} | {r['runner_up']} | "
                         f"{'yes' if r['fits'] else 'no (said)'} | {100 * r['closed_loop']:.0f} % of taus |")
    return "\n".join(lines)


def targets(rows: list[dict]) -> list[str]:
    """The selection targets over every synthetic row, and the CRM100 3 h accuracy ones."""
    gls = [r for r in rows if r["method"] == "allan-gls"]
    out = []
    dom = [(r, n, e) for r in gls for n, e in r["terms"].items() if e.get("dominant")]
    worst = max(dom, key=lambda t: t[2]["wrongly_omitted"])
    out.append(f"dominant true term omitted: worst {100 * worst[2]['wrongly_omitted']:.0f} % "
               f"({worst[0]['case']} {worst[0]['hours'] * 60:.0f} min, {SYM[worst[1]]}) (target <= 2 %): "
               f"{'met' if worst[2]['wrongly_omitted'] <= 0.02 else 'MISSED'}")
    absent = [(r, n, e) for r in gls for n, e in r["terms"].items() if "wrongly_kept" in e]
    worst = max(absent, key=lambda t: t[2]["wrongly_kept"])
    out.append(f"absent term kept: worst {100 * worst[2]['wrongly_kept']:.0f} % "
               f"({worst[0]['case']} {worst[0]['hours'] * 60:.0f} min, {SYM[worst[1]]}) (target <= 5 %): "
               f"{'met' if worst[2]['wrongly_kept'] <= 0.05 else 'MISSED'}")
    cov = [(r, n, e) for r in gls for n, e in r["terms"].items() if "coverage68" in e]
    bad = [(r, n, e) for r, n, e in cov
           if _outside_band(round(e["coverage68"] * _coverage_runs(r, e)), _coverage_runs(r, e))]
    out.append(f"68 % coverage outside 68 +- 5 %: {len(bad)} of {len(cov)} kept terms"
               + (": " + ", ".join(f"{r['case']} {r['hours'] * 60:.0f} min {SYM[n]} {100 * e['coverage68']:.0f} %"
                                   + _split_text(e) for r, n, e in bad) if bad else "")
               + f" {'(met)' if not bad else '(MISSED)'}")
    out.append(coverage_calibration(cov, len(bad)))
    unannounced = max(r["misfit_without_statement"] for r in gls)
    out.append(f"chi2/dof > 3 without the no-fit statement: {100 * unannounced:.0f} % of runs at worst "
               f"(target 0): {'met' if unannounced == 0 else 'MISSED'}")
    t = max(r["ieee_selection_time_s"] for r in gls)
    out.append(f"selection time (31 IEEE subsets), slowest row median {t:.3f} s (target <= 0.3 s): "
               f"{'met' if t <= 0.3 else 'MISSED'}; with the Markov and sinusoid tries "
               f"{max(r['selection_time_s'] for r in gls):.2f} s")
    for r in gls:
        for n, e in r["terms"].items():
            if "param_median_abs" in e:
                out.append(f"{r['case']} {SYM[n]}: amplitude median |err| {100 * e.get('median_abs', math.nan):.1f} %, "
                           f"coverage {100 * e.get('coverage68', math.nan):.0f} %{_split_text(e)}; parameter median "
                           f"|err| {100 * e['param_median_abs']:.1f} %, coverage {100 * e['param_coverage68']:.0f} %"
                           + (f" ({_pct(e, 'param_coverage68_true_subset', 0)} where the true subset was chosen)"
                              if "param_coverage68_true_subset" in e else ""))
    for hours, goal in ((2 / 3, 0.12), (3.0, 0.06)):
        r = next((r for r in gls if r["case"] == "N+K" and abs(r["hours"] - hours) < 1e-9), None)
        if r:
            e = r["terms"]["rate_random_walk"]
            out.append(f"N+K {hours * 60:.0f} min: K median |err| {100 * e.get('median_abs', math.nan):.1f} % "
                       f"(target <= {100 * goal:.0f} %; GMWM 13.3 % / 8.3 %; Cramer-Rao bound "
                       f"{100 * crb_median_rel_err_k(hours):.1f} %): "
                       f"{'met' if e.get('median_abs', 1) <= goal else 'MISSED'}")
    return out


def _split_text(e: dict) -> str:
    """' (true subset chosen: 64 % of 271; other: 34 % of 29)' when the runs recorded it."""
    if "coverage_runs_true_subset" not in e:
        return ""
    parts = [f"{label}: {_pct(e, 'coverage68_' + key, 0)} of {e['coverage_runs_' + key]}"
             for key, label in (("true_subset", "true subset chosen"), ("other_subset", "other"))]
    return " (" + "; ".join(parts) + ")"


def _coverage_runs(row: dict, e: dict) -> int:
    """How many 68 % intervals a coverage is over (results before coverage_runs: the kept runs)."""
    return e.get("coverage_runs", round(row["runs"] * (1.0 - e.get("wrongly_omitted", 0.0))))


def _outside_band(hits: np.ndarray | int, n: int) -> np.ndarray | bool:
    """hits of n outside 68 +- 5 %, counted in runs so 63 of 100 is inside as 73 of 100 is
    (in floats, 0.63 - 0.68 is 0.05000000000000004)."""
    return np.abs(hits - 0.68 * n) > 0.05 * n + 1e-9


def coverage_calibration(cov: list[tuple[dict, str, dict]], n_outside: int) -> str:
    """What calibrated 68 % intervals would show on these rows, as one line: the pooled
    coverage and its binomial standard error, Pearson's chi-square of the rows against 68 %
    (sum (h - 0.68 n)^2 / (0.68 * 0.32 n), ~ chi2(rows) when every interval is calibrated;
    Pearson 1900), and how many rows a calibrated interval leaves outside 68 +- 5 % at these
    run counts (the sum of each row's exact Binomial(n, 0.68) mass outside the band)."""
    ns = np.array([_coverage_runs(r, e) for r, _, e in cov])
    hits = np.array([round(e["coverage68"] * n) for (_, _, e), n in zip(cov, ns)])
    pooled, se = hits.sum() / ns.sum(), math.sqrt(0.68 * 0.32 / ns.sum())
    stat = float(np.sum((hits - 0.68 * ns) ** 2 / (0.68 * 0.32 * ns)))
    p_out = np.array([binom.pmf(x, n, 0.68)[_outside_band(x, n)].sum()
                      for n in ns for x in [np.arange(n + 1)]])
    return (f"68 % coverage against calibration: pooled {100 * pooled:.1f} % +- {100 * se:.1f} over {ns.sum()} "
            f"intervals; the rows' chi-square {stat:.1f} on {ns.size} (p = {chi2.sf(stat, ns.size):.2g}); "
            f"calibrated intervals would leave {p_out.sum():.1f} +- {math.sqrt(np.sum(p_out * (1 - p_out))):.1f} "
            f"of {ns.size} rows outside 68 +- 5 % at these run counts (here {n_outside})")


def crb_median_rel_err_k(hours: float, fs: float = 200.0, n_rad: float = 1e-3, k: float = 2e-5) -> float:
    """Median |relative error| of K that an efficient estimator would reach from the full data.

    Whittle's Fisher information of the increments dy_k of interval-averaged white rate (N)
    plus rate random walk (K) noise, whose spectrum is exact:
    S(nu) = N^2 fs 4 sin^2(pi nu) + K^2 (2 + cos 2 pi nu) / (3 fs) (nu in cycles per sample;
    Whittle 1953; the RRW part is the MA(1) of var 2K^2 tau0/3, lag-1 K^2 tau0/6). The
    Cramer-Rao bound of K^2 gives sd(K)/K = sd(K^2) / (2 K^2), and a Gaussian's median
    |error| is 0.674 sd.
    """
    n = int(hours * 3600 * fs)
    nu = np.arange(1, n // 2) / n
    d_n = fs * 4.0 * np.sin(np.pi * nu) ** 2
    d_k = (2.0 + np.cos(2.0 * np.pi * nu)) / (3.0 * fs)
    s = n_rad**2 * d_n + k**2 * d_k
    a, b = d_n / s, d_k / s
    info = np.array([[a @ a, a @ b], [a @ b, b @ b]])
    sd_k2 = math.sqrt(np.linalg.inv(info)[1, 1])
    return 0.674 * sd_k2 / (2.0 * k**2)


def real_rows(seed: int) -> list[dict]:
    """Every axis of the real recordings in ../shared/data: chosen model and closed-loop band."""
    path = Path(__file__).resolve().parents[2] / "shared" / "data" / "adis16405_imu1.npz"
    if not path.exists():
        return []
    data = np.load(path)
    fs = float(data["fs_hz"])
    out = []
    for i, axis in enumerate("xyz"):
        y = np.radians(data["gyro_dps"][:, i])
        fit = fit_noise_model(allan_deviation(y, fs, "octave"))
        sim = simulate(fit.model, y.size / fs, fs, np.random.default_rng([seed, i]))
        frac = closed_loop_fraction(fit.model, allan_deviation(sim, fs, "octave"))
        sel = fit.selection
        out.append({"recording": path.name, "axis": axis, "chosen": sel.chosen.label,
                    "runner_up": sel.runner_up.label if sel.runner_up else None, "fits": sel.fits,
                    "statement": sel.statement, "closed_loop": frac})
    return out


def plot(rows: list[dict], path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    styles = {"allan-gls": "o-", "allan-wls-indep": "s:", "readoff": "^--", "lsq-log": "v-."}
    for case, key, label in (("N+B", "angle_random_walk", "N+B: N"), ("N+B", "bias_instability", "N+B: B"),
                             ("N+K", "rate_random_walk", "N+K: K")):
        for method in METHODS:
            sub = [r for r in rows if r["case"] == case and r["method"] == method
                   and "median_abs" in r["terms"][key]]
            if not sub:
                continue
            h = [r["hours"] for r in sub]
            e = [100 * r["terms"][key]["median_abs"] for r in sub]
            t = [r["time_s"] for r in sub]
            axes[0].loglog(h, e, styles[method], label=f"{label} {method}")
            axes[1].loglog(t, e, styles[method], label=f"{label} {method}")
    hours = sorted({r["hours"] for r in rows if r["case"] == "N+K"})
    if hours:
        axes[0].loglog(hours, [100 * crb_median_rel_err_k(h) for h in hours], "k:", lw=2,
                       label="N+K: K, Cramer-Rao bound (full data)")
    axes[0].set_xlabel("recording length (h)")
    axes[1].set_xlabel("compute time per recording (s): Allan curve + fit")
    for ax in axes:
        ax.set_ylabel("median |relative error| (%)")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend(fontsize=7, ncol=2)
    fig.suptitle("N+B: CRM100-like, 100 Hz; N+K: Kalibr-like, 200 Hz — error against length and run time")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def render(out: Path) -> None:
    """Re-write out/fit_accuracy.md from out/fit_accuracy.json (markdown and targets of this
    version), keeping the lines above the old file's first table (notes written by hand)."""
    saved = json.loads((out / "fit_accuracy.json").read_text())
    md = out / "fit_accuracy.md"
    old = md.read_text().splitlines() if md.exists() else []
    notes = old[:next((i for i, line in enumerate(old) if line.startswith("|")), len(old))]
    checks = targets(saved["rows"])
    text = "\n".join(notes + [markdown(saved["rows"], saved["real"]), "", *(f"- {c}" for c in checks)]) + "\n"
    tmp = md.with_suffix(".md.tmp")
    tmp.write_text(text)
    tmp.replace(md)
    for c in checks:
        print(c)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=100)
    ap.add_argument("--seed-base", type=int, default=20000,
                    help="first seed (thresholds were chosen on 0; reported tables use 20000)")
    ap.add_argument("--jobs", type=int, default=mp.cpu_count())
    ap.add_argument("--quick", action="store_true", help="crm100 at 1 h only (a smoke run)")
    ap.add_argument("--only", help="one case and length, e.g. crm100:3 (for a tighter coverage estimate)")
    ap.add_argument("--out", default="bench/results")
    ap.add_argument("--render", metavar="DIR",
                    help="runs nothing: re-writes DIR/fit_accuracy.md from DIR/fit_accuracy.json with this "
                         "version's tables and targets, keeping the notes above its first table")
    args = ap.parse_args()
    if args.render:
        render(Path(args.render))
        return
    tasks = [(case, h, s) for case, (_, _, hours) in CASES.items() for h in hours
             for s in range(args.seed_base, args.seed_base + args.seeds)
             if not args.quick or (case == "N+B" and h == 1.0)]
    if args.only:
        wanted = [(name, float(hours)) for name, hours in (o.rsplit(":", 1) for o in args.only.split(","))]
        tasks = [t for t in tasks if any(t[0] == n and abs(t[1] - h) < 1e-6 for n, h in wanted)]
    t0 = time.perf_counter()
    with mp.get_context("spawn").Pool(args.jobs) as pool:
        runs = pool.map(one_run, sorted(tasks, key=lambda t: -t[1]), chunksize=1)
    wall = time.perf_counter() - t0
    rows = summarise(runs)
    real = [] if args.quick or args.only else real_rows(args.seed_base)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    table = markdown(rows, real)
    checks = targets(rows)
    (out / "fit_accuracy.md").write_text(table + "\n\n" + "\n".join(f"- {c}" for c in checks) + "\n")
    (out / "fit_accuracy.json").write_text(json.dumps({"seeds": args.seeds, "seed_base": args.seed_base, "wall_s": wall,
                                                              "rows": rows, "real": real}, indent=1))
    plot(rows, out / "fit_accuracy.png")
    print(table)
    print()
    for c in checks:
        print(c)
    print(f"{len(runs)} recordings in {wall:.0f} s on {args.jobs} processes; wrote {out}/fit_accuracy.{{md,json,png}}")


if __name__ == "__main__":
    main()
