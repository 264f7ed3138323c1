"""Silicon Sensing CRM100 facts used across the package (no numerics, no rclpy).

From public driver code; the datasheet was not available, so every value is configurable
where it is used. Rate output: signed 16-bit, scale 96/48/24/8 LSB per deg/s for the
+-75/150/300/900 deg/s ranges (range command 0x38/0x30/0x28/0x20).

The SPI message (the protocol the bridge firmware and the driver's spidev transport both
speak; firmware/crm100_bridge/core/crm100_protocol.h holds the same constants and
test/firmware/test_protocol_agrees.py keeps the two equal): 6 bytes full duplex, the host
sends the range command, four zeros and a checksum; the sensor answers status, rate
(int16 big-endian), temperature (uint16 big-endian) and a checksum; checksum = bitwise
NOT of the 8-bit sum of the first five bytes. The answer to a message was sampled before
its command arrived, so a new range rules the next answer.
"""

from __future__ import annotations

import math
import struct

import numpy as np

from gyro_allan.core.model import NoiseModel

MESSAGE_LEN = 6
STATUS_OK = 0x00
#: RESET (active low) is held this long, then the answers are not trusted for STARTUP_S
RESET_HOLD_S = 0.1
STARTUP_S = 0.3
#: messages in a row with an SPI error or a bad checksum before the bridge restarts the sensor
FAILS_BEFORE_RESET = 100
#: range (deg/s) -> (range command byte, scale LSB per deg/s)
RANGES = {75.0: (0x38, 96.0), 150.0: (0x30, 48.0), 300.0: (0x28, 24.0), 900.0: (0x20, 8.0)}
#: El-Sheimy-style seed values for the CRM100 (the seed paper's Table 2, raw data)
SEED_ARW_DEG_SQRT_H = 0.2209
SEED_BIAS_INSTABILITY_DEG_H = 24.4691


def crm100_truth() -> NoiseModel:
    """The seed's CRM100 noise model in SI: N = 0.2209 deg/sqrt(h), B = 24.4691 deg/h."""
    n = math.radians(SEED_ARW_DEG_SQRT_H) / 60.0
    b = math.radians(SEED_BIAS_INSTABILITY_DEG_H) / 3600.0
    return NoiseModel({"angle_random_walk": n, "bias_instability": b})


def scale_lsb_per_dps(range_dps: float) -> float:
    """LSB per deg/s for a CRM100 range."""
    try:
        return RANGES[float(range_dps)][1]
    except KeyError:
        raise ValueError(f"{range_dps=} is not a CRM100 range; use one of {sorted(RANGES)}") from None


def quantize_lsb(rate_rad_s: np.ndarray, range_dps: float = 300.0) -> np.ndarray:
    """Round rates to the 16-bit output steps of the given range, saturating; rad/s in and out."""
    scale = scale_lsb_per_dps(range_dps)
    lsb = np.clip(np.round(np.degrees(rate_rad_s) * scale), -32768, 32767)
    return np.radians(lsb / scale)


#: temperature: (raw - 531) / 2.75 degC (public driver code)
TEMPERATURE_OFFSET_RAW = 531.0
TEMPERATURE_LSB_PER_DEGC = 2.75
#: range command byte -> range, deg/s
RANGE_BY_COMMAND = {cmd: rng for rng, (cmd, _) in RANGES.items()}


def temperature_degc(raw: int) -> float:
    """CRM100 temperature word to degC."""
    return (raw - TEMPERATURE_OFFSET_RAW) / TEMPERATURE_LSB_PER_DEGC


def temperature_raw(degc: float) -> int:
    """degC to the CRM100 temperature word."""
    return int(round(degc * TEMPERATURE_LSB_PER_DEGC + TEMPERATURE_OFFSET_RAW))


def crm_checksum(data: bytes) -> int:
    """CRM100 checksum: bitwise NOT of the 8-bit sum of the bytes (public driver code)."""
    return (~sum(data)) & 0xFF


def crm_response(status: int, rate_lsb: int, temperature_raw: int) -> bytes:
    """The 6-byte CRM100 answer for these values."""
    body = struct.pack(">BhH", status & 0xFF, rate_lsb, temperature_raw & 0xFFFF)
    return body + bytes([crm_checksum(body)])


def command_message(range_command: int) -> bytes:
    """The 6-byte message the host sends: range command, four zeros, checksum."""
    if range_command not in RANGE_BY_COMMAND:
        raise ValueError(f"range command 0x{range_command:02x} is not one of "
                         f"{', '.join(f'0x{c:02x}' for c in RANGE_BY_COMMAND)}")
    body = bytes([range_command, 0, 0, 0, 0])
    return body + bytes([crm_checksum(body)])


def response_ok(response: bytes) -> bool:
    """True when a 6-byte answer carries the right checksum."""
    return len(response) == MESSAGE_LEN and crm_checksum(response[:5]) == response[5]
