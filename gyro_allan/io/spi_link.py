"""The CRM100 on the host's own SPI bus (Linux spidev): the bridge's job done in Python.

A second transport beside io.serial_link, with the same face (``read()`` returns bytes,
``is_open``, ``reconnects``, ``last_error``, ``close()``): every ``read()`` waits for the
next sample tick, sends one CRM100 message (gyro_allan.crm100.command_message) and
returns its answer wrapped in a bridge frame v1 (io.bridge.encode_frame), so the driver
runs the one parser, stamping and publishing path for both transports. The frame's
timestamp is CLOCK_MONOTONIC in microseconds at the message, its counter +1 per frame,
its flags: SPI error (the ioctl failed), bad CRM checksum. The first answer after opening
was sampled under a range nobody knows (the command rules the next answer), so it is not
framed. Ticks missed because the process was late are not made up: the timestamps show
the gap. After crm100.FAILS_BEFORE_RESET failed messages in a row the device is reopened
(there is no RESET line on this transport).

Not run on hardware: tested against the simulated CRM100 of firmware/crm100_bridge/host
at the message layer (test/io/test_spi_link.py).
"""

from __future__ import annotations

import re
import time
from collections.abc import Callable
from typing import Any

from gyro_allan.crm100 import FAILS_BEFORE_RESET, command_message, response_ok
from gyro_allan.errors import GyroAllanError
from gyro_allan.io.bridge import FLAG_BAD_CRM_CHECKSUM, FLAG_SPI_ERROR, encode_frame
from gyro_allan.io.serial_link import ReopeningLink

_DEVICE = re.compile(r"^/dev/spidev(\d+)\.(\d+)$")


def parse_device(path: str) -> tuple[int, int]:
    """(bus, chip select) of a /dev/spidevB.C path."""
    m = _DEVICE.match(path)
    if not m:
        raise GyroAllanError(f"spi_device {path!r} is not a spidev path — give /dev/spidevBUS.CS, e.g. /dev/spidev0.0")
    return int(m.group(1)), int(m.group(2))


def _spidev_factory() -> Callable[[], Any]:
    try:
        import spidev
    except ImportError:
        raise GyroAllanError("transport spidev needs the Python package spidev — pip install spidev") from None
    return spidev.SpiDev


class SpiLink(ReopeningLink):
    """One CRM100 on spidev, paced at rate_hz; read() returns one bridge frame or b''."""

    def __init__(self, device: str, speed_hz: int, mode: int, range_command: int, rate_hz: float,
                 log: Callable[[str, str], None], retry_period_s: float = 1.0,
                 spi_factory: Callable[[], Any] | None = None) -> None:
        super().__init__(device, log, retry_period_s)
        self.bus, self.chip_select = parse_device(device)
        if not 0 <= mode <= 3:
            raise GyroAllanError(f"spi_mode {mode} is not an SPI mode — give 0, 1, 2 or 3")
        if speed_hz <= 0 or rate_hz <= 0:
            raise GyroAllanError(f"spi_speed_hz {speed_hz} and rate_hz {rate_hz:g} must be > 0")
        self.speed_hz, self.mode = int(speed_hz), int(mode)
        self._tx = list(command_message(range_command))   # refuses a byte that is no range command
        self.range_command = range_command
        self.period_ns = int(round(1e9 / rate_hz))
        self._factory = spi_factory or _spidev_factory()
        self._spi: Any = None
        self._primed = False
        self._next_ns = 0
        self._counter = 0
        self._fails = 0
        self.late_ticks = 0

    @property
    def is_open(self) -> bool:
        return self._spi is not None

    def _open_hint(self) -> str:
        return "check that spidev is enabled (dtparam=spi=on) and the spi_device parameter"

    def _connect(self) -> str:
        spi = self._factory()
        spi.open(self.bus, self.chip_select)
        spi.max_speed_hz = self.speed_hz
        spi.mode = self.mode
        spi.bits_per_word = 8
        self._spi = spi
        self._primed = False
        self._fails = 0
        self._next_ns = time.monotonic_ns()
        return f"opened {self.port} at {self.speed_hz} Hz, SPI mode {self.mode}"

    def read(self, size: int = 4096) -> bytes:
        """The next sample's frame (waits for its tick); b'' while the device is absent."""
        del size                                          # one frame per call
        if self._spi is None:
            self._open(0.05)
            return b""
        now = time.monotonic_ns()
        if now < self._next_ns:
            time.sleep((self._next_ns - now) * 1e-9)
        elif now - self._next_ns > self.period_ns:
            self.late_ticks += (now - self._next_ns) // self.period_ns
            self._next_ns = now                           # ticks missed are not made up
        self._next_ns += self.period_ns
        stamp_us = (time.monotonic_ns() // 1000) & 0xFFFFFFFF
        flags = 0
        try:
            rx = bytes(self._spi.xfer2(list(self._tx)))
            if len(rx) != 6:
                raise OSError(f"{len(rx)} bytes clocked in, not 6")
        except OSError as exc:
            self.last_error = str(exc)
            rx, flags = bytes(6), FLAG_SPI_ERROR
        if not flags and not response_ok(rx):
            flags = FLAG_BAD_CRM_CHECKSUM
        self._fails = self._fails + 1 if flags else 0
        if self._fails >= FAILS_BEFORE_RESET:
            self._lost(self.last_error or "bad checksums",
                       f"{self._fails} failed CRM100 messages in a row on {self.port}")
            return b""
        if not self._primed:
            # its answer was sampled under the sensor's earlier (unknown) range
            self._primed = not flags
            return b""
        frame = encode_frame(self._counter, stamp_us, rx, flags, self.range_command)
        self._counter = (self._counter + 1) & 0xFFFF
        return frame

    def close(self) -> None:
        if self._spi is not None:
            try:
                self._spi.close()
            except OSError:
                pass
            self._spi = None
