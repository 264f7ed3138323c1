"""What the full data can tell: K against B and R in a short N+K recording, R in 10 h.

    python bench/bench_selection_limit.py [--case N+K|N+K+R|N+B+K+R] [--seeds 100]
        [--seed-base 30000] [--jobs 2] [--hours 0.3333,0.6667,1,3] [--out bench/results]

The fit's selection sees only the octave Allan variance. When it loses rate random walk K
to bias instability B or rate ramp R in a short recording, is that the Allan variance's
information loss, or do the data themselves not tell the models apart? This bench answers
with an efficient reference on the same recordings: the exact Gaussian likelihood of the
whole record, reduced to the increments of its block means, d_j = ybar_{j+1} - ybar_j, with
blocks of tau_b = T / 1200 (the terms that compete here live at tau >> tau_b).

d is stationary for Q, N, B and K, and its covariance is exact: with x the angle sampled at
the block edges, d_j tau_b is the second difference of x, so
cov(d_0, d_k) tau_b^2 = the fourth central difference of the generalised covariance C(h) of
x at k tau_b (Matheron 1973, intrinsic random functions of order 1), where
C(h) = Q^2 [h = 0] - N^2 |h| / 2 + B^2 h^2 ln|h| / (2 pi) + K^2 |h|^3 / 12; these reproduce
2 tau_b^2 sigma^2(tau_b) = 6C(0) - 8C(tau_b) + 2C(2 tau_b) term by term (IEEE Std 952 C.1).
A rate ramp R is deterministic (IEEE Std 952 C.1.5): it adds the mean R tau_b to d, whose
AVAR R^2 tau^2 / 2 is the same. The likelihood is evaluated by Durbin-Levinson, maximised
over the log coefficients (Nelder-Mead), and the subsets of {N, B, K} with and without R
are ranked by BIC, as the fit ranks them.

Per length: how often each selector keeps the disputed term (--case N+K, the Kalibr-like
case of bench_fit_accuracy.py at 200 Hz: K; --case N+K+R or N+B+K+R, the 10 h rows: R), how
often the reference's best model without it is within 2 of the best with it in -2 ln L
(the data barely tell them apart), and the reference's median |error| of it beside the
Cramer-Rao bound. Writes selection_limit.{md,json} (N+K) or selection_limit_<case>.{md,json}
into --out.

The bound for R: the rate of N + K + R is a random walk with drift R, whose drift an
observer of the whole rate path estimates at best with sd K / sqrt(T) (the Brownian drift's
Fisher information T / K^2; N and B only add to it), so R / sd(R) = R sqrt(T) / K.
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse
import json
import math
import multiprocessing as mp
import time
from collections import Counter
from pathlib import Path

import numba
import numpy as np
from scipy.optimize import minimize

from bench_fit_accuracy import CASES, crb_median_rel_err_k
from gyro_allan.core.allan import allan_deviation
from gyro_allan.core.fit import gls_fit, select_model
from gyro_allan.core.model import TERM_BY_NAME
from gyro_allan.core.simulate import simulate

#: block means per record: enough for the taus where K, B and R compete, few enough for
#: an O(n^2) likelihood in a few ms
BLOCKS = 1200
REFERENCE_TERMS = ("angle_random_walk", "bias_instability", "rate_random_walk")
SYMBOL = {"angle_random_walk": "N", "bias_instability": "B", "rate_random_walk": "K"}
#: the cases of bench_fit_accuracy.CASES this bench studies, and the term disputed in each
DISPUTED = {"N+K": "rate_random_walk", "N+K+R": "rate_ramp", "N+B+K+R": "rate_ramp"}


# by hand: statsmodels.tsa.stattools.levinson_durbin steps in Python and returns no
# innovations of a data vector; this is the same recursion (Brockwell & Davis 1991, prop.
# 5.2.1) compiled, with the innovations of d and of the ones vector (for the ramp's mean)
@numba.njit(cache=True)
def _durbin_levinson(gamma: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    n = d.size
    v, ed, e1 = np.empty(n), np.empty(n), np.empty(n)
    phi, prev = np.zeros(n), np.zeros(n)
    v[0], ed[0], e1[0] = gamma[0], d[0], 1.0
    for t in range(1, n):
        acc = gamma[t]
        for j in range(t - 1):
            acc -= prev[j] * gamma[t - 1 - j]
        k = acc / v[t - 1]
        phi[t - 1] = k
        for j in range(t - 1):
            phi[j] = prev[j] - k * prev[t - 2 - j]
        v[t] = v[t - 1] * (1.0 - k * k)
        pd, p1 = 0.0, 0.0
        for j in range(t):
            pd += phi[j] * d[t - 1 - j]
            p1 += phi[j]
        ed[t], e1[t] = d[t] - pd, 1.0 - p1
        for j in range(t):
            prev[j] = phi[j]
    return v, ed, e1


def _generalised_cov(h: np.ndarray, name: str) -> np.ndarray:
    """C(h) of the angle for a unit coefficient (module docstring)."""
    a = np.abs(h)
    if name == "angle_random_walk":
        return -a / 2.0
    if name == "rate_random_walk":
        return a**3 / 12.0
    if name == "bias_instability":
        return np.where(a > 0, a**2 * np.log(np.where(a > 0, a, 1.0)), 0.0) / (2.0 * math.pi)
    raise KeyError(name)


def increment_autocov(n: int, tau_b: float, name: str) -> np.ndarray:
    """cov(d_0, d_k), k = 0..n-1, of the block-mean increments for a unit coefficient."""
    k = np.arange(n, dtype=float)
    stencil = ((-2, 1.0), (-1, -4.0), (0, 6.0), (1, -4.0), (2, 1.0))
    return sum(c * _generalised_cov((k + s) * tau_b, name) for s, c in stencil) / tau_b**2


def neg2_log_l(log_c: np.ndarray, bases: list[np.ndarray], d: np.ndarray, ramp: bool) -> float:
    """-2 ln L of d (up to a constant) for coefficients exp(log_c) (squared: exp(2 log_c))."""
    gamma = sum(math.exp(2.0 * lc) * b for lc, b in zip(log_c, bases))
    if not gamma[0] > 0:
        return math.inf
    v, ed, e1 = _durbin_levinson(gamma, d)
    if not np.all(v > 0):
        return math.inf
    if ramp:  # the mean R tau_b at its GLS value
        ed = ed - _gls_mean(v, ed, e1) * e1
    return float(np.sum(np.log(v)) + np.sum(ed * ed / v))


def _gls_mean(v: np.ndarray, ed: np.ndarray, e1: np.ndarray) -> float:
    """GLS mean of d from its innovations and those of the ones vector (R tau_b)."""
    return float(np.sum(ed * e1 / v) / np.sum(e1 * e1 / v))


def ramp_estimate(log_c: np.ndarray, bases: list[np.ndarray], d: np.ndarray, tau_b: float) -> float:
    """R, rad/s^2, at the coefficients exp(log_c): the GLS mean of d over tau_b."""
    gamma = sum(math.exp(2.0 * lc) * b for lc, b in zip(log_c, bases))
    v, ed, e1 = _durbin_levinson(gamma, d)
    return _gls_mean(v, ed, e1) / tau_b


def reference_select(y: np.ndarray, rate_hz: float, octave) -> dict:
    """Every subset of N, B, K, each with and without R, by the exact increments likelihood."""
    m = max(1, y.size // (BLOCKS + 1))
    tau_b = m / rate_hz
    nb = y.size // m
    d = np.diff(y[:nb * m].reshape(nb, m).mean(axis=1))
    bases = {n: increment_autocov(d.size, tau_b, n) for n in REFERENCE_TERMS}
    out = {}
    for mask in range(1, 8):
        names = tuple(n for j, n in enumerate(REFERENCE_TERMS) if mask >> j & 1)
        # start at the Allan fit of the same terms (a zero coefficient at 1e-3 of the largest)
        c2 = gls_fit(octave, names).c2
        start = np.log(np.sqrt(np.maximum(c2, 1e-6 * c2.max())))
        for ramp in (False, True):
            sol = minimize(neg2_log_l, start, args=([bases[n] for n in names], d, ramp), method="Nelder-Mead",
                           options={"xatol": 1e-4, "fatol": 1e-3, "maxiter": 4000})
            label = "+".join([SYMBOL[n] for n in names] + (["R"] if ramp else []))
            k = len(names) + ramp
            coefficients = {SYMBOL[n]: float(math.exp(v)) for n, v in zip(names, sol.x)}
            if ramp:
                coefficients["R"] = ramp_estimate(sol.x, [bases[n] for n in names], d, tau_b)
            out[label] = {"neg2_log_l": float(sol.fun), "bic": float(sol.fun + k * math.log(d.size)),
                          "coefficients": coefficients}
    return out


def _has(label: str, symbol: str) -> bool:
    return symbol in label.split("+")


def one_run(task: tuple[str, float, int]) -> dict:
    case, hours, seed = task
    truth, rate, _ = CASES[case]
    sym = TERM_BY_NAME[DISPUTED[case]].symbol
    y = simulate(truth, hours * 3600.0, rate, np.random.default_rng([seed, int(round(hours * 3600)), 0, 952]))
    octave = allan_deviation(y, rate, "octave")
    sel = select_model(octave)
    t0 = time.perf_counter()
    ref = reference_select(y, rate, octave)
    t_ref = time.perf_counter() - t0
    best = min(ref, key=lambda k: ref[k]["bic"])
    with_it = min((k for k in ref if _has(k, sym)), key=lambda k: ref[k]["neg2_log_l"])
    without = min((k for k in ref if not _has(k, sym)), key=lambda k: ref[k]["neg2_log_l"])
    return {"case": case, "hours": hours, "seed": seed, "avar_chosen": sel.chosen.label, "reference_chosen": best,
            "reference_value": ref[best]["coefficients"].get(sym),
            "reference_gap_without": ref[without]["neg2_log_l"] - ref[with_it]["neg2_log_l"],
            "reference_best_without": without, "reference_s": t_ref}


def crb_median_rel_err(case: str, hours: float) -> float:
    """Median |relative error| at the Cramer-Rao bound of the disputed term (module docstring)."""
    if case == "N+K":
        return crb_median_rel_err_k(hours)
    c = CASES[case][0].coefficients
    return 0.674 * c["rate_random_walk"] / (c["rate_ramp"] * math.sqrt(hours * 3600.0))


def summarise(runs: list[dict], case: str) -> list[dict]:
    name = DISPUTED[case]
    sym, true_value = TERM_BY_NAME[name].symbol, CASES[case][0].coefficients[name]
    rows = []
    for hours in sorted({r["hours"] for r in runs}):
        sub = [r for r in runs if r["hours"] == hours]
        kept_ref = [r for r in sub if r["reference_value"] is not None]
        err = [abs(r["reference_value"] / true_value - 1.0) for r in kept_ref]
        rows.append({"case": case, "term": sym, "hours": hours, "runs": len(sub),
                     "avar_omitted": float(np.mean([not _has(r["avar_chosen"], sym) for r in sub])),
                     "reference_omitted": float(np.mean([r["reference_value"] is None for r in sub])),
                     "reference_close_call": float(np.mean([r["reference_gap_without"] < 2.0 for r in sub])),
                     "both_omit": float(np.mean([r["reference_value"] is None and not _has(r["avar_chosen"], sym)
                                                 for r in sub])),
                     "reference_median_abs_err": float(np.median(err)) if err else None,
                     "crb_median_abs_err": crb_median_rel_err(case, hours),
                     "reference_chosen": dict(Counter(r["reference_chosen"] for r in sub).most_common()),
                     "avar_chosen": dict(Counter(r["avar_chosen"] for r in sub).most_common()),
                     "reference_s_median": float(np.median([r["reference_s"] for r in sub]))})
    return rows


def markdown(rows: list[dict], case: str, seeds: int, seed_base: int) -> str:
    truth, rate, _ = CASES[case]
    given = ", ".join(f"{TERM_BY_NAME[n].symbol} = {v:.3g} {TERM_BY_NAME[n].unit}" for n, v in truth.coefficients.items())
    t = TERM_BY_NAME[DISPUTED[case]].symbol
    lines = [f"{case} at {rate:.0f} Hz ({given}), {seeds} recordings per length, seeds {seed_base}..{seed_base + seeds - 1}.",
             "",
             f"| length | {t} omitted: Allan selection | {t} omitted: exact likelihood of the full data | "
             f"both omit it | data barely tell (best model without {t} within 2 in -2 ln L) | "
             f"{t} median abs err, exact likelihood (runs that kept {t}) | Cramer-Rao bound | "
             "chosen by the exact likelihood | chosen by the Allan selection | time per recording (reference) |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        chosen = {k: ", ".join(f"{m} {100 * v / r['runs']:.0f} %" for m, v in list(r[k].items())[:4])
                  for k in ("reference_chosen", "avar_chosen")}
        err = "—" if r["reference_median_abs_err"] is None else f"{100 * r['reference_median_abs_err']:.1f} %"
        lines.append(f"| {60 * r['hours']:.0f} min | {100 * r['avar_omitted']:.0f} % | "
                     f"{100 * r['reference_omitted']:.0f} % | {100 * r['both_omit']:.0f} % | "
                     f"{100 * r['reference_close_call']:.0f} % | {err} | {100 * r['crb_median_abs_err']:.1f} % | "
                     f"{chosen['reference_chosen']} | {chosen['avar_chosen']} | {r['reference_s_median']:.1f} s |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--case", default="N+K", choices=sorted(DISPUTED))
    ap.add_argument("--seeds", type=int, default=100)
    ap.add_argument("--seed-base", type=int, default=30000)
    ap.add_argument("--jobs", type=int, default=mp.cpu_count())
    ap.add_argument("--hours", default=None, help="lengths, h (default: N+K 0.3333,0.6667,1,3; "
                                                  "the others their bench_fit_accuracy length)")
    ap.add_argument("--out", default="bench/results")
    args = ap.parse_args()
    if args.hours is None:
        hours = [1 / 3, 2 / 3, 1.0, 3.0] if args.case == "N+K" else list(CASES[args.case][2])
    else:
        hours = [float(h) for h in args.hours.split(",")]
    tasks = [(args.case, h, s) for h in hours for s in range(args.seed_base, args.seed_base + args.seeds)]
    t0 = time.perf_counter()
    with mp.get_context("spawn").Pool(args.jobs) as pool:
        runs = pool.map(one_run, sorted(tasks, key=lambda t: -t[1]), chunksize=1)
    rows = summarise(runs, args.case)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    stem = "selection_limit" if args.case == "N+K" else f"selection_limit_{args.case}"
    table = markdown(rows, args.case, args.seeds, args.seed_base)
    (out / f"{stem}.md").write_text(table + "\n")
    (out / f"{stem}.json").write_text(json.dumps({"case": args.case, "seeds": args.seeds, "seed_base": args.seed_base,
                                                  "wall_s": time.perf_counter() - t0, "rows": rows,
                                                  "runs": runs}, indent=1))
    print(table)
    print(f"{len(runs)} recordings in {time.perf_counter() - t0:.0f} s; wrote {out}/{stem}.{{md,json}}")


if __name__ == "__main__":
    main()
