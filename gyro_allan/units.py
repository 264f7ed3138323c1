"""Unit conversions, applied once at the edges.

SI inside the package: rad, rad/s, rad/s/sqrt(Hz), rad/s^2/sqrt(Hz), rad/s^2.
Datasheet units appear only in human-facing reports.
"""

from __future__ import annotations

import math

from gyro_allan.errors import InputError

DEG_PER_RAD = 180.0 / math.pi
RAD_PER_DEG = math.pi / 180.0
S_PER_H = 3600.0
SQRT_S_PER_SQRT_H = 60.0

#: factor from an input rate unit to rad/s
RATE_UNITS_TO_RAD_S = {
    "rad/s": 1.0,
    "deg/s": RAD_PER_DEG,
    "deg/h": RAD_PER_DEG / S_PER_H,
}


#: standard acceleration of gravity, m/s^2 (3rd CGPM, 1901; ISO 80000-3)
G_M_S2 = 9.80665

#: factor from an input acceleration unit to m/s^2 (accelerometer sample files)
ACCEL_UNITS_TO_M_S2 = {
    "m/s^2": 1.0,
    "g": G_M_S2,
    "mg": G_M_S2 * 1e-3,
}


def sample_unit(units: str) -> tuple[float, str]:
    """(factor to SI, quantity) of a sample file's unit: a rate to rad/s (gyro) or an
    acceleration to m/s^2 (accel)."""
    if units in ACCEL_UNITS_TO_M_S2:
        return ACCEL_UNITS_TO_M_S2[units], "accel"
    return rate_unit_factor(units), "gyro"


def rate_unit_factor(units: str) -> float:
    """Return the factor that turns a rate in ``units`` into rad/s."""
    try:
        return RATE_UNITS_TO_RAD_S[units]
    except KeyError:
        known = ", ".join(RATE_UNITS_TO_RAD_S)
        raise InputError(f"unknown rate units {units!r} — use one of {known}") from None


def rad_s_to_deg_h(value_rad_s: float) -> float:
    """Rate (or bias instability B) from rad/s to deg/h."""
    return value_rad_s * DEG_PER_RAD * S_PER_H


def arw_rad_sqrt_s_to_deg_sqrt_h(value: float) -> float:
    """Angle random walk N from rad/s/sqrt(Hz) (= rad/sqrt(s)) to deg/sqrt(h)."""
    return value * DEG_PER_RAD * SQRT_S_PER_SQRT_H


def rrw_si_to_deg_h_sqrt_h(value: float) -> float:
    """Rate random walk K from rad/s^2/sqrt(Hz) (= rad/s^1.5) to deg/h/sqrt(h)."""
    return value * DEG_PER_RAD * S_PER_H * SQRT_S_PER_SQRT_H


def ramp_rad_s2_to_deg_h2(value: float) -> float:
    """Rate ramp R from rad/s^2 to deg/h^2."""
    return value * DEG_PER_RAD * S_PER_H * S_PER_H


def quant_rad_to_urad(value: float) -> float:
    """Quantization Q from rad to microradian."""
    return value * 1e6
