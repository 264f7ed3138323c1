"""Live curves, refits and stop targets of a recording (gyro_allan.progress), without ROS."""

from __future__ import annotations

import numpy as np
import pytest

from gyro_allan.core.allan import allan_deviation
from gyro_allan.core.plan import required_duration
from gyro_allan.core.simulate import simulate
from gyro_allan.crm100 import crm100_truth
from gyro_allan.errors import GyroAllanError
from gyro_allan.progress import LiveAxes, evaluate, parse_stop_when

RATE = 100.0


def batches(y: np.ndarray, t0_ns: int = 10**18, step_ns: int = 10**7, n: int = 100):
    stamps = t0_ns + step_ns * np.arange(y.size, dtype=np.int64)
    for a in range(0, y.size, n):
        g = np.zeros((min(n, y.size - a), 3))
        g[:, 2] = y[a:a + n]
        yield stamps[a:a + n], g, np.zeros_like(g)


def test_the_live_curve_with_a_gap_and_motion_is_the_batch_curve_of_what_is_kept():
    rng = np.random.default_rng(5)
    y = simulate(crm100_truth(), 1200.0, RATE, rng)
    live = LiveAxes([("gyro", "z")], {}, 60.0, exact_m=2**16)
    stamps = 10**18 + 10**7 * np.arange(y.size, dtype=np.int64)
    stamps[60_000:] += 5 * 10**8                     # a 0.5 s gap after 600 s
    moving = np.zeros(y.size, bool)
    moving[90_000:90_300] = True                     # 3 s of motion, cut out
    for a in range(0, y.size, 100):
        g = np.zeros((min(100, y.size - a), 3))
        g[:, 2] = y[a:a + 100]
        live.feed(stamps[a:a + 100], g, np.zeros_like(g), moving[a:a + 100], 1e7)
    r = live.snapshot()["gyro_z"]
    segs = [(0, 60_000), (60_000, 90_000), (90_300, y.size)]
    ref = allan_deviation(y, RATE, "octave", segments=segs)
    assert r.segment_samples == ref.segment_samples
    np.testing.assert_allclose(r.adev, ref.adev, rtol=1e-9)


def test_a_message_that_is_not_a_number_is_cut_out_of_the_live_curve_as_the_analysis_cuts_it():
    # one NaN reading summed into the live curve's running angle made every later point NaN,
    # and each live fit failed for the rest of the recording (stop_when never reached); a
    # column NaN throughout (an accelerometer the IMU does not fill) counted as measured
    from gyro_allan.io.timing import check_timing

    rng = np.random.default_rng(6)
    y = simulate(crm100_truth(), 600.0, RATE, rng)
    stamps = 10**18 + 10**7 * np.arange(y.size, dtype=np.int64)
    g = np.zeros((y.size, 3))
    g[:, 2] = y
    g[[1000, 30_000, 30_001], 2] = np.nan
    a = np.full((y.size, 3), np.nan)
    live = LiveAxes([("gyro", "z"), ("accel", "x")], {}, 60.0, exact_m=2**16)
    for k in range(0, y.size, 100):
        live.feed(stamps[k:k + 100], g[k:k + 100], a[k:k + 100], np.zeros(min(100, y.size - k), bool), 1e7)
    r = live.snapshot()["gyro_z"]
    _, kept, tm = check_timing(stamps, g[:, 2])
    assert tm["non_finite_dropped"] == 3
    ref = allan_deviation(kept, RATE, "octave", segments=tm["segments"])
    assert r.segment_samples == ref.segment_samples
    np.testing.assert_allclose(r.adev, ref.adev, rtol=1e-9)
    assert live.not_measured == ["accel_x"]


def test_targets_are_reached_near_the_planned_length():
    truth = crm100_truth()
    planned = required_duration(truth, RATE, "bias_instability", 0.05)
    y = simulate(truth, 3 * planned, RATE, np.random.default_rng(21))
    live = LiveAxes([("gyro", "z")], {"bias_instability": 0.05}, 20.0)
    stop = None
    for st, g, a in batches(y):
        live.feed(st, g, a, np.zeros(st.size, bool), 1e7)
        if live.due():
            recorded = live.n_samples / RATE
            doc, fits = evaluate(live.snapshot(), live.targets, recorded, 3 * planned)
            t = doc["axes"]["gyro_z"]["terms"]["bias_instability"]
            assert t["target_relative"] == 0.05 and t["unit"] == "deg/h"
            if doc["targets_reached"]:
                stop = recorded
                assert t["half_width_relative"] <= 0.05 and t["remaining_s"] == 0.0
                break
            assert t["remaining_s"] is None or t["remaining_s"] > 0
    assert stop is not None and 0.7 <= stop / planned <= 1.4


def test_stop_when_is_refused_in_one_line_when_malformed():
    assert parse_stop_when(["", "B:3%", "angle_random_walk:1%"]) == {"bias_instability": 0.03,
                                                                     "angle_random_walk": 0.01}
    with pytest.raises(GyroAllanError, match="stop_when"):
        parse_stop_when(["bias_instability:3"])


def test_accelerometer_axes_report_their_own_names_and_units():
    from gyro_allan.core.model import NoiseModel

    rng = np.random.default_rng(8)
    model = NoiseModel({"angle_random_walk": 1e-3, "bias_instability": 2e-4})
    a_z = simulate(model, 600.0, RATE, rng)
    live = LiveAxes([("gyro", "z"), ("accel", "z")], {"angle_random_walk": 0.5}, 60.0)
    for st, g, a in batches(a_z):
        a[:, 2] = g[:, 2] * 10.0
        live.feed(st, g, a, np.zeros(st.size, bool), 1e7)
    doc, _ = evaluate(live.snapshot(), live.targets, 600.0, 3600.0)
    acc = doc["axes"]["accel_z"]["terms"]["angle_random_walk"]
    gyro = doc["axes"]["gyro_z"]["terms"]["angle_random_walk"]
    assert acc["name"] == "velocity_random_walk" and acc["unit"] == "m/s/sqrt(h)"
    assert gyro["name"] == "angle_random_walk" and gyro["unit"] == "deg/sqrt(h)"
    assert acc["value"] == pytest.approx(10 * 1e-3 * 60, rel=0.05)
    assert doc["targets_reached"] and acc["reached"] and gyro["reached"]


def _live_and_quality(stamps: np.ndarray, y: np.ndarray, batch: int = 400):
    """The recorder's two consumers of each flushed batch: its quality count and live curve."""
    from gyro_allan.recording import Quality

    live = LiveAxes([("gyro", "z")], {}, 60.0, exact_m=2**16)
    q = Quality()
    for a in range(0, y.size, batch):
        st = stamps[a:a + batch]
        g = np.zeros((st.size, 3))
        g[:, 2] = y[a:a + batch]
        q.update(st, g, {})
        live.feed(st, g, np.zeros_like(g), np.zeros(st.size, bool), q.nominal_step_ns)
    return live, q


def _assert_the_live_curve_is_the_analysis(live: LiveAxes, y: np.ndarray, tm: dict) -> None:
    r = live.snapshot()["gyro_z"]
    assert abs(len(r.segment_samples) - len(tm["segments"])) <= 0.05 * len(tm["segments"])
    ref = allan_deviation(y, 1e9 / tm["nominal_step_ns"], "octave", segments=tm["segments"])
    k = min(r.tau_s.size, ref.tau_s.size)
    np.testing.assert_allclose(r.adev[:k], ref.adev[:k], rtol=0.02)
    assert r.tau_s[-1] == pytest.approx(ref.tau_s[-1], rel=1e-3)      # its longest tau: whole segments, not bits


def _arrival_stamped(seed: int, jitter_periods: float, lost: float, n: int = 240_000, step: int = 2_500_000):
    """400 Hz stamped on arrival (uniform +-jitter_periods) with a share ``lost`` of the
    messages lost: (white samples, the recorder's live curve and quality count,
    check_timing's report)."""
    from gyro_allan.io.timing import check_timing

    rng = np.random.default_rng(seed)
    stamps = 10**18 + step * np.arange(n, dtype=np.int64)
    stamps += np.round(rng.uniform(-jitter_periods, jitter_periods, n) * step).astype(np.int64)
    kept = rng.random(n) >= lost
    stamps, y = stamps[kept], rng.standard_normal(n)[kept] * 1e-3
    live, q = _live_and_quality(stamps, y)
    return y, live, q, check_timing(stamps)[-1]


def test_jittered_stamps_give_the_live_curve_and_quality_count_the_analysis_gives():
    # a driver stamping on arrival (+-0.4 periods) at 400 Hz, 0.1 % lost, 1 s batches: the live
    # curves split at every long step (about 1 in 10) and quality.json counted each as a gap
    step = 2_500_000
    y, live, q, tm = _arrival_stamped(9, 0.4, 0.001)
    assert q.stream.jittered and abs(q.nominal_step_ns / step - 1) < 5e-4
    assert abs(q.gaps - tm["gaps"]) <= 0.05 * tm["gaps"] and q.out_of_order == 0
    _assert_the_live_curve_is_the_analysis(live, y, tm)


def test_jittered_stamps_that_lost_5_percent_give_the_live_rate_and_gaps_the_analysis_gives():
    # +-0.3 periods at 400 Hz, 5 % lost, 1 s batches: the live gaps (phase steps) merged two
    # losses within 16 stamps, and the live period between them was 2.8 % long: the live
    # curves' taus, the stop targets and quality.json's period, unsaid. Now each stamp's
    # sample index at the period locked onto the last 2^18 stamps (phase steps until the
    # lock: the first 8800 stamps, seed 9, by hand)
    step = 2_500_000
    y, live, q, tm = _arrival_stamped(43, 0.3, 0.05)
    assert q.stream.jittered and abs(q.nominal_step_ns / step - 1) < 1e-6, q.nominal_step_ns
    assert abs(q.gaps - tm["gaps"]) <= 0.05 * tm["gaps"], (q.gaps, tm["gaps"])
    # segments of 20 samples on average: the curves agree where most of them give terms
    # (tau up to 32 samples); beyond, the few long segments the live count left whole
    # (before the lock) weigh in (4.7 % apart at 64 samples, this seed)
    r = live.snapshot()["gyro_z"]
    assert abs(len(r.segment_samples) - len(tm["segments"])) <= 0.05 * len(tm["segments"])
    ref = allan_deviation(y, 1e9 / tm["nominal_step_ns"], "octave", segments=tm["segments"])
    k = int(np.count_nonzero(ref.tau_s <= 32 * step * 1e-9 + 1e-12))
    np.testing.assert_allclose(r.adev[:k], ref.adev[:k], rtol=0.02)
    np.testing.assert_allclose(r.tau_s[:k], ref.tau_s[:k], rtol=1e-6)


def test_stamps_of_a_coarse_clock_give_the_live_curve_and_quality_count_the_analysis_gives():
    # 2 kHz under a 1 ms stamp clock, 0.1 % lost, 0.2 s batches: quality.json counted every
    # repeated stamp as a duplicate (the analysis dropped them too, and halved the rate)
    from gyro_allan.io.timing import check_timing

    rng = np.random.default_rng(11)
    n, rate = 240_000, 2000.0
    stamps = 10**18 + ((np.arange(n) * 1e9 / rate + 3e5 + rng.uniform(-0.2, 0.2, n) * 5e5).astype(np.int64)
                       // 1_000_000 * 1_000_000)
    kept = rng.random(n) >= 0.001
    stamps, y = stamps[kept], rng.standard_normal(n)[kept] * 1e-3
    live, q = _live_and_quality(stamps, y)
    _, _, tm = check_timing(stamps, y)
    assert tm["used"] == y.size and tm["repeated_stamps"] == q.repeated_stamps > 0.4 * n and q.duplicates == 0
    assert q.stream.jittered and abs(q.nominal_step_ns * rate / 1e9 - 1) < 5e-4
    assert abs(q.gaps - tm["gaps"]) <= 0.05 * tm["gaps"]
    _assert_the_live_curve_is_the_analysis(live, y, tm)


def test_an_axis_the_imu_does_not_fill_is_left_out_of_the_live_fits_and_the_targets():
    # a gyro-only IMU recorded with axes all: the accelerometer's zeros failed every live fit
    # ("the signal is constant"), so a stop_when target was never reached
    from gyro_allan.core.model import NoiseModel

    model = NoiseModel({"angle_random_walk": 1e-3})
    y = simulate(model, 600.0, RATE, np.random.default_rng(12))
    live = LiveAxes([("gyro", "z"), ("accel", "z"), ("accel", "x")], {"angle_random_walk": 0.5}, 60.0)
    for st, g, a in batches(y):
        a[:] = 0.0
        live.feed(st, g, a, np.zeros(st.size, bool), 1e7)
    assert live.not_measured == ["accel_z", "accel_x"]
    snap = live.snapshot()
    assert list(snap) == ["gyro_z"]
    doc, _ = evaluate(snap, live.targets, 600.0, 3600.0)
    assert doc["targets_reached"]


def test_an_empty_batch_of_jittered_stamps_changes_nothing_once_the_phase_is_locked():
    # the live index reads the batch's last stamp: an empty flush must pass through
    from gyro_allan.io.timing import StampStream

    rng = np.random.default_rng(46)
    st = 10**18 + 2_500_000 * np.arange(20_000, dtype=np.int64)
    st += np.round(rng.uniform(-0.3, 0.3, 20_000) * 2.5e6).astype(np.int64)
    ss, found = StampStream(), 0
    for a in range(0, st.size, 400):
        found += int(ss.gaps(st[a:a + 400], None).sum())
        assert ss.gaps(st[:0], None).size == 0
    assert ss._locked is not None and abs(ss.nominal_ns / 2.5e6 - 1) < 1e-6 and found == 0
