"""The IEEE Std 952 gyro noise model: five terms, two parametric ones, and their Allan variance.

sigma^2(tau) = 3Q^2/tau^2 + N^2/tau + (2 ln2/pi) B^2 + K^2 tau/3 + R^2 tau^2/2
(IEEE Std 952-1997 annex C, eqs. C.21-C.30; El-Sheimy, Hou & Niu 2008, eq. 4), plus
the annex-C terms real parts need:
- exponentially correlated (first-order Gauss-Markov) noise, stationary sd s and
  correlation time T_c: 2 s^2 g(u)/u^2, u = tau/T_c (IEEE Std 952 eq. C.28; with
  q_c^2 T_c / 2 = s^2 it is the standard's (q_c T_c)^2/tau [1 - ...] form);
- sinusoidal noise, amplitude W0 and frequency f0: W0^2 (sin^2(pi f0 tau)/(pi f0 tau))^2
  (IEEE Std 952 eq. C.31).

SI values: Q rad, N rad/s/sqrt(Hz), B rad/s, K rad/s^2/sqrt(Hz), R rad/s^2, s rad/s
(T_c in s), W0 rad/s (f0 in Hz).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from gyro_allan import units
from gyro_allan.errors import FitError

#: (2 ln 2 / pi): flicker plateau of the Allan variance, IEEE Std 952 eq. C.25
FLICKER_AVAR_FACTOR = 2.0 * math.log(2.0) / math.pi
#: ADEV plateau over B, sqrt(2 ln2 / pi) = 0.6643
FLICKER_ADEV_FACTOR = math.sqrt(FLICKER_AVAR_FACTOR)


@dataclass(frozen=True)
class Term:
    """One noise term: its AVAR basis, units and datasheet conversion.

    A parametric term (``param`` set) has a basis of (tau, p), p its nonlinear parameter
    in ``param_unit``; the fit profiles over p (core.fit).
    """

    name: str
    symbol: str
    unit: str
    display_unit: str
    to_display: Callable[[float], float]
    basis: Callable[..., np.ndarray]
    slope: float  # log-log slope of its ADEV (nan for parametric terms)
    param: str | None = None
    param_unit: str | None = None
    #: rate PSD of a unit coefficient at f (Hz), given the sample interval dt (s) and the
    #: parameter p, in IEEE Std 952 annex C's convention sigma^2(tau) = 4 int_0^inf S(f)
    #: sin^4(pi f tau) / (pi f tau)^2 df; None for a line spectrum (the sinusoid)
    psd: Callable[[float, float, float | None], float] | None = None


def markov_basis(tau_s: np.ndarray, correlation_time_s: float | np.ndarray) -> np.ndarray:
    """AVAR of a unit-variance first-order Gauss-Markov rate: 2 g(u)/u^2, u = tau/T_c
    (IEEE Std 952 eq. C.28), g(u) = u - 3/2 + 2e^-u - e^-2u/2 without cancellation."""
    u = np.asarray(tau_s, dtype=float) / np.asarray(correlation_time_s, dtype=float)
    return 2.0 * markov_g(u) / u**2


def markov_g(u: np.ndarray) -> np.ndarray:
    """g(u) = u - 2(1 - e^-u) + (1 - e^-2u)/2: series sum_{n>=3} (-u)^n (2 - 2^{n-1}) / n!
    below 0.5 (the direct form cancels there), expm1 above."""
    u = np.asarray(u, dtype=float)
    # Horner on the series' coefficients (one polyval call, not 24 array passes)
    series = np.polyval(_MARKOV_SERIES, np.minimum(u, 0.5)) * np.minimum(u, 0.5) ** 3
    direct = u + 2.0 * np.expm1(-u) - 0.5 * np.expm1(-2.0 * u)
    return np.where(u < 0.5, series, direct)


#: markov_g's series coefficients (-1)^n (2 - 2^{n-1}) / n!, n = 24 .. 3 (np.polyval order)
_MARKOV_SERIES = np.array([(-1.0) ** n * (2.0 - 2.0 ** (n - 1)) / math.factorial(n) for n in range(24, 2, -1)])


def sinusoid_basis(tau_s: np.ndarray, frequency_hz: float) -> np.ndarray:
    """AVAR of a unit-amplitude sinusoid: (sin^2(pi f0 tau) / (pi f0 tau))^2 (IEEE Std 952 eq. C.31)."""
    x = np.pi * float(frequency_hz) * np.asarray(tau_s, dtype=float)
    return (np.sin(x) ** 2 / x) ** 2


TERMS: tuple[Term, ...] = (
    # the PSDs of IEEE Std 952 annex C.1 (quantization's up to 1 / (2 dt); the rate ramp's
    # R^2 / (2 pi f)^3 is the one the standard gives, though a deterministic ramp has none)
    Term("quantization", "Q", "rad", "urad", units.quant_rad_to_urad,
         lambda t: 3.0 / t**2, -1.0, psd=lambda f, dt, p: (2.0 * math.pi * f) ** 2 * dt),
    Term("angle_random_walk", "N", "rad/s/sqrt(Hz)", "deg/sqrt(h)",
         units.arw_rad_sqrt_s_to_deg_sqrt_h, lambda t: 1.0 / t, -0.5, psd=lambda f, dt, p: 1.0),
    Term("bias_instability", "B", "rad/s", "deg/h", units.rad_s_to_deg_h,
         lambda t: np.full_like(t, FLICKER_AVAR_FACTOR), 0.0, psd=lambda f, dt, p: 1.0 / (2.0 * math.pi * f)),
    Term("rate_random_walk", "K", "rad/s^2/sqrt(Hz)", "deg/h/sqrt(h)",
         units.rrw_si_to_deg_h_sqrt_h, lambda t: t / 3.0, 0.5, psd=lambda f, dt, p: (2.0 * math.pi * f) ** -2),
    Term("rate_ramp", "R", "rad/s^2", "deg/h^2", units.ramp_rad_s2_to_deg_h2,
         lambda t: t**2 / 2.0, 1.0, psd=lambda f, dt, p: (2.0 * math.pi * f) ** -3),
)
#: the parametric annex-C terms: up to two Markov terms and one sinusoid
PARAMETRIC_TERMS: tuple[Term, ...] = tuple(
    # a unit-variance Gauss-Markov rate: 2 T_c / (1 + (2 pi f T_c)^2) (IEEE Std 952 C.1.6 with
    # q_c^2 T_c = 2 sigma^2)
    Term(f"markov_{i}", f"M{i}", "rad/s", "deg/h", units.rad_s_to_deg_h, markov_basis, math.nan,
         "correlation_time_s", "s", lambda f, dt, p: 2.0 * p / (1.0 + (2.0 * math.pi * f * p) ** 2))
    for i in (1, 2)) + (
    Term("sinusoid", "S", "rad/s", "deg/h", units.rad_s_to_deg_h, sinusoid_basis, math.nan,
         "frequency_hz", "Hz"),)
#: the five IEEE 952 power-law terms (the names every subset is drawn from)
TERM_NAMES: tuple[str, ...] = tuple(t.name for t in TERMS)
#: every term, power-law then parametric, in report order
ALL_TERM_NAMES: tuple[str, ...] = TERM_NAMES + tuple(t.name for t in PARAMETRIC_TERMS)
TERM_BY_NAME: dict[str, Term] = {t.name: t for t in TERMS + PARAMETRIC_TERMS}


def term_basis(name: str, tau_s: np.ndarray, params: Mapping[str, float] | None = None) -> np.ndarray:
    """AVAR of one term with unit coefficient at tau_s; parametric terms read params[name]."""
    term = TERM_BY_NAME[name]
    t = np.asarray(tau_s, dtype=float)
    if term.param is None:
        return term.basis(t)
    if not params or name not in params:
        raise FitError(f"term {name} needs its {term.param} — give it in the model")
    if t.ndim == 1 and t.size <= 64:
        return _parametric_basis(name, tuple(t.tolist()), float(params[name]))
    return term.basis(t, params[name])


@lru_cache(maxsize=4096)
def _parametric_basis(name: str, tau_s: tuple[float, ...], param: float) -> np.ndarray:
    """term_basis of a parametric term on an octave grid, cached: a selection's profile asks
    for the same (tau grid, T_c or f0) in every step of a fit (read-only array)."""
    out = TERM_BY_NAME[name].basis(np.array(tau_s), param)
    out.flags.writeable = False
    return out


def avar_basis(tau_s: np.ndarray, names: tuple[str, ...] = TERM_NAMES,
               params: Mapping[str, float] | None = None) -> np.ndarray:
    """Design matrix G with AVAR(tau) = G @ [c^2 for c in names], shape (n_tau, n_terms)."""
    return np.column_stack([term_basis(n, tau_s, params) for n in names])


@dataclass(frozen=True)
class NoiseModel:
    """Coefficients of the kept terms, SI units; absent terms are not part of the model."""

    coefficients: Mapping[str, float]
    #: where the bias-instability minimum was seen, s (for the single first-order filter)
    bias_instability_tau_s: float | None = None
    #: tau range the model was identified on, s
    tau_range_s: tuple[float, float] | None = None
    #: nonlinear parameter of each kept parametric term (T_c in s, f0 in Hz)
    parameters: Mapping[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for name, value in self.coefficients.items():
            if name not in TERM_BY_NAME:
                raise FitError(f"unknown noise term {name!r} — use one of {', '.join(ALL_TERM_NAMES)}")
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise FitError(f"noise term {name} = {value!r} must be a finite number >= 0 — fix the model")
            term = TERM_BY_NAME[name]
            if term.param is not None:
                p = self.parameters.get(name)
                if not (isinstance(p, (int, float)) and math.isfinite(p) and p > 0):
                    raise FitError(f"noise term {name} needs a positive finite {term.param}, got {p!r} — fix the model")

    @property
    def names(self) -> tuple[str, ...]:
        """Kept term names in report order (IEEE, then parametric)."""
        return tuple(n for n in ALL_TERM_NAMES if n in self.coefficients)

    def avar(self, tau_s: np.ndarray) -> np.ndarray:
        """Model Allan variance, (rad/s)^2."""
        names = self.names
        t = np.asarray(tau_s, dtype=float)
        if not names:
            return np.zeros_like(t)
        c2 = np.array([self.coefficients[n] ** 2 for n in names])
        return avar_basis(t, names, self.parameters) @ c2

    def adev(self, tau_s: np.ndarray) -> np.ndarray:
        """Model Allan deviation, rad/s."""
        return np.sqrt(self.avar(tau_s))

    def term_adev(self, name: str, tau_s: np.ndarray) -> np.ndarray:
        """ADEV of one kept term alone, rad/s."""
        return self.coefficients[name] * np.sqrt(term_basis(name, tau_s, self.parameters))

    def imu_rate_variance(self, sample_rate_hz: float) -> float:
        """Per-sample angular-velocity variance at sample_rate_hz, (rad/s)^2.

        White rate noise of density N has per-sample variance N^2 fs; differenced angle
        quantization adds 2 Q^2 fs^2 (IEEE Std 952 annex C.2).
        """
        n = self.coefficients.get("angle_random_walk", 0.0)
        q = self.coefficients.get("quantization", 0.0)
        return n * n * sample_rate_hz + 2.0 * q * q * sample_rate_hz**2


@dataclass(frozen=True)
class AccelTerm:
    """The same IEEE 952 term read for an accelerometer (IEEE Std 1293 uses the same model)."""

    name: str
    unit: str
    display_unit: str
    to_display: Callable[[float], float]


_G = units.G_M_S2
#: gyro term name -> its accelerometer counterpart (names, SI units, datasheet units)
ACCEL_TERMS: dict[str, AccelTerm] = {
    "quantization": AccelTerm("velocity_quantization", "m/s", "mm/s", lambda v: v * 1e3),
    "angle_random_walk": AccelTerm("velocity_random_walk", "m/s^2/sqrt(Hz)", "m/s/sqrt(h)", lambda v: v * 60.0),
    "bias_instability": AccelTerm("bias_instability", "m/s^2", "ug", lambda v: v / _G * 1e6),
    "rate_random_walk": AccelTerm("acceleration_random_walk", "m/s^3/sqrt(Hz)", "m/s^2/sqrt(h)",
                                  lambda v: v * 60.0),
    "rate_ramp": AccelTerm("acceleration_ramp", "m/s^3", "m/s^2/h", lambda v: v * 3600.0),
    "markov_1": AccelTerm("markov_1", "m/s^2", "ug", lambda v: v / _G * 1e6),
    "markov_2": AccelTerm("markov_2", "m/s^2", "ug", lambda v: v / _G * 1e6),
    "sinusoid": AccelTerm("sinusoid", "m/s^2", "ug", lambda v: v / _G * 1e6),
}
