"""Device timestamps to host time: unwrap the bridge's 32-bit microsecond clock and anchor it.

Host receive time = device time + offset + transport delay, with delay >= 0 and a clock
drift of tens of ppm. The offset and drift are estimated from the lower envelope of
(host - device): the minimum per block of device time, a straight line fitted through
the minima of the last blocks (the usual one-way-delay estimator of NTP-style filters,
e.g. Mills, RFC 5905 sec. 10, applied to one-way samples).
"""

from __future__ import annotations

from collections import deque

import numpy as np

_WRAP_US = 1 << 32


class DeviceClock:
    """Maps bridge timestamps (uint32 us) to host seconds, monotonic and drift-corrected."""

    def __init__(self, block_s: float = 1.0, blocks: int = 60, max_jump_s: float = 5.0) -> None:
        self.block_s = block_s
        self.max_jump_s = max_jump_s
        self._minima: deque[tuple[float, float]] = deque(maxlen=blocks)
        self.reset()
        self._last_stamp = -float("inf")
        self._last_ns = -1

    def reset(self) -> None:
        """Forget the anchor (after a reconnect or a device restart); stamps stay monotonic."""
        self._wraps = 0
        self._last_us: int | None = None
        self._t0: float | None = None
        self._block_start: float | None = None
        self._block_min = (0.0, float("inf"))
        self._minima.clear()
        self._fit = (0.0, 0.0)
        self._last_host: float | None = None

    @property
    def last_timestamp_us(self) -> int | None:
        """The last raw timestamp seen (None after a reset)."""
        return self._last_us

    def device_seconds(self, timestamp_us: int) -> float:
        """Unwrapped device time since the first timestamp, s."""
        if self._last_us is not None and timestamp_us < self._last_us and self._last_us - timestamp_us > _WRAP_US // 2:
            self._wraps += 1
        self._last_us = timestamp_us
        return (self._wraps * _WRAP_US + timestamp_us) * 1e-6

    def stamp(self, timestamp_us: int, host_s: float) -> float:
        """Host-time stamp of a sample taken at device time timestamp_us, received at host_s."""
        t = self.device_seconds(timestamp_us)
        if self._t0 is None:
            self._t0 = t
        d = t - self._t0
        off = host_s - d
        if self._last_host is not None and self._minima:
            a, b = self._fit
            # a device restart or a long outage breaks the anchor: start again
            if abs(off - (a + b * d)) > self.max_jump_s:
                self.reset()
                return self.stamp(timestamp_us, host_s)
        self._last_host = host_s
        if self._block_start is None:
            self._block_start = d
        if d - self._block_start >= self.block_s:
            self._minima.append(self._block_min)
            self._block_start = d
            self._block_min = (d, off)
            self._refit()
        elif off < self._block_min[1]:
            self._block_min = (d, off)
        if not self._minima:
            a, b = min(self._block_min[1], off), 0.0
        else:
            a, b = self._fit
        s = d + a + b * d
        if s <= self._last_stamp:
            s = np.nextafter(self._last_stamp, np.inf)
        self._last_stamp = float(s)
        return float(s)

    def stamp_ns(self, timestamp_us: int, host_s: float) -> int:
        """stamp() in integer nanoseconds, strictly increasing too: two stamps one float ulp
        apart (2.4e-7 s at 1.7e9 s) can round to the same nanosecond product, which a 1 kHz
        driver test once published as two messages with one stamp."""
        t_ns = int(round(self.stamp(timestamp_us, host_s) * 1e9))
        if t_ns <= self._last_ns:
            t_ns = self._last_ns + 1
        self._last_ns = t_ns
        return t_ns

    def _refit(self) -> None:
        pts = np.array(self._minima)
        if pts.shape[0] >= 3:
            b, a = np.polyfit(pts[:, 0] - pts[-1, 0], pts[:, 1], 1)
            # line through the envelope, re-expressed in absolute device time
            self._fit = (float(a - b * pts[-1, 0]), float(b))
        else:
            self._fit = (float(pts[:, 1].min()), 0.0)


class DeviceTimeline:
    """Device time as host-epoch nanoseconds, anchored once: for a device faster than real time.

    An emulator at 10x runs a clock no host clock can follow, so its stamps are its own
    time, placed at the host time of the first frame. Across a reconnect the anchor is kept
    when the device's clock went on (the frames lost while unplugged are a gap of the right
    length); when it went back (the device restarted) a new anchor is taken that starts
    after the last stamp, so two stretches never overlap in time (io.timing would refuse them).
    """

    def __init__(self) -> None:
        self._clock = DeviceClock()
        self._anchor_ns: int | None = None
        self._last_ns: int | None = None
        self._reconnected = False
        #: device restarts seen (new anchors after the first)
        self.restarts = 0

    def reconnect(self) -> None:
        """The port was re-opened: check the next frame's clock against the last one."""
        self._reconnected = True

    def stamp_ns(self, timestamp_us: int, host_ns: int, step_ns: int) -> int:
        """Stamp of a frame with device clock timestamp_us, received at host_ns."""
        clock = self._clock
        last_us = clock.last_timestamp_us
        # after a reconnect, the same clock went on when it moved forward by less than half
        # the 32-bit range (a wrap included); anything else is a device that restarted
        restarted = (self._reconnected and self._last_ns is not None
                     and not (last_us is not None and 0 < (timestamp_us - last_us) % _WRAP_US < _WRAP_US // 2))
        self._reconnected = False
        if restarted:
            self.restarts += 1
            clock.reset()
        dev_ns = int(round(clock.device_seconds(timestamp_us) * 1e9))
        if restarted:
            self._anchor_ns = max(host_ns, self._last_ns + step_ns) - dev_ns
        elif self._anchor_ns is None:
            self._anchor_ns = host_ns - dev_ns
        t = self._anchor_ns + dev_ns
        if self._last_ns is not None and t <= self._last_ns:
            t = self._last_ns + 1
        self._last_ns = t
        return t
