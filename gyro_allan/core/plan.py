"""How long to record: each term's predicted 68 % half-width against recording length.

No data and no Monte Carlo: for a model and a length the planner builds what the analysis
would see on average (the octave grid of that length, tau = m/fs for m = 1, 2, 4, ...,
N/2; the model's exact AVAR on it) and takes the covariance the fit would report there,
fit.coefficient_covariance: the EDF per tau of the model's mixture of power laws
(edf.edf_mixture_table, the Greenhall-Riley EDF with its cross terms), the correlations
between taus (spectral, times edf.finite_record_factor at the last taus), and the GLS
covariance (G^T C^-1 G)^-1 of the squared coefficients. The half-width is that of the interval
the fit reports (fit.term_interval, Wald in ln c^2): half its width relative to c, sinh(s / (2 c^2))
for a squared-coefficient standard error s.

The planner is calibrated against Monte Carlo in bench/bench_plan.py (README, "How long
to record").
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gyro_allan.core.allan import AllanResult
from gyro_allan.core.fit import coefficient_covariance, heavy_tail_covariance, power_of_two_scale, term_interval
from gyro_allan.core.model import NoiseModel, avar_basis
from gyro_allan.errors import InputError

#: the longest recording the planner looks at, s (1000 h)
CAP_S = 1000 * 3600.0
#: the shortest, s: a fit needs at least 3 octave taus, and the planner a little more
MIN_S = 16.0


def expected_result(model: NoiseModel, duration_s: float, sample_rate_hz: float,
                    white_excess_kurtosis: float = 0.0) -> AllanResult:
    """The octave Allan result a recording of this length has on average (AVAR = the model's)."""
    n = int(round(duration_s * sample_rate_hz))
    if n < 8:
        raise InputError(f"{duration_s:g} s at {sample_rate_hz:g} Hz is {n} samples — plan at least 8")
    m = 2 ** np.arange(0, int(math.log2(n // 2)) + 1)
    tau = m / sample_rate_hz
    adev = model.adev(tau)
    nan = np.full(tau.size, np.nan)
    return AllanResult(tau, adev, nan, nan, (n + 1 - 2 * m).astype(np.int64), nan, np.zeros(tau.size, int),
                       m.astype(np.int64), float(sample_rate_hz), n, 0.68, True,
                       white_excess_kurtosis=white_excess_kurtosis)


def halfwidths(model: NoiseModel, duration_s: float, sample_rate_hz: float,
               white_excess_kurtosis: float = 0.0) -> dict[str, float]:
    """Predicted relative 68 % half-width of every kept term after duration_s of data; a
    heavy-tailed white noise (excess kurtosis > 0) widens N's as the fit does
    (fit.heavy_tail_covariance)."""
    names = model.names
    if not names:
        raise InputError("the model has no term — give at least one")
    # any finite scale: the coefficients are divided by a power of two first (exact), so
    # their squares neither underflow nor overflow
    k = power_of_two_scale(np.array([model.coefficients[n] for n in names]))
    model = NoiseModel({n: v / k for n, v in model.coefficients.items()}, parameters=model.parameters)
    res = expected_result(model, duration_s, sample_rate_hz, white_excess_kurtosis)
    c2 = np.array([model.coefficients[n] ** 2 for n in names])
    g = avar_basis(res.tau_s, names, model.parameters)
    cov, _, _ = coefficient_covariance(res, names, c2, g @ c2, params=model.parameters, design=g)
    cov = heavy_tail_covariance(names, c2, cov, res)
    out = {}
    for i, name in enumerate(names):
        if not c2[i] > 0:
            out[name] = math.inf
            continue
        lo, hi = term_interval(float(c2[i]), float(cov[i, i]))
        out[name] = (hi - lo) / 2.0 / math.sqrt(c2[i])
    return out


@dataclass(frozen=True)
class Plan:
    """Recording lengths for targets, and the half-width table behind them."""

    sample_rate_hz: float
    #: term -> relative 68 % half-width asked for
    targets: dict[str, float]
    #: term -> length that reaches its target, s; None when it cannot within CAP_S
    per_term_s: dict[str, float | None]
    #: length that reaches every target, s; None when one cannot
    duration_s: float | None
    #: lengths (s) and, per kept term, the half-width at each
    table_s: tuple[float, ...]
    table: dict[str, tuple[float, ...]]

    @property
    def at_the_edge(self) -> tuple[str, ...]:
        """Targets looser than EDGE_HALF_WIDTH: planned right, but the fit may leave the term out."""
        return tuple(n for n, v in self.targets.items() if v > EDGE_HALF_WIDTH)


def required_duration(model: NoiseModel, sample_rate_hz: float, term: str, target: float,
                      cap_s: float = CAP_S, white_excess_kurtosis: float = 0.0) -> float | None:
    """Shortest length whose predicted half-width of term is within target, s; None if none <= cap_s.

    A coarse scan (4 lengths per octave) brackets the first length that reaches the
    target, then bisection in log length to 0.5 %: the half-width falls with length but
    steps where the octave grid gains a tau, so it is not strictly monotone.
    """
    if term not in model.coefficients:
        raise InputError(f"target term {term} is not in the model (it has {', '.join(model.names)}) — "
                         f"plan a term the model keeps")
    if not 0 < target < 1:
        raise InputError(f"target {target:g} for {term} must be a fraction between 0 and 1 — e.g. {term}:3%")
    lo = max(MIN_S, 8.0 / sample_rate_hz)
    grid = lo * 2.0 ** (np.arange(0, math.log2(cap_s / lo) * 4 + 1) / 4)
    prev = None
    for t in grid:
        if halfwidths(model, t, sample_rate_hz, white_excess_kurtosis)[term] <= target:
            if prev is None:
                return float(t)
            a, b = prev, float(t)
            while b / a > 1.005:
                mid = math.sqrt(a * b)
                if halfwidths(model, mid, sample_rate_hz, white_excess_kurtosis)[term] <= target:
                    b = mid
                else:
                    a = mid
            return b
        prev = float(t)
    return None


#: above this relative half-width a term sits at the edge of what the curve separates: the
#: selection left it out of up to 10 % of the recordings there (bench/bench_plan.py, seeds
#: 10000-10549: K to 20 % lost K in 5 of 50, K to 10 % in 1 of 50, none below)
EDGE_HALF_WIDTH = 0.15
#: the table's lengths, h
TABLE_H = (0.25, 0.5, 1.0, 2.0, 4.0, 8.0, 16.0)


def plan(model: NoiseModel, sample_rate_hz: float, targets: dict[str, float],
         table_h: tuple[float, ...] = TABLE_H, cap_s: float = CAP_S, white_excess_kurtosis: float = 0.0) -> Plan:
    """Lengths for every target and the half-width table (one line per kept term); the white
    noise's excess kurtosis (model.json's) widens N's as the fit does."""
    if not sample_rate_hz > 0 or not math.isfinite(sample_rate_hz):
        raise InputError(f"sample rate {sample_rate_hz!r} Hz must be a positive number — give --rate HZ")
    per = {t: required_duration(model, sample_rate_hz, t, v, cap_s, white_excess_kurtosis) for t, v in targets.items()}
    lengths = tuple(h * 3600.0 for h in table_h)
    rows = [halfwidths(model, t, sample_rate_hz, white_excess_kurtosis) for t in lengths]
    table = {n: tuple(r[n] for r in rows) for n in model.names}
    need = None if any(v is None for v in per.values()) else max(per.values(), default=None)
    return Plan(float(sample_rate_hz), dict(targets), per, need, lengths, table)


def _term_by_name_or_symbol(text: str) -> str:
    """A term's key from its name, an accelerometer's name for it (velocity_random_walk is
    angle_random_walk's) or its IEEE symbol."""
    from gyro_allan.core.model import ACCEL_TERMS, ALL_TERM_NAMES, TERM_BY_NAME

    name = text.strip()
    if name in TERM_BY_NAME:
        return name
    by_accel = {a.name: n for n, a in ACCEL_TERMS.items()}
    if name in by_accel:
        return by_accel[name]
    by_symbol = {t.symbol: n for n, t in TERM_BY_NAME.items()}
    if name in by_symbol:
        return by_symbol[name]
    raise InputError(f"unknown term {name!r} — use one of {', '.join(ALL_TERM_NAMES)} (or N, B, K, Q, R)")


def parse_target(text: str) -> tuple[str, float]:
    """'bias_instability:3%' (or 'B:3%') -> ('bias_instability', 0.03)."""
    name, sep, pct = text.partition(":")
    if not sep or not pct.strip().endswith("%"):
        raise InputError(f"target {text!r} is not TERM:PCT% — write e.g. bias_instability:3%")
    try:
        value = float(pct.strip()[:-1]) / 100.0
    except ValueError:
        raise InputError(f"target {text!r}: {pct!r} is not a percentage — write e.g. bias_instability:3%") from None
    if not 0 < value < 1:
        raise InputError(f"target {text!r} must be between 0 % and 100 % — e.g. bias_instability:3%")
    return _term_by_name_or_symbol(name), value


def parse_term(text: str) -> tuple[str, float]:
    """'angle_random_walk=0.22deg/sqrt(h)' (SI or datasheet unit, required) -> (name, SI value)."""
    import re

    from gyro_allan.core.model import TERM_BY_NAME

    name, sep, rest = text.partition("=")
    m = re.match(r"^\s*([-+0-9.eE]+)\s*(\S.*?)?\s*$", rest) if sep else None
    if not m:
        raise InputError(f"term {text!r} is not NAME=VALUE UNIT — write e.g. angle_random_walk=0.22deg/sqrt(h)")
    name = _term_by_name_or_symbol(name)
    t = TERM_BY_NAME[name]
    if t.param is not None:
        raise InputError(f"term {name} needs its {t.param} — give it in a model.json (--model), not --term")
    try:
        value = float(m.group(1))
    except ValueError:
        raise InputError(f"term {text!r}: {m.group(1)!r} is not a number — write e.g. N=0.22deg/sqrt(h)") from None
    unit = (m.group(2) or "").replace(" ", "")
    if unit == t.unit.replace(" ", ""):
        si = value
    elif unit == t.display_unit.replace(" ", ""):
        si = value / t.to_display(1.0)       # every display conversion is a linear factor
    else:
        raise InputError(f"term {text!r}: unit {unit or '(none)'!r} — give {name} in {t.display_unit} or {t.unit}")
    if not (math.isfinite(si) and si > 0):
        raise InputError(f"term {text!r} must be a positive finite value — give the datasheet value")
    return name, si
