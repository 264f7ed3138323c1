"""Stamps to uniform segments: the one definition of a gap, the sample rate and disorder.

A step between consecutive stamps longer than GAP_FACTOR nominal periods is a gap (the
recorder counts with it live, the analysis splits the record at it). The Allan
estimator needs uniform sampling, so a record is a list of gap-free segments; every
segment is used (core.allan pools them), none is stitched across a gap.

The nominal period is the median positive step in the order the stamps were stored: two
stretches whose stamps overlap (a device clock that restarted) would, once sorted,
interleave and halve the median step, i.e. double the inferred rate. Such a record is
refused with one line; stretches that are merely stored out of order are sorted.
"""

from __future__ import annotations

import numpy as np

from gyro_allan.errors import InputError

#: a step above this many nominal periods is a gap
GAP_FACTOR = 1.5


def gap_mask(step_ns: np.ndarray, nominal_step_ns: float) -> np.ndarray:
    """True where a stamp step is a gap (longer than GAP_FACTOR nominal periods)."""
    return np.asarray(step_ns) > GAP_FACTOR * nominal_step_ns


def nominal_step(stamp_ns: np.ndarray, step_ns: np.ndarray | None = None) -> float:
    """The nominal period, ns: the median positive step in stored order (0 when none);
    step_ns: np.diff(stamp_ns) when the caller has it."""
    step = np.diff(stamp_ns) if step_ns is None else step_ns
    forward = step[step > 0]
    # forward is this function's own copy: the median may reorder it (no second copy)
    return float(np.median(forward, overwrite_input=True)) if forward.size else 0.0


def _between(gaps: np.ndarray, n: int) -> list[tuple[int, int]]:
    """[start, stop) of the runs of n samples between the gaps after samples ``gaps``."""
    if n == 0:
        return []
    edges = np.concatenate(([0], gaps + 1, [n]))
    return [(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:])]


#: stamps per chunk of check_timing's passes over an ordered record
_CHUNK = 1 << 20


def _ordered_steps(stamp_ns: np.ndarray, chunk: int = _CHUNK) -> tuple[bool, float]:
    """(every step positive, the nominal step) of stored stamps, in chunks.

    The median needs every step at once: it partitions them as int32 (4 B a step; a step
    beyond 2^31 - 1 ns is clipped there, which leaves a median below that unchanged), so
    a 36 M-message record holds no int64 step array beside its samples."""
    n = stamp_ns.size
    steps = np.empty(max(0, n - 1), np.int32)
    big = np.iinfo(np.int32).max
    for a in range(0, n - 1, chunk):
        d = np.diff(stamp_ns[a:a + chunk + 1])
        if d.min() <= 0:
            return False, 0.0
        np.minimum(d, big, out=d)
        steps[a:a + d.size] = d
    if not steps.size:
        return True, 0.0
    nominal = float(np.median(steps, overwrite_input=True))
    if 2 * nominal >= big:      # a middle step may be clipped (a period above ~1 s): exactly, in int64
        return True, nominal_step(stamp_ns)
    return True, nominal


def _gaps_and_jitter(stamp_ns: np.ndarray, nominal: float, chunk: int = _CHUNK) -> tuple[np.ndarray, float, float]:
    """(gap positions, gap seconds, relative jitter of the steps that are not gaps) of sorted,
    unique stamps, in chunks. The jitter is that of the steps between gaps: a gap is
    reported as a gap, and the analysed segments lie between gaps, so their steps are what
    the Allan estimator sees."""
    gaps, gap_ns, total, count = [], 0.0, 0.0, 0
    for a in range(0, stamp_ns.size - 1, chunk):
        d = np.diff(stamp_ns[a:a + chunk + 1])
        mask = gap_mask(d, nominal) if nominal > 0 else np.zeros(d.size, bool)
        g = np.flatnonzero(mask)
        gaps.append(g + a)
        gap_ns += float(np.sum(d[g] - nominal))
        total += float(np.sum(d[~mask], dtype=np.float64))
        count += d.size - g.size
    gap_at = np.concatenate(gaps) if gaps else np.zeros(0, np.int64)
    if not count or nominal <= 0:
        return gap_at, gap_ns * 1e-9, 0.0
    mean, ss = total / count, 0.0
    for a in range(0, stamp_ns.size - 1, chunk):
        d = np.diff(stamp_ns[a:a + chunk + 1]).astype(np.float64)
        d[gap_mask(d, nominal)] = mean
        d -= mean
        ss += float(d @ d)
    return gap_at, gap_ns * 1e-9, float(np.sqrt(ss / count) / nominal)


def check_timing(stamp_ns: np.ndarray, *channels: np.ndarray, show: int = 5, source: str = "the stamps"):
    """Sort by stamp, drop exact duplicate stamps, find the gaps and the uniform segments.

    Returns (stamp_ns, *channels, report): report holds counts and the first ``show``
    positions (indices into the record as stored) of each finding, and ``segments``, the
    gap-free [start, stop) index pairs of the returned arrays.
    """
    n = stamp_ns.size
    ordered, nominal = _ordered_steps(stamp_ns)
    if ordered:
        # already in order and unique (the usual case): no copies of big arrays, steps in chunks
        s, chans = stamp_ns, list(channels)
        back = order = dup = np.zeros(0, np.int64)
        gaps, gap_s, jitter = _gaps_and_jitter(s, nominal)
    else:
        step = np.diff(stamp_ns)
        back = np.flatnonzero(step < 0)
        # the nominal period from the order of storage (see the module docstring)
        nominal = nominal_step(stamp_ns, step)
        order = np.argsort(stamp_ns, kind="stable")
        s = stamp_ns[order]
        dup = np.flatnonzero(np.diff(s) == 0) + 1
        keep = np.ones(n, bool)
        keep[dup] = False
        s = s[keep]
        chans = [c[order][keep] for c in channels]
        d = np.diff(s)
        jumps = np.flatnonzero(step < -GAP_FACTOR * nominal) if nominal > 0 else np.zeros(0, int)
        interleaved = int(np.sum(d <= 0.5 * nominal)) if nominal > 0 else 0
        if jumps.size and interleaved > max(3, n // 1000):
            i = int(jumps[0])
            raise InputError(
                f"{source} go back {(stamp_ns[i] - stamp_ns[i + 1]) * 1e-9:.3f} s at message {i + 1} into time "
                f"already covered ({interleaved} samples would interleave, halving the period): a clock "
                f"restarted, and no sample rate can be inferred — re-stamp the recording (e.g. --stamps "
                f"receive) or analyse the stretches before and after message {i + 1} separately")
        gaps, gap_s, jitter = _gaps_and_jitter(s, nominal)
    segs = _between(gaps, s.size)
    lengths = [b - a for a, b in segs]
    report = {
        "messages": int(n), "used": int(s.size), "median_step_ns": nominal,
        "out_of_order": int(back.size), "out_of_order_at": (back + 1)[:show].tolist(),
        "duplicates_dropped": int(dup.size), "duplicates_at": (order[dup][:show].tolist() if dup.size else []),
        "gaps": int(gaps.size), "gaps_at": gaps[:show].tolist(),
        "gap_seconds": gap_s, "step_jitter_relative": jitter, "non_uniform": bool(jitter > 0.05),
        "segments": segs, "longest_segment_samples": max(lengths) if lengths else 0,
    }
    return (s, *chans, report)
