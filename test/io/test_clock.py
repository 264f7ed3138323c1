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
