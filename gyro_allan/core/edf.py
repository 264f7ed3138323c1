"""Equivalent degrees of freedom and power-law noise identification for the Allan variance.

The EDF follows C. A. Greenhall and W. J. Riley, "Uncertainty of stability variances
based on finite differences", 35th PTTI (2003), eqs. (7)-(13) and Tables 2-3, for the
unmodified Allan variance (d = 2), overlapping (stride S = m) or not (S = 1); for a
mixture of power laws the same sums with their cross terms (edf_mixture_table). The
correlation between taus' estimates is the many-averages spectral one (avar_correlation)
times the finite record's factor (finite_record_factor), both from Isserlis' theorem.
Noise identification uses the lag-1 autocorrelation method of Riley & Greenhall (2004),
as described in NIST SP 1065 sec. 5.6.

Power-law exponent alpha of the *rate* (frequency) PSD S_y(f) ~ f^alpha, mapped to IEEE
Std 952 gyro terms: +2 quantization, 0 angle random walk, -1 bias instability (flicker),
-2 rate random walk (a rate ramp has no stationary alpha: the fit takes it as deterministic,
its AVAR scattering only through its cross term with the noise, core.fit._ramp_cross).

Written by hand: allantools is only a test dependency here (its values are the
reference in test_edf.py), and for rate noises this version takes F = inf on purpose
(see edf_allan).
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
from scipy import special

_J_MAX = 100
_D = 2  # Allan variance: second difference of phase
# Greenhall & Riley (2003) Table 2, column d = 2: (a0, a1) for alpha = 2, 1, 0, -1, -2.
_TABLE2_D2 = {2: (35.0 / 18.0, 1.0), 1: (790.0, 410.0), 0: (2.0 / 3.0, 1.0 / 3.0),
              -1: (0.852, 0.375), -2: (1.079, 0.368)}
# Greenhall & Riley (2003) Table 3, d = 2, alpha = 1: (b0, b1).
_TABLE3_D2 = (15.23, 12.0)


# Chi-square and normal quantiles from scipy.special, the functions scipy.stats' chi2 and
# norm call (chi2._ppf = 2 gammaincinv(df/2, p), chi2._sf = chdtrc, norm._ppf = ndtri):
# the same numbers without importing scipy.stats, half a second of every run's start-up.
def chi2_ppf(p, df):
    """Quantile of the chi-square distribution with df degrees of freedom at probability p."""
    return 2.0 * special.gammaincinv(np.asarray(df, dtype=float) / 2.0, p)


def chi2_sf(x, df) -> float | np.ndarray:
    """Survival function P(X > x) of the chi-square distribution with df degrees of freedom."""
    return special.chdtrc(df, np.maximum(x, 0.0))


def norm_ppf(p):
    """Quantile of the standard normal distribution at probability p."""
    return special.ndtri(p)


def _sw(t: np.ndarray, alpha: int) -> np.ndarray:
    """Greenhall & Riley (2003) eq. (7): generalised autocovariance kernel sw(t)."""
    t = np.abs(np.asarray(t, dtype=float))
    if alpha == 2:
        return -t
    if alpha == 0:
        return t**3
    if alpha == -2:
        return -(t**5)
    if alpha == -4:
        return t**7
    if alpha not in (1, -1, -3):
        raise ValueError(f"{alpha=} must be an integer in -4..2")
    with np.errstate(divide="ignore", invalid="ignore"):
        logt = np.where(t > 0, np.log(np.where(t > 0, t, 1.0)), 0.0)
    if alpha == 1:
        return t**2 * logt
    if alpha == -1:
        return -(t**4) * logt
    return t**6 * logt


def _sx(t: np.ndarray, f: float, alpha: int) -> np.ndarray:
    """Greenhall & Riley (2003) eq. (8); f = inf is the limit sw(t, alpha + 2)."""
    if math.isinf(f):
        return _sw(t, alpha + 2)
    return f * f * (2.0 * _sw(t, alpha) - _sw(t - 1.0 / f, alpha) - _sw(t + 1.0 / f, alpha))


def _sz(t: np.ndarray, f: float, alpha: int) -> np.ndarray:
    """Greenhall & Riley (2003) eq. (9) for d = 2 (binomial weights 6, -4, 1)."""
    return (6.0 * _sx(t, f, alpha) - 4.0 * (_sx(t - 1.0, f, alpha) + _sx(t + 1.0, f, alpha))
            + _sx(t - 2.0, f, alpha) + _sx(t + 2.0, f, alpha))


def _basic_sum(j_count: int, m_count: float, stride: float, f: float, alpha: int) -> float:
    """Greenhall & Riley (2003) eq. (10), written A - B / M (M = m_count)."""
    a, b = _basic_sum_ab(j_count, stride, f, alpha)
    return a - b / m_count


@lru_cache(maxsize=8192)
def _basic_sum_ab(j_count: int, stride: float, f: float, alpha: int) -> tuple[float, float]:
    """A and B of eq. (10) = A - B / M: the sum's terms do not depend on M otherwise, so many
    segments of one recording (one M each) share them."""
    j = np.arange(1, j_count, dtype=float)
    s2 = _sz(j / stride, f, alpha) ** 2
    first = float(_sz(np.array(0.0), f, alpha)) ** 2
    last = float(_sz(np.array(j_count / stride), f, alpha)) ** 2
    return first + 2.0 * float(np.sum(s2)) + last, 2.0 * float(np.sum(j * s2)) + j_count * last


@lru_cache(maxsize=256)
def _sz0_squared(f: float, alpha: int) -> float:
    return float(_sz(np.array(0.0), f, alpha)) ** 2


@lru_cache(maxsize=4096)
def edf_allan(alpha: int, m: int, n_phase: int, overlapping: bool = True) -> float:
    """EDF of the (overlapping) Allan variance at averaging factor m.

    Greenhall & Riley (2003) eq. (13) and its large-M approximations (cases 2-4) for the
    unmodified variance, d = 2.

    Args:
        alpha: integer power-law exponent of the rate PSD, clipped to -2..2.
        m: averaging factor, tau = m * tau0.
        n_phase: number of phase (angle) points, i.e. rate samples + 1.
        overlapping: stride S = m (overlapping estimator) or S = 1.

    Returns:
        The equivalent degrees of freedom (>= 1 is not enforced; it is what the paper gives).
    """
    alpha = int(min(2, max(-2, alpha)))
    f = float(m)
    stride = float(m) if overlapping else 1.0
    length = m / f + m * _D
    if n_phase < length:
        raise ValueError(f"{m=} needs at least {length:.0f} phase points, got {n_phase}")
    m_count = 1.0 + math.floor(stride * (n_phase - length) / m)
    j_count = int(min(m_count, (_D + 1) * stride))
    r = m_count / stride
    if alpha <= 0:
        if j_count <= _J_MAX:
            # F = inf: the angle samples are exact samples of the integrated rate, which is
            # what interval-averaged gyro output is. Greenhall's F = m (frequency averaged
            # again over tau0) overstates the EDF at small m: 78260 instead of the exact
            # 2M/3 = 66666 for white rate noise at m = 1, N = 1e5 (see test_edf.py).
            f_eff = math.inf
            inv = _basic_sum(j_count, m_count, stride, f_eff, alpha) / (
                m_count * _sz0_squared(f_eff, alpha))
        elif r > _D + 1:
            a0, a1 = _TABLE2_D2[alpha]
            inv = (a0 - a1 / r) / r
        else:
            m_prime = _J_MAX / r
            inv = _basic_sum(_J_MAX, _J_MAX, m_prime, math.inf, alpha) / (
                _J_MAX * _sz0_squared(math.inf, alpha))
    elif alpha == 1:
        b0, b1 = _TABLE3_D2
        if j_count <= _J_MAX:
            inv = _basic_sum(j_count, m_count, stride, float(m), 1) / (
                m_count * _sz0_squared(float(m), 1))
        elif r > _D + 1:
            a0, a1 = _TABLE2_D2[1]
            inv = (a0 - a1 / r) / ((b0 + b1 * math.log(m)) ** 2 * r)
        else:
            m_prime = _J_MAX / r
            inv = _basic_sum(_J_MAX, _J_MAX, m_prime, m_prime, 1) / (
                _J_MAX * (b0 + b1 * math.log(m)) ** 2)
    else:  # alpha == 2, case 4
        if j_count <= _J_MAX:
            inv = _basic_sum(j_count, m_count, stride, float(m), 2) / (
                m_count * _sz0_squared(float(m), 2))
        else:
            a0, a1 = _TABLE2_D2[2]
            inv = (a0 - a1 / max(r, 1.0)) / m_count
    return 1.0 / inv


#: the power laws a mixture's EDF is built from (edf_mixture_table): quantization (+2),
#: white rate (0), flicker rate (-1) and random-walk rate (-2), every term's alpha or the
#: two around it
MIX_ALPHAS = (2, 0, -1, -2)
#: Greenhall & Riley (2003) eq. (9) at t = 0, 1, 2 for white phase (alpha = 2, F = m),
#: relative to t = 0: its second differences are correlated at lags 0, S and 2S only
_SZ_WHITE_PHASE = (1.0, -4.0 / 6.0, 1.0 / 6.0)


def _shat(t: np.ndarray, alpha: int) -> np.ndarray:
    """sz(t) / sz(0) of a rate noise (alpha <= 0, F = inf): the correlation of the second
    differences at lag t tau."""
    return _sz(t, math.inf, alpha) / _shat_point(0.0, alpha, normalised=False)


@lru_cache(maxsize=64)
def _shat_point(t: float, alpha: int, normalised: bool = True) -> float:
    """_shat at one lag (sz itself with normalised=False), cached: the white-phase cross terms
    ask for t = 0, 1, 2 at every tau."""
    value = float(_sz(np.array(t), math.inf, alpha))
    return value / _shat_point(0.0, alpha, normalised=False) if normalised else value


@lru_cache(maxsize=None)
def _table2_cross(a: int, b: int) -> tuple[float, float]:
    """(a0, a1) of Greenhall & Riley (2003) Table 2 for the cross term of rate noises a, b:
    a0 = 2 int_0^3 s_a s_b du, a1 = 2 int_0^3 u s_a s_b du (s = _shat), the limits their
    Table 2 tabulates for a = b (reproduced to its three digits, test_edf.py)."""
    # composite Simpson by hand, on a grid with the kernels' breakpoints u = 0, 1, 2, 3 on
    # it: scipy.integrate's import alone costs 0.5 s of a run's start-up
    u, h = np.linspace(0.0, 3.0, 30_001, retstep=True)
    w = np.full(u.size, 2.0)
    w[1::2] = 4.0
    w[0] = w[-1] = 1.0
    prod = _shat(u, a) * _shat(u, b) * w * (h / 3.0)
    return 2.0 * float(np.sum(prod)), 2.0 * float(np.sum(u * prod))


@lru_cache(maxsize=8192)
def _cross_sum_ab(j_count: int, stride: float, a: int, b: int) -> tuple[float, float]:
    """_basic_sum_ab of the cross products s_a s_b (rate noises, F = inf), relative to s(0)^2."""
    j = np.arange(1, j_count, dtype=float)
    prod = _shat(j / stride, a) * _shat(j / stride, b)
    last = _shat_point(j_count / stride, a) * _shat_point(j_count / stride, b)
    return 1.0 + 2.0 * float(np.sum(prod)) + last, 2.0 * float(np.sum(j * prod)) + j_count * last


@lru_cache(maxsize=16384)
def edf_cross_inverse(a: int, b: int, m: int, n_phase: int, overlapping: bool = True) -> float:
    """X_ab such that a mixture of power laws whose AVAR shares at m are p_a has
    1 / edf = sum_ab p_a p_b X_ab; X_aa = 1 / edf_allan(a, m, n_phase).

    The second differences of a sum of independent noises have the sum of their
    covariances, sum_a p_a s_a(j / S) relative to the variance, and Greenhall & Riley's
    (2003) eq. (10) sums the squares of that covariance over the lags j: the cross
    products s_a s_b are summed as their squares are, in the same three cases (exact sum,
    Table 2's large-M limit, the rescaled sum for few averages). White phase (alpha = 2)
    is correlated at lags 0, S and 2S only, so its cross terms are that three-term sum.
    """
    if a == b:
        return 1.0 / edf_allan(a, m, n_phase, overlapping)
    if a not in MIX_ALPHAS or b not in MIX_ALPHAS:
        raise ValueError(f"alphas {a}, {b} must be in {MIX_ALPHAS}")
    stride = float(m) if overlapping else 1.0
    length = 1.0 + m * _D
    if n_phase < length:
        raise ValueError(f"{m=} needs at least {length:.0f} phase points, got {n_phase}")
    m_count = 1.0 + math.floor(stride * (n_phase - length) / m)
    if 2 in (a, b):
        other = b if a == 2 else a
        total = _SZ_WHITE_PHASE[0]
        for t in (1, 2):
            if t * stride < m_count:
                total += 2.0 * (1.0 - t * stride / m_count) * _SZ_WHITE_PHASE[t] * _shat_point(float(t), other)
        return total / m_count
    j_count = int(min(m_count, (_D + 1) * stride))
    r = m_count / stride
    if j_count <= _J_MAX:
        big_a, big_b = _cross_sum_ab(j_count, stride, a, b)
        return (big_a - big_b / m_count) / m_count
    if r > _D + 1:
        a0, a1 = _table2_cross(a, b)
        return (a0 - a1 / r) / r
    big_a, big_b = _cross_sum_ab(_J_MAX, _J_MAX / r, a, b)
    return (big_a - big_b / _J_MAX) / _J_MAX


def segment_terms(m: int, n_phase: int, overlapping: bool = True) -> int:
    """Second differences at lag m in one uniform segment of n_phase angle points (0 if it is too short)."""
    if overlapping:
        return max(0, n_phase - 2 * m)
    return max(0, (n_phase - 1) // m - 1)


def edf_segments(alpha: int, m: int, segment_phase_points: tuple[int, ...], overlapping: bool = True) -> float:
    """EDF of the Allan variance pooled over independent uniform segments (0 if none reaches m).

    The pooled estimate sum_i S_i / sum_i c_i (S_i the segment's sum of squared second
    differences, c_i their number) is a weighted mean of the segments' estimates with
    weights c_i / sum c; independent estimates of variance 2 AVAR^2 / edf_i give
    edf = (sum c_i)^2 / sum (c_i^2 / edf_i) (Satterthwaite, Biometrics Bull. 2 (1946) eq. 3),
    which is sum edf_i when edf_i is proportional to c_i. Segments too short for m add nothing.
    """
    total = 0.0
    weighted = 0.0
    for n in segment_phase_points:
        c = segment_terms(m, n, overlapping)
        if c < 1:
            continue
        total += c
        weighted += c * c / edf_allan(alpha, m, n, overlapping)
    return total * total / weighted if weighted > 0 else 0.0


def edf_mixture_table(ms: tuple[int, ...], segment_phase_points: tuple[int, ...],
                      overlapping: bool = True) -> np.ndarray:
    """edf_cross_inverse pooled over independent segments, shape (4, 4, len(ms)) over
    MIX_ALPHAS: 1 / edf(m) = p^T X[:, :, i] p for the AVAR shares p at m. Pooling as in
    edf_segments, linear in 1 / edf: X = sum_i c_i^2 X_i / (sum_i c_i)^2; inf where no
    segment reaches m."""
    k = len(MIX_ALPHAS)
    out = np.full((k, k, len(ms)), math.inf)
    for t, m in enumerate(ms):
        counts = [(segment_terms(m, n, overlapping), n) for n in segment_phase_points]
        counts = [(c, n) for c, n in counts if c >= 1]
        total = sum(c for c, _ in counts)
        if total == 0:
            continue
        for i, a in enumerate(MIX_ALPHAS):
            for j in range(i, k):
                x = sum(c * c * edf_cross_inverse(a, MIX_ALPHAS[j], m, n, overlapping) for c, n in counts)
                out[i, j, t] = out[j, i, t] = x / (total * total)
    return out


#: fewer tau-averages than this give no identification (r1 would scatter by > 0.1)
MIN_ID_AVERAGES = 100


def lag1_noise_id(block_means: np.ndarray) -> int | None:
    """Dominant integer power-law alpha of rate data from the lag-1 autocorrelation.

    Riley & Greenhall (2004), NIST SP 1065 sec. 5.6: difference until
    delta = r1 / (1 + r1) < 0.25, then alpha = -round(2 delta) - 2 d (frequency data).
    Returns None when fewer than MIN_ID_AVERAGES block means are available (NIST SP 1065
    asks for at least 30; 100 keeps misidentification at long taus rare).
    """
    z = np.asarray(block_means, dtype=float)
    if z.size < MIN_ID_AVERAGES:
        return None
    d = 0
    while True:
        zc = z - z.mean()
        den = float(np.dot(zc, zc))
        r1 = float(np.dot(zc[1:], zc[:-1])) / den if den > 0 else 0.0
        delta = r1 / (1.0 + r1) if r1 > -1.0 else -1.0
        if delta < 0.25 or d >= 1:
            alpha = int(-round(2.0 * delta) - 2 * d)
            return int(min(2, max(-2, alpha)))
        z = np.diff(z)
        d += 1


# --- correlation between overlapping AVAR estimates at different taus --------------------
#: noise types with a discrete-time rate PSD shape (alpha -> S(f), f in cycles per sample)
_PSD_SHAPES = {2: lambda s, f: 4.0 * s * s,        # quantization: y = diff(e)
               0: lambda s, f: np.ones_like(f),     # white rate
               -1: lambda s, f: 1.0 / f,            # flicker rate
               -2: lambda s, f: 1.0 / (4.0 * s * s)}  # random-walk rate
#: octave separations computed exactly; beyond, the decay per octave is extrapolated
_RHO_OCTAVES = 6
#: m of the smaller tau beyond which the correlation no longer depends on m
_RHO_M_ASYMPTOTIC = 16


def compute_rho_table(alpha: int, n_freq: int = 1 << 19) -> np.ndarray:
    """rho[k, d - 1] for m1 = 2^k (k = 0..4) and m2 = 2^d m1 (d = 1.._RHO_OCTAVES).

    The spectral formula of avar_correlation on an n_freq-point midpoint grid of
    (0, 1/2] cycles per sample; about 1.5 s per alpha, so its values are stored in _RHO
    and test_edf.py recomputes them.
    """
    f = (np.arange(n_freq) + 0.5) * (0.5 / n_freq)
    s = np.sin(np.pi * f)
    psd = _PSD_SHAPES[alpha](s, f)
    n_k = int(math.log2(_RHO_M_ASYMPTOTIC)) + 1
    table = np.ones((n_k, _RHO_OCTAVES))
    for k in range(n_k):
        m1 = 2**k
        w1 = psd * 4.0 * np.sin(np.pi * f * m1) ** 4 / (m1 * m1 * s * s)
        e1 = float(np.sum(w1 * w1))
        for d in range(1, _RHO_OCTAVES + 1):
            m2 = m1 * 2**d
            w2 = psd * 4.0 * np.sin(np.pi * f * m2) ** 4 / (m2 * m2 * s * s)
            table[k, d - 1] = float(np.sum(w1 * w2)) / math.sqrt(e1 * float(np.sum(w2 * w2)))
    return table


#: compute_rho_table(alpha) to 4 decimals (rows m1 = 1, 2, 4, 8, 16; columns d = 1..6)
_RHO = {
    2: ((0.4000, 0.5143, 0.5143, 0.5143, 0.5143, 0.5143),) * 5,
    0: ((0.4629, 0.1806, 0.0657, 0.0234, 0.0083, 0.0029), (0.5016, 0.1823, 0.0649, 0.0230, 0.0081, 0.0029),
        (0.5216, 0.1858, 0.0658, 0.0233, 0.0082, 0.0029), (0.5280, 0.1870, 0.0662, 0.0234, 0.0083, 0.0029),
        (0.5298, 0.1874, 0.0663, 0.0234, 0.0083, 0.0029)),
    -1: ((0.5976, 0.2442, 0.0913, 0.0330, 0.0118, 0.0042), (0.6602, 0.2894, 0.1120, 0.0413, 0.0149, 0.0053),
         (0.6824, 0.3044, 0.1187, 0.0439, 0.0159, 0.0057), (0.6877, 0.3081, 0.1204, 0.0446, 0.0161, 0.0058),
         (0.6890, 0.3091, 0.1208, 0.0448, 0.0162, 0.0058)),
    -2: ((0.7171, 0.4891, 0.3418, 0.2410, 0.1703, 0.1204), (0.8583, 0.6392, 0.4582, 0.3251, 0.2301, 0.1627),
         (0.8813, 0.6676, 0.4812, 0.3419, 0.2421, 0.1712), (0.8861, 0.6740, 0.4864, 0.3458, 0.2448, 0.1732),
         (0.8873, 0.6755, 0.4876, 0.3467, 0.2455, 0.1737)),
}


#: above this many averages of the smaller tau (M/m) finite_record_factor is taken as 1.
#: Just below it the factor is 1 - 5e-4 one octave apart but 1 - 0.05 six octaves apart
#: (measured; on correlations of at most 0.17 there), so the cut is a small step for far
#: pairs; a threshold in averages of the larger tau would remove it (not changed)
_RHO_FINITE_R = 1000.0
#: sub-intervals per tau of the kernels' prefix integrals, and Gauss-Legendre nodes in each
#: (exact for the polynomial pieces of the white and random-walk kernels, whose breakpoints
#: fall on the sub-interval edges)
_RHO_SUBDIVISIONS = 8
_RHO_NODES = np.polynomial.legendre.leggauss(4)
_SECOND_DIFFERENCE = (1.0, -2.0, 1.0)


#: the nine (i, j) terms of two second differences: their weights w_i w_j and, per kernel
#: of _kernels_squared, (i, j) as the multiples of m1 and m2 in the lag u + j m_b - i m_a
_PAIR_WEIGHTS = np.outer(_SECOND_DIFFERENCE, _SECOND_DIFFERENCE).ravel()
_PAIR_I, _PAIR_J = np.divmod(np.arange(9), 3)


def _kernels_squared(alpha: int, d: int, u: np.ndarray, which: tuple[int, ...] = (0, 1, 2)) -> np.ndarray:
    """c12^2, c11^2, c22^2 at lags u (units of m1, m2 = 2^d m1), shape (len(which), u.size).

    c_ab(u) = sum_ij w_i w_j G(u + j m_b - i m_a) is the covariance of the second
    differences z_a(n) and z_b(n + u m1), with G(t) = sw(t, alpha + 2) the angle's
    generalised autocovariance (Greenhall & Riley 2003 eq. 8 at F = inf). The nine terms
    of every asked kernel in one _sw call: the per-term calls were most of a first fit's
    correlation matrices (0.095 s of its 0.13 s of per-grid set-up, by hand)."""
    big = 2**d
    ma, mb = np.array([(1, big), (1, 1), (big, big)])[list(which)].T
    shift = _PAIR_J[None, :] * mb[:, None] - _PAIR_I[None, :] * ma[:, None]            # (k, 9)
    g = _sw(np.asarray(u, dtype=float)[None, None, :] + shift[:, :, None], alpha + 2)  # (k, 9, n)
    return np.einsum("j,kjn->kn", _PAIR_WEIGHTS, g) ** 2


@lru_cache(maxsize=None)
def _pair_kernels(alpha: int, d: int) -> tuple[np.ndarray, np.ndarray, float]:
    """(edges, prefix, rho_inf) for taus m1 and m2 = 2^d m1, lags u in units of m1:
    prefix[q, k, i] = int_{edges[0]}^{edges[i]} u^q c_k^2 du for the kernels of
    _kernels_squared, and rho_inf = int c12^2 / sqrt(int c11^2 int c22^2), the
    many-averages correlation (the limit in m1 of _RHO, reproduced to 4e-4, test_edf.py)."""
    big = 2**d
    # flicker's kernels are not compactly supported; they fall as u^-2, so 4 m2 is plenty
    half = (4 if alpha == -1 else 2) * big + 2
    edges = np.linspace(-half, half, 2 * half * _RHO_SUBDIVISIONS + 1)
    x, wq = _RHO_NODES
    mid, rad = (edges[1:] + edges[:-1]) / 2.0, (edges[1] - edges[0]) / 2.0
    u = (mid[:, None] + rad * x[None, :]).ravel()
    sq = _kernels_squared(alpha, d, u) * np.tile(wq * rad, mid.size)
    pieces = np.stack([sq.reshape(3, mid.size, -1).sum(axis=2), (sq * u).reshape(3, mid.size, -1).sum(axis=2)])
    prefix = np.concatenate([np.zeros((2, 3, 1)), np.cumsum(pieces, axis=2)], axis=2)
    return edges, prefix, float(prefix[0, 0, -1] / math.sqrt(prefix[0, 1, -1] * prefix[0, 2, -1]))


def _linear_times_kernel(alpha: int, d: int, k: int, pieces) -> float:
    """sum over (a, b, c0, c1) of int_a^b (c0 + c1 u) c_k(u)^2 du: the whole sub-intervals
    from the prefix integrals, the partial ones at a and b by Gauss-Legendre (so a piece
    shorter than a sub-interval, the last tau's few terms, is integrated directly)."""
    edges, prefix, _ = _pair_kernels(alpha, d)
    h = edges[1] - edges[0]
    x, wq = _RHO_NODES

    def direct(lo: float, hi: float, c0: float, c1: float) -> float:
        if hi <= lo:
            return 0.0
        u = (lo + hi) / 2.0 + (hi - lo) / 2.0 * x
        return float(_kernels_squared(alpha, d, u, (k,))[0] @ ((c0 + c1 * u) * wq)) * (hi - lo) / 2.0

    total = 0.0
    for lo, hi, c0, c1 in pieces:
        lo, hi = max(lo, edges[0]), min(hi, edges[-1])
        i_lo, i_hi = int(math.ceil((lo - edges[0]) / h)), int(math.floor((hi - edges[0]) / h))
        if i_hi < i_lo:            # inside one sub-interval
            total += direct(lo, hi, c0, c1)
            continue
        total += (c0 * (prefix[0, k, i_hi] - prefix[0, k, i_lo]) + c1 * (prefix[1, k, i_hi] - prefix[1, k, i_lo])
                  + direct(lo, edges[i_lo], c0, c1) + direct(edges[i_hi], hi, c0, c1))
    return total


def finite_record_factor(alpha: int, m1: int, m2: int, segment_phase_points: tuple[int, ...]) -> float:
    """rho(finite record) / rho(many averages) of overlapping AVAR estimates at m1 < m2.

    Isserlis' theorem gives Cov(sum_n z1(n)^2, sum_n z2(n)^2) = 2 sum_k count(k) c12(k)^2,
    count(k) the pairs (n, n + k) inside the record; avar_correlation takes count as
    constant (many averages). For the last taus, where a record holds a few m2, the
    counts are trapezoids that cut into the kernels: at 4.7 averages of the smaller tau
    the correlation of random-walk-rate estimates an octave apart is 0.795, where 2000
    recordings give 0.78-0.80 and many averages 0.887 (test_edf.py). Pooled over independent segments as
    their sums are (each segment's counts). Rate noises only (alpha 0, -1, -2); 1 beyond
    _RHO_OCTAVES or when every segment holds over _RHO_FINITE_R of m1.
    """
    d = int(round(math.log2(m2 / m1)))
    rs = [(n - 2.0 * m1) / m1 for n in segment_phase_points if n > 2 * m1]
    if alpha not in (0, -1, -2) or not 1 <= d <= _RHO_OCTAVES or not rs or min(rs) > _RHO_FINITE_R:
        return 1.0
    rho_inf = _pair_kernels(alpha, d)[2]
    i12 = i11 = i22 = 0.0
    for r1 in rs:
        # counts per unit m1: M1/m1 = r1 of z1, M2/m1 = r2 of z2 (2 (m2 - m1) fewer terms)
        r2 = r1 - 2.0 * (2**d - 1)
        i11 += _linear_times_kernel(alpha, d, 1, ((-r1, 0.0, r1, 1.0), (0.0, r1, r1, -1.0)))
        if r2 > 0:
            i12 += _linear_times_kernel(alpha, d, 0, ((-r1, r2 - r1, r1, 1.0), (r2 - r1, 0.0, r2, 0.0),
                                                          (0.0, r2, r2, -1.0)))
            i22 += _linear_times_kernel(alpha, d, 2, ((-r2, 0.0, r2, 1.0), (0.0, r2, r2, -1.0)))
    if i12 <= 0.0 or i11 <= 0.0 or i22 <= 0.0:
        return 1.0
    return i12 / math.sqrt(i11 * i22) / rho_inf


def avar_correlation(alpha: int, m1: int, m2: int) -> float:
    """Correlation of overlapping AVAR estimates at averaging factors m1, m2 (octave apart).

    For Gaussian noise with rate PSD S(f), Isserlis' theorem and Parseval give, for many
    averages, rho = int S^2 |H1|^2 |H2|^2 df / sqrt(int S^2 |H1|^4 df int S^2 |H2|^4 df),
    with |H_m(f)|^2 = 4 sin^4(pi f m) / (m^2 sin^2(pi f)) the filter of ybar_{i+m} - ybar_i
    (the same spectral route as Greenhall & Riley 2003 take for the EDF). Values come from
    _RHO; beyond six octaves the last per-octave decay is extrapolated. m1 and m2 must be
    powers of two (the octave grid the fit uses).
    """
    if alpha not in _PSD_SHAPES:
        alpha = 2 if alpha > 0 else -2
    lo, hi = (m1, m2) if m1 <= m2 else (m2, m1)
    k = min(int(round(math.log2(lo))), int(math.log2(_RHO_M_ASYMPTOTIC)))
    d = int(round(math.log2(hi / lo)))
    if d == 0:
        return 1.0
    row = _RHO[alpha][k]
    if d <= _RHO_OCTAVES:
        return float(row[d - 1])
    last, prev = row[-1], row[-2]
    return float(last * (last / prev) ** (d - _RHO_OCTAVES)) if prev > 0 else 0.0
