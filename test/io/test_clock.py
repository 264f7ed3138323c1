"""Device-clock anchoring: wrap, offset and drift filtering, monotonic stamps."""

from __future__ import annotations

import numpy as np

from gyro_allan.io.clock import DeviceClock


def test_drift_and_jitter_are_filtered_to_below_a_millisecond():
    rng = np.random.default_rng(2)
    clock = DeviceClock()
    fs = 100.0
    n = int(300 * fs)
    device_true = np.arange(n) / fs
    host_true = 1000.0 + device_true * (1 + 80e-6)            # the device runs 80 ppm slow
    delay = rng.exponential(2e-3, n) + 1e-4                     # transport delay >= 0
    us = np.round(device_true * 1e6).astype(np.int64) & 0xFFFFFFFF
    stamps = np.array([clock.stamp(int(u), float(h + d)) for u, h, d in zip(us, host_true, delay)])
    assert np.all(np.diff(stamps) > 0)
    err = stamps[int(60 * fs):] - host_true[int(60 * fs):]
    assert np.max(np.abs(err)) < 1e-3
    assert abs(np.median(err)) < 3e-4


def test_32_bit_microsecond_wrap_is_unwrapped():
    clock = DeviceClock()
    t0 = (1 << 32) - 5000
    a = clock.stamp(t0, 10.0)
    b = clock.stamp((t0 + 10_000) & 0xFFFFFFFF, 10.01)
    assert abs((b - a) - 0.01) < 1e-6


def test_a_device_restart_re_anchors():
    clock = DeviceClock()
    for k in range(500):
        clock.stamp(k * 10_000, 100.0 + k * 0.01)
    s = clock.stamp(0, 200.0)                          # device restarted, 95 s later
    assert abs(s - 200.0) < 1e-3


def test_unanchored_timeline_keeps_its_anchor_across_a_reconnect_at_10x():
    """A 100 Hz device at 10x real time, unplugged for 0.5 s of wall time (5 s of its time):
    the stamps after the replug continue the device's time, the gap is the frames lost,
    and nothing overlaps (the old anchor-at-reconnect put them ~4.5 s into the past)."""
    from gyro_allan.io.clock import DeviceTimeline

    tl = DeviceTimeline()
    step = 10_000_000
    host0 = 1_700_000_000_000_000_000
    first = [tl.stamp_ns(k * 10_000, host0 + k * step // 10, step) for k in range(3000)]
    tl.reconnect()
    k0 = 3000 + 500                      # 5 s of device time lost while unplugged
    after = [tl.stamp_ns(k * 10_000, host0 + 3000 * step // 10 + 500_000_000 + (k - k0) * step // 10, step)
             for k in range(k0, k0 + 1000)]
    assert after[0] - first[-1] == 501 * step
    assert np.all(np.diff(after) == step) and np.all(np.diff(first) == step)
    assert tl.restarts == 0


def test_unanchored_timeline_after_a_device_restart_starts_after_the_last_stamp():
    from gyro_allan.io.clock import DeviceTimeline

    tl = DeviceTimeline()
    step = 10_000_000
    host0 = 10**18
    first = [tl.stamp_ns(k * 10_000, host0 + k * step // 10, step) for k in range(3000)]
    tl.reconnect()
    again = [tl.stamp_ns(k * 10_000, host0 + 3000 * step // 10 + k * step // 10, step) for k in range(100)]
    assert tl.restarts == 1
    assert again[0] >= first[-1] + step          # never into time already covered
    assert np.all(np.diff(again) == step)


def test_unanchored_timeline_unwraps_the_32_bit_clock_across_a_reconnect():
    from gyro_allan.io.clock import DeviceTimeline

    tl = DeviceTimeline()
    step = 10_000_000
    t0 = (1 << 32) - 50_000
    a = tl.stamp_ns(t0, 10**18, step)
    tl.reconnect()
    b = tl.stamp_ns((t0 + 100_000) & 0xFFFFFFFF, 10**18 + 10**7, step)
    assert b - a == 100_000_000 and tl.restarts == 0


def test_anchored_stamps_never_go_back_across_a_reset():
    """A reconnect resets the anchor; the first stamps after it (host time earlier than the
    drift-corrected device time, say) still come after the last one published."""
    clock = DeviceClock()
    last = [clock.stamp(k * 10_000, 100.0 + k * 0.01 + 0.002) for k in range(300)][-1]
    clock.reset()
    after = [clock.stamp(k * 10_000, 102.5 + k * 0.01) for k in range(5)]   # host 0.49 s behind the last stamp
    assert after[0] > last and all(b > a for a, b in zip(after, after[1:]))


def test_nanosecond_stamps_strictly_increase_where_the_float_stamps_are_clamped():
    # stamp() clamps a stamp that would go back to one float ulp above the last (2.4e-7 s
    # at an epoch of 1.7e9 s), and two such stamps can round to one nanosecond product:
    # a 1 kHz driver test once published two messages with one stamp. stamp_ns never does.
    t = 1.7e9
    while round(t * 1e9) != round(np.nextafter(t, np.inf) * 1e9):
        t = float(np.nextafter(t, np.inf))
    floats = iter([t, float(np.nextafter(t, np.inf)), float(np.nextafter(np.nextafter(t, np.inf), np.inf))])

    class Clamped(DeviceClock):
        def stamp(self, timestamp_us, host_s):
            return next(floats)

    clock = Clamped()
    ns = [clock.stamp_ns(k * 1000, 0.0) for k in range(3)]
    assert ns[0] == round(t * 1e9) and ns[1] > ns[0] and ns[2] > ns[1]
