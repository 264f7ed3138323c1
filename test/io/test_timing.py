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
