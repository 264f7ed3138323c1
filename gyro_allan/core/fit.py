"""Identify the IEEE Std 952 terms from an Allan variance curve.

Primary method: least squares on AVAR, linear in the squared coefficients with
non-negativity (scipy.optimize.nnls). The AVAR estimates on the octave grid (m = 2^k) are
correlated (0.5 to 0.9 between neighbours), so the weights are the full covariance
(generalised least squares): variances 2 model_i^2/edf_i (NIST SP 1065 sec. 5.3) and
correlations from the rate spectrum (edf.avar_correlation), iterated so both come from
the fitted model. Columns are scaled so coefficients spanning 1e-15..1e3 stay
conditioned. 68 % intervals come from the GLS covariance of the squared coefficients;
bench/bench_fit_accuracy.py measures their coverage (independent weights, the plain WLS,
cover only ~50 %).

Model selection (select_model): every subset of the candidate terms is fitted and scored
by BIC; only subsets whose every term carries at least DOMINANCE_SHARE of the model AVAR
somewhere in the measured tau range and whose chi2 is plausible (p >= P_FIT, chi2/dof <= 3)
may win. A model-error floor is added only when no subset fits, and then said in words.

Second method: the classic slope read-off (IEEE Std 952 annex C, fig. C.8): N at tau = 1 s
on the -1/2 line, K at tau = 3 s on the +1/2 line, B = min / 0.6643, Q at tau = sqrt(3) s
on the -1 line, R at tau = sqrt(2) s on the +1 line.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
from scipy.linalg.lapack import dpotrf, dtrtrs
from scipy.optimize import nnls
from scipy.special import digamma, polygamma

from gyro_allan.core.allan import AllanResult, chi2_interval
from gyro_allan.core.blas import single_blas_thread
from gyro_allan.core.edf import (MIX_ALPHAS, avar_correlation, chi2_ppf, chi2_sf, edf_mixture_table,
                                 finite_record_factor, norm_ppf)
from gyro_allan.core.model import (ALL_TERM_NAMES, FLICKER_ADEV_FACTOR, PARAMETRIC_TERMS, TERM_BY_NAME,
                                   TERM_NAMES, NoiseModel, avar_basis, markov_g)
from gyro_allan.errors import FitError

#: power-law alpha of the rate PSD per term (rate ramp has none: the weights treat it as
#: -2, the intervals as deterministic, coefficient_covariance)
TERM_ALPHA = {"quantization": 2, "angle_random_walk": 0, "bias_instability": -1,
              "rate_random_walk": -2, "rate_ramp": -2,
              # a Markov term's alpha depends on tau/T_c (_term_alphas); a sinusoid's own AVAR
              # has no chi-square scatter (_sinusoid_cross), its alpha only labels it
              "sinusoid": 0}
#: a subset whose chi2 has a smaller p-value does not describe the curve
P_FIT = 1e-3
#: nor one whose chi2/dof is larger: with fewer than 10 dof the p-value gate alone lets
#: chi2/dof reach 10.8 (1 dof), which no reader takes for a fit; from 10 dof on P_FIT is
#: the stricter of the two (chi2 at p = 1e-3 with 10 dof is 2.96 per dof)
MAX_CHI2_PER_DOF = 3.0
#: extra BIC a subset pays per term, as a prior (2 ln prior odds against): rate ramp is
#: "more of a deterministic error than a random noise" (IEEE Std 952 C.1.5) and its tau^2
#: also comes from any slow drift, so a rise that rate random walk explains as well stays K.
#: Chosen on tuning seeds: with 0, K was omitted in 4 of 20 40-min N+K recordings (to N+R)
#: and 7 of 30 1-h ones; with 3, in 0 of 20 and 2 of 30, while N+B+R kept R in 19 of 20
#: (20 without) and the weak top-octave R of N+K+R (10 h) was lost in 9 of 20 (4 without).
PRIOR_PENALTY = {"rate_ramp": 3.0}
SELECTION_CRITERION = ("BIC on the log-AVAR likelihood (log-gamma marginals, AVAR correlations), "
                       "+3 prior penalty for rate ramp; eligible: identifiable, p >= 1e-3 and chi2/dof <= 3")
#: a kept term carries at least this share of the model AVAR at some measured tau (a term
#: below it is never the largest one there, so the curve cannot separate it)
DOMINANCE_SHARE = 0.3
#: heavy tails are stated when they widen N's interval by this factor or more (Gaussian noise never
#: did in the bench's 100 one-hour recordings; the test holds its widening under 1.02 at 20 min)
HEAVY_TAIL_STATED = 1.1
#: a quantiser is stated when its step is this many times the white noise's sd or more: at a
#: step of 1 sd, N's scatter between recordings matched its interval; at 2 sd it was 2.4x it
#: and N read 16 % high (CRM100 model, 30 min, 30 recordings, seeds 200..229)
STEP_STATED = 1.5
_ITERATIONS = 8
_START_ITERATIONS = 6
#: damped step lengths tried per iteration, and 0 (the current point) last
_STEPS = np.append(2.0 ** -np.arange(10), 0.0)


#: the widest 68 % interval term_interval gives: a factor exp(50) each way (finite in JSON)
_MAX_LOG_HALF = 50.0


def term_interval(c2: float, var_c2: float) -> tuple[float, float]:
    """68 % interval of a coefficient sqrt(c2) whose squared value has variance var_c2: the Wald
    interval in ln c2 (delta method, sd(ln c2) = sd(c2) / c2; Cox & Hinkley 1974, sec. 9.3),
    ln K = ln(c2) / 2 +- sd(c2) / (2 c2), at most _MAX_LOG_HALF each way.

    The log because the AVAR covariance scales with the model: a K fitted low gets a small sd
    too, so the Wald interval in c2, sqrt(c2 -+ sd), missed the truth above it twice as often
    as below and covered K in N+K in 64.7 % and 64.8 % of 200 one-hour and 200 3-h recordings
    (tuning seeds 0..199, bench/results/interval_tuning); in ln c2 69.0 % and 68.9 %. On the
    bench's report seeds the two cover alike (README, Coverage). Where sd << c2 they agree."""
    if not c2 > 0:
        return 0.0, math.sqrt(max(var_c2, 0.0))
    k = math.sqrt(c2)
    half = min(math.sqrt(max(var_c2, 0.0)) / (2.0 * c2), _MAX_LOG_HALF)
    return k * math.exp(-half), k * math.exp(half)


@dataclass(frozen=True)
class TermEstimate:
    """A kept coefficient with its 68 % interval, SI units."""

    value: float
    ci68: tuple[float, float]
    #: a parametric term's T_c (s) or f0 (Hz), and its 68 % profile-likelihood interval
    param: float | None = None
    param_ci68: tuple[float, float] | None = None


@dataclass(frozen=True)
class FitResult:
    """The selected model, its intervals, what was left out and the read-off values."""

    model: NoiseModel
    estimates: dict[str, TermEstimate]
    omitted: dict[str, str]
    readoff: dict[str, float | None]
    readoff_points: dict[str, tuple[float, float]]
    allan: AllanResult
    #: chi2/dof of the kept terms without a model-error floor (Selection.chi2_per_dof)
    chi2_per_dof: float
    #: relative AVAR model-error floor used (0 when a subset of the terms fits)
    model_error_floor: float = 0.0
    #: every subset tried and how the model was chosen
    selection: Selection | None = None
    #: taus where the model leaves the data's simultaneous 95 % band (taus_outside_band)
    inadequate_taus_s: tuple[float, ...] = ()
    #: why allan (the fit range) starts above the shortest measured tau, or None
    tau_range_reason: str | None = None
    #: the power of two the curve was divided by for the fit (fit_noise_model): the GLS
    #: coefficients inside ``selection`` are in units of it; every other amplitude is not
    internal_scale: float = 1.0
    #: how many times N's interval was widened for heavy-tailed white noise (heavy_tail_covariance)
    heavy_tail_widening: float = 1.0

    @property
    def adequate(self) -> bool:
        """A subset fits without a floor and the model stays inside the data's 95 % band."""
        return (self.selection is None or self.selection.fits) and not self.inadequate_taus_s

    @property
    def band_statement(self) -> str | None:
        """'the model does not describe 5-200 s (...)', or None."""
        if not self.inadequate_taus_s:
            return None
        return (f"the model does not describe {tau_ranges_text(self.inadequate_taus_s, self.allan.tau_s)}"
                " (outside the data's 95 % band)")

    @property
    def heavy_tail_statement(self) -> str | None:
        """'the white noise is heavy-tailed (...)' when N's interval widened by 10 % or more for it, or None."""
        if self.heavy_tail_widening < HEAVY_TAIL_STATED:
            return None
        return (f"the white noise is heavy-tailed (excess kurtosis {self.allan.white_excess_kurtosis:.3g}, "
                f"Gaussian 0: spikes, bursts or a coarse quantiser), so the angle random walk's interval is "
                f"{self.heavy_tail_widening:.2g}x the Gaussian one; N gives the noise's variance, and a "
                f"Gaussian simulation or filter reproduces that, not the spikes")

    @property
    def quantiser_statement(self) -> str | None:
        """'the output moves in steps ...' when its LSB is STEP_STATED times its white noise's sd or more, or None."""
        r = self.allan.step_to_noise
        if r < STEP_STATED:
            return None
        kept = "N and B" if "bias_instability" in self.estimates else "N"
        return (f"the output moves in steps (its LSB) {r:.2g}x the sd of its white noise: the noise is largely "
                f"the quantiser's, so {kept} depend on where the bias sits between steps and differ between "
                f"recordings by more than their intervals — record at a finer range or resolution")

    @property
    def adequacy_statement(self) -> str | None:
        """In words, where and why the model does not describe the curve; None when it does."""
        parts = [self.band_statement, self.selection.statement if self.selection else None]
        return "; ".join(p for p in parts if p) or None

    def inside_band_fraction(self, res: AllanResult | None = None, with_floor: bool = False) -> float:
        """Share of tau points whose CI band contains the fitted ADEV.

        with_floor widens each band by the fitted model-error floor, AVAR * (1 +- z floor)
        with z the normal quantile of the band's level.
        """
        r = res or self.allan
        model = self.model.adev(r.tau_s)
        lo, hi = r.adev_lo, r.adev_hi
        if with_floor and self.model_error_floor > 0:
            f = self.model_error_floor * float(norm_ppf(0.5 + r.ci / 2.0))
            lo = np.sqrt(np.maximum(lo**2 - f * r.avar, 0.0))
            hi = np.sqrt(hi**2 + f * r.avar)
        return float(np.mean((model >= lo) & (model <= hi)))


def _term_alphas(names: tuple[str, ...], tau_s: np.ndarray, params: Mapping[str, float] | None) -> np.ndarray:
    """Power-law alpha of each term at each tau, shape (n_tau, n_terms): integers for the
    IEEE terms; for a Markov term the alpha of the power law with its local AVAR slope,
    alpha = -1 - d ln AVAR / d ln tau = 1 - u g'(u) / g(u), u = tau/T_c (model.markov_g,
    g' = (1 - e^-u)^2), which runs smoothly from -2 (RRW-like, tau << T_c) to 0 (white,
    tau >> T_c). Smoothly, so the EDF and the correlations move with T_c and its profile
    likelihood has no steps (a stepped alpha put the best T_c on a grid point with an
    interval of +-0.01 %)."""
    if not any(n.startswith("markov") for n in names):
        return _ieee_alphas(names, tau_s.size)
    out = np.empty((tau_s.size, len(names)))
    for j, n in enumerate(names):
        out[:, j] = _markov_alpha(tuple(tau_s.tolist()), float(params[n])) if n.startswith("markov") \
            else TERM_ALPHA[n]
    return out


@lru_cache(maxsize=256)
def _ieee_alphas(names: tuple[str, ...], n_tau: int) -> np.ndarray:
    """_term_alphas of IEEE terms (read-only; cached, as every GLS step asks again)."""
    return np.broadcast_to(np.array([TERM_ALPHA[n] for n in names], dtype=np.int64), (n_tau, len(names)))


@lru_cache(maxsize=4096)
def _markov_alpha(tau_s: tuple[float, ...], correlation_time_s: float) -> np.ndarray:
    """alpha = 1 - u g'(u) / g(u) at u = tau/T_c (_term_alphas); cached, as every GLS step of
    a profile asks for the same T_c again (markov_g's series costs 0.1 ms a call)."""
    u = np.array(tau_s) / correlation_time_s
    return 1.0 - u * (-np.expm1(-u)) ** 2 / markov_g(u)


def _model_stats(c2: np.ndarray, names: tuple[str, ...], res: AllanResult,
                 params: Mapping[str, float] | None = None, design: np.ndarray | None = None,
                 ramp_cross: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """EDF per tau, and each term's share of the model AVAR (design: avar_basis of names,
    when the caller has it).

    The EDF is that of the model's mixture of power laws, 1/edf = p^T X p over the AVAR
    shares p of each alpha (edf.edf_mixture_table, Greenhall & Riley's sums with the cross
    terms): exact for the IEEE terms. A Markov term, whose alpha moves with tau/T_c
    (_term_alphas), lends its share to the two integer alphas around its alpha, linearly,
    so the EDF moves smoothly with T_c. The EDF of the dominant term alone, used before,
    is 473 where K carries 65 % and recordings scatter as 670-710 (the mixture: 667;
    test_edf.py's Monte Carlo). A sinusoid's own AVAR does not scatter: what does is the
    other terms' chi-square part and its cross term with them (_sinusoid_cross), whose
    variance this EDF carries, 1/edf = (1 - p_s)^2 / edf_rest + p_s^2 c / (2 span). Counted
    as white noise, as before, its amplitude's 68 % intervals covered 86 % and its f0's
    100 %; with only edf / (1 - p_s^2) (a cross term independent between taus) 55 %
    (bench/results/sinusoid_edf_reverted): the cross term is one random factor at every tau.
    With ramp_cross, a rate ramp's the same, with its cross term's variance (_ramp_cross);
    without, as the fit's weights take it, a random walk's chi-square share, whose sd is
    2-22x the ramp's where it dominates (test_fit.py; coefficient_covariance says why)."""
    g = avar_basis(res.tau_s, names, params) if design is None else design
    parts = g * c2[None, :]
    total = parts.sum(axis=1)
    shares = parts / np.where(total > 0, total, 1.0)[:, None]
    ms, segs, taus = res.grid_key
    table = _mix_table(ms, segs, res.overlapping)
    lend = _alpha_columns(names, taus, _param_key(names, params), ramp_cross)
    by_alpha = np.einsum("tk,tka->ta", shares, lend)
    inv = np.einsum("ta,abt,tb->t", by_alpha, table, by_alpha)
    cross = _sinusoid_cross(c2, names, res, params)
    if cross is not None:
        # var = 2 total^2 / edf: the other terms' chi-square part (the sinusoid lends them no
        # share) plus its cross term's S^2 c / span, S = p_s total; at most 1e16 (a sinusoid alone)
        c, span = cross
        inv = np.maximum(inv + 0.5 * shares[:, names.index("sinusoid")] ** 2 * c / span, 1e-16)
    ramp = _ramp_cross(c2, names, res) if ramp_cross else None
    if ramp is not None:
        # the same for a ramp: the other terms' chi-square part plus its cross term's S_R^2 var(eps)
        inv = np.maximum(inv + 0.5 * shares[:, names.index("rate_ramp")] ** 2 * np.diag(ramp), 1e-16)
    ok = np.isfinite(inv) & (inv > 0)
    if ok.all():
        edf = 1.0 / inv
    else:
        with np.errstate(invalid="ignore", divide="ignore"):
            edf = np.where(ok, 1.0 / inv, 0.0)
    return edf, shares


#: rows of the correlation stacks: alpha = 2, 1, 0, -1, -2
_ALPHA_ROW = (2, 1, 0, -1, -2)


#: column of edf.MIX_ALPHAS for alpha + 2 = 0 .. 4 (alpha = 1 is no term's: -1)
_MIX_COLUMN = np.array([MIX_ALPHAS.index(a) if a in MIX_ALPHAS else -1 for a in (-2, -1, 0, 1, 2)])


def _param_key(names: tuple[str, ...], params: Mapping[str, float] | None) -> tuple[tuple[str, float], ...]:
    """The parametric terms' parameters of names, hashable (a cache key)."""
    return tuple((n, float(params[n])) for n in names if params and n in params)


@lru_cache(maxsize=512)
def _alpha_columns(names: tuple[str, ...], tau_s: tuple[float, ...], params: tuple[tuple[str, float], ...],
                   ramp_cross: bool = False) -> np.ndarray:
    """How each term lends its AVAR share to the columns of edf.MIX_ALPHAS, (n_tau, n_terms,
    n_alphas): an IEEE term all to its alpha's; a Markov term, whose alpha moves with tau/T_c,
    to the two integer alphas around it, linearly (cached per tau grid and T_c)."""
    alphas = np.clip(_term_alphas(names, np.array(tau_s), dict(params)), -2, 2)
    lo = np.floor(alphas).astype(np.int64)
    w = alphas - lo
    out = np.zeros((len(tau_s), len(names), len(MIX_ALPHAS)))
    rows = np.arange(len(tau_s))
    for t in range(len(names)):
        if names[t] == "sinusoid" or (ramp_cross and names[t] == "rate_ramp"):
            continue   # deterministic: no chi-square share (_sinusoid_cross, _ramp_cross)
        out[rows, t, _MIX_COLUMN[lo[:, t] + 2]] += 1.0 - w[:, t]
        if np.any(w[:, t]):
            # only a Markov term has a fractional alpha, and it lies in -2..0
            out[rows, t, _MIX_COLUMN[lo[:, t] + 3]] += w[:, t]
    out.flags.writeable = False
    return out


def _sinusoid_cross(c2: np.ndarray | None, names: tuple[str, ...], res: AllanResult,
                    params: Mapping[str, float] | None) -> tuple[float, np.ndarray] | None:
    """(c, span): the sinusoid's AVAR S_i scatters as S_i eps_i with cov(eps_i, eps_j) =
    c / max(span_i, span_j); None without a sinusoid (or without c2).

    An AVAR estimate of A sin(2 pi f0 t + phi) + n(t) is S + (noise AVAR) + X: the sinusoid's
    own part is deterministic, X = (1/M) sum_k d_k e_k is the cross term of its Allan
    differences d_k with the noise's e_k. For M large X/S is the noise's Fourier component
    at f0 over the span T of the differences, the same at every tau (|H_tau(f0)|^2 cancels),
    with var(X/S) = 8 S_n(f0) / (A^2 T), S_n the other terms' PSD in model.Term.psd's
    convention (derived here from the Wiener-Khinchin theorem; test_fit.py checks it by
    Monte Carlo). Spans nest, so two taus' eps correlate as sqrt(T_short / T_long).
    """
    if c2 is None or "sinusoid" not in names:
        return None
    s = names.index("sinusoid")
    if c2[s] <= 0:
        return None
    f0 = float(params["sinusoid"])
    dt = 1.0 / res.sample_rate_hz
    s_n = sum(float(c2[t]) * TERM_BY_NAME[n].psd(f0, dt, params.get(n) if params else None)
              for t, n in enumerate(names) if t != s)
    return 8.0 * s_n / float(c2[s]), _difference_span(res.grid_key[0], res.segment_samples, dt)


def _ramp_cross(c2: np.ndarray | None, names: tuple[str, ...], res: AllanResult) -> np.ndarray | None:
    """cov(eps_i, eps_j): a rate ramp's AVAR S_i scatters as S_i eps_i; None without a ramp
    (or without c2).

    A ramp R t adds R tau to every Allan difference e_k of the noise, so the overlapping AVAR
    estimate is S + (noise AVAR) + X with X = (R tau / M) sum_k e_k, and the sum telescopes:
    sum_k e_k = m (W_end - W_start), W the triangular-weighted means of the rate over the
    first and the last 2 tau of a segment (derived here). So eps_i = X_i / S_i =
    2 D_i / (R T_i), T_i the differences' span (_difference_span) and D_i the sum of
    W_end - W_start over the segments; cov(D_i, D_j) is _ramp_unit_cov per unit coefficient
    of each noise term. For N + K it is 4 K^2 / (R^2 T) (K's walk over the record), the
    same at every tau; test_fit.py checks it by Monte Carlo. Quantization's, the Markov
    terms' and the sinusoid's cross terms with the ramp are left out.
    """
    if c2 is None or "rate_ramp" not in names:
        return None
    r = names.index("rate_ramp")
    if c2[r] <= 0:
        return None
    dt = 1.0 / res.sample_rate_hz
    ms = res.grid_key[0]
    # no noise term: the ramp alone does not scatter (zeros)
    v = sum((float(c2[t]) * _ramp_unit_cov(n, ms, res.segment_samples, dt)
             for t, n in enumerate(names) if n in _RAMP_CROSS_TERMS and c2[t] > 0), np.zeros((len(ms), len(ms))))
    span = _difference_span(ms, res.segment_samples, dt)
    with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
        out = 4.0 * v / (float(c2[r]) * np.outer(span, span))
    # a ramp so small that 1 / R^2 overflows carries no share for its cross term to matter
    return out if np.all(np.isfinite(out)) else None


#: the noise terms whose cross term with a ramp _ramp_unit_cov knows, and the fourth
#: antiderivative G of their rate's generalised covariance C (Matheron 1973; N: delta(h),
#: B: -ln|h| / pi, K: -|h| / 2, each reproducing its AVAR of IEEE Std 952 C.1; the n-th
#: antiderivative of ln x is x^n (ln x - H_n) / n!)
_RAMP_CROSS_G4 = {
    "angle_random_walk": lambda x: np.maximum(x, 0.0) ** 3 / 6.0,
    "bias_instability": lambda x: -x**4 * (np.log(np.maximum(np.abs(x), 1e-300)) - 25.0 / 12.0) / (24.0 * math.pi),
    "rate_random_walk": lambda x: -np.abs(x) ** 5 / 240.0,
}
_RAMP_CROSS_TERMS = tuple(_RAMP_CROSS_G4)


def _uniform_sum_expect(g4, widths: tuple[np.ndarray, ...], shift: np.ndarray) -> np.ndarray:
    """E C(shift + sum_k U_k), U_k uniform on [0, widths[k]], from C's fourth antiderivative
    g4: the fourth divided difference, sum over subsets S of (-1)^(4 - |S|) g4(shift + sum_S w)
    over prod w (exact; a sum of uniforms' density is a B-spline)."""
    total = np.zeros_like(shift)
    for mask in range(16):
        x = shift.copy()
        for k in range(4):
            if mask >> k & 1:
                x = x + widths[k]
        total += (-1.0) ** (4 - bin(mask).count("1")) * g4(x)
    return total / (widths[0] * widths[1] * widths[2] * widths[3])


@lru_cache(maxsize=64)
def _ramp_unit_cov(name: str, ms: tuple[int, ...], segment_samples: tuple[int, ...], dt: float) -> np.ndarray:
    """sum over segments of (l_i l_j / (tau_i tau_j)) cov(D_i, D_j), _ramp_cross' D for a
    unit coefficient of one noise term, (rad/s)^2.

    In a segment of n samples tau's M = n - 2m + 1 Allan differences telescope to the
    difference of two windows of L = min(M, m) cluster means at its start and its end
    (triangles of 2 tau when L = m, else trapezoids: a tau and an l = L dt boxcar
    convolved), weighted l / tau against the triangle's. cov(D_i, D_j) = 2 E C(s - t)
    over the two start windows (_uniform_sum_expect, exact) minus twice E C over a start
    and an end window: exact too where they are within 8 widths (or overlap, at the last
    taus); farther, where the exact sum would cancel away float64's digits, C at their
    centres' distance h0 plus half its curvature times their variances (tau^2 + l^2) / 12
    (exact for N and K; for B to O(tau^4 / h0^4) < 3e-4). Cached per grid.
    """
    m = np.array(ms, dtype=float)
    tau = m * dt
    g4 = _RAMP_CROSS_G4[name]
    out = np.zeros((m.size, m.size))
    for n_seg in segment_samples:
        big_m = n_seg - 2.0 * m + 1.0
        ell = np.where(big_m >= 1.0, np.minimum(big_m, m), 0.0) * dt
        if not np.any(ell > 0):
            continue
        ti, tj = np.meshgrid(tau, tau, indexing="ij")
        li, lj = np.meshgrid(np.maximum(ell, dt), np.maximum(ell, dt), indexing="ij")
        widths = (ti, li, tj, lj)
        start = _uniform_sum_expect(g4, widths, -(tj + lj))
        h0 = n_seg * dt - (ti + li) / 2.0 - (tj + lj) / 2.0
        near = h0 < 8.0 * np.maximum(ti + li, tj + lj)
        if name == "angle_random_walk":
            far = np.zeros_like(h0)
        elif name == "rate_random_walk":
            far = -0.5 * h0
        else:
            v = (ti**2 + li**2 + tj**2 + lj**2) / 12.0
            far = -np.log(np.maximum(h0, dt)) / math.pi + v / (2.0 * math.pi * np.maximum(h0, dt) ** 2)
        if near.any():
            # windows that are near or overlap (the last taus): the exact sum, whose
            # cancellation costs at most (16)^4 ~ 1e5 of float64's 1e16 there
            far = np.where(near, _uniform_sum_expect(g4, widths, np.full_like(h0, -n_seg * dt)), far)
        weight = np.outer(ell / tau, ell / tau)
        out += weight * (2.0 * start - 2.0 * far)
    out.flags.writeable = False
    return out


@lru_cache(maxsize=64)
def _difference_span(ms: tuple[int, ...], segment_samples: tuple[int, ...], dt: float) -> np.ndarray:
    """Time spanned by each tau's overlapping Allan differences, summed over the segments, s
    (once per grid: _sinusoid_cross asks in every solve)."""
    m = np.array(ms)
    out = dt * np.maximum(np.sum([np.maximum(n - 2 * m + 1, 1) for n in segment_samples], axis=0), 1)
    out.flags.writeable = False
    return out


@lru_cache(maxsize=64)
def _mix_table(ms: tuple[int, ...], segment_phase_points: tuple[int, ...], overlapping: bool) -> np.ndarray:
    """edf_mixture_table, computed once per tau grid and segmentation."""
    return edf_mixture_table(ms, segment_phase_points, overlapping)


@lru_cache(maxsize=64)
def _rho_matrix(alpha: int, ms: tuple[int, ...], segment_phase_points: tuple[int, ...]) -> np.ndarray:
    """Correlations of one power law's AVAR estimates on the grid: many averages
    (avar_correlation) times the record's finite_record_factor."""
    rho = np.array([[avar_correlation(alpha, a, b) for b in ms] for a in ms])
    for i, a in enumerate(ms):
        for j in range(i + 1, len(ms)):
            rho[i, j] = rho[j, i] = rho[i, j] * finite_record_factor(alpha, a, ms[j], segment_phase_points)
    return rho


@lru_cache(maxsize=256)
def _rho_stack(alphas: tuple[int, ...], ms: tuple[int, ...], segment_phase_points: tuple[int, ...]) -> np.ndarray:
    """_rho_matrix of each alpha, stacked (n_terms, n_tau, n_tau)."""
    return np.stack([_rho_matrix(a, ms, segment_phase_points) for a in alphas])


@lru_cache(maxsize=512)
def _term_rho(names: tuple[str, ...], ms: tuple[int, ...], segment_phase_points: tuple[int, ...],
              tau_s: tuple[float, ...], params: tuple[tuple[str, float], ...]) -> np.ndarray:
    """Each term's correlation matrix of the AVAR estimates, stacked (n_terms, n_tau, n_tau):
    _rho_matrix of its alpha; for a term whose alpha changes with tau (a Markov term), the
    alpha halfway between each pair's, linear between the integer alphas' matrices around
    it (smooth in T_c, as the EDF). Cached per grid and T_c: a profile's every step asks again."""
    alphas = _term_alphas(names, np.array(tau_s), dict(params))
    n = len(tau_s)
    out = np.empty((len(names), n, n))
    stack = None
    for t in range(len(names)):
        a = alphas[:, t]
        if np.all(a == a[0]) and float(a[0]).is_integer():
            out[t] = _rho_matrix(int(a[0]), ms, segment_phase_points)
            continue
        stack = _rho_stack(_ALPHA_ROW, ms, segment_phase_points) if stack is None else stack
        pair = np.clip((a[:, None] + a[None, :]) / 2.0, -2.0, 2.0)
        lo = np.floor(pair)
        wt = pair - lo
        i_lo = (_ALPHA_ROW[0] - lo).astype(np.int64)
        i_hi = (i_lo - 1).clip(0)
        ii, jj = np.indices((n, n))
        out[t] = (1.0 - wt) * stack[i_lo, ii, jj] + wt * stack[i_hi, ii, jj]
    out.flags.writeable = False
    return out


def _close(new: np.ndarray, old: np.ndarray, rtol: float) -> bool:
    """np.allclose(new, old, rtol, atol=0) for finite arrays, without its generality's cost."""
    return bool(np.all(np.abs(new - old) <= rtol * np.abs(old)))


def avar_covariance(model_avar: np.ndarray, edf: np.ndarray, shares: np.ndarray,
                    names: tuple[str, ...], res: AllanResult, floor: float = 0.0,
                    params: Mapping[str, float] | None = None, c2: np.ndarray | None = None,
                    ramp_cross: bool = False) -> np.ndarray:
    """Covariance of the AVAR estimates on an octave grid, (rad/s)^4.

    Variances 2 model^2 / edf (NIST SP 1065 sec. 5.3); correlations between taus from
    edf.avar_correlation per term, times the record's edf.finite_record_factor (the last
    taus hold a few averages), mixed by the terms' AVAR shares,
    rho_ij = sum_t sqrt(p_it p_jt) rho_t(m_i, m_j); plus an independent relative model
    error (floor * model)^2 on the diagonal. A term whose alpha changes with tau (a Markov
    term) takes, for each pair of taus, the alpha halfway between theirs, its correlation
    linear between those of the integer alphas around it. A sinusoid (with c2, the squared
    coefficients of names), and with ramp_cross a rate ramp, add no chi-square share: their
    cross terms with the other noise are S_i S_j c / max(span_i, span_j) (_sinusoid_cross)
    and S_i S_j cov(eps_i, eps_j) (_ramp_cross), and the other terms' mixture, by their
    shares among themselves, has the rest of the variance (edf and shares from
    _model_stats with the same ramp_cross).
    """
    n = model_avar.size
    cross = _sinusoid_cross(c2, names, res, params)
    ramp = _ramp_cross(c2, names, res) if ramp_cross else None
    det = [names.index(d) for d, x in (("sinusoid", cross), ("rate_ramp", ramp)) if x is not None]
    if det:
        p_det = shares[:, det].sum(axis=1)
        p_ramp = shares[:, names.index("rate_ramp")] if ramp is not None else None
        p_s = shares[:, names.index("sinusoid")] if cross is not None else None
        shares = shares.copy()
        shares[:, det] = 0.0
        shares /= np.where(p_det < 1.0, 1.0 - p_det, 1.0)[:, None]
    if not res.overlapping_octaves:
        rho = np.eye(n)  # correlations are tabulated for overlapping octave estimates only
    else:
        stack = _term_rho(names, *res.grid_key, _param_key(names, params))
        w = np.sqrt(shares)
        rho = np.einsum("it,tij,jt->ij", w, stack, w)
        np.fill_diagonal(rho, 1.0)
    sd = _chi2_sd(model_avar, edf)
    if not det:
        cov = rho * np.outer(sd, sd)
    else:
        x = np.zeros((n, n))
        if cross is not None:
            c, span = cross
            sin_avar = p_s * model_avar
            x += np.outer(sin_avar, sin_avar) * (c / np.maximum.outer(span, span))
        if ramp is not None:
            ramp_avar = p_ramp * model_avar
            x += np.outer(ramp_avar, ramp_avar) * ramp
        sd_rest = np.sqrt(np.maximum(sd**2 - np.diag(x), 0.0))
        cov = rho * np.outer(sd_rest, sd_rest) + x
    cov[np.diag_indices(n)] += (floor * model_avar) ** 2
    return cov


def _chi2_sd(model_avar: np.ndarray, edf: np.ndarray) -> np.ndarray:
    """sd of a chi-square AVAR estimate, model sqrt(2 / edf) (NIST SP 1065 sec. 5.3)."""
    return model_avar * np.sqrt(2.0 / edf)


def avar_sd(model_avar: np.ndarray, edf: np.ndarray, floor: float = 0.0) -> np.ndarray:
    """sqrt of avar_covariance's diagonal, without the correlations (the independent
    weights' whitener is this diagonal)."""
    return np.hypot(_chi2_sd(model_avar, edf), floor * model_avar)


def _lower_solve(chol: np.ndarray, b: np.ndarray) -> np.ndarray:
    """L^-1 b for lower-triangular L: LAPACK dtrtrs, the routine scipy.linalg.solve_triangular
    calls, without its argument checks (5 against 19 us a call for 20x20, ~1000 calls a curve)."""
    x, info = dtrtrs(chol, b, lower=1)
    if info != 0:
        raise np.linalg.LinAlgError(f"singular whitener (dtrtrs info {info})")
    return x


def _whiten(whitener: np.ndarray, b: np.ndarray) -> np.ndarray:
    """L^-1 b for a lower-triangular whitener L, or b / sd for a diagonal one given as its vector."""
    return _lower_solve(whitener, b) if whitener.ndim == 2 else b / whitener.reshape((-1,) + (1,) * (b.ndim - 1))


def _whitener(cov: np.ndarray) -> np.ndarray:
    """Lower-triangular L with cov = L L^T, after lifting eigenvalues below 1e-9 of the largest
    (the mixed correlation matrix is only approximately positive definite)."""
    d = np.sqrt(np.diag(cov))
    corr = cov / np.outer(d, d)
    # LAPACK dpotrf, the routine np.linalg.cholesky calls, without its wrapper (4 against 12 us a call for 20x20, timed by hand)
    chol, info = dpotrf(corr, lower=1)
    if info != 0:
        w, v = np.linalg.eigh(corr)
        w = np.maximum(w, 1e-9 * w.max())
        chol = np.linalg.cholesky((v * w) @ v.T)
    return chol * d[:, None]


def coefficient_covariance(res: AllanResult, names: tuple[str, ...], c2: np.ndarray, sigma_avar: np.ndarray,
                           floor: float = 0.0, params: Mapping[str, float] | None = None,
                           correlated: bool = True, design: np.ndarray | None = None
                           ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Covariance of the GLS squared coefficients, (G^T C^-1 G)^-1, the whitener L (L L^T = C)
    and the EDF per tau of the model's mixture.

    C is the AVAR covariance (avar_covariance) of the model c2 on res's taus, with sigma_avar
    its AVAR; the same covariance a fit reports and the planner (core.plan) predicts from.
    Columns are scaled to unit norm before the pseudo-inverse, so 1e-15..1e3 stay conditioned.

    With a rate ramp the weights C (and the EDF the selection's likelihood uses) take R's
    share as a random walk's, and the covariance is the sandwich
    (G^T C^-1 G)^-1 G^T C^-1 C_R C^-1 G (G^T C^-1 G)^-1 (White 1982) with C_R the AVAR
    covariance of a deterministic ramp (avar_covariance with ramp_cross): the estimate's
    own covariance under weights that are not the data's. Weighted by C_R instead, the
    selection omitted K in 48 % of 20-min N+K records (24 % as shipped) and kept an absent
    R in 24 % (0 %), and no extra R prior fixed both (tuning seeds 0..99,
    bench_ramp_prior.py, the README's "Rate ramps"); as R's own, C overstates R's AVAR sd
    2-22x where R dominates, and (G^T C^-1 G)^-1's 68 % interval covered 97 % (N+B+R, 1 h).
    """
    g = avar_basis(res.tau_s, names, params) if design is None else design
    edf, shares = _model_stats(c2, names, res, params, g)
    sigma = np.maximum(sigma_avar, np.finfo(float).tiny)
    cov = avar_covariance(sigma, edf, shares, names, res, floor, params, c2)
    if not correlated:
        cov = np.diag(np.diag(cov))
    chol = _whitener(cov)
    a = _lower_solve(chol, g)
    col = np.linalg.norm(a, axis=0)
    col[col == 0] = 1.0
    an = a / col
    bread = np.linalg.pinv(an.T @ an)
    if _ramp_cross(c2, names, res) is not None:
        edf_r, shares_r = _model_stats(c2, names, res, params, g, ramp_cross=True)
        cov_r = avar_covariance(sigma, edf_r, shares_r, names, res, floor, params, c2, ramp_cross=True)
        if not correlated:
            cov_r = np.diag(np.diag(cov_r))
        half = _lower_solve(chol, _lower_solve(chol, cov_r).T)      # L^-1 C_R L^-T
        bread = bread @ (an.T @ half @ an) @ bread
    return bread / np.outer(col, col), chol, edf


@dataclass(frozen=True)
class GlsFit:
    """Squared coefficients (SI^2), their covariance, the fit statistics and the final whitener."""

    c2: np.ndarray
    cov: np.ndarray
    #: r^T C^-1 r at the solution, with C the AVAR covariance of the fitted model
    chi2: float
    #: tau points minus fitted terms (at least 1)
    dof: int
    #: ln det C, so chi2 + logdet is -2 ln L of the Gaussian approximation (up to a constant)
    logdet: float
    #: lower-triangular L, L L^T = AVAR covariance at the solution
    whitener: np.ndarray
    #: EDF per tau of the fitted model's mixture (_model_stats), when known
    edf: np.ndarray | None = None

    @property
    def chi2_per_dof(self) -> float:
        """chi2 / dof."""
        return self.chi2 / self.dof


def gls_fit(res: AllanResult, names: tuple[str, ...], floor: float = 0.0, correlated: bool = True,
            params: Mapping[str, float] | None = None) -> GlsFit:
    """Iterated generalised least squares of AVAR: squared coefficients, covariance, chi2/dof.

    Each step solves min ||L^-1 (G c2 - avar)|| with c2 >= 0 (scipy.optimize.nnls, columns
    scaled to unit norm so 1e-15..1e3 coefficients stay conditioned), L L^T the AVAR
    covariance of the current model (avar_covariance; diagonal when correlated is False,
    the plain WLS). Re-weighting from the model can run away (a model too high somewhere
    weights those points down), so each step is damped: taken only as far as it lowers
    the Gaussian negative log-likelihood r^T C^-1 r / 2 + sum ln sd at the current correlation.
    """
    avar = res.avar
    g = avar_basis(res.tau_s, names, params)

    def solve(sigma_avar: np.ndarray, c2_for_stats: np.ndarray | None, corr: bool = correlated
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if c2_for_stats is None:
            edf, shares = res.edf, np.ones((avar.size, len(names))) / len(names)
        else:
            edf, shares = _model_stats(c2_for_stats, names, res, params, g)
        sigma = np.maximum(sigma_avar, np.finfo(float).tiny)
        if corr:
            chol = _whitener(avar_covariance(sigma, edf, shares, names, res, floor, params, c2_for_stats))
            a = _lower_solve(chol, g)
            b = _lower_solve(chol, avar)
        else:
            # independent weights: the whitener is the diagonal of sds (no correlations to
            # build), kept as the vector (_whiten)
            chol = avar_sd(sigma, edf, floor)
            a, b = g / chol[:, None], avar / chol
        col = np.sqrt(np.einsum("ij,ij->j", a, a))
        col[col == 0] = 1.0
        x, _ = nnls(a / col, b)
        return x / col, chol, a

    # start: independent weights, first from the data points themselves, then a few
    # reweightings from the model (the fixed point of the independent chi-square likelihood).
    # Always from here, never from a neighbouring fit's solution: the damped loop below stops
    # where no step along the GLS proposal lowers its objective, and from a profile
    # neighbour's solution that was another point (on one N+M curve, by hand: a Markov T_c
    # 2.5 % away, -2 ln L 0.007 higher), so a warm start would make the answer depend on the order of the search.
    # Correlated weights built from a model far from the data can put the GLS estimate
    # below every data point (Peelle's pertinent puzzle; a falling last tau then zeroes a
    # rate random walk that every other tau shows), so they come in only from there.
    c2 = solve(avar, None, False)[0]
    for _ in range(_START_ITERATIONS):
        model = g @ c2
        if np.any(model <= 0):
            break
        new, chol, _ = solve(model, c2, False)
        if _close(new, c2, 1e-6):
            c2 = new
            break
        c2 = new
    for _ in range(4 * _ITERATIONS):
        model = g @ c2
        if np.any(model <= 0):
            break
        proposal, chol, _ = solve(model, c2)

        # the damped step: the longest of 1, 1/2, ..., 2^-9 that does not raise the Gaussian
        # negative log-likelihood (sd scaling with the model, correlation fixed); none does at
        # the damped fixed point. Every candidate is evaluated in one batch
        cand = c2[None, :] + _STEPS[:, None] * (proposal - c2)[None, :]
        m = cand @ g.T
        valid = np.all(m > 0, axis=1)
        m_safe = np.where(valid[:, None], m, 1.0)
        r = _whiten(chol, ((avar - m_safe) * model / m_safe).T)
        obj = np.where(valid, 0.5 * np.sum(r * r, axis=0) + np.sum(np.log(m_safe), axis=1), np.inf)
        base = obj[-1]
        better = np.flatnonzero(obj[:-1] <= base)
        if not better.size:
            break   # no step lowers it: the damped fixed point
        new = cand[better[0]]
        converged = _close(new, c2, 1e-9)
        c2 = new
        if converged:
            break
    model = g @ c2
    sigma = np.where(model > 0, model, avar)
    cov, chol, edf = coefficient_covariance(res, names, c2, sigma, floor, params, correlated, g)
    resid = _lower_solve(chol, avar - g @ c2)
    dof = max(1, avar.size - len(names))
    logdet = 2.0 * float(np.sum(np.log(np.abs(np.diag(chol)))))
    return GlsFit(c2, cov, float(resid @ resid), dof, logdet, chol, edf)


@dataclass(frozen=True)
class SubsetFit:
    """One candidate subset of terms, fitted by gls_fit and scored."""

    names: tuple[str, ...]
    gls: GlsFit
    #: q of log_likelihood_stats: ~ chi2(dof) for a true model
    chi2: float
    #: tau points minus fitted parameters (a parametric term has two)
    dof: int
    #: chi-square survival probability of chi2 with dof degrees of freedom
    p_value: float
    #: -2 ln L of the log-AVAR likelihood (q + ln det), up to a constant
    neg2_log_l: float
    #: BIC = -2 ln L + k ln(n_tau) + PRIOR_PENALTY (Schwarz 1978); lower is better
    score: float
    #: per kept term: its largest share of the model AVAR over the measured taus, and that tau
    max_share: tuple[float, ...]
    max_share_tau_s: tuple[float, ...]
    #: nonlinear parameter of each parametric term, and its 68 % profile-likelihood interval
    params: dict[str, float] = field(default_factory=dict)
    param_ci68: dict[str, tuple[float, float]] = field(default_factory=dict)
    #: a parametric term's best parameter sat at the edge of its profile grid
    param_at_edge: bool = False
    #: what the parameters' profile intervals add to gls.cov (delta method; _profile)
    param_spread: np.ndarray | None = None

    @property
    def identifiable(self) -> bool:
        """Every term is fitted above zero and carries >= DOMINANCE_SHARE of the AVAR somewhere
        (and a parametric term's parameter lies inside the measured range)."""
        return bool(self.names) and not self.param_at_edge and all(
            c > 0 and sh >= DOMINANCE_SHARE for c, sh in zip(self.gls.c2, self.max_share))

    @property
    def fits(self) -> bool:
        """The curve is a plausible draw of this model: p >= P_FIT and chi2/dof <= MAX_CHI2_PER_DOF."""
        return self.p_value >= P_FIT and self.chi2 <= MAX_CHI2_PER_DOF * self.dof

    @property
    def label(self) -> str:
        """'N+B' style label in report order."""
        return "+".join(TERM_BY_NAME[n].symbol for n in self.names) or "none"


@dataclass(frozen=True)
class Selection:
    """Every subset tried, the winner and how it was chosen."""

    subsets: tuple[SubsetFit, ...]
    chosen: SubsetFit
    runner_up: SubsetFit | None
    #: the winner passed the goodness-of-fit gate without a model-error floor
    fits: bool
    #: relative AVAR model-error floor (0 unless no subset fits)
    floor: float
    #: the plain statement when no subset fits, else None
    statement: str | None
    omitted: dict[str, str]
    #: chi2/dof of the chosen terms without a model-error floor (what the data say): the
    #: log-AVAR statistic that gates the selection (SubsetFit.chi2), not the GLS one
    chi2_per_dof: float

    def by_names(self, names: tuple[str, ...]) -> SubsetFit | None:
        """The fitted subset with exactly these names, if it was tried."""
        key = tuple(n for n in ALL_TERM_NAMES if n in names)
        return next((s for s in self.subsets if s.names == key), None)


def log_likelihood_stats(res: AllanResult, names: tuple[str, ...], fit: GlsFit, floor: float = 0.0,
                         params: Mapping[str, float] | None = None) -> tuple[float, float]:
    """(q, logdet): the quadratic form and ln det of the log-AVAR residuals of a fitted subset.

    ln of a chi-square AVAR estimate with edf nu has mean ln(model) + psi(nu/2) - ln(nu/2)
    and variance psi'(nu/2) (the log-gamma law; Johnson, Kotz & Balakrishnan, Continuous
    Univariate Distributions vol. 1, ch. 17), and is close to Gaussian even at nu ~ 1,
    where AVAR itself is far from it; a model-error floor adds floor^2 to that variance.
    The correlation between taus is that of the AVAR estimates (delta method). q ~
    chi2(n - k) for a true model, and q + logdet is -2 ln L up to a constant.
    """
    model = avar_basis(res.tau_s, names, params) @ fit.c2
    if np.any(model <= 0):
        return math.inf, 0.0
    edf = fit.edf if fit.edf is not None else _model_stats(fit.c2, names, res, params)[0]
    half = edf / 2.0
    r = np.log(res.avar) - np.log(model) - (digamma(half) - np.log(half))
    sd_log = np.sqrt(polygamma(1, half) + floor**2)
    d = np.sqrt(np.sum(fit.whitener**2, axis=1))
    chol = fit.whitener / d[:, None] * sd_log[:, None]   # the AVAR estimates' correlation
    z = _lower_solve(chol, r)
    return float(z @ z), 2.0 * float(np.sum(np.log(np.abs(np.diag(chol)))))


def _n_params(names: tuple[str, ...]) -> int:
    return sum(2 if TERM_BY_NAME[n].param else 1 for n in names)


def _subset_fit(res: AllanResult, names: tuple[str, ...], floor: float,
                params: Mapping[str, float] | None = None) -> SubsetFit:
    fit = gls_fit(res, names, floor, params=params)
    parts = avar_basis(res.tau_s, names, params) * fit.c2[None, :]
    total = parts.sum(axis=1)
    share = parts / np.where(total > 0, total, 1.0)[:, None]
    i_max = np.argmax(share, axis=0)
    q, logdet = log_likelihood_stats(res, names, fit, floor, params)
    k = _n_params(names)
    dof = max(1, res.tau_s.size - k)
    score = q + logdet + k * math.log(res.tau_s.size) + sum(PRIOR_PENALTY.get(n, 0.0) for n in names)
    return SubsetFit(names, fit, q, dof, float(chi2_sf(q, dof)), q + logdet, float(score),
                     tuple(float(share[i, t]) for t, i in enumerate(i_max)),
                     tuple(float(res.tau_s[i]) for i in i_max),
                     {n: float(params[n]) for n in names if TERM_BY_NAME[n].param} if params else {})


#: profile grid density of a parametric term's parameter, points per octave
_PROFILE_PER_OCTAVE = 2
#: the IEEE subsets (best first) a parametric term is added to
_PARAMETRIC_BASES = 3
#: grid points of a profile fitted fully after the screen
_PROFILE_FULL = 3
#: screens of a profile's grid at most: the base model's covariance, then the best fit's
_PROFILE_SCREENS = 4
#: a profile is refined until -2 ln L rises by at most this over one step (about 2 sd)
_PROFILE_RISE = 4.0
#: ... or its step in ln p is this small
_PROFILE_MIN_STEP = 1e-4


def _param_grid(name: str, res: AllanResult) -> np.ndarray:
    """Candidate T_c (s) or f0 (Hz) whose AVAR feature (the Markov hump at 1.89 T_c, the
    sinusoid's first peak at 0.371/f0) lies between the second and the next-to-last tau."""
    # inside the measured range, not at its ends: the first and last taus cannot show a
    # hump or a peak apart from the power-law terms (a filter's roll-off, a random walk's end)
    lo, hi = float(res.tau_s[min(1, res.tau_s.size - 1)]), float(res.tau_s[max(0, res.tau_s.size - 2)])
    if name == "sinusoid":
        lo, hi = 0.371 / hi, 0.371 / lo
    else:
        lo, hi = lo / 1.89, hi / 1.89
    n = max(2, int(math.ceil(math.log2(hi / lo) * _PROFILE_PER_OCTAVE)) + 1)
    return np.geomspace(lo, hi, n)


def _screen(res: AllanResult, names: tuple[str, ...], params: Mapping[str, float], whitener: np.ndarray
            ) -> float:
    """GLS residual norm of names at a fixed whitener (one non-negative solve)."""
    g = _lower_solve(whitener, avar_basis(res.tau_s, names, params))
    b = _lower_solve(whitener, res.avar)
    col = np.linalg.norm(g, axis=0)
    col[col == 0] = 1.0
    return float(nnls(g / col, b)[1])


def _profile(res: AllanResult, names: tuple[str, ...], name: str, fixed: dict[str, float],
             floor: float, grid: np.ndarray, whitener: np.ndarray, carry: SubsetFit | None = None
             ) -> SubsetFit:
    """Best fit over the grid of ``name``'s parameter (the others fixed): the grid screened,
    the best few fitted fully, screened again at the best fit's covariance and walked to a
    grid point no neighbour beats, then refined by halving the grid step around it; carries
    the 68 % profile interval (-2 ln L within 1).
    carry: an earlier profile of the same names over another parameter, whose interval and
    covariance spread are kept (its interval is conditional on the value this one had)."""
    tried: dict[float, SubsetFit] = {}

    def at(p: float) -> SubsetFit:
        if p not in tried:
            tried[p] = _subset_fit(res, names, floor, {**fixed, name: p})
        return tried[p]

    # screen the grid by one GLS solve each at the base model's covariance (whitener), then
    # fit fully the best few: the full iterated fit costs ~10 solves
    def screened(w: np.ndarray, keep: list[float]) -> float:
        proxy = np.array([_screen(res, names, {**fixed, name: float(p)}, w) for p in grid])
        return min([float(grid[i]) for i in np.argsort(proxy)[:_PROFILE_FULL]] + keep, key=lambda p: at(p).neg2_log_l)

    first = screened(whitener, [])
    # The base model's covariance (without this term) can rank the grid wrongly: an N-only
    # fit of a Markov hump ranks the longest T_c first, and the search below moves a step at
    # a time, so N + M1 was left at T_c = 33-134 s, -2 ln L up to 65 above its minimum, and
    # lost to N + K + M1 in 15 of the 29 of 300 N + M recordings that kept the absent K
    # (seeds 70000.., bench_fit_accuracy.py; on fresh seeds 21 of 300, 11 with what follows).
    # So the grid is screened again at the best full fit's own covariance until its best
    # stays, then walked, fully fitted, to a grid point whose neighbours are no better; both
    # that point and the first screen's best are refined (a sinusoid's minimum is narrower
    # than the grid's step, so the deeper grid point need not hold the deeper minimum) and
    # the lower minimum is kept.
    walked = first
    for _ in range(_PROFILE_SCREENS - 1):
        new = screened(at(walked).gls.whitener, [walked])
        if new == walked:
            break
        walked = new
    i = int(np.argmin(np.abs(grid - walked)))
    while True:
        j = min((k for k in (i - 1, i, i + 1) if 0 <= k < grid.size), key=lambda k: at(float(grid[k])).neg2_log_l)
        if j == i:
            break
        i = j
    walked = float(grid[i])

    def refine(best: float) -> tuple[float, float]:
        step = math.log(grid[1] / grid[0]) if grid.size > 1 else 0.0
        for _ in range(2):
            step /= 2.0
            best = min((best * math.exp(-step), best, best * math.exp(step)), key=lambda p: at(float(p)).neg2_log_l)
        # go on halving while the profile rises by more than _PROFILE_RISE over one step, so
        # the curvature below is the minimum's own: a sinusoid's f0 is known to ~0.1 %, 40x
        # finer than the grid's step after two halvings, and a parabola through points that
        # far out made its 68 % intervals cover 37 % of 100 recordings (tuning seeds 60000..,
        # by hand). (Shrinking the step at once to where a parabola through the rise reaches
        # _PROFILE_RISE lost the minimum: each step's three-point search moves the best by
        # one step only.)
        while step > _PROFILE_MIN_STEP:
            rise = min(at(best * math.exp(-step)).neg2_log_l, at(best * math.exp(step)).neg2_log_l) \
                - at(best).neg2_log_l
            if rise <= _PROFILE_RISE:
                break
            step /= 2.0
            best = min((best * math.exp(-step), best, best * math.exp(step)), key=lambda p: at(float(p)).neg2_log_l)
        fit = at(float(best))
        lo_fit, hi_fit = at(best * math.exp(-step)), at(best * math.exp(step))
        curv = (lo_fit.neg2_log_l + hi_fit.neg2_log_l - 2.0 * fit.neg2_log_l) / step**2 if step > 0 else 0.0
        if curv > 0:   # the parabola's vertex through the last three points
            shift = -(hi_fit.neg2_log_l - lo_fit.neg2_log_l) / (2.0 * step * curv)
            if abs(shift) < step:
                vertex = best * math.exp(shift)
                if at(vertex).neg2_log_l < fit.neg2_log_l:
                    best = vertex
        return float(best), step

    (best, step), start = min(((refine(p), p) for p in dict.fromkeys((first, walked))),
                              key=lambda e: at(e[0][0]).neg2_log_l)
    fit = at(best)
    edge = start in (float(grid[0]), float(grid[-1]))
    # 68 % interval where -2 ln L rises by 1: from the curvature in ln p at the last step,
    # or, where that is not convex, from every parameter value tried
    lo_fit, hi_fit = at(best * math.exp(-step)), at(best * math.exp(step))
    curv = (lo_fit.neg2_log_l + hi_fit.neg2_log_l - 2.0 * fit.neg2_log_l) / step**2 if step > 0 else 0.0
    if curv > 0:
        half = min(math.sqrt(2.0 / curv), 50.0)   # a flat profile: the interval spans decades
        ci = (float(best * math.exp(-half)), float(best * math.exp(half)))
        # the linear coefficients move with the parameter: add that to their covariance
        # (delta method, d c2 / d ln p from the neighbours, var(ln p) = half^2)
        d = (hi_fit.gls.c2 - lo_fit.gls.c2) / (2.0 * step)
        spread = np.outer(d, d) * half**2
    else:
        ps = np.array(sorted(tried))
        nll = np.array([tried[p].neg2_log_l for p in ps])
        inside = ps[nll <= fit.neg2_log_l + 1.0]
        ci = (float(inside.min()), float(inside.max()))
        spread = np.zeros_like(fit.gls.cov)
    kept = {}
    if carry is not None and carry.names == fit.names:
        kept = {n: v for n, v in carry.param_ci68.items() if n != name}
        edge = edge or carry.param_at_edge
        if carry.param_spread is not None:
            spread = spread + carry.param_spread
    gls = dataclasses.replace(fit.gls, cov=fit.gls.cov + spread)
    return SubsetFit(**{**fit.__dict__, "gls": gls, "param_spread": spread,
                        "param_ci68": {**fit.param_ci68, **kept, name: ci},
                        "param_at_edge": fit.param_at_edge or edge})


def _parametric_fits(res: AllanResult, bases: list[SubsetFit], floor: float,
                     replace: list[SubsetFit]) -> list[SubsetFit]:
    """Each base subset plus one Markov term, two Markov terms, or one sinusoid, each
    parameter profiled (the second Markov term with the first held, then the first again);
    and each ``replace`` subset plus one Markov term (a Markov term can take the place of a
    term of the best subset: its rising side looks like K, its hump like B, its tail like N)."""
    out = []
    grid_t, grid_f = _param_grid("markov_1", res), _param_grid("sinusoid", res)
    for base in replace:
        out.append(_profile(res, base.names + ("markov_1",), "markov_1", {}, floor, grid_t, base.gls.whitener))
    for base in bases:
        w = base.gls.whitener
        one = _profile(res, base.names + ("markov_1",), "markov_1", {}, floor, grid_t, w)
        out.append(one)
        t1 = one.params["markov_1"]
        w = one.gls.whitener
        two = _profile(res, base.names + ("markov_1", "markov_2"), "markov_2", {"markov_1": t1},
                       floor, grid_t[np.abs(np.log2(grid_t / t1)) >= 1.0], w)
        two = _profile(res, two.names, "markov_1", {"markov_2": two.params["markov_2"]}, floor,
                       grid_t[np.abs(np.log2(grid_t / two.params["markov_2"])) >= 1.0], two.gls.whitener,
                       carry=two)
        out.append(two)
        out.append(_profile(res, base.names + ("sinusoid",), "sinusoid", {}, floor, grid_f, base.gls.whitener))
    return out


def _subsets(candidates: tuple[str, ...]) -> list[tuple[str, ...]]:
    """Every non-empty subset of candidates, in IEEE order."""
    names = [n for n in TERM_NAMES if n in candidates]
    return [tuple(n for j, n in enumerate(names) if mask >> j & 1) for mask in range(1, 1 << len(names))]


def _omit_reason(name: str, chosen: SubsetFit, sel: list[SubsetFit]) -> str:
    """Why ``name`` is not in ``chosen``, from the fit of chosen + name (true by construction)."""
    label = name.replace("_", " ")
    plus = tuple(n for n in ALL_TERM_NAMES if n in chosen.names or n == name)
    with_it = next((s for s in sel if s.names == plus), None)
    if with_it is None:
        return f"{label}: not tried beside {chosen.label} (see the selection table)"
    i = with_it.names.index(name)
    param = TERM_BY_NAME[name].param
    where = f" (best {param} {with_it.params[name]:.4g})" if name in with_it.params else ""
    if with_it.gls.c2[i] <= 0:
        return (f"{label}: adding it to {chosen.label} does not lower chi2 "
                f"(its fitted squared coefficient is zero{where})")
    share, tau = with_it.max_share[i], with_it.max_share_tau_s[i]
    if share < DOMINANCE_SHARE:
        return (f"{label}: fitted beside {chosen.label} it would carry at most {share:.1%} of the "
                f"Allan variance (at {tau:.4g} s){where}, under the {DOMINANCE_SHARE:.0%} a term needs to "
                "be told apart from the others")
    if with_it.param_at_edge:
        if name in with_it.params:
            return (f"{label}: its best {param}, {with_it.params[name]:.4g}, lies at the edge of what the "
                    "measured taus can show, so it is not told apart from the power-law terms")
        # the subset's other parametric term sits at the edge once this one is added
        edge = ", ".join(f"{n.replace('_', ' ')} {TERM_BY_NAME[n].param} {v:.4g}" for n, v in with_it.params.items())
        return (f"{label}: fitted beside {chosen.label}, the best {edge} lies at the edge of what the "
                "measured taus can show, so that model is not told apart from the power-law terms")
    if not with_it.identifiable:
        weak = [with_it.names[j].replace("_", " ") for j, (c, sh) in
                enumerate(zip(with_it.gls.c2, with_it.max_share)) if c <= 0 or sh < DOMINANCE_SHARE]
        return (f"{label}: with it, {', '.join(weak)} would no longer be identifiable "
                f"(under {DOMINANCE_SHARE:.0%} of the Allan variance at every tau)")
    k = _n_params(with_it.names) - _n_params(chosen.names)
    d_chi2 = chosen.chi2 - with_it.chi2
    d2ll = chosen.neg2_log_l - with_it.neg2_log_l
    p = float(chi2_sf(max(d2ll, 0.0), k))
    return (f"{label}: adding it to {chosen.label}{where} lowers chi2 by {d_chi2:.2f} and -2 ln L by "
            f"{d2ll:.2f} for {k} dof (p = {p:.2g}); BIC {with_it.score:.1f} against {chosen.score:.1f}")


def _select(res: AllanResult, candidates: tuple[str, ...], floor: float, parametric: bool
            ) -> tuple[list[SubsetFit], list[SubsetFit]]:
    """All subsets fitted and sorted by score; and those eligible to be chosen (identifiable and
    fitting, or, when none fits, identifiable)."""
    fits = sorted((_subset_fit(res, names, floor) for names in _subsets(candidates)), key=lambda s: s.score)
    ieee_fits = any(s.identifiable and s.fits for s in fits)
    if parametric and not ieee_fits:
        bases = [s for s in fits if s.identifiable][:_PARAMETRIC_BASES]
        by_names = {s.names: s for s in fits}
        replace = [by_names[tuple(n for n in bases[0].names if n != drop)] for drop in bases[0].names
                   if len(bases[0].names) > 1] if bases else []
        replace = [s for s in replace if s not in bases]
        fits = sorted(fits + _parametric_fits(res, bases, floor, replace), key=lambda s: s.score)
    ok = [s for s in fits if s.identifiable]
    good = [s for s in ok if s.fits]
    return fits, (good or ok)


@single_blas_thread
def select_model(res: AllanResult, candidates: tuple[str, ...] = TERM_NAMES, parametric: bool = True
                 ) -> Selection:
    """Best subset of the candidate terms for this Allan curve.

    Every non-empty subset of the IEEE candidates is fitted by gls_fit and scored by BIC
    (Schwarz 1978: -2 ln L + k ln n, n the number of octave taus, k the fitted
    parameters) on the likelihood of the log-AVAR estimates (log_likelihood_stats), plus
    PRIOR_PENALTY. The log domain because at the long taus, where K, B and R are told
    apart, the estimates have edf ~ 1-10 and a Gaussian in AVAR rewards a model that
    overshoots them (its penalty grows only as 2 ln model). With parametric, and only when
    no subset of the five IEEE terms fits, the _PARAMETRIC_BASES best identifiable subsets
    are also tried with one Markov term, two, or one sinusoid (their parameters profiled,
    two parameters each in k); trying every combination would cost 6x more fits for terms
    that only ever join the best few. Tried always, a Markov term with a long T_c replaced
    K in 17-20 % of 3-h N+K and N+B+K recordings (bench_fit_accuracy.py, 100 seeds), so the
    annex-C terms come in only where the power-law terms cannot describe the curve.
    Eligible are the identifiable subsets (every term above zero and >= DOMINANCE_SHARE
    of the AVAR at some tau, with its own fitted value) whose chi2 is plausible
    (p >= P_FIT and chi2/dof <= MAX_CHI2_PER_DOF); the lowest score wins. When no
    identifiable subset fits, the curve has structure the terms do not describe: a
    relative model-error floor (model_error_floor) is added, the selection runs again
    with it, and Selection.statement says so in words.
    """
    names = tuple(n for n in TERM_NAMES if n in candidates)
    fits, eligible = _select(res, names, 0.0, parametric)
    unfloored = {(s.names, tuple(sorted(s.params.items()))): s for s in fits}
    floor, statement, ok = 0.0, None, True
    if not eligible or not eligible[0].fits:
        best = eligible[0] if eligible else fits[0]
        floor = model_error_floor(res, names)
        ok = False
        fits, eligible = _select(res, names, floor, parametric)
        statement = (f"no subset of the terms fits this curve: the best, {best.label}, has "
                     f"chi2/dof = {best.chi2 / best.dof:.3g} (p = {best.p_value:.2g}); a model-error "
                     f"floor (an extra independent {floor:.1%} error on every Allan variance) was "
                     "added, so the terms below are the closest description these terms give, not a "
                     "model of the data")
    if not eligible:
        raise FitError("no noise term is supported by this Allan curve — is the signal constant "
                       "or the record too short?")
    chosen = eligible[0]
    runner = eligible[1] if len(eligible) > 1 else None
    pool = names + (tuple(t.name for t in PARAMETRIC_TERMS) if parametric else ())
    tried = any(s.params for s in fits)
    omitted = {n: (_omit_reason(n, chosen, fits) if n in names or tried else _annex_c_reason(n, floor, unfloored))
               for n in pool if n not in chosen.names}
    same = unfloored.get((chosen.names, tuple(sorted(chosen.params.items()))))
    if same is None:
        same = _subset_fit(res, chosen.names, 0.0, chosen.params)
    # the statistic that gated the choice, so a reported chi2/dof above MAX_CHI2_PER_DOF
    # always comes with the statement (the GLS chi2 in AVAR is heavy-tailed at edf ~ 1)
    raw = same.chi2 / same.dof
    return Selection(tuple(fits), chosen, runner, ok, floor, statement, omitted, raw)


def _annex_c_reason(name: str, floor: float, unfloored: Mapping[tuple, SubsetFit]) -> str:
    """Why an annex-C term that the chosen selection did not try is left out: a subset of the
    IEEE terms fits; or, with the model-error floor, the term was tried without it and no
    subset with it fitted either (the floor's own selection tries the IEEE terms first)."""
    label = name.replace("_", " ")
    if not floor:
        return f"{label}: not needed, a subset of the five IEEE terms fits (the annex-C terms are tried only when none does)"
    with_it = sorted((s for s in unfloored.values() if name in s.names), key=lambda s: s.score)
    if not with_it:
        return (f"{label}: not tried: no subset of the five IEEE terms was identifiable to add it to, and with the "
                "model-error floor a subset of them fits (the annex-C terms are tried only when none does)")
    best = with_it[0]
    return (f"{label}: tried without the model-error floor, where no subset with it fits either (the best, "
            f"{best.label}, has chi2/dof = {best.chi2 / best.dof:.3g}, p = {best.p_value:.2g}); with the floor a "
            "subset of the five IEEE terms fits, and the annex-C terms are tried only when none does")


def model_error_floor(res: AllanResult, names: tuple[str, ...]) -> float:
    """Relative AVAR error floor that brings chi2/dof of the full model to 1.

    Used only when no subset fits (select_model): real sensors have structure the terms do
    not describe (internal filters, temperature); without a floor the short taus, with
    edf ~ 1e6, would force every other term to bend the fit there.
    """
    if gls_fit(res, names).chi2_per_dof <= 1.0:
        return 0.0
    lo, hi = -6.0, 0.5
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        if gls_fit(res, names, 10.0**mid).chi2_per_dof > 1.0:
            lo = mid
        else:
            hi = mid
    return 10.0**hi


def _local_slopes(res: AllanResult) -> np.ndarray:
    lt = np.log10(res.tau_s)
    la = np.log10(np.maximum(res.adev, np.finfo(float).tiny))
    return np.gradient(la, lt) if lt.size > 1 else np.zeros(1)


def readoff(res: AllanResult, tolerance: float = 0.15) -> tuple[dict[str, float | None],
                                                               dict[str, tuple[float, float]]]:
    """Slope read-off: a term is read where the local ADEV slope is nearest its own, on its
    part of the curve (IEEE Std 952 fig. C.8). Q and N on the curve's first descent (from the
    shortest tau to where it first stops falling), in the first stretch of it whose slopes lie
    within ``tolerance`` of the term's; K and R after that descent. Read anywhere, the -1/2 of
    the sparse longest taus falling again gave N 37x the fit's on the real ADIS16405's z
    accelerometer, and N's 90th-percentile error in 100 half-hour CRM100-like recordings
    was 588 %, now 1.6 % (bench_readoff.py).

    Returns None for a term whose slope the curve never comes within ``tolerance`` of there.
    """
    slopes = _local_slopes(res)
    values: dict[str, float | None] = {}
    points: dict[str, tuple[float, float]] = {}
    rising = np.flatnonzero(slopes >= 0)
    end = max(1, int(rising[0])) if rising.size else slopes.size       # the first descent: [0, end)
    for term in (TERM_BY_NAME[n] for n in TERM_NAMES):
        if term.name == "bias_instability":
            # as the classic tools do: the global minimum, even at the end of the curve
            i = int(np.argmin(res.adev))
            values[term.name] = float(res.adev[i] / FLICKER_ADEV_FACTOR)
            points[term.name] = (float(res.tau_s[i]), float(res.adev[i]))
            continue
        if term.slope < 0:
            near = np.flatnonzero(np.abs(slopes[:end] - term.slope) <= tolerance)
            # the first stretch at this slope (consecutive taus), not a later one the noise made
            breaks = np.flatnonzero(np.diff(near) > 1)
            run = near[:breaks[0] + 1] if breaks.size else near
            lo, hi = (int(run[0]), int(run[-1]) + 1) if run.size else (0, end)
        else:
            lo, hi = min(end, slopes.size - 1), slopes.size
        i = lo + int(np.argmin(np.abs(slopes[lo:hi] - term.slope)))
        if abs(slopes[i] - term.slope) > tolerance:
            values[term.name] = None
            continue
        tau_i, adev_i = float(res.tau_s[i]), float(res.adev[i])
        # line of the term's slope through the point, read at the IEEE 952 tau
        value = adev_i / math.sqrt(float(term.basis(np.array([tau_i]))[0]))
        values[term.name] = value
        read_tau = {"quantization": math.sqrt(3.0), "angle_random_walk": 1.0,
                    "rate_random_walk": 3.0, "rate_ramp": math.sqrt(2.0)}[term.name]
        points[term.name] = (read_tau, adev_i * (read_tau / tau_i) ** term.slope)
    return values, points


def power_of_two_scale(values: np.ndarray) -> float:
    """2^e nearest the median of the positive values (1.0 if none): dividing by it is exact
    in binary floating point, so a scaled computation gives the same digits, without the
    overflow of squares beyond 1e154 or the underflow below 1e-154."""
    pos = values[np.isfinite(values) & (values > 0)]
    return 1.0 if pos.size == 0 else math.ldexp(1.0, int(round(math.log2(float(np.median(pos))))))


def _scaled_allan(res: AllanResult, k: float) -> AllanResult:
    return dataclasses.replace(res, adev=res.adev * k, adev_lo=res.adev_lo * k, adev_hi=res.adev_hi * k)


@single_blas_thread
def fit_noise_model(res: AllanResult, candidates: tuple[str, ...] = TERM_NAMES,
                    parametric: bool = True) -> FitResult:
    """Select and fit the terms the Allan curve supports, with 68 % intervals.

    Any finite scale works: the curve is divided by a power of two near its median ADEV
    (power_of_two_scale), fitted, and every amplitude of the result multiplied back;
    chi2, p-values, BIC (a likelihood of log AVAR) and the texts do not depend on it.

    Args:
        res: an Allan result (the octave grid is recommended; see the module docstring).
        candidates: the IEEE terms that may be kept.
        parametric: also try Markov and sinusoid terms (select_model).
    """
    if res.tau_s.size < 3:
        raise FitError(f"only {res.tau_s.size} tau points — a fit needs at least 3; record longer")
    if not np.any(res.adev > 0):
        raise FitError("the Allan deviation is zero at every tau — the signal is constant; "
                       "check the sensor output")
    k = power_of_two_scale(res.adev)
    fit = _fit_unit_scale(_scaled_allan(res, 1.0 / k), candidates, parametric)
    if k == 1.0:
        return fit
    est = {n: dataclasses.replace(e, value=e.value * k, ci68=(e.ci68[0] * k, e.ci68[1] * k))
           for n, e in fit.estimates.items()}
    model = dataclasses.replace(fit.model, coefficients={n: v * k for n, v in fit.model.coefficients.items()})
    return dataclasses.replace(
        fit, model=model, estimates=est, allan=_scaled_allan(fit.allan, k),
        readoff={n: (None if v is None else v * k) for n, v in fit.readoff.items()},
        readoff_points={n: (t, a * k) for n, (t, a) in fit.readoff_points.items()}, internal_scale=k)


def heavy_tail_covariance(names: tuple[str, ...], c2: np.ndarray, cov: np.ndarray, res: AllanResult) -> np.ndarray:
    """The coefficients' covariance with the white noise's excess kurtosis counted.

    The fourth cumulant of white noise adds kappa (N^2 / tau_i)(N^2 / tau_j) / N_s to the AVAR
    covariance (N_s samples; allan.heavy_tail_edf), a rank-one term along N's own basis. A
    linear unbiased estimate's covariance under an added term X A X^T gains exactly A
    (Rao 1967, least squares with an estimated dispersion matrix), so only Var(N^2) grows, by
    kappa N^4 / N_s: a sample variance's (kappa + 2) sigma^4 / n against the Gaussian
    2 sigma^4 / n (Cramer 1946, ch. 27). Gaussian data (kappa ~ 0) leave it as it was; the
    estimates, chi2 and the selection do not change."""
    kappa = max(res.white_excess_kurtosis, 0.0)
    if not kappa > 0 or "angle_random_walk" not in names:
        return cov
    i = names.index("angle_random_walk")
    out = np.array(cov, dtype=float, copy=True)
    out[i, i] += kappa * float(c2[i]) ** 2 / res.n_samples
    return out


def _fit_unit_scale(res: AllanResult, candidates: tuple[str, ...], parametric: bool) -> FitResult:
    """fit_noise_model on a curve of order one."""
    full = res
    sel = select_model(res, candidates, parametric)
    range_reason = None
    if not sel.fits:
        k, why = _filter_shaped_taus(res)
        if k:
            trimmed = select_model(res.subset(slice(k, None)), candidates, parametric)
            if trimmed.fits:
                res, sel, range_reason = res.subset(slice(k, None)), trimmed, why
    names, c2 = sel.chosen.names, sel.chosen.gls.c2
    cov = heavy_tail_covariance(names, c2, sel.chosen.gls.cov, res)
    i_n = names.index("angle_random_walk") if "angle_random_walk" in names else None
    widening = (math.sqrt(cov[i_n, i_n] / sel.chosen.gls.cov[i_n, i_n])
                if i_n is not None and sel.chosen.gls.cov[i_n, i_n] > 0 else 1.0)
    estimates = {}
    for i, (n, v2) in enumerate(zip(names, c2)):
        estimates[n] = TermEstimate(math.sqrt(v2), term_interval(float(v2), float(cov[i, i])),
                                    sel.chosen.params.get(n), sel.chosen.param_ci68.get(n))
    i_min = int(np.argmin(res.adev))
    model = NoiseModel({n: e.value for n, e in estimates.items()},
                       bias_instability_tau_s=float(res.tau_s[i_min]),
                       tau_range_s=(float(res.tau_s[0]), float(res.tau_s[-1])),
                       parameters=dict(sel.chosen.params))
    ro, points = readoff(full)
    outside = taus_outside_band(model, res)
    return FitResult(model, estimates, sel.omitted, ro, points, res, sel.chi2_per_dof,
                     sel.floor, sel, tuple(float(t) for t in res.tau_s[outside]), range_reason,
                     heavy_tail_widening=widening)


#: a fit range may leave out at most this share of the octave taus (at the short end)
MAX_TAUS_LEFT_OUT = 0.2


def _filter_shaped_taus(res: AllanResult) -> tuple[int, str | None]:
    """How many of the shortest taus the sensor's own low-pass filter shapes, and why.

    White rate noise falls as tau^-1/2 and quantization as tau^-1; a curve that falls
    slower than -0.45 from its first tau, before any other term can rise, is the signature
    of an internal filter (it removes power above its bandwidth). At most
    MAX_TAUS_LEFT_OUT of the taus; 0 when the first slope is not shallow.
    """
    slopes = np.diff(np.log(res.adev)) / np.diff(np.log(res.tau_s))
    k_max = int(MAX_TAUS_LEFT_OUT * res.tau_s.size)
    k = 0
    while k < min(k_max, slopes.size) and slopes[k] > -0.45:
        k += 1
    if k == 0:
        return 0, None
    return k, (f"taus below {res.tau_s[k]:.3g} s are left out: from {res.tau_s[0]:.3g} s the Allan "
               f"deviation falls with slope {slopes[0]:.2f}, slower than white noise's -0.5, the "
               "signature of the sensor's internal low-pass filter")


def taus_outside_band(model: NoiseModel, res: AllanResult, ci: float = 0.95) -> np.ndarray:
    """Mask of the taus where the model leaves the data's simultaneous ci band.

    The band is the chi-square interval of each AVAR estimate (NIST SP 1065 eq. 43) with
    the EDF of the model's mixture (_model_stats), at level 1 - (1 - ci) / n_taus per tau
    (Bonferroni), so a true model is flagged anywhere with probability <= 1 - ci.
    """
    level = 1.0 - (1.0 - ci) / max(1, res.tau_s.size)
    names = model.names
    c2 = np.array([model.coefficients[n] ** 2 for n in names])
    edf, _ = _model_stats(c2, names, res, model.parameters)
    lo, hi = chi2_interval(res.avar, edf, level)
    m = model.avar(res.tau_s)
    return (m < lo) | (m > hi)


def tau_ranges_text(taus_s: tuple[float, ...], grid_s: np.ndarray) -> str:
    """'0.01-0.04 s, 80-320 s': runs of neighbouring grid taus, in words."""
    idx = [int(np.argmin(np.abs(grid_s - t))) for t in taus_s]
    runs: list[list[int]] = []
    for i in idx:
        if runs and i == runs[-1][-1] + 1:
            runs[-1].append(i)
        else:
            runs.append([i])
    return ", ".join(f"{grid_s[r[0]]:.3g} s" if len(r) == 1 else f"{grid_s[r[0]]:.3g}-{grid_s[r[-1]]:.3g} s"
                     for r in runs)


def expected_band(model: NoiseModel, res: AllanResult, ci: float = 0.95,
                  simultaneous: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Where the ADEV of a recording drawn from ``model`` falls: (lo, hi) in rad/s.

    Chi-square interval around the model AVAR with the EDF of the model's mixture
    (_model_stats) at each tau of ``res`` (NIST SP 1065 eq. 43 read the other way). With simultaneous, the
    level per tau is 1 - (1 - ci) / n_taus (Bonferroni), so a whole curve from the model
    lies inside with probability >= ci although neighbouring taus are correlated.
    """
    if simultaneous:
        ci = 1.0 - (1.0 - ci) / max(1, res.tau_s.size)
    names = model.names
    c2 = np.array([model.coefficients[n] ** 2 for n in names])
    edf, _ = _model_stats(c2, names, res, model.parameters)
    avar = model.avar(res.tau_s)
    lo = avar * chi2_ppf(0.5 - ci / 2.0, edf) / edf
    hi = avar * chi2_ppf(0.5 + ci / 2.0, edf) / edf
    return np.sqrt(lo), np.sqrt(hi)


def closed_loop_fraction(model: NoiseModel, res: AllanResult, ci: float = 0.95) -> float:
    """Share of taus of ``res`` (e.g. a simulation's Allan curve) inside the simultaneous
    expected_band at level ci."""
    lo, hi = expected_band(model, res, ci)
    return float(np.mean((res.adev >= lo) & (res.adev <= hi)))
