"""The CRM100 serial-bridge frame, version 1: encoder and incremental parser (pure).

A microcontroller reads the CRM100 over SPI and sends one frame per sample:

    offset size  field
    0      2     sync 0xA5 0x5A
    2      1     version (high nibble, 1) and frame type (low nibble, 1 = CRM100 sample)
    3      1     body length after this byte up to the checksum: 14 for v1 type 1
    4      2     sample counter, uint16 little-endian, +1 per SPI transfer (wraps)
    6      4     bridge timestamp, uint32 little-endian, microseconds, taken at the SPI transfer (wraps)
    10     6     the CRM100 response, unchanged: status, rate (int16 big-endian), temperature
                 (uint16 big-endian), CRM checksum (bitwise NOT of the 8-bit sum of the 5 bytes)
    16     1     bridge flags: bit0 SPI error, bit1 bad CRM checksum seen by the bridge,
                 bit2 UART overrun (frames dropped before this one), bit3 sensor in reset
    17     1     range command byte in use (0x38/0x30/0x28/0x20 for +-75/150/300/900 deg/s)
    18     2     Fletcher-16 (RFC 1146 mod-255 sums) over bytes 2..17, little-endian: sum1 then sum2

20 bytes per sample: 1 kHz needs 200 kbit/s of 8N1, so 460800 baud is the default.
The version nibble lets later firmware add fields; the parser skips unknown versions and
types by their length (counted, not published).

The parser takes any byte chunks; after a bad sync, length or checksum it drops one byte
and rescans, so valid frames surrounded by garbage are all recovered.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field

import numpy as np

# the CRM100 answer's own checksum and builder live with the other CRM100 facts
from gyro_allan.crm100 import crm_checksum

SYNC = b"\xa5\x5a"
VERSION = 1
TYPE_CRM100 = 1
HEADER_LEN = 4
BODY_LEN_V1 = 14
FRAME_LEN_V1 = HEADER_LEN + BODY_LEN_V1 + 2
#: longest body any version may declare (bounds how long a false sync can stall the scan)
MAX_BODY_LEN = 64

FLAG_SPI_ERROR = 0x01
FLAG_BAD_CRM_CHECKSUM = 0x02
FLAG_OVERRUN = 0x04
FLAG_IN_RESET = 0x08
#: a frame with any of these flags carries no usable rate: it is counted, never published
FLAGS_UNUSABLE = FLAG_SPI_ERROR | FLAG_BAD_CRM_CHECKSUM | FLAG_IN_RESET

_BODY = struct.Struct("<HI6sBB")


def fletcher16(data: bytes) -> int:
    """Fletcher-16 (mod 255) of data: (sum2 << 8) | sum1 (RFC 1146)."""
    s1 = s2 = 0
    # Written by hand: no well-kept library ships Fletcher-16; 18 bytes per frame.
    for b in data:
        s1 = (s1 + b) % 255
        s2 = (s2 + s1) % 255
    return (s2 << 8) | s1


@dataclass(frozen=True)
class Frame:
    """One decoded bridge frame (raw values; units are applied by the driver)."""

    counter: int
    timestamp_us: int
    status: int
    rate_lsb: int
    temperature_raw: int
    crm_checksum_ok: bool
    flags: int
    range_command: int

    @property
    def usable(self) -> bool:
        """A rate to publish: a good answer checksum, no SPI error, sensor out of reset."""
        return self.crm_checksum_ok and not self.flags & FLAGS_UNUSABLE


def encode_frame(counter: int, timestamp_us: int, response: bytes, flags: int = 0,
                 range_command: int = 0x28) -> bytes:
    """A version-1 CRM100 sample frame."""
    if len(response) != 6:
        raise ValueError(f"CRM100 response must be 6 bytes, got {len(response)}")
    body = bytes([(VERSION << 4) | TYPE_CRM100, BODY_LEN_V1]) + _BODY.pack(
        counter & 0xFFFF, timestamp_us & 0xFFFFFFFF, response, flags & 0xFF, range_command & 0xFF)
    return SYNC + body + struct.pack("<H", fletcher16(body))


@dataclass
class ParserStats:
    """Counters of everything the parser saw."""

    frames: int = 0
    bad_checksums: int = 0
    junk_bytes: int = 0
    counter_gaps: int = 0
    missed_frames: int = 0
    duplicate_counters: int = 0
    crm_status_faults: int = 0
    crm_checksum_errors: int = 0
    unknown_frames: int = 0
    spi_errors: int = 0
    in_reset_frames: int = 0
    overrun_flags: int = 0
    unusable_frames: int = 0
    last_status: int | None = None
    #: counter steps and device microseconds summed between consecutive frames (steps of
    #: 1..MAX_RATE_STEP over at most a second: no reconnect, no restart), so that
    #: steps / (us * 1e-6) is the rate the bridge samples at by its own clock, lost
    #: frames included (device_rate_hz)
    rate_steps: int = 0
    rate_us: int = 0


#: the longest counter step (and, below, device-clock step) the sample-rate sums take
MAX_RATE_STEP = 1000
MAX_RATE_US = 1_000_000


def device_rate_hz(steps: int, us: int) -> float | None:
    """The sample rate of counter steps over device microseconds (ParserStats' sums, or
    their change over a window); None below 2 s of device time, where one sample more
    or less moves it by over 0.5 % at 100 Hz."""
    return steps / (us * 1e-6) if us >= 2_000_000 else None


@dataclass
class BridgeParser:
    """Incremental frame parser: feed(bytes) -> decoded frames; never raises on any input."""

    stats: ParserStats = field(default_factory=ParserStats)
    _buf: bytearray = field(default_factory=bytearray)
    _last_counter: int | None = None
    _last_timestamp_us: int | None = None

    def feed(self, data: bytes) -> list[Frame]:
        """Append data and return every complete valid frame it finishes."""
        buf = self._buf
        buf += data
        out: list[Frame] = []
        pos = 0
        n = len(buf)
        st = self.stats
        while True:
            i = buf.find(SYNC, pos)
            if i < 0:
                # keep a trailing 0xA5: it may be the first half of a sync
                keep = 1 if n > pos and buf[-1] == 0xA5 else 0
                st.junk_bytes += n - pos - keep
                pos = n - keep
                break
            st.junk_bytes += i - pos
            pos = i
            if n - pos < HEADER_LEN:
                break
            body_len = buf[pos + 3]
            if body_len > MAX_BODY_LEN or body_len < 2:
                st.junk_bytes += 1
                pos += 1
                continue
            end = pos + HEADER_LEN + body_len + 2
            if end > n:
                break
            body = bytes(buf[pos + 2:pos + HEADER_LEN + body_len])
            (check,) = struct.unpack_from("<H", buf, end - 2)
            if fletcher16(body) != check:
                st.bad_checksums += 1
                st.junk_bytes += 1
                pos += 1
                continue
            version_type = body[0]
            if version_type != (VERSION << 4) | TYPE_CRM100 or body_len != BODY_LEN_V1:
                st.unknown_frames += 1
                pos = end
                continue
            counter, ts, resp, flags, rng = _BODY.unpack_from(body, 2)
            status, rate_lsb, temp = struct.unpack(">BhH", resp[:5])
            ok = crm_checksum(resp[:5]) == resp[5]
            out.append(Frame(counter, ts, status, rate_lsb, temp, ok, flags, rng))
            self._count(counter, ts, status, ok, flags)
            pos = end
        del buf[:pos]
        return out

    def _count(self, counter: int, timestamp_us: int, status: int, checksum_ok: bool, flags: int) -> None:
        st = self.stats
        st.frames += 1
        st.last_status = status
        if not checksum_ok and not flags & FLAG_SPI_ERROR:   # after an SPI error the answer is no answer
            st.crm_checksum_errors += 1
        st.spi_errors += bool(flags & FLAG_SPI_ERROR)
        st.in_reset_frames += bool(flags & FLAG_IN_RESET)
        st.overrun_flags += bool(flags & FLAG_OVERRUN)
        st.unusable_frames += (not checksum_ok) or bool(flags & FLAGS_UNUSABLE)
        if status != 0:
            st.crm_status_faults += 1
        if self._last_counter is not None:
            step = (counter - self._last_counter) & 0xFFFF
            if step == 0:
                st.duplicate_counters += 1
            elif step != 1:
                st.counter_gaps += 1
                st.missed_frames += (step - 1) & 0xFFFF
            dt_us = (timestamp_us - self._last_timestamp_us) & 0xFFFFFFFF
            if 0 < step <= MAX_RATE_STEP and 0 < dt_us <= MAX_RATE_US:
                st.rate_steps += step
                st.rate_us += dt_us
        self._last_counter = counter
        self._last_timestamp_us = timestamp_us

    def reset_sequence(self) -> None:
        """Forget the last counter (after a reconnect the bridge may have restarted)."""
        self._last_counter = None
        self._last_timestamp_us = None
        self._buf.clear()


def encode_frames(counter: np.ndarray, timestamp_us: np.ndarray, rate_lsb: np.ndarray, temperature_raw: int,
                  status: int = 0, flags: int = 0, range_command: int = 0x28) -> bytes:
    """Many version-1 frames at once (numpy), byte-identical to encode_frame per sample."""
    n = int(counter.size)
    f = np.zeros((n, FRAME_LEN_V1), np.uint8)
    f[:, 0], f[:, 1] = 0xA5, 0x5A
    f[:, 2], f[:, 3] = (VERSION << 4) | TYPE_CRM100, BODY_LEN_V1
    f[:, 4:6] = (counter & 0xFFFF).astype("<u2").view(np.uint8).reshape(n, 2)
    f[:, 6:10] = (timestamp_us & 0xFFFFFFFF).astype("<u4").view(np.uint8).reshape(n, 4)
    f[:, 10] = status & 0xFF
    f[:, 11:13] = rate_lsb.astype(">i2").view(np.uint8).reshape(n, 2)
    f[:, 13:15] = np.frombuffer(struct.pack(">H", temperature_raw & 0xFFFF), np.uint8)
    f[:, 15] = (~f[:, 10:15].sum(axis=1, dtype=np.int64)) & 0xFF
    f[:, 16], f[:, 17] = flags & 0xFF, range_command & 0xFF
    body = f[:, 2:18].astype(np.int64)
    # Fletcher-16: the mod-255 reductions commute with the sums, so one cumsum does it
    s1 = body.sum(axis=1) % 255
    s2 = (np.cumsum(body, axis=1) % 255).sum(axis=1) % 255
    f[:, 18], f[:, 19] = s1, s2
    return f.tobytes()
