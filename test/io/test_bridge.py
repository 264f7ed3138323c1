"""Bridge frames: layout, checksums, and an incremental parser that survives any bytes."""

from __future__ import annotations

import struct

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from gyro_allan.crm100 import crm_checksum, crm_response
from gyro_allan.io.bridge import FRAME_LEN_V1, BridgeParser, device_rate_hz, encode_frame, fletcher16


def frames(n: int, start: int = 0) -> list[bytes]:
    return [encode_frame(start + k, 1000 * (start + k), crm_response(0, (k * 37) % 6000 - 3000, 600))
            for k in range(n)]


def test_frame_layout_is_the_documented_one():
    f = encode_frame(0x1234, 0xDEADBEEF, crm_response(0x01, -2, 0x0265), 0x04, 0x28)
    assert len(f) == FRAME_LEN_V1 == 20
    assert f[:2] == b"\xa5\x5a" and f[2] == 0x11 and f[3] == 14
    assert struct.unpack_from("<HI", f, 4) == (0x1234, 0xDEADBEEF)
    assert f[10:16] == bytes([0x01, 0xFF, 0xFE, 0x02, 0x65, crm_checksum(bytes([0x01, 0xFF, 0xFE, 0x02, 0x65]))])
    assert f[16] == 0x04 and f[17] == 0x28
    assert struct.unpack_from("<H", f, 18)[0] == fletcher16(f[2:18])


def test_fletcher16_reference_values():
    # RFC 1146 / Wikipedia test vectors
    assert fletcher16(b"abcde") == 0xC8F0
    assert fletcher16(b"abcdef") == 0x2057
    assert fletcher16(b"abcdefgh") == 0x0627


def test_crm_checksum_is_not_of_the_sum():
    assert crm_checksum(bytes([0x01, 0x02, 0x03])) == 0xF9


def test_decodes_values_and_counts_nothing_wrong():
    p = BridgeParser()
    out = p.feed(b"".join(frames(100)))
    assert [f.counter for f in out] == list(range(100))
    assert out[5].rate_lsb == (5 * 37) % 6000 - 3000 and out[5].timestamp_us == 5000
    assert all(f.crm_checksum_ok for f in out)
    s = p.stats
    assert (s.frames, s.junk_bytes, s.bad_checksums, s.counter_gaps) == (100, 0, 0, 0)


def test_any_chunking_gives_the_same_frames():
    data = b"".join(frames(50))
    rng = np.random.default_rng(1)
    p = BridgeParser()
    got = []
    i = 0
    while i < len(data):
        n = int(rng.integers(1, 30))
        got += p.feed(data[i:i + n])
        i += n
    assert [f.counter for f in got] == list(range(50))


def test_gaps_duplicates_and_wrap_are_counted():
    p = BridgeParser()
    seq = [65534, 65535, 0, 1, 1, 5]
    p.feed(b"".join(encode_frame(c, 0, crm_response(0, 0, 600)) for c in seq))
    assert p.stats.counter_gaps == 1 and p.stats.missed_frames == 3 and p.stats.duplicate_counters == 1


def test_the_device_rate_counts_lost_frames_and_skips_restarts_across_both_wraps():
    """200 Hz by the bridge's counter and clock, whatever is lost, duplicated or wrapped."""
    counter, t_us, out = 65000, 0xFFFFFFFF - 2_000_000, []
    for k in range(1200):                                  # 6 s at 200 Hz, both fields wrap
        if k == 300:
            counter, t_us = counter + 3, t_us + 3 * 5000   # two frames lost on the way
        elif k == 600:
            counter, t_us = 7, t_us + 40_000_000           # a restart: counter anew, 40 s later
        elif k == 900:
            pass                                           # frame 899 once more: a duplicate
        else:
            counter, t_us = counter + 1, t_us + 5000
        out.append(encode_frame(counter, t_us, crm_response(0, 0, 600)))
    p = BridgeParser()
    p.feed(b"".join(out))
    s = p.stats
    assert device_rate_hz(s.rate_steps, s.rate_us) == 200.0
    # 1199 transitions between 1200 frames, the restart's and the duplicate's left out, the loss's one counted as 3
    assert s.rate_us == 5000 * s.rate_steps and s.rate_steps == (1199 - 2) - 1 + 3 and s.duplicate_counters == 1
    assert device_rate_hz(399, 1_995_000) is None                               # under 2 s of device time


def test_bad_crm_checksum_and_status_are_counted_not_dropped():
    resp = bytearray(crm_response(0x40, 10, 600))
    resp[5] ^= 0xFF
    p = BridgeParser()
    out = p.feed(encode_frame(0, 0, bytes(resp)))
    assert len(out) == 1 and not out[0].crm_checksum_ok
    assert p.stats.crm_checksum_errors == 1 and p.stats.crm_status_faults == 1 and p.stats.last_status == 0x40


def test_flagged_frames_are_returned_counted_and_not_usable():
    from gyro_allan.io.bridge import FLAG_BAD_CRM_CHECKSUM, FLAG_IN_RESET, FLAG_OVERRUN, FLAG_SPI_ERROR
    good = crm_response(0, 10, 600)
    bad = bytearray(good)
    bad[5] ^= 1
    frames = [(good, 0), (good, FLAG_SPI_ERROR), (good, FLAG_IN_RESET), (good, FLAG_OVERRUN),
              (bytes(bad), FLAG_BAD_CRM_CHECKSUM), (bytes(bad), 0)]
    p = BridgeParser()
    out = p.feed(b"".join(encode_frame(k, k, r, f) for k, (r, f) in enumerate(frames)))
    assert [f.usable for f in out] == [True, False, False, True, False, False]
    st = p.stats
    assert (st.spi_errors, st.in_reset_frames, st.overrun_flags, st.unusable_frames) == (1, 1, 1, 4)
    assert st.crm_checksum_errors == 2


def test_a_flipped_bit_loses_only_that_frame():
    data = bytearray(b"".join(frames(10)))
    data[5 * FRAME_LEN_V1 + 12] ^= 0x10
    p = BridgeParser()
    out = p.feed(bytes(data))
    assert [f.counter for f in out] == [0, 1, 2, 3, 4, 6, 7, 8, 9]
    assert p.stats.bad_checksums >= 1 and p.stats.counter_gaps == 1


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=4000))
def test_arbitrary_bytes_never_raise(data):
    p = BridgeParser()
    p.feed(data)
    p.feed(data[::-1])
    assert p.stats.junk_bytes <= 2 * len(data)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.binary(max_size=300), min_size=1, max_size=20), st.integers(1, 64))
def test_valid_frames_between_garbage_are_all_recovered(garbage, chunk):
    fr = frames(len(garbage))
    stream = b"".join(g + f for g, f in zip(garbage, fr))
    p = BridgeParser()
    got = []
    for i in range(0, len(stream), chunk):
        got += p.feed(stream[i:i + chunk])
    assert [f.counter for f in got] == list(range(len(fr)))
    # garbage is counted as junk (a false sync inside it is junk too)
    assert p.stats.junk_bytes == sum(len(g) for g in garbage)


def test_vectorised_encoder_is_byte_identical():
    from gyro_allan.io.bridge import encode_frames
    rng = np.random.default_rng(5)
    k = np.arange(65530, 65530 + 300)
    ts = k * 1000 + (1 << 32) - 5000
    lsb = rng.integers(-32768, 32768, k.size)
    ref = b"".join(encode_frame(int(c), int(t), crm_response(0, int(v), 606), 0, 0x38) for c, t, v in zip(k, ts, lsb))
    assert encode_frames(k, ts, lsb, 606, range_command=0x38) == ref
