"""Equivalent degrees of freedom and power-law noise identification for the Allan variance.

The EDF follows C. A. Greenhall and W. J. Riley, "Uncertainty of stability variances
based on finite differences", 35th PTTI (2003), eqs. (7)-(13) and Tables 2-3, for the
unmodified Allan variance (d = 2), overlapping (stride S = m) or not (S = 1).
Noise identification uses the lag-1 autocorrelation method of Riley & Greenhall (2004),
as described in NIST SP 1065 sec. 5.6.

Power-law exponent alpha of the *rate* (frequency) PSD S_y(f) ~ f^alpha, mapped to IEEE
Std 952 gyro terms: +2 quantization, 0 angle random walk, -1 bias instability (flicker),
-2 rate random walk (rate ramp has no stationary alpha; it is treated as -2).

Written by hand: allantools is only a test dependency here (its values are the
reference in test_edf.py), and for rate noises this version takes F = inf on purpose
(see edf_allan).
"""

from __future__ import annotations

import math

import numpy as np

_J_MAX = 100
_D = 2  # Allan variance: second difference of phase
# Greenhall & Riley (2003) Table 2, column d = 2: (a0, a1) for alpha = 2, 1, 0, -1, -2.
_TABLE2_D2 = {2: (35.0 / 18.0, 1.0), 1: (790.0, 410.0), 0: (2.0 / 3.0, 1.0 / 3.0),
              -1: (0.852, 0.375), -2: (1.079, 0.368)}
# Greenhall & Riley (2003) Table 3, d = 2, alpha = 1: (b0, b1).
_TABLE3_D2 = (15.23, 12.0)


def _sw(t: np.ndarray, alpha: int) -> np.ndarray:
    """Greenhall & Riley (2003) eq. (7): generalised autocovariance kernel sw(t)."""
    t = np.abs(np.asarray(t, dtype=float))
    with np.errstate(divide="ignore", invalid="ignore"):
        logt = np.where(t > 0, np.log(np.where(t > 0, t, 1.0)), 0.0)
    if alpha == 2:
        return -t
    if alpha == 1:
        return t**2 * logt
    if alpha == 0:
        return t**3
    if alpha == -1:
        return -(t**4) * logt
    if alpha == -2:
        return -(t**5)
    if alpha == -3:
        return t**6 * logt
    if alpha == -4:
        return t**7
    raise ValueError(f"{alpha=} must be an integer in -4..2")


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
    """Greenhall & Riley (2003) eq. (10)."""
    j = np.arange(1, j_count, dtype=float)
    inner = 2.0 * np.sum((1.0 - j / m_count) * _sz(j / stride, f, alpha) ** 2)
    first = float(_sz(np.array(0.0), f, alpha)) ** 2
    last = (1.0 - j_count / m_count) * float(_sz(np.array(j_count / stride), f, alpha)) ** 2
    return first + inner + last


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
                m_count * float(_sz(np.array(0.0), f_eff, alpha)) ** 2)
        elif r > _D + 1:
            a0, a1 = _TABLE2_D2[alpha]
            inv = (a0 - a1 / r) / r
        else:
            m_prime = _J_MAX / r
            inv = _basic_sum(_J_MAX, _J_MAX, m_prime, math.inf, alpha) / (
                _J_MAX * float(_sz(np.array(0.0), math.inf, alpha)) ** 2)
    elif alpha == 1:
        b0, b1 = _TABLE3_D2
        if j_count <= _J_MAX:
            inv = _basic_sum(j_count, m_count, stride, float(m), 1) / (
                m_count * float(_sz(np.array(0.0), float(m), 1)) ** 2)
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
                m_count * float(_sz(np.array(0.0), float(m), 2)) ** 2)
        else:
            a0, a1 = _TABLE2_D2[2]
            inv = (a0 - a1 / max(r, 1.0)) / m_count
    return 1.0 / inv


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
