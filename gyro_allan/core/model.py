"""The IEEE Std 952 gyro noise model: five terms and their Allan variance.

sigma^2(tau) = 3Q^2/tau^2 + N^2/tau + (2 ln2/pi) B^2 + K^2 tau/3 + R^2 tau^2/2
(IEEE Std 952-1997 annex C, eqs. C.21-C.30; El-Sheimy, Hou & Niu 2008, eq. 4).

SI values: Q rad, N rad/s/sqrt(Hz), B rad/s, K rad/s^2/sqrt(Hz), R rad/s^2.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np

from gyro_allan import units
from gyro_allan.errors import FitError

#: (2 ln 2 / pi): flicker plateau of the Allan variance, IEEE Std 952 eq. C.25
FLICKER_AVAR_FACTOR = 2.0 * math.log(2.0) / math.pi
#: ADEV plateau over B, sqrt(2 ln2 / pi) = 0.6643
FLICKER_ADEV_FACTOR = math.sqrt(FLICKER_AVAR_FACTOR)


@dataclass(frozen=True)
class Term:
    """One IEEE 952 term: its AVAR basis, units and datasheet conversion."""

    name: str
    symbol: str
    unit: str
    display_unit: str
    to_display: Callable[[float], float]
    basis: Callable[[np.ndarray], np.ndarray]
    slope: float  # log-log slope of its ADEV


TERMS: tuple[Term, ...] = (
    Term("quantization", "Q", "rad", "urad", units.quant_rad_to_urad,
         lambda t: 3.0 / t**2, -1.0),
    Term("angle_random_walk", "N", "rad/s/sqrt(Hz)", "deg/sqrt(h)",
         units.arw_rad_sqrt_s_to_deg_sqrt_h, lambda t: 1.0 / t, -0.5),
    Term("bias_instability", "B", "rad/s", "deg/h", units.rad_s_to_deg_h,
         lambda t: np.full_like(t, FLICKER_AVAR_FACTOR), 0.0),
    Term("rate_random_walk", "K", "rad/s^2/sqrt(Hz)", "deg/h/sqrt(h)",
         units.rrw_si_to_deg_h_sqrt_h, lambda t: t / 3.0, 0.5),
    Term("rate_ramp", "R", "rad/s^2", "deg/h^2", units.ramp_rad_s2_to_deg_h2,
         lambda t: t**2 / 2.0, 1.0),
)
TERM_NAMES: tuple[str, ...] = tuple(t.name for t in TERMS)
TERM_BY_NAME: dict[str, Term] = {t.name: t for t in TERMS}


def avar_basis(tau_s: np.ndarray, names: tuple[str, ...] = TERM_NAMES) -> np.ndarray:
    """Design matrix G with AVAR(tau) = G @ [c^2 for c in names], shape (n_tau, n_terms)."""
    t = np.asarray(tau_s, dtype=float)
    return np.column_stack([TERM_BY_NAME[n].basis(t) for n in names])


@dataclass(frozen=True)
class NoiseModel:
    """Coefficients of the kept terms, SI units; absent terms are not part of the model."""

    coefficients: Mapping[str, float]
    #: where the bias-instability minimum was seen, s (for the single first-order filter)
    bias_instability_tau_s: float | None = None
    #: tau range the model was identified on, s
    tau_range_s: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        for name, value in self.coefficients.items():
            if name not in TERM_BY_NAME:
                raise FitError(f"unknown noise term {name!r} — use one of {', '.join(TERM_NAMES)}")
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise FitError(f"noise term {name} = {value!r} must be a finite number >= 0")

    @property
    def names(self) -> tuple[str, ...]:
        """Kept term names in IEEE order."""
        return tuple(n for n in TERM_NAMES if n in self.coefficients)

    def avar(self, tau_s: np.ndarray) -> np.ndarray:
        """Model Allan variance, (rad/s)^2."""
        names = self.names
        t = np.asarray(tau_s, dtype=float)
        if not names:
            return np.zeros_like(t)
        c2 = np.array([self.coefficients[n] ** 2 for n in names])
        return avar_basis(t, names) @ c2

    def adev(self, tau_s: np.ndarray) -> np.ndarray:
        """Model Allan deviation, rad/s."""
        return np.sqrt(self.avar(tau_s))

    def term_adev(self, name: str, tau_s: np.ndarray) -> np.ndarray:
        """ADEV of one kept term alone, rad/s."""
        t = np.asarray(tau_s, dtype=float)
        return self.coefficients[name] * np.sqrt(TERM_BY_NAME[name].basis(t))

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


_G = 9.80665
#: gyro term name -> its accelerometer counterpart (names, SI units, datasheet units)
ACCEL_TERMS: dict[str, AccelTerm] = {
    "quantization": AccelTerm("velocity_quantization", "m/s", "mm/s", lambda v: v * 1e3),
    "angle_random_walk": AccelTerm("velocity_random_walk", "m/s^2/sqrt(Hz)", "m/s/sqrt(h)", lambda v: v * 60.0),
    "bias_instability": AccelTerm("bias_instability", "m/s^2", "ug", lambda v: v / _G * 1e6),
    "rate_random_walk": AccelTerm("acceleration_random_walk", "m/s^3/sqrt(Hz)", "m/s^2/sqrt(h)",
                                  lambda v: v * 60.0),
    "rate_ramp": AccelTerm("acceleration_ramp", "m/s^3", "m/s^2/h", lambda v: v * 3600.0),
}
