"""A serial port that can vanish: open with retries, read chunks, report state (pyserial).

No rclpy: the driver node passes a logger callback. One log line per outage, not one
per retry.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import serial


class SerialLink:
    """Owns one pyserial port; read() returns b'' while the port is absent."""

    def __init__(self, port: str, baud: int, log: Callable[[str, str], None],
                 retry_period_s: float = 1.0, read_timeout_s: float = 0.05) -> None:
        self.port = port
        self.baud = baud
        self.retry_period_s = retry_period_s
        self.read_timeout_s = read_timeout_s
        self._log = log
        self._ser: serial.Serial | None = None
        self._next_try = 0.0
        self._in_outage = False
        self.reconnects = 0
        self.opened_once = False
        self.last_error = ""

    @property
    def is_open(self) -> bool:
        return self._ser is not None

    def _open(self) -> None:
        now = time.monotonic()
        if now < self._next_try:
            time.sleep(min(self.read_timeout_s, self._next_try - now))
            return
        self._next_try = now + self.retry_period_s
        try:
            self._ser = serial.Serial(self.port, self.baud, timeout=self.read_timeout_s)
        except (serial.SerialException, OSError, ValueError) as exc:
            self.last_error = str(exc)
            if not self._in_outage:
                self._in_outage = True
                self._log("error", f"cannot open serial port {self.port} at {self.baud} baud ({exc}) — "
                                   f"retrying every {self.retry_period_s:g} s; check the cable and the port parameter")
            return
        if self.opened_once:
            self.reconnects += 1
        self._log("info", f"opened {self.port} at {self.baud} baud"
                          + (f" (reconnect {self.reconnects})" if self.opened_once else ""))
        self.opened_once = True
        self._in_outage = False

    def read(self, size: int = 4096) -> bytes:
        """Up to size bytes (waits at most read_timeout_s); b'' when nothing or no port."""
        if self._ser is None:
            self._open()
            return b""
        try:
            first = self._ser.read(1)                      # waits up to read_timeout_s
            if not first:
                return b""
            return first + self._ser.read(min(size - 1, self._ser.in_waiting))
        except (serial.SerialException, OSError, TypeError) as exc:
            # TypeError: pyserial reading a port whose fd was closed under it
            self.last_error = str(exc)
            self._log("warn", f"serial port {self.port} lost ({exc}) — closing and retrying every "
                              f"{self.retry_period_s:g} s")
            self._in_outage = True
            self.close()
            self._next_try = time.monotonic() + self.retry_period_s
            return b""

    def close(self) -> None:
        if self._ser is not None:
            try:
                self._ser.close()
            except (serial.SerialException, OSError):
                pass
            self._ser = None
