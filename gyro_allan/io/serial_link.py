"""A serial port that can vanish: open with retries, read chunks, report state (pyserial).

No rclpy: the driver node passes a logger callback. One log line per outage, not one
per retry.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import serial


class ReopeningLink:
    """What every transport shares: open with retries, one log line per outage, reconnects
    counted. A subclass implements _connect() (raising OSError/ValueError/TypeError or its
    own errors listed in _open_errors) and is_open."""

    _open_errors: tuple[type[BaseException], ...] = (OSError, ValueError, TypeError)

    def __init__(self, port: str, log: Callable[[str, str], None], retry_period_s: float) -> None:
        self.port = port
        self.retry_period_s = retry_period_s
        self._log = log
        self._next_try = 0.0
        self._in_outage = False
        self.reconnects = 0
        self.opened_once = False
        self.last_error = ""

    def _connect(self) -> str:
        """Open the device; return the text of the 'opened ...' log line."""
        raise NotImplementedError

    def _open_hint(self) -> str:
        return "check the cable and the port parameter"

    def _open(self, wait_s: float) -> None:
        now = time.monotonic()
        if now < self._next_try:
            time.sleep(min(wait_s, self._next_try - now))
            return
        self._next_try = now + self.retry_period_s
        try:
            text = self._connect()
        except self._open_errors as exc:
            self.last_error = str(exc)
            if not self._in_outage:
                self._in_outage = True
                self._log("error", f"cannot open {self._what()} ({exc}) — retrying every "
                                   f"{self.retry_period_s:g} s; {self._open_hint()}")
            return
        if self.opened_once:
            self.reconnects += 1
        self._log("info", text + (f" (reconnect {self.reconnects})" if self.opened_once else ""))
        self.opened_once = True
        self._in_outage = False

    def _what(self) -> str:
        return self.port

    def _lost(self, exc: BaseException | str, what: str) -> None:
        """The open device failed: log once, close, retry after retry_period_s."""
        self.last_error = str(exc)
        self._log("warn", f"{what} ({exc}) — closing and retrying every {self.retry_period_s:g} s")
        self._in_outage = True
        self.close()
        self._next_try = time.monotonic() + self.retry_period_s

    def close(self) -> None:
        raise NotImplementedError


class SerialLink(ReopeningLink):
    """Owns one pyserial port; read() returns b'' while the port is absent."""

    _open_errors = (serial.SerialException, OSError, ValueError)

    def __init__(self, port: str, baud: int, log: Callable[[str, str], None],
                 retry_period_s: float = 1.0, read_timeout_s: float = 0.05) -> None:
        super().__init__(port, log, retry_period_s)
        self.baud = baud
        self.read_timeout_s = read_timeout_s
        self._ser: serial.Serial | None = None

    @property
    def is_open(self) -> bool:
        return self._ser is not None

    def _what(self) -> str:
        return f"serial port {self.port} at {self.baud} baud"

    def _connect(self) -> str:
        self._ser = serial.Serial(self.port, self.baud, timeout=self.read_timeout_s)
        return f"opened {self.port} at {self.baud} baud"

    def read(self, size: int = 4096) -> bytes:
        """Up to size bytes (waits at most read_timeout_s); b'' when nothing or no port."""
        if self._ser is None:
            self._open(self.read_timeout_s)
            return b""
        try:
            first = self._ser.read(1)                      # waits up to read_timeout_s
            if not first:
                return b""
            return first + self._ser.read(min(size - 1, self._ser.in_waiting))
        except (serial.SerialException, OSError, TypeError) as exc:
            # TypeError: pyserial reading a port whose fd was closed under it
            self._lost(exc, f"serial port {self.port} lost")
            return b""

    def close(self) -> None:
        if self._ser is not None:
            try:
                self._ser.close()
            except (serial.SerialException, OSError):
                pass
            self._ser = None
