"""The timing check's chunked passes against the same definitions on whole arrays."""

from __future__ import annotations

import numpy as np
import pytest

from gyro_allan.io.timing import GAP_FACTOR, check_timing


def reference(stamp: np.ndarray) -> dict:
    """Median positive step, gaps, jitter and segments of ordered stamps, on whole arrays."""
    d = np.diff(stamp)
    nominal = float(np.median(d))
    gaps = np.flatnonzero(d > GAP_FACTOR * nominal)
    keep = np.ones(d.size, bool)
    keep[gaps] = False
    edges = np.concatenate(([0], gaps + 1, [stamp.size]))
    return {"median_step_ns": nominal, "gaps_at": gaps[:5].tolist(), "gaps": gaps.size,
            "gap_seconds": float(np.sum(d[gaps] - nominal)) * 1e-9,
            "step_jitter_relative": float(np.std(d[keep].astype(float)) / nominal),
            "segments": [(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:])]}


@pytest.mark.parametrize("seed", [0, 1])
def test_chunked_check_of_an_ordered_record_equals_the_whole_array_definitions(seed):
    rng = np.random.default_rng(seed)
    n = 3_000_000                                   # three chunks of 2^20 stamps
    step = 1_000_000 + rng.integers(-2000, 2000, n - 1)        # 1 kHz with jitter
    at = rng.choice(n - 1, 40, replace=False)
    step[at[:30]] += rng.integers(2_000_000, 50_000_000, 30)   # gaps, some at chunk edges
    step[at[30:]] = 5_000_000_000                              # gaps longer than int32 nanoseconds
    step[(1 << 20) - 1] = 9_000_000
    stamp = 1_700_000_000_000_000_000 + np.concatenate(([0], np.cumsum(step)))
    got = check_timing(stamp, np.zeros((n, 3)))[-1]
    ref = reference(stamp)
    for key in ("median_step_ns", "gaps", "gaps_at", "segments"):
        assert got[key] == ref[key], key
    assert got["gap_seconds"] == pytest.approx(ref["gap_seconds"], rel=1e-12)
    assert got["step_jitter_relative"] == pytest.approx(ref["step_jitter_relative"], rel=1e-9)
    assert got["out_of_order"] == got["duplicates_dropped"] == 0 and got["used"] == n


def test_a_nominal_step_beyond_int32_nanoseconds_is_exact():
    stamp = np.arange(50, dtype=np.int64) * 3_000_000_007           # 0.33 Hz
    got = check_timing(stamp)[-1]
    assert got["median_step_ns"] == 3_000_000_007.0 and got["gaps"] == 0
    # an even count of steps whose two middle ones straddle 2^31 ns: their mean, exactly
    step = np.array([2_000_000_000] * 5 + [2_200_000_000] * 5)
    got = check_timing(np.concatenate(([0], np.cumsum(step))))[-1]
    assert got["median_step_ns"] == 2_100_000_000.0


def jittered(seed: int, jitter_periods: float, loss: float, n: int = 240_000, step_ns: int = 2_500_000):
    """400 Hz stamps with uniform +-jitter_periods of stamp jitter (the samples stay uniform)
    and a share ``loss`` of messages lost; returns (stamps, sample index, lost runs)."""
    rng = np.random.default_rng(seed)
    k = np.arange(n)
    stamp = 1_700_000_000_000_000_000 + k * step_ns + np.round(
        rng.uniform(-jitter_periods, jitter_periods, n) * step_ns).astype(np.int64)
    kept = rng.random(n) >= loss
    runs = int(np.sum(np.diff(k[kept]) > 1))
    return stamp[kept], k[kept].astype(float), runs


@pytest.mark.parametrize("seed, jitter", [(0, 0.3), (1, 0.3), (2, 0.6), (3, 0.6), (4, 0.45)])
def test_stamp_jitter_is_not_a_gap_and_does_not_move_the_rate(seed, jitter):
    # +-0.3 periods cut 10 min at 400 Hz into 3552 "segments" of at most 1.2 s (a gap for every
    # long step); +-0.6 swapped 3301 samples by sorting, put the rate at 396.5 Hz and was refused
    stamp, index, runs = jittered(seed, jitter, 0.001)
    s, idx, tm = check_timing(stamp, index)
    assert np.array_equal(idx, index)                       # no sample dropped, none reordered
    assert tm["out_of_order"] == tm["duplicates_dropped"] == 0
    assert abs(1e9 / tm["nominal_step_ns"] / 400.0 - 1) < 5e-4, tm["nominal_step_ns"]
    assert abs(tm["gaps"] - runs) <= 0.05 * runs, (tm["gaps"], runs)
    # each loss is split at or next to its place (a stamp late by over half a period blurs it
    # by one or two; two losses within PHASE_WINDOW / 2 stamps are one gap)
    true = np.flatnonzero(np.diff(index) > 1)
    found = np.array([b - 1 for a, b in tm["segments"][:-1]])
    off = np.array([np.min(np.abs(found - t)) for t in true])
    assert np.mean(off <= 2) >= 0.9, np.unique(off, return_counts=True)
    assert tm["longest_segment_samples"] > 5000
    assert tm["jittered_back"] > 0 if jitter > 0.5 else tm["jittered_back"] == 0


def test_clean_stamps_keep_the_median_step_exactly():
    stamp, index, runs = jittered(0, 0.0, 0.05)             # 5 % lost, no jitter
    s, idx, tm = check_timing(stamp, index)
    assert tm["nominal_step_ns"] == tm["median_step_ns"] == 2_500_000.0 and tm["nominal_from"] == "median step"
    assert tm["gaps"] == runs


def test_phase_gaps_in_chunks_are_the_whole_records():
    from gyro_allan.io.timing import phase_gaps
    stamp, _, _ = jittered(2, 0.6, 0.003)
    whole = phase_gaps(stamp, 2_500_000.0, chunk=stamp.size)
    assert whole.size > 500
    for chunk in (10_000, 65_536, 99_991):
        assert np.array_equal(phase_gaps(stamp, 2_500_000.0, chunk=chunk), whole), chunk


def coarse(seed: int, rate_hz: float, tick_ns: int, jitter_periods: float, loss: float = 0.001,
           minutes: float = 5.0):
    """Stamps from a clock of tick_ns, coarser than the period (floored, after uniform
    +-jitter_periods), a random phase, a share ``loss`` lost; (stamps, sample index, lost runs)."""
    rng = np.random.default_rng(seed)
    n = int(rate_hz * 60 * minutes)
    k = np.arange(n)
    period = 1e9 / rate_hz
    t = (k * period + rng.uniform(0, 1e9) + rng.uniform(-jitter_periods, jitter_periods, n) * period).astype(np.int64)
    stamp = 1_700_000_000_000_000_000 + t // tick_ns * tick_ns
    kept = rng.random(n) >= loss
    return stamp[kept], k[kept].astype(float), int(np.sum(np.diff(k[kept]) > 1))


# thresholds chosen on seeds 0-4 (10 min): rate within 2.0e-5, gaps 0.87-0.95 of the losses;
# the test runs fresh seeds
@pytest.mark.parametrize("seed", [5, 6, 7])
@pytest.mark.parametrize("rate_hz, tick_ns, jitter", [(2000, 1_000_000, 0.0), (2000, 1_000_000, 0.3),
                                                      (200, 15_625_000, 0.3), (1000, 4_000_000, 0.2)])
def test_stamps_of_a_clock_coarser_than_the_period_keep_every_sample_and_the_rate(seed, rate_hz, tick_ns, jitter):
    # each repeated stamp was dropped as a duplicate: 2 kHz under 1 ms stamps lost every other
    # sample and was analysed as 1000 Hz (N sqrt(2) high), 200 Hz under Windows' 15.6 ms clock as 64 Hz
    stamp, index, runs = coarse(seed, rate_hz, tick_ns, jitter)
    s, idx, tm = check_timing(stamp, index)
    assert np.array_equal(idx, index)                       # no sample dropped, none reordered
    assert tm["duplicates_dropped"] == 0 and tm["repeated_stamps"] > 0.4 * index.size
    assert abs(1e9 / tm["nominal_step_ns"] / rate_hz - 1) < 5e-5, tm["nominal_step_ns"]
    # two losses within 16 ticks are one gap
    assert 0.8 * runs <= tm["gaps"] <= runs, (tm["gaps"], runs)
    true = np.flatnonzero(np.diff(index) > 1)
    found = np.array([b - 1 for a, b in tm["segments"][:-1]])
    off = np.array([np.min(np.abs(true - f)) for f in found])
    assert np.mean(off <= 16 * tick_ns * rate_hz / 1e9) >= 0.85, np.unique(off, return_counts=True)


def test_a_message_stored_twice_is_dropped_and_a_repeated_stamp_with_its_own_sample_is_kept():
    stamp, index, _ = jittered(0, 0.0, 0.0, n=10_000)
    # a repeated stamp with its own sample (kept), then a message stored twice (dropped)
    st = np.insert(stamp, [100, 5000], [stamp[99], stamp[4999]])
    ix = np.insert(index, [100, 5000], [-1.0, index[4999]])
    s, idx, tm = check_timing(st, ix)
    assert tm["duplicates_dropped"] == 1 and tm["repeated_stamps"] == 1 and tm["repeated_stamps_at"] == [100]
    assert idx.size == st.size - 1 and idx[100] == -1.0
    # the same, stored out of order (the sorted path)
    sw = st.copy()
    sw[[7000, 7001]] = sw[[7001, 7000]]
    s, idx, tm = check_timing(sw, ix)
    assert tm["duplicates_dropped"] == 1 and tm["repeated_stamps"] == 1 and tm["out_of_order"] == 1
    assert idx.size == st.size - 1 and -1.0 in idx


@pytest.mark.parametrize("seed", [5, 6])
def test_the_period_of_jittered_stamps_stays_within_1e_3_at_one_percent_lost(seed):
    # the mean step between gaps leant on each segment's end stamps: 2.7-2.9e-3 long at 1 %
    # lost (seeds 0-4); the least-squares slope per segment: 5.2-5.7e-4 (seeds 0-4), the
    # rest from losses within PHASE_WINDOW / 2 stamps, one gap (26 % of the runs here)
    stamp, index, runs = jittered(seed, 0.3, 0.01)
    s, idx, tm = check_timing(stamp, index)
    assert abs(1e9 / tm["nominal_step_ns"] / 400.0 - 1) < 1e-3, tm["nominal_step_ns"]


def test_the_segment_slope_in_batches_is_the_per_segment_least_squares_fit():
    from gyro_allan.io.timing import SegmentSlope, _segment_period
    stamp, index, _ = jittered(4, 0.5, 0.003, n=50_000)
    s, _, tm = check_timing(stamp, index)
    gaps = np.array([b - 1 for a, b in tm["segments"][:-1]], np.int64)
    # reference: each segment's centred sums, on whole arrays, in exact integers where they can be
    sxx = sxy = 0.0
    for a, b in tm["segments"]:
        x = np.arange(b - a, dtype=float)
        y = (s[a:b] - s[a]).astype(float)
        sxx += float(np.sum((x - x.mean()) ** 2))
        sxy += float(np.sum((x - x.mean()) * (y - y.mean())))
    ref = sxy / sxx
    assert tm["nominal_step_ns"] == pytest.approx(ref, rel=1e-12)
    for chunk in (997, 4096, s.size):
        assert _segment_period(s, gaps, chunk=chunk) == pytest.approx(ref, rel=1e-12), chunk
    fit = SegmentSlope()                               # batches that begin and end on gaps
    edges = sorted({0, s.size, *(gaps[:3] + 1).tolist(), 12_345})
    for a, b in zip(edges[:-1], edges[1:]):
        new = np.isin(np.arange(a, b), gaps + 1)
        fit.add(s[a:b], new)
    assert fit.period_ns == pytest.approx(ref, rel=1e-12)


def test_held_samples_are_runs_of_one_length_and_chance_repeats_are_not():
    from gyro_allan.io.timing import finite_messages, held_samples

    rng = np.random.default_rng(3)
    y = rng.standard_normal(10_000)
    for p in (2, 3, 5):
        starts, found = held_samples([np.repeat(y, p)])
        assert found == p and np.array_equal(starts, np.arange(0, p * y.size, p))
    # a field the IMU does not fill (0 throughout) decides nothing; both channels must hold
    zeros = np.zeros((2 * y.size, 3))
    assert held_samples([np.repeat(y, 2)[:, None] * [1, 1, 1], zeros])[1] == 2
    assert held_samples([np.repeat(y, 2), rng.standard_normal(2 * y.size)]) is None
    # a signal quantised to 2 sigma repeats 52 % of its samples, in runs of geometric length
    coarse = np.round(rng.standard_normal(20_000) / 2.0)
    assert np.mean(coarse[1:] == coarse[:-1]) > 0.45
    assert held_samples([coarse]) is None
    assert held_samples([np.zeros(100)]) is None and held_samples([np.repeat(y[:3], 2)]) is None
    assert held_samples([np.zeros(0)]) is None          # an empty record (the contract test found it)
    assert finite_messages([np.zeros(0)]) is None and finite_messages([np.zeros((0, 3))]) is None
    # a field the IMU fills with NaN decides nothing (NaN != NaN hid every repeat)
    unfilled = np.c_[np.repeat(y, 2), np.full(2 * y.size, np.nan)]
    assert held_samples([unfilled])[1] == 2
    # one run in twenty of another length is still a held record
    lengths = np.where(rng.random(5000) < 0.05, 3, 2)
    held = np.repeat(rng.standard_normal(5000), lengths)
    assert held_samples([held])[1] == 2
    # check_timing keeps the first message of each run: the sensor's rate
    st = np.arange(2 * y.size, dtype=np.int64) * 5_000_000
    s, v, report = check_timing(st, np.repeat(y, 2))
    assert report["nominal_step_ns"] == 10_000_000 and np.array_equal(v, y) and report["held_dropped"] == y.size
    assert report["held"]["repeats"] == 2 and report["held"]["published_step_ns"] == 5_000_000


@pytest.mark.parametrize("rate_hz, tick_ns, jitter", [(2000, 1_000_000, 0.3), (200, 15_625_000, 0.3),
                                                      (1000, 4_000_000, 0.2), (1000, 10_000_000, 0.2)])
def test_one_rate_under_coarse_clocks_jitter_and_losses_is_no_other_period(rate_hz, tick_ns, jitter):
    from gyro_allan.io.timing import other_periods

    stamp, _, _ = coarse(8, rate_hz, tick_ns, jitter, loss=0.01)
    assert check_timing(stamp)[-1]["other_periods"] == []
    # a quarter of it at half the rate is one stretch, at twice the period
    half = stamp[::2][: stamp.size // 4]
    both = np.r_[stamp, stamp[-1] + (half - half[0]) + int(2e9 / rate_hz)]
    (st,) = other_periods(both, 1e9 / rate_hz)
    assert st["period_ns"] == pytest.approx(2e9 / rate_hz, rel=0.05)
    assert abs(st["first_message"] - stamp.size) <= 4096 and st["messages"] >= half.size - 2 * 4096


# chosen on seeds 0-2 (at most 7 messages of the other rate kept, none of the record's lost,
# over these four clocks and 2 kHz under 1 ms at 0 jitter); the test runs fresh seeds
@pytest.mark.parametrize("seed", [3, 4])
@pytest.mark.parametrize("factor", [2.0, 0.5, 1.4])
@pytest.mark.parametrize("rate_hz, tick_ns, jitter", [(2000, 1_000_000, 0.3), (200, 15_625_000, 0.3),
                                                      (1000, 4_000_000, 0.2), (200, 1, 0.3)])
def test_a_stretch_at_another_rate_is_dropped_from_where_the_rate_changes(seed, factor, rate_hz, tick_ns, jitter):
    # 6 min at the record's rate, 2 min's worth of samples at rate / factor, 6 min at the
    # record's rate again, 1 % lost throughout. Before, the stretch was analysed as samples
    # at the record's rate, and a faster one (no gap in its phase, which only falls) was one
    # long segment that outweighed the record's in the slope: 200 Hz came out as 306-396 Hz.
    a, ia, _ = coarse(seed, rate_hz, tick_ns, jitter, loss=0.01, minutes=6)
    b, ib, _ = coarse(seed + 100, rate_hz / factor, tick_ns, jitter, loss=0.01, minutes=2 * factor)
    c, ic, _ = coarse(seed + 200, rate_hz, tick_ns, jitter, loss=0.01, minutes=6)
    b = b - b[0] + a[-1] + int(1e9 / rate_hz)
    c = c - c[0] + b[-1] + int(1e9 * factor / rate_hz)
    s, tag, tm = check_timing(np.r_[a, b, c], np.r_[ia, ib + 1e8, ic + 2e8])
    other = (tag >= 1e8) & (tag < 2e8)
    assert np.count_nonzero(other) <= 10 and np.count_nonzero(~other) >= a.size + c.size - 10
    assert tm["other_rate_dropped"] == a.size + b.size + c.size - s.size
    (st,) = tm["other_periods"]
    assert st["kind"] == "rate" and st["period_ns"] == pytest.approx(factor * 1e9 / rate_hz, rel=0.03)
    assert abs(st["cut"][0] - a.size) <= 10 and abs(st["cut"][1] - (a.size + b.size)) <= 10
    # the rate is the record's, as it is without the stretch (1 % lost biases both alike)
    alone = check_timing(np.r_[a, c - (c[0] - a[-1]) + int(1e9 / rate_hz)], np.r_[ia, ic + 2e8])[-1]["nominal_step_ns"]
    assert tm["nominal_step_ns"] == pytest.approx(alone, rel=2e-3)


def test_a_field_filled_with_nan_does_not_hide_duplicates():
    # NaN != NaN: with an accelerometer the IMU fills with NaN, every message stored twice
    # differed from its copy, and was kept as a sample of a stamp clock coarser than the period
    st = np.arange(10_000, dtype=np.int64) * 5_000_000
    g = np.random.default_rng(0).standard_normal((10_000, 3))
    a = np.full((10_000, 3), np.nan)
    idx = np.sort(np.r_[np.arange(10_000), np.arange(0, 10_000, 50)])
    s, gg, aa, tm = check_timing(st[idx], g[idx], a[idx])
    assert tm["duplicates_dropped"] == 200 and tm["repeated_stamps"] == 0
    assert np.array_equal(s, st) and np.array_equal(gg, g)


# one rate under many clocks, jitters and losses (seeds 0-9 by hand: no stretch cut as another
# rate; 20-30 % lost at random is reported as "lost", never cut); the test runs fresh seeds
@pytest.mark.parametrize("rate_hz, tick_ns, jitter, loss", [
    (400, 1, 0.6, 0.01), (400, 1, 0.3, 0.05), (200, 1_000, 0.0, 0.0), (100, 1, 0.0, 0.2), (1000, 1, 0.45, 0.02),
    (2000, 1_000_000, 0.3, 0.02), (200, 15_625_000, 0.3, 0.05), (100, 10_000_000, 0.3, 0.001),
    (500, 1_000_000, 0.5, 0.01), (1000, 10_000_000, 0.2, 0.01), (1000, 16_000_000, 0.2, 0.001), (50, 1, 0.0, 0.3)])
def test_one_rate_is_never_cut_as_another(rate_hz, tick_ns, jitter, loss):
    for seed in (10, 11):
        rng = np.random.default_rng(seed)
        n = int(rate_hz * 300)
        t = (np.arange(n) * 1e9 / rate_hz + rng.uniform(0, 1e9)
             + rng.uniform(-jitter, jitter, n) * 1e9 / rate_hz).astype(np.int64)
        kept = rng.random(n) >= loss
        st = 1_700_000_000_000_000_000 + t // tick_ns * tick_ns
        s, idx, tm = check_timing(st[kept], np.flatnonzero(kept).astype(float))
        assert tm["other_rate_dropped"] == 0 and s.size == kept.sum()
        assert all(r["kind"] == "lost" for r in tm["other_periods"])


# Chosen on bench_timing's seeds 0-4 (rate within 2.3e-8, every gap at its place); fresh seeds here.
@pytest.mark.parametrize("seed", [21, 22])
@pytest.mark.parametrize("jitter, loss", [(0.3, 0.05), (0.4, 0.05), (0.3, 0.2)])
def test_jittered_stamps_that_lost_many_samples_keep_their_rate_and_every_gap_at_its_place(seed, jitter, loss):
    # 5 % lost under +-0.3 periods of jitter: two losses within 16 stamps were one gap, so 3 in
    # 4 losses stayed inside segments and their slope put 400 Hz 2.7 % low, without a word
    from gyro_allan.io.timing import FROM_INDEX, jittered_nominal, nominal_step, phase_step_period
    stamp, index, runs = jittered(seed, jitter, loss)
    s, idx, tm = check_timing(stamp, index)
    assert np.array_equal(idx, index) and tm["nominal_from"] == FROM_INDEX
    assert abs(1e9 / tm["nominal_step_ns"] / 400.0 - 1) < 1e-6, tm["nominal_step_ns"]
    true = np.flatnonzero(np.diff(index) > 1)
    found = np.array([b - 1 for a, b in tm["segments"][:-1]])
    # every loss a gap, at its place (+-0.4 periods: 3 in 11550 one or two samples off, seed 21)
    assert tm["gaps"] == runs and np.all(np.abs(found - true) <= 2) and np.mean(found == true) > 0.999
    # the rule before, on the same stamps (the fallback now): the period over 1 % long
    assert phase_step_period(stamp, jittered_nominal(stamp, nominal_step(stamp)))[0] / 2.5e6 - 1 > 0.01


@pytest.mark.parametrize("seed", [23, 24])
def test_a_wandering_and_skewed_stamp_clock_keeps_every_gap(seed):
    # a host clock that slews (the stamps' offset wanders by +-3 periods) and runs 50 ppm fast
    rng = np.random.default_rng(seed)
    n, step = 240_000, 2_500_000 * (1 + 50e-6)
    k = np.arange(n)
    t = 10**18 + k * step + (rng.uniform(-0.3, 0.3, n) + 3.0 * np.sin(2 * np.pi * 3 * k / n)) * step
    kept = rng.random(n) >= 0.02
    s, idx, tm = check_timing(t.astype(np.int64)[kept], k[kept].astype(float))
    true = np.flatnonzero(np.diff(k[kept]) > 1)
    found = np.array([b - 1 for a, b in tm["segments"][:-1]])
    assert np.array_equal(found, true)
    # the wander's share of a straight line through the stamps: 1e-5 of the period at most
    assert abs(tm["nominal_step_ns"] / step - 1) < 1e-5


@pytest.mark.parametrize("seed", [25, 26])
def test_stamps_late_in_bursts_through_a_queue_keep_the_phase_locked_rate(seed):
    # stamped on arrival through a queue (latency of mean 0.25 periods, a late message holds back
    # the next), 2 % lost: no index can be read off each stamp, and the slope between the phase
    # steps put the rate 0.43 % low (bench_timing, seeds 0-4); the sample clock's phase still locks
    from gyro_allan.io.timing import FROM_LOCK
    rng = np.random.default_rng(seed)
    n, step = 240_000, 2_500_000
    k = np.arange(n)
    kept = rng.random(n) >= 0.02
    t = np.maximum.accumulate((10**18 + k * step + rng.exponential(0.25, n) * step).astype(np.int64)[kept])
    s, idx, tm = check_timing(t, k[kept].astype(float))
    assert tm["nominal_from"] == FROM_LOCK and np.array_equal(idx, k[kept])
    assert abs(tm["nominal_step_ns"] / step - 1) < 1e-6, tm["nominal_step_ns"]


def test_a_period_from_phase_steps_with_many_gaps_says_the_rate_may_be_off():
    # +-0.6 periods of jitter (no phase to lock onto) and 5 % lost: the period is 2.8 % long
    from gyro_allan.io.timing import FROM_PHASE_STEPS, period_text
    stamp, index, _ = jittered(27, 0.6, 0.05)
    _, _, tm = check_timing(stamp, index)
    assert tm["nominal_from"] == FROM_PHASE_STEPS and 1e9 / tm["nominal_step_ns"] < 0.99 * 400.0
    text = period_text(tm, "imu")
    assert text and "Hz may be off" in text and f"{tm['gaps']} gaps were found" in text
    # 0.1 % lost: the same rule's period is within 2e-6, and nothing is said
    stamp, index, _ = jittered(28, 0.6, 0.001)
    _, _, tm = check_timing(stamp, index)
    assert tm["nominal_from"] == FROM_PHASE_STEPS and abs(1e9 / tm["nominal_step_ns"] / 400.0 - 1) < 1e-5
    assert period_text(tm, "imu") is None


@pytest.mark.parametrize("other_hz", [180.0, 195.0, 220.0])
def test_a_stretch_on_the_grid_at_a_rate_within_a_quarter_of_the_record_is_another_rate(other_hz):
    # 30 min at 200 Hz, then 5 min at 180, 195 or 220 Hz (a driver reconfigured): within the
    # 25 % a block's mean step may stray (losses lengthen it), so the stretch was analysed as
    # 200 Hz samples, every tau of it 10 % off, without a word
    a = np.arange(360_000, dtype=np.int64) * 5_000_000
    b = a[-1] + np.arange(1, 60_001, dtype=np.int64) * int(1e9 / other_hz)
    st, tag = 10**18 + np.r_[a, b], np.arange(420_000, dtype=float)
    s, kept, tm = check_timing(st, tag)
    (sp,) = tm["other_periods"]
    assert sp["kind"] == "rate" and sp["period_ns"] == pytest.approx(1e9 / other_hz, rel=1e-3)
    assert abs(sp["cut"][0] - 360_000) <= 2 and sp["cut"][1] == 420_000
    assert tm["nominal_step_ns"] == 5_000_000 and kept.max() < 360_002 and tm["other_rate_dropped"] >= 59_998


def test_a_grid_with_losses_and_a_burst_of_jitter_is_one_rate():
    # what the grid's median test must not take for another rate: 5 % lost throughout, a
    # stretch that lost 40 %, 1 % of the steps 3 % off, and 10 s of +-20 % arrival jitter
    rng = np.random.default_rng(31)
    n, step = 420_000, 5_000_000
    t = np.arange(n) * float(step)
    t[rng.random(n) < 0.01] += 0.03 * step
    t[200_000:202_000] += rng.uniform(-0.2, 0.2, 2000) * step
    keep = rng.random(n) >= 0.05
    keep[100_000:120_000] &= rng.random(20_000) >= 0.4
    _, _, tm = check_timing(10**18 + t.astype(np.int64)[keep], np.arange(n, dtype=float)[keep])
    assert tm["other_rate_dropped"] == 0 and all(p["kind"] == "lost" for p in tm["other_periods"])
    assert tm["nominal_step_ns"] == step


@pytest.mark.parametrize("seed, other_hz", [(32, 180.0), (33, 195.0), (34, 220.0)])
def test_jittered_stamps_at_a_rate_within_a_quarter_of_the_record_are_another_rate(seed, other_hz):
    # the same under +-0.3 periods of arrival jitter and 2 % lost: the 180 Hz stretch was read
    # as 200 Hz samples with a "gap" every 10, the 220 Hz one as 200 Hz samples without a gap
    rng = np.random.default_rng(seed)
    t = np.r_[np.arange(360_000) * 5e6, 360_000 * 5e6 + np.arange(60_000) * (1e9 / other_hz)]
    t += rng.uniform(-0.3, 0.3, t.size) * 5e6
    keep = rng.random(t.size) >= 0.02
    tag = np.arange(t.size, dtype=float)[keep]
    s, kept, tm = check_timing((10**18 + t).astype(np.int64)[keep], tag)
    (sp,) = tm["other_periods"]
    assert sp["kind"] == "rate" and sp["period_ns"] == pytest.approx(1e9 / other_hz, rel=0.03)
    # where the rate changes is read off the steps (_change_point), less sharply the closer the
    # two rates under jitter and losses: 195 Hz, seed 33: 137 messages late, and the end 44
    # early (by hand, once)
    first_other = int(np.searchsorted(tag, 360_000))
    assert abs(sp["cut"][0] - first_other) <= 300 and abs(sp["cut"][1] - tag.size) <= 300
    assert abs(tm["nominal_step_ns"] / 5e6 - 1) < 1e-6 and np.count_nonzero(kept >= 360_000) <= 300


@pytest.mark.parametrize("seed", [35, 36])
def test_a_minute_of_heavy_jitter_and_losses_is_not_another_rate(seed):
    # a CPU overloaded for two minutes: the arrival jitter there grows from +-0.1 to +-1
    # period and 3 % more are lost. Its phase runs off the record's clock as another rate's
    # would, but it locks onto no other period, so it is no evidence of one: nothing is cut
    rng = np.random.default_rng(seed)
    n, step = 720_000, 2.5e6
    t = np.arange(n) * step + rng.uniform(-0.1, 0.1, n) * step
    t[300_000:348_000] += rng.uniform(-1.0, 1.0, 48_000) * step
    keep = rng.random(n) >= 0.01
    keep[300_000:348_000] &= rng.random(48_000) >= 0.03
    st = np.sort((10**18 + t).astype(np.int64)[keep])
    _, _, tm = check_timing(st, np.arange(n, dtype=float)[keep])
    assert tm["other_rate_dropped"] == 0 and tm["other_periods"] == []
    assert abs(tm["nominal_step_ns"] / step - 1) < 1e-6
    from gyro_allan.io.timing import _block_coherence, locked_period
    # the stretch's phase does run off (what the other-rate test reads first)
    locked, c2 = locked_period(st, step)
    coherence = _block_coherence(st, locked, (st.size - 1) // 4096)
    assert np.any(coherence < min(0.5 * np.sqrt(c2), 0.14))


@pytest.mark.parametrize("sensor_hz, published_hz", [(100.0, 250.0), (100.0, 350.0), (200.0, 430.0)])
def test_the_latest_sample_published_on_a_faster_timer_is_held_and_analysed_at_the_sensors_rate(sensor_hz, published_hz):
    # a driver that publishes the latest 100 Hz sample on a 250 Hz timer holds each for 2 or
    # 3 messages: not one length, so it was not held, and the record was analysed at 250 Hz
    # (a file: N 6 % low, outside its interval; a bag: every sample taken for motion)
    from gyro_allan.io.timing import held_samples, held_text
    rng = np.random.default_rng(37)
    n = int(600 * sensor_hz)
    y = rng.standard_normal((n, 3))
    m = int(600 * published_hz)
    t_pub = np.arange(m) / published_hz
    idx = np.floor(t_pub * sensor_hz + 1e-9).astype(int)
    starts, p = held_samples([y[idx]])
    assert p == pytest.approx(published_hz / sensor_hz, rel=1e-3) and np.array_equal(idx[starts], np.arange(n))
    st = (10**18 + t_pub * 1e9).astype(np.int64)
    s, v, tm = check_timing(st, y[idx])
    assert np.array_equal(v, y) and tm["held_dropped"] == m - n
    assert abs(tm["nominal_step_ns"] * sensor_hz / 1e9 - 1) < 1e-6, tm["nominal_step_ns"]
    text = held_text(tm, "imu")
    assert f"for {int(p)} or {int(p) + 1} messages in a row" in text and f"analysed at {sensor_hz:g} Hz" in text
    # chance repeats of a quantised signal come in runs of geometric length, most often 1
    coarse = np.round(rng.standard_normal(50_000) / 3.0)
    assert np.mean(coarse[1:] == coarse[:-1]) > 0.6 and held_samples([coarse]) is None


def test_the_finite_check_reads_a_bags_column_major_channels_without_copying_them():
    """finite_messages' flat sum raveled a column-major (n, 3) channel in C order: a copy of
    it, 52 MB of a 3 h 200 Hz bag's peak for gyro and accel. In memory order it is a view."""
    import tracemalloc

    from gyro_allan.io.timing import finite_messages

    n = 400_000
    g = np.asfortranarray(np.random.default_rng(0).standard_normal((n, 3)))
    tracemalloc.start()
    try:
        assert finite_messages((g, g)) is None
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 0.1 * g.nbytes, peak
    g[7, 1] = np.nan                                  # and the check still finds a non-finite value
    mask = finite_messages((g,))
    assert mask is not None and not mask[7] and mask.sum() == n - 1


def _quantised(n, lsb_over_sd, seed):
    rng = np.random.default_rng(seed)
    y = rng.standard_normal(n) + np.cumsum(rng.standard_normal(n)) * 1e-3 + rng.uniform()
    return np.round(y / lsb_over_sd)


def test_a_stuck_output_is_dropped_as_a_gap_and_a_quantisers_own_repeats_are_not():
    """A serial link that stalls while the driver republishes its last sample, or a driver
    that zero-fills, repeats one value in every channel: those repeats were analysed as
    samples. They are gaps now (stuck_messages); a quantised output's chance repeats are not
    (thresholds chosen on seeds 0-19 by hand, these are fresh ones)."""
    from gyro_allan.io.timing import stuck_messages, stuck_text

    rng = np.random.default_rng(40)
    n = 200_000
    st = 1_700_000_000_000_000_000 + np.arange(n, dtype=np.int64) * 10_000_000
    g, a = rng.standard_normal((n, 3)) * 0.01, rng.standard_normal((n, 3)) * 0.02 + [0, 0, 9.8]
    g[50_001:50_300], a[50_001:50_300] = g[50_000], a[50_000]          # the last sample republished
    g[120_000:122_000], a[120_000:122_000] = 0.0, 0.0                  # zero-filled
    g[180_001:180_060], a[180_001:180_060] = g[180_000], a[180_000]    # 60 messages: just over the minimum
    s, g2, a2, rep = check_timing(st, g, a)
    assert rep["stuck_dropped"] == 299 + 1999 + 59 and rep["stuck_runs"] == 3 and rep["stuck_longest"] == 2000
    assert rep["stuck_at"] == [50_001, 120_001, 180_001]
    assert rep["gaps"] == 3 and [b for _, b in rep["segments"]][:3] == [50_001, 120_001 - 299, 180_001 - 299 - 1999]
    assert "up to 2000 messages in a row (3 run(s)" in stuck_text(rep, "/imu")
    assert s.size == n - rep["stuck_dropped"] and not np.any(np.all(np.diff(g2, axis=0) == 0, axis=1)[:-1] &
                                                              np.all(np.diff(g2, axis=0)[1:] == 0, axis=1))
    # 49 repeats are no stall; a channel that never changes (an axis the IMU does not fill) decides nothing
    quiet = rng.standard_normal((n, 3)) * 0.01
    quiet[:, 0] = 0.0
    quiet[7_001:7_049] = quiet[7_000]
    assert stuck_messages((quiet,)) is None
    # quantised outputs, fine to 20x coarser than their noise, with a drifting bias: no stall
    for ratio in (0.1, 0.5, 1.0, 2.0, 5.0, 10.0, 20.0):
        for seed in range(100, 105):
            assert stuck_messages((_quantised(400_000, ratio, seed),)) is None, (ratio, seed)
    # a stall in a finely quantised output is found
    q = _quantised(400_000, 0.5, 105)
    q[300_001:300_400] = q[300_000]
    assert stuck_messages((q,))[1].tolist() == [300_001]
    # held samples (each published twice) are more than half repeats and are not judged: a stall
    # among them is one long run of the held sample, whose repeats the held step drops, so it is
    # a gap there, counted among the held repeats
    held = np.repeat(rng.standard_normal((n // 2, 3)) * 0.01, 2, axis=0)
    held[100_000:100_800] = held[99_999]
    s, h2, rep = check_timing(st, held)
    assert rep["stuck_dropped"] == 0 and rep["held"]["repeats"] == 2 and rep["nominal_step_ns"] == 20_000_000
    assert rep["gaps"] == 1 and rep["gaps_at"] == [49_999] and rep["held_dropped"] == 100_400   # 99 600 samples kept
