"""ARMA baseline: fit ARMA(p, q) to raw rate samples and simulate from it (statsmodels).

The seed paper's comparison model. The order is chosen by BIC (or AIC) over a small grid
with statsmodels' ARIMA (state-space exact likelihood). A fit costs about 1.5 s per order
per 10k samples here (the README's compare run: 37.6 s for six orders on 40k samples), so
records longer than ``max_samples`` are block-averaged
first by the smallest integer factor that brings them under it; the fitted ARMA then
describes the decimated series and its simulation is compared at that rate, i.e. for
tau >= decimation / sample_rate_hz. The factor is recorded in the result.
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass

import numpy as np

from gyro_allan.errors import FitError

#: the (p, q) grid searched by default
DEFAULT_ORDERS: tuple[tuple[int, int], ...] = ((1, 0), (2, 0), (1, 1), (2, 1), (1, 2), (2, 2))


@dataclass(frozen=True)
class ArmaFit:
    """An ARMA(p, q) model of rate samples: y_k - mean = sum ar_i (y_{k-i} - mean) + e_k + sum ma_j e_{k-j}."""

    order: tuple[int, int]
    ar: tuple[float, ...]
    ma: tuple[float, ...]
    #: innovation variance, (rad/s)^2
    sigma2: float
    #: rad/s
    mean: float
    #: block-averaging factor applied before the fit (1: none)
    decimation: int
    #: rate of the modelled series, Hz (the input rate / decimation)
    sample_rate_hz: float
    criterion: str
    criterion_value: float
    #: every order tried -> its criterion value (inf when the fit failed)
    tried: dict[str, float]
    fit_time_s: float


def block_average(y: np.ndarray, factor: int) -> np.ndarray:
    """Means of consecutive blocks of ``factor`` samples (a trailing partial block is dropped)."""
    n = (y.size // factor) * factor
    return y[:n].reshape(-1, factor).mean(axis=1)


def fit_arma(rate_rad_s: np.ndarray, sample_rate_hz: float,
             orders: tuple[tuple[int, int], ...] = DEFAULT_ORDERS, criterion: str = "bic",
             max_samples: int = 40_000) -> ArmaFit:
    """Fit ARMA(p, q) for every order in ``orders`` and keep the best by ``criterion``.

    Args:
        rate_rad_s: rate samples, rad/s.
        sample_rate_hz: their rate, Hz.
        orders: (p, q) pairs to try.
        criterion: ``bic`` or ``aic`` (statsmodels' values of the exact Gaussian likelihood).
        max_samples: block-average longer records down to at most this many samples.
    """
    from statsmodels.tsa.arima.model import ARIMA

    if criterion not in ("bic", "aic"):
        raise FitError(f"ARMA order criterion {criterion!r} — use bic or aic")
    y = np.asarray(rate_rad_s, dtype=np.float64)
    if y.size < 100:
        raise FitError(f"only {y.size} samples — an ARMA fit needs at least 100")
    factor = max(1, math.ceil(y.size / max_samples))
    z = block_average(y, factor) if factor > 1 else y
    mean = float(np.mean(z))
    scale = float(np.std(z))
    if not scale > 1e-12 * max(abs(mean), np.finfo(float).tiny):
        raise FitError("the rate is constant — there is no noise to model")
    # statsmodels' optimiser works in the data's own scale; rad/s noise of 1e-4 would sit
    # at its tolerances, so the series is standardised and the variance scaled back
    u = (z - mean) / scale
    t0 = time.perf_counter()
    best = None
    tried: dict[str, float] = {}
    for p, q in orders:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # convergence chatter on poor orders
            try:
                res = ARIMA(u, order=(p, 0, q), trend="n").fit()
            except (ValueError, np.linalg.LinAlgError):
                tried[f"({p},{q})"] = math.inf
                continue
        value = float(getattr(res, criterion))
        tried[f"({p},{q})"] = value
        if math.isfinite(value) and (best is None or value < best[0]):
            best = (value, (p, q), res)
    if best is None:
        raise FitError("no ARMA order could be fitted — try a longer or less degenerate record")
    value, (p, q), res = best
    params = dict(zip(res.param_names, res.params))
    ar = tuple(float(params[f"ar.L{i}"]) for i in range(1, p + 1))
    ma = tuple(float(params[f"ma.L{i}"]) for i in range(1, q + 1))
    return ArmaFit((p, q), ar, ma, float(params["sigma2"]) * scale * scale, mean, factor,
                   sample_rate_hz / factor, criterion, value, tried, time.perf_counter() - t0)


def simulate_arma(fit: ArmaFit, duration_s: float, rng: np.random.Generator) -> np.ndarray:
    """Rate samples (rad/s) at fit.sample_rate_hz for duration_s, from a stationary start."""
    from statsmodels.tsa.arima_process import ArmaProcess

    n = int(round(duration_s * fit.sample_rate_hz))
    if n < 1:
        raise FitError(f"duration {duration_s} s at {fit.sample_rate_hz} Hz gives no sample — simulate longer")
    process = ArmaProcess(np.r_[1.0, -np.array(fit.ar)], np.r_[1.0, np.array(fit.ma)])
    if not process.isstationary:
        raise FitError(f"the fitted ARMA{fit.order} is not stationary — it cannot be simulated")
    # burn-in long enough for the slowest AR root to forget the zero start
    # (AR coefficients that are all 0, e.g. underflowed at 1e152 rad/s, leave no root)
    root = float(np.max(np.abs(1.0 / process.arroots))) if fit.ar and process.arroots.size else 0.0
    burnin = int(min(10 * n, max(1000, 20.0 / max(1e-12, -math.log(max(root, 1e-300))))))
    y = process.generate_sample(nsample=n, scale=math.sqrt(fit.sigma2),
                                distrvs=rng.standard_normal, burnin=burnin)
    return np.asarray(y, dtype=np.float64) + fit.mean
