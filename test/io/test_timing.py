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
