"""Stamps to uniform segments: the one definition of a gap, the sample rate and disorder.

Stamps on a clock's grid (the usual case): a step between consecutive stamps longer than
GAP_FACTOR nominal periods is a gap (the recorder counts with it live, the analysis splits
the record at it). Stamps that jitter (a driver that stamps on arrival; over
_JITTERED_SHARE of the steps off the median by more than _OFF_GRID): a gap is where
samples are missing. While the jitter leaves the sample clock's phase readable (under
about half a period: locked_period), each stamp's sample index is read off it (lattice)
and a gap is where the index skips. Otherwise, and in the recorder's live count
(StampStream), a gap is where the stamps' phase against a uniform clock,
r_k = t_k - t_0 - k T, steps up by at least half a period and stays (phase_gaps); a late stamp makes a long step
and a short one and no lasting step, so it is jitter, reported as such, and stamps less
than a period behind the one before stay in recorded order. Before that test, stamps
jittering by +-0.3 periods cut 10 min at 400 Hz into 3552 "segments" of at most 1.2 s, and
+-0.6 periods reordered 3301 samples, put the rate 0.9 % low and was refused as "record
longer without interruption". The Allan
estimator needs uniform sampling, so a record is a list of gap-free segments; every
segment is used (core.allan pools them), none is stitched across a gap.

The nominal period is the median positive step in the order the stamps were stored (for
jittered stamps, the slope of the stamps on their sample index, or between gaps:
SegmentSlope): two stretches whose stamps
overlap (a device clock that restarted) would, once sorted, interleave and halve the
median step, i.e. double the inferred rate. Such a record is refused with one line;
stretches that are merely stored out of order are sorted.
"""

from __future__ import annotations

import math

import numpy as np

from gyro_allan.errors import InputError

#: a step above this many nominal periods is a gap (of stamps on a clock's grid)
GAP_FACTOR = 1.5
#: stamps on each side of a split whose mean phase must step by half a period (jittered stamps)
PHASE_WINDOW = 32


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


#: a step more than this far (relative) from the median step is off the clock's grid
_OFF_GRID = 0.05
#: ... and stamps with more such steps than this share jitter: their nominal period is
#: the median over NOMINAL_WINDOW stamps, not the median step
_JITTERED_SHARE = 0.25
NOMINAL_WINDOW = 64


def jittered_nominal(stamp_ns: np.ndarray, median_step: float, chunk: int = _CHUNK) -> float | None:
    """The nominal period of stamps that jitter, ns, or None when they sit on a clock's grid.

    Stamps sit on a grid when at most _JITTERED_SHARE of the steps that are not gaps (up to
    GAP_FACTOR periods) lie over _OFF_GRID from the median step. Otherwise the median step
    is biased (a step that goes back is dropped from it: +-0.6 periods of jitter put it
    0.9 % long, one realisation) or wrong (stamps rounded to 1 ms at 400 Hz: 3 ms), and the
    period is the median of (t[k+w] - t[k]) / w over disjoint windows of w = NOMINAL_WINDOW
    stamps: jitter enters it divided by w, a gap only the windows that hold one; lost
    samples lengthen it by about their share. It starts _nominal_and_gaps."""
    n = stamp_ns.size
    if median_step <= 0 or n < 4 * NOMINAL_WINDOW:
        return None
    off = total = 0
    for a in range(0, n - 1, chunk):
        d = np.diff(stamp_ns[a:a + chunk + 1]).astype(np.float64)
        d = d[d <= GAP_FACTOR * median_step]
        off += int(np.count_nonzero(np.abs(d - median_step) > _OFF_GRID * median_step))
        total += d.size
    if not total or off <= _JITTERED_SHARE * total:
        return None
    ends = stamp_ns[::NOMINAL_WINDOW]
    return float(np.median(np.diff(ends).astype(np.float64))) / NOMINAL_WINDOW


def phase_gaps(stamp_ns: np.ndarray, nominal: float, w: int = PHASE_WINDOW, chunk: int = _CHUNK) -> np.ndarray:
    """_phase_gaps in chunks of stamps (with 2 w + 2 stamps of context on each side, all that
    one split's test and placement read; the phase's offset cancels in them), so a 36 M-stamp
    record needs no seven float64 arrays of its length."""
    n = stamp_ns.size
    pad = 2 * w + 2
    found = []
    for a in range(0, n, chunk):
        lo, hi = max(0, a - pad), min(n, a + chunk + pad)
        g = _phase_gaps(stamp_ns[lo:hi], nominal, w) + lo
        found.append(g[(g >= a) & (g < a + chunk)])
    return np.concatenate(found) if found else np.zeros(0, np.int64)


def _phase_gaps(stamp_ns: np.ndarray, nominal: float, w: int = PHASE_WINDOW) -> np.ndarray:
    """The gaps of jittered stamps: where the phase r_k = t_k - t_0 - k T steps up for good.

    The phase is read at the stamps that step forward (_forward: every stamp, unless the
    stamp clock is coarser than the period and stamps repeat; then the first stamp of each
    tick, late by under a period, where a repeated stamp is late by up to the clock's
    resolution). D_i = mean(r over the w such stamps after split i) - mean(r over the w
    before) (running sums, O(n); fewer stamps at the record's ends) peaks at a loss of m
    samples with height m T, and against per-stamp jitter of sd s scatters by s sqrt(2 / w)
    (0.09 T at w = 32 and +-0.6 T); a gap is a peak of at least T/2 that is the largest
    within w/2. It is then placed at the split of those stamps within w/2 that leaves the
    fewest on the wrong side of the two levels' midpoint (a stamp late by more than half a
    period can make the longer step), before the forward stamp after it."""
    n = stamp_ns.size
    if n < 2 * w or nominal <= 0:
        return np.zeros(0, np.int64)
    k = _forward(stamp_ns)
    m = k.size
    if m < 2 * w:
        return np.zeros(0, np.int64)
    t = stamp_ns if m == n else stamp_ns[k]          # every stamp forward: no gather
    r = (t - t[0]).astype(np.float64)
    r -= (k - k[0]) * nominal
    c = np.concatenate(([0.0], np.cumsum(r)))
    split = np.arange(m - 1)                          # after forward stamp i
    lo = np.maximum(split + 1 - w, 0)
    hi = np.minimum(split + 1 + w, m)
    d = (c[hi] - c[split + 1]) / (hi - split - 1) - (c[split + 1] - c[lo]) / (split + 1 - lo)
    half = w // 2
    from scipy.ndimage import maximum_filter1d     # O(n) running max (a window view's max: O(n w))
    # near the record's ends a side holds fewer than w stamps, and D scatters by
    # sqrt(1/n_before + 1/n_after) instead of sqrt(2/w): the threshold grows with it (a
    # stamp early by half a period was a gap after the first stamp, one realisation)
    scatter = np.sqrt((1.0 / (hi - split - 1) + 1.0 / (split + 1 - lo)) * (w / 2.0))
    peak = (d >= 0.5 * nominal * scatter) & (d >= maximum_filter1d(d, 2 * half + 1, mode="constant",
                                                                    cval=-np.inf))
    at = np.flatnonzero(peak)
    if at.size > 1:                                  # a flat top: its first stamp
        at = at[np.concatenate(([True], np.diff(at) > half))]
    out = at.copy()
    for i, g in enumerate(at):
        a, b = max(g + 1 - w - half, 0), min(g + 1 + w + half, m)
        seg = r[a:b]
        mid = 0.5 * ((c[min(g + 1 + w, m)] - c[g + 1]) / (min(g + 1 + w, m) - g - 1)
                     + (c[g + 1] - c[max(g + 1 - w, 0)]) / (g + 1 - max(g + 1 - w, 0)))
        above = seg > mid
        # wrong side for a split after stamp j: above before it, below after it
        wrong_before = np.concatenate(([0], np.cumsum(above)))
        wrong_after = np.concatenate((np.cumsum((~above)[::-1])[::-1], [0]))
        cand = np.arange(max(g - half, a), min(g + half, b - 2) + 1)
        cost = wrong_before[cand - a + 1] + wrong_after[cand - a + 1]
        best = cand[cost == cost.min()]
        out[i] = best[np.argmax(t[best + 1] - stamp_ns[k[best + 1] - 1])]     # ties: the longest step
    return np.unique(k[out + 1] - 1)        # the gap: before the forward stamp after the split


def _forward(stamp_ns: np.ndarray) -> np.ndarray:
    """Indices of the stamps that step forward from the one before (the first stamp too):
    all of them, unless stamps repeat or step back (then those are left out)."""
    fwd = np.empty(stamp_ns.size, bool)
    fwd[0] = True
    np.greater(stamp_ns[1:], stamp_ns[:-1], out=fwd[1:])
    return np.flatnonzero(fwd)


class SegmentSlope:
    """The period of jittered stamps, ns: the least-squares slope of stamp on sample index
    with an intercept per gap-free segment, pooled (sum S_xy / sum S_xx), fed stamp batches
    in order (check_timing's chunks, the recorder's messages). The mean step between gaps,
    span over steps, leans on each segment's two end stamps, and those are biased where
    stamps repeat (the tick that holds the sample before a loss is more likely a long
    one): between the same gaps, 0.1 % lost, it put the period up to 1.7e-3 short under a
    4 ms clock at 1 kHz (+-0.2 periods of jitter), 1.1e-3 under 15.6 ms at 200 Hz, where the
    slope is within 2.0e-5 (bench_timing's stamps, seeds 0-4, 10 min, by hand); the slope
    weighs a segment's ends by ~6/L of its span. x and y count from the segment's first
    stamp (float64 is exact there)."""

    def __init__(self) -> None:
        self._sxx = self._sxy = 0.0                 # the finished segments'
        self._cur = np.zeros(5)                     # the open segment's n, sum x, y, xx, xy
        self._t0 = 0                                # its first stamp

    def add(self, stamps: np.ndarray, new: np.ndarray) -> None:
        """stamps (ns) in order; new[i]: a gap before stamps[i] (a segment begins there)."""
        if not stamps.size:
            return
        ids = np.cumsum(new)                        # piece 0 goes on with the open segment
        m = int(ids[-1]) + 1
        starts = np.concatenate(([0], np.flatnonzero(new)))
        if new[0]:
            starts = starts[1:]
        if ids[0]:                                  # the open segment ends before this batch
            self._close()
            ids -= 1
            m -= 1
        base_n = np.zeros(m)
        base_n[0] = self._cur[0] if self._cur[0] else 0.0
        base_t = stamps[starts].copy()
        if self._cur[0]:
            base_t[0] = self._t0
        x = (np.arange(stamps.size) - starts[ids]) + base_n[ids]
        y = (stamps - base_t[ids]).astype(np.float64)
        length = np.diff(np.concatenate((starts, [stamps.size]))).astype(np.float64)
        # a piece's x runs base .. base + L - 1: its count, sum and sum of squares in closed form
        sums = np.array([length, length * base_n + length * (length - 1) / 2,
                         np.bincount(ids, weights=y, minlength=m),
                         length * base_n ** 2 + base_n * length * (length - 1)
                         + (length - 1) * length * (2 * length - 1) / 6,
                         np.bincount(ids, weights=x * y, minlength=m)])
        if not self._cur[0]:
            self._t0 = int(stamps[0])
        for p in range(m):
            if p:
                self._close()
                self._t0 = int(base_t[p])
            self._cur += sums[:, p]

    def _close(self) -> None:
        n, sx, sy, sxx, sxy = self._cur
        if n > 1:
            self._sxx += sxx - sx * sx / n
            self._sxy += sxy - sx * sy / n
        self._cur = np.zeros(5)

    @property
    def period_ns(self) -> float:
        """The slope so far (0 before a segment holds two stamps)."""
        n, sx, sy, sxx, sxy = self._cur
        den = self._sxx + (sxx - sx * sx / n if n > 1 else 0.0)
        num = self._sxy + (sxy - sx * sy / n if n > 1 else 0.0)
        return num / den if den > 0 else 0.0


def _segment_period(stamp_ns: np.ndarray, gaps: np.ndarray, chunk: int = _CHUNK) -> float:
    """SegmentSlope of a whole record, in chunks."""
    fit = SegmentSlope()
    for a in range(0, stamp_ns.size, chunk):
        b = min(stamp_ns.size, a + chunk)
        new = np.zeros(b - a, bool)
        g = gaps[(gaps >= a - 1) & (gaps < b - 1)] - a + 1
        new[g] = True
        fit.add(stamp_ns[a:b], new)
    return fit.period_ns


#: stamps summed per phasor in each pass of locked_period: each pass needs the last one's
#: period within 1/(2 w (1 + share lost)) and leaves it ~16x closer
_LOCK_WINDOWS = (1, 16, 256, 4096)
#: the phase lock needs coherence^2 sqrt(pairs read) over this (its first pass's phase then
#: scatters by ~1/20 rad by the estimator's variance, where the second pass tolerates ~1/4;
#: a wrong lock fails _lock's coherence test, or lattice's collisions) ...
_LOCK_MIN_SNR = 20.0
#: ... and a coherence^2 over this (jitter of sd ~0.25 period or less), read on at least
#: this share of the steps (steps forward by up to 3 periods)
_LOCK_MIN_COHERENCE2 = 0.02
_LOCK_MIN_PAIRS = 0.25
#: stamps (centred) whose mean phasor is the local phase of the sample clock in lattice()
LATTICE_WINDOW = 256
#: lattice() is refused when more than this share of steps land on an index already taken
_LATTICE_COLLISIONS = 1e-3


#: the sample clock's phase is locked onto only while at most this share of stamps repeat
_LOCK_MAX_REPEATED = 0.1


def _repeated_share(stamp_ns: np.ndarray, chunk: int = _CHUNK) -> float:
    """The share of steps that repeat the stamp before (a stamp clock coarser than the
    period repeats 1 - period/tick of them), in chunks."""
    same = sum(int(np.count_nonzero(np.diff(stamp_ns[a:a + chunk + 1]) == 0))
               for a in range(0, stamp_ns.size - 1, chunk))
    return same / max(stamp_ns.size - 1, 1)


def locked_period(stamp_ns: np.ndarray, nominal: float, chunk: int = _CHUNK) -> tuple[float | None, float]:
    """(period ns, coherence^2) of jittered stamps by locking onto the phase of their sample
    clock, which samples that are lost do not move; the period is None when the phase is
    too faint to lock onto (coherence^2 under _LOCK_MIN_COHERENCE2 or, for the record's
    length, _LOCK_MIN_SNR).

    Each stamp is a phasor z_k = exp(2 pi i t_k / T0). Stamps t_k = a + n_k T + e_k (n_k
    the sample's index, lost samples skipped) advance its phase by 2 pi (1/T0 - 1/T) per ns
    whatever n_k is, so the angle of sum Z_{j+1} conj(Z_j) over sums Z_j of w consecutive
    phasors, divided by 2 pi times their mean spacing, is 1/T0 - 1/T (the pulse-pair
    frequency estimator, Kay 1989, on the stamps' phasors); pairs spaced over 3 w periods
    (gaps) are left out. Passes with w = 1, 16, 256, 4096 each start from the last. The
    windows' median (jittered_nominal) is long by about the share lost (4.8 % at 5 % lost,
    one realisation), which the phase of the gaps' detector (phase_gaps) could not
    survive. Coherence^2: |mean z_{k+1} conj(z_k)| over steps of up to 3 periods,
    |E exp(2 pi i e/T)|^2 for jitter e (0.02 for uniform +-0.42 periods, 0 for +-0.5).
    The period stands only when the last pass's sums stay coherent (_lock); when they do
    not, the passes are redone with the steps' mean turn in the first, and else None."""
    period, c2, ok = _lock(stamp_ns, nominal, False, chunk)
    if period is not None and not ok:
        # stamps late by a sawtooth (each sample's first message on a faster timer)
        # mislead the phasors' first pass; the steps' mean turn does not
        period, _, ok = _lock(stamp_ns, nominal, True, chunk)
    return (period if ok else None), c2


def _lock(stamp_ns: np.ndarray, nominal: float, mean_turns: bool, chunk: int = _CHUNK
          ) -> tuple[float | None, float, bool]:
    """locked_period's passes: (period, coherence^2, locked), period None when the phase is
    too faint. mean_turns: single stamps' passes (three of them, as wrapped turns shrink
    it) take the mean of the steps' phase turns, not the angle of their phasors' sum,
    which stamps late by a sawtooth bias (a 200 Hz sample's first message on a 430 Hz
    timer: 85 % of the steps turn by -0.44 rad, 15 % by +2.48; the angle of the sum is
    -0.39 rad, the mean 0; by hand), but which jitter wrapping past half a period shrinks and
    scatters (+-0.4 periods, 5 % lost: a lock 6 % off). Locked: the last pass's sums of up
    to LATTICE_WINDOW phasors keep at least half the coherence^2 (w^2 c2 per pair; a wrong
    lock's sums add up like noise, w per pair); longer sums lose the coherence of an offset
    that drifts (+-3 periods three times over 10 min), and only refine the period."""
    n = stamp_ns.size
    f = 1.0 / nominal
    t0 = int(stamp_ns[0])
    c2, ok = 0.0, False
    for w in ((1, 1) if mean_turns else ()) + _LOCK_WINDOWS:
        m = n // w
        if m < 3:
            if w == 1:
                return None, 0.0, False
            break
        step = max(1, chunk // w) * w
        p, dt_sum, pairs, turns = 0j, 0.0, 0, 0.0
        prev = None
        limit = 3.0 * w / f
        for a in range(0, m * w, step):
            x = (stamp_ns[a:min(a + step, m * w)] - t0).astype(np.float64)
            tc = x.reshape(-1, w).mean(axis=1)
            x *= f
            x -= np.floor(x)            # the phase in cycles, exact to ~1e-9 over days
            z = np.exp(2j * np.pi * x).reshape(-1, w).sum(axis=1)
            if prev is not None:
                z, tc = np.concatenate(([prev[0]], z)), np.concatenate(([prev[1]], tc))
            d = np.diff(tc)
            ok_pairs = (d > 0) & (d <= limit)     # a repeated stamp (a coarse clock) says nothing of the phase
            prod = (z[1:] * np.conj(z[:-1]))[ok_pairs]
            p += np.sum(prod)
            if w == 1 and mean_turns:
                turns += float(np.sum(np.angle(prod)))
            dt_sum += float(np.sum(d[ok_pairs]))
            pairs += int(np.count_nonzero(ok_pairs))
            prev = (z[-1], tc[-1])
        if not pairs or p == 0 or dt_sum <= 0:
            if w == 1:
                return None, 0.0, False
            break
        if w == 1 and not c2:
            # judged on the pairs it reads: under a clock coarser than the period the steps
            # are 0 or a tick (over 3 periods), and the few left (a splice) had coherence 1
            c2 = abs(p) / pairs
            if pairs < _LOCK_MIN_PAIRS * (n - 1) or c2 < _LOCK_MIN_COHERENCE2 or c2 * np.sqrt(pairs) < _LOCK_MIN_SNR:
                return None, c2, False
        if w <= LATTICE_WINDOW:         # longer sums also lose a drifting offset's coherence
            ok = w == 1 or abs(p) / pairs >= 0.5 * w * w * c2
        turn = turns / pairs if (w == 1 and mean_turns) else float(np.angle(p))
        f -= turn / (2.0 * np.pi * dt_sum / pairs)
    return 1.0 / f, c2, ok


def lattice(stamp_ns: np.ndarray, period: float, w: int = LATTICE_WINDOW, chunk: int = _CHUNK
            ) -> tuple[np.ndarray, float] | None:
    """(gaps, period ns) of jittered stamps from the sample index of every stamp, or None
    when the jitter is too large for an index to be read off each stamp.

    The sample clock's local phase is the angle of the mean phasor exp(2 pi i t/T) of the
    w stamps around each stamp, unwrapped along the record (it follows a slow drift of the
    stamps' offset); a stamp's index is round((t - t_0)/T - phase / 2 pi), exact while its
    jitter about the local phase is under half a period. A gap is where the index steps
    by 2 or more: every lost sample is found, however close to the next (the phase steps
    of phase_gaps merge two losses within PHASE_WINDOW / 2 stamps into one, so at 5 %
    lost 3 in 4 losses stayed inside segments and the slope put the period 2.7 % long,
    one realisation). A stamp rounded into its neighbour's index beside an empty one is
    moved into it; when more than _LATTICE_COLLISIONS of the steps still do not advance,
    None. The period is the least-squares slope of the stamps on their index (all of the
    record, not segment by segment: the gaps' lengths are known)."""
    n = stamp_ns.size
    if n < 2 * w:
        return None
    t0 = int(stamp_ns[0])
    found, collisions = [], 0
    sums = np.zeros(5)              # count, sum k, sum r, sum k^2, sum k r; r = t - t_0 - k T
    for a, b, kk in _index_chunks(stamp_ns, period, w, chunk):
        dn = np.diff(kk)
        base = b - kk.size
        found.append(np.flatnonzero(dn >= 2) + base)
        collisions += int(np.count_nonzero(dn <= 0))
        ks = kk[kk.size - (b - a):]
        r = (stamp_ns[a:b] - t0).astype(np.float64) - ks * period
        sums += (ks.size, ks.sum(), r.sum(), ks @ ks, ks @ r)
    if collisions > _LATTICE_COLLISIONS * (n - 1):
        return None
    cnt, sk, sr, skk, skr = sums
    den = skk - sk * sk / cnt
    return np.concatenate(found), period + ((skr - sk * sr / cnt) / den if den > 0 else 0.0)


def _index_chunks(stamp_ns: np.ndarray, period: float, w: int = LATTICE_WINDOW, chunk: int = _CHUNK):
    """lattice's sample index of each stamp, counted from stamp_ns[0], in chunks: yields
    (a, b, kk), kk the indices of stamps a..b-1 with, after the first chunk, the last
    chunk's final index before them (the step into a is then kk[1] - kk[0])."""
    n = stamp_ns.size
    t0 = int(stamp_ns[0])
    prev_k = prev_phase = None
    for a in range(0, n, chunk):
        b = min(n, a + chunk)
        lo, hi = max(0, a - w), min(n, b + w)
        x = (stamp_ns[lo:hi] - t0).astype(np.float64) / period
        c = np.concatenate(([0j], np.cumsum(np.exp(2j * np.pi * (x - np.floor(x))))))
        i = np.arange(a - lo, b - lo)
        phase = np.unwrap(np.angle(c[np.minimum(i + w // 2 + 1, hi - lo)] - c[np.maximum(i - w // 2, 0)]))
        if prev_phase is not None:          # continue the last chunk's unwrapped phase
            phase += 2.0 * np.pi * np.round((prev_phase - phase[0]) / (2.0 * np.pi))
        k = np.rint(x[i] - phase / (2.0 * np.pi))
        kk = k if prev_k is None else np.concatenate(([prev_k], k))
        for late in (True, False):          # a stamp rounded onto its neighbour's index, beside a hole
            dn = np.diff(kk)
            same = np.flatnonzero(dn[1:-1] == 0) + 1
            if late:
                j = same[dn[same - 1] >= 2]
                kk[j] -= 1                  # stamp j late: into the index before it
            else:
                j = same[dn[same + 1] >= 2]
                kk[j + 1] += 1              # stamp j + 1 early: into the index after it
        yield a, b, kk
        prev_k, prev_phase = kk[-1], phase[-1]


def _gaps_and_jitter(stamp_ns: np.ndarray, nominal: float, jittered: bool = False, chunk: int = _CHUNK,
                     known: tuple[np.ndarray, float] | None = None) -> tuple[np.ndarray, float, float, float]:
    """(gap positions, gap seconds, relative jitter of the steps that are not gaps, their
    mean step in ns, for jittered stamps SegmentSlope's period) of ordered stamps, in
    chunks. Stamps on a clock's grid: every step over GAP_FACTOR periods is a gap;
    jittered stamps: where the phase steps (phase_gaps), or ``known``: (gaps, period) the
    caller found (lattice(), or phase_gaps at a locked period). The jitter is that of the steps between gaps: a gap is reported as a gap, and
    the analysed segments lie between gaps, so their steps are what the Allan estimator
    sees."""
    if known is not None:
        gap_at = known[0]
    elif jittered:
        gap_at = phase_gaps(stamp_ns, nominal)
    else:
        found = []
        for a in range(0, stamp_ns.size - 1, chunk):
            d = np.diff(stamp_ns[a:a + chunk + 1])
            found.append(np.flatnonzero(gap_mask(d, nominal)) + a if nominal > 0 else np.zeros(0, np.int64))
        gap_at = np.concatenate(found) if found else np.zeros(0, np.int64)
    gap_step = (stamp_ns[gap_at + 1] - stamp_ns[gap_at]).astype(np.float64)
    gap_ns = float(np.sum(gap_step - nominal))
    count = stamp_ns.size - 1 - gap_at.size
    total = float(stamp_ns[-1] - stamp_ns[0]) - float(np.sum(gap_step)) if stamp_ns.size > 1 else 0.0
    if not count or nominal <= 0:
        return gap_at, gap_ns * 1e-9, 0.0, nominal
    mean = known[1] if known is not None else _segment_period(stamp_ns, gap_at) if jittered else total / count
    ss = 0.0
    for a in range(0, stamp_ns.size - 1, chunk):
        d = np.diff(stamp_ns[a:a + chunk + 1]).astype(np.float64)
        g = gap_at[(gap_at >= a) & (gap_at < a + d.size)] - a
        d[g] = mean
        d -= mean
        ss += float(d @ d)
    return gap_at, gap_ns * 1e-9, float(np.sqrt(ss / count) / nominal), mean


#: how check_timing found the period (its report's nominal_from)
FROM_MEDIAN = "median step"
FROM_INDEX = "slope of the stamps on their sample index (the steps jitter)"
FROM_LOCK = "phase of the stamps' sample clock (the steps jitter)"
FROM_PHASE_STEPS = "slope of the stamps between gaps (the steps jitter)"


def _nominal_and_gaps(s: np.ndarray, median_step: float, windowed: float | None | bool = False,
                      lock: tuple[float | None, float] | None | bool = False
                      ) -> tuple[float, np.ndarray, float, float, str]:
    """(nominal period ns, gaps, gap seconds, relative step jitter, how: FROM_*) of ordered
    stamps: the median step on a clock's grid; for jittered stamps (jittered_nominal) whose
    sample clock's phase can be read (locked_period), every stamp's sample index (lattice):
    every loss is a gap and the period is the stamps' slope on their index, or when no
    index can be read off each stamp, the locked period and phase_gaps at it; otherwise
    (stamps jitter by about half a period or more, or come from a clock coarser than the
    period) phase_step_period. windowed, lock: jittered_nominal's and locked_period's
    answers (lock None: not tried, the stamps repeat) when the caller has them."""
    if windowed is False:
        windowed = jittered_nominal(s, median_step)
    if windowed is None:
        gaps, gap_s, jitter, _ = _gaps_and_jitter(s, median_step)
        return median_step, gaps, gap_s, jitter, FROM_MEDIAN
    # Not under a stamp clock coarser than the period (stamps repeat): its ticks are a
    # lattice of their own, and the lock can take a fraction of a tick for the period
    # (15.6 ms ticks at 200 Hz, 5 % lost: a third of a tick, 4.2 % long; bench_timing
    # seeds 1, 2), or index ticks that hold two samples but split some twice (2 kHz under
    # 1 ms: up to 27 % more gaps than losses, seeds 5-9)
    if lock is False:
        lock = locked_period(s, windowed) if _repeated_share(s) <= _LOCK_MAX_REPEATED else None
    locked = lock[0] if lock is not None else None
    if locked is not None:
        indexed = lattice(s, locked)
        if indexed is not None:
            gaps, gap_s, jitter, mean = _gaps_and_jitter(s, indexed[1], known=indexed)
            return mean, gaps, gap_s, jitter, FROM_INDEX
        # late stamps in runs (a queue's bursts) keep an index from being read off each
        # stamp, but not the phase: the locked period stands, the gaps are phase steps at it
        # (latency of mean 0.25 periods through a queue, 2 % lost: the slope between those
        # gaps was 0.43 % long, the locked period 1e-8; bench_timing, seeds 0-4)
        gaps, gap_s, jitter, _ = _gaps_and_jitter(s, locked, known=(phase_gaps(s, locked), locked))
        return locked, gaps, gap_s, jitter, FROM_LOCK
    return (*phase_step_period(s, windowed), FROM_PHASE_STEPS)


def phase_step_period(s: np.ndarray, windowed: float) -> tuple[float, np.ndarray, float, float]:
    """(period ns, gaps, gap seconds, relative step jitter) of jittered stamps from the gaps
    phase_gaps finds and the slope of the stamps between them (SegmentSlope: jitter enters
    divided by a segment's length to the power 1.5). A loss phase_gaps misses (one within
    PHASE_WINDOW / 2 stamps of another) stays inside a segment and makes the period long by
    its share: the fallback when no sample index can be read (lattice).

    The windows' period is off by up to a stamp's resolution over NOMINAL_WINDOW (stamps
    from a 15.6 ms clock at 200 Hz: 2.3 %), which tilts the phase by w times that, most
    of the T/2 a gap needs; the slope between the gaps found is off only by the
    time of the gaps missed over the span, so a second pass with it finds the gaps.
    A pass is repeated while its period tilts the phase over a window by over T/20."""
    nominal = windowed
    for _ in range(3):
        gaps, gap_s, jitter, mean = _gaps_and_jitter(s, nominal, jittered=True)
        if PHASE_WINDOW * abs(mean - nominal) <= 0.05 * mean:
            break
        nominal = mean
    return mean, gaps, gap_s, jitter


def _same_samples(channels: tuple[np.ndarray, ...] | list[np.ndarray], i: np.ndarray, j: np.ndarray) -> np.ndarray:
    """True where message i carries the same values as message j in every channel (with no
    channels, stamps alone, always: a repeated stamp is then a duplicate)."""
    same = np.ones(i.size, bool)
    for c in channels:
        a, b = c[i], c[j]
        eq = a == b
        if np.issubdtype(eq.dtype, np.bool_) and np.issubdtype(c.dtype, np.floating):
            eq |= np.isnan(a) & np.isnan(b)        # a field the IMU fills with NaN: the same in both
        same &= eq.all(axis=tuple(range(1, eq.ndim))) if eq.ndim > 1 else eq
    return same


#: runs of equal samples of one length in at least this share of a record's runs: held samples
HELD_REGULAR = 0.9


def _equal_neighbours(channels: tuple[np.ndarray, ...] | list[np.ndarray], at_least: float) -> np.ndarray | None:
    """True where a message repeats the one before in every channel (held_samples,
    stuck_messages), or None when fewer than ``at_least`` do or no channel is read. A channel
    NaN throughout (finite_messages kept it) decides nothing; one column at a time, so a
    record with few repeats is done after its first."""
    n = channels[0].shape[0]
    same = None
    for c in (c.reshape(n, -1) for c in channels):
        for j in range(c.shape[1]):
            if np.issubdtype(c.dtype, np.floating) and not np.isfinite(c[0, j]) and not np.isfinite(c[:, j]).any():
                continue
            eq = c[1:, j] == c[:-1, j]
            same = eq if same is None else same & eq
            if np.count_nonzero(same) < at_least:
                return None
    return same


def held_samples(channels: tuple[np.ndarray, ...] | list[np.ndarray]) -> tuple[np.ndarray, float] | None:
    """(index of each new sample, p) when the record repeats every sample in every channel
    for p >= 2 messages in a row, in at least HELD_REGULAR of its runs of equal samples (a
    driver that publishes each of the sensor's samples p times, or faster than the sensor
    samples), or for two neighbouring lengths of at least 2 in that share (a driver
    publishing on a timer that is not a multiple of the sensor's period; p is then the
    mean run, a float); None otherwise. Repeats a quantised signal makes by chance come in runs of
    geometric length, whose most common length is 1; a channel that never changes (a field
    the IMU does not fill) decides nothing."""
    n = channels[0].shape[0] if len(channels) and channels[0].ndim else 0
    if n < 8:
        return None                       # also an empty record (no shape to reshape to)
    # p >= 2 in HELD_REGULAR of the runs repeats at least HELD_REGULAR / 2 of the samples
    same = _equal_neighbours(channels, HELD_REGULAR / 2 * (n - 1))
    if same is None:
        return None
    starts = np.flatnonzero(np.r_[True, ~same])
    if starts.size < 8:
        return None                       # a constant record: no sample to hold
    lengths = np.diff(np.r_[starts, n])
    counts = np.bincount(lengths)
    p = int(counts.argmax())
    if p < 2:
        return None
    if counts[p] >= HELD_REGULAR * lengths.size:
        return starts, p
    # a driver publishing on a timer not a multiple of the sensor's period (250 Hz from a
    # 100 Hz sensor: runs of 2 and 3) holds each sample for p or p + 1 messages (or p - 1
    # and p): their mean is the ratio. Before, such a record was analysed at the messages'
    # rate and N came out 6 % low, outside its interval (a file of 250 Hz messages from a
    # 100 Hz sensor, by hand, once; as a bag the static check took every sample for motion)
    q = p + 1 if counts[p + 1:p + 2].sum() >= counts[p - 1] else p - 1
    if min(p, q) >= 2 and counts[p] + counts[q] >= HELD_REGULAR * lengths.size:
        return starts, float(np.mean(lengths))
    return None


def held_text(report: dict, source: str) -> str | None:
    """One line on the held samples check_timing dropped (report["held"]), or None."""
    h = report.get("held")
    if not h:
        return None
    p = h["repeats"]
    if isinstance(p, int):
        how = (f"for {p} messages in a row ({h['runs_regular']:.1%} of the runs; the driver publishes each "
               f"sensor sample {p} times)")
    else:
        how = (f"for {int(p)} or {int(p) + 1} messages in a row ({p:.4g} on average, {h['runs_regular']:.1%} of "
               f"the runs; the driver publishes the latest sensor sample on a timer {p:.4g} times the sensor's rate)")
    return (f"{source}: every sample repeats in every channel {how}: {h['dropped']} repeats dropped, the "
            f"{h['kept']} distinct samples analysed at "
            f"{1e9 / report['nominal_step_ns']:.6g} Hz, the sensor's rate, instead of the "
            f"{1e9 / h['published_step_ns']:.6g} Hz the messages come at — publish each sample once")


def drop_held(s: np.ndarray, chans: list[np.ndarray], nominal: float
              ) -> tuple[np.ndarray, list[np.ndarray], float, dict | None]:
    """check_timing's held-sample step: the first message of each run of a held sample, and the
    median step of those (held_samples)."""
    held = held_samples(chans) if chans else None
    if held is None:
        return s, chans, nominal, None
    starts, p = held
    lengths = np.diff(np.r_[starts, s.size])
    regular = isinstance(p, int)
    info = {"repeats": p if regular else round(p, 4), "dropped": int(s.size - starts.size), "kept": int(starts.size),
            "runs_regular": float(np.mean(lengths == p)) if regular else
            float(np.mean((lengths == int(p)) | (lengths == int(p) + 1))), "published_step_ns": nominal,
            "one_length": bool(np.all(lengths[:-1] == lengths[0]))}      # the last run may be cut short
    s = s[starts]
    return s, [c[starts] for c in chans], nominal_step(s), info


#: stamps per block of other_periods, and how far a block's period may lie from the record's
PERIOD_BLOCK = 4096
PERIOD_TOLERANCE = 0.25
#: ... and, for stamps on a clock's grid, how far its median step may
GRID_TOLERANCE = 0.01


def _block_coherence(s: np.ndarray, period: float, n_blocks: int, w: int = LATTICE_WINDOW) -> np.ndarray:
    """Per block of PERIOD_BLOCK stamps, the mean over its stamps of |mean phasor
    exp(2 pi i t/period)| of the w stamps around each: the jitter's coherence where the
    stamps keep to the clock of ``period``, ~0.9/sqrt(w) (0.055) where their phase runs
    off it (another rate: at 0.2 % off, a quarter cycle over w stamps), in chunks."""
    out = np.zeros(n_blocks)
    t0, per_chunk, half = int(s[0]), max(1, _CHUNK // PERIOD_BLOCK), w // 2
    for b0 in range(0, n_blocks, per_chunk):
        b1 = min(b0 + per_chunk, n_blocks)
        a, b = b0 * PERIOD_BLOCK, b1 * PERIOD_BLOCK
        lo, hi = max(0, a - half), min(s.size, b + half + 1)
        x = (s[lo:hi] - t0).astype(np.float64) / period
        c = np.concatenate(([0j], np.cumsum(np.exp(2j * np.pi * (x - np.floor(x))))))
        i = np.arange(a - lo, b - lo)
        top, bottom = np.minimum(i + half + 1, hi - lo), np.maximum(i - half, 0)
        out[b0:b1] = (np.abs(c[top] - c[bottom]) / (top - bottom)).reshape(b1 - b0, PERIOD_BLOCK).mean(axis=1)
    return out


#: a jittered record's blocks are told from another rate by their phase only while the
#: record's coherence is over this (coherent blocks then sit over twice the 0.14 cut)
PHASE_RATE_MIN_COHERENCE = 0.28


def other_periods(s: np.ndarray, nominal: float, tick_ns: float = 0.0, grid: bool = False,
                  phase: tuple[float | None, float] | None = None) -> list[dict]:
    """Stretches of ordered stamps whose period is not the record's ``nominal`` (a driver
    reconfigured mid-recording, or a stretch that lost many of its messages): blocks of
    PERIOD_BLOCK stamps whose mean step, gaps (below) left out, lies more than
    PERIOD_TOLERANCE from nominal, or, when most of a block's steps are such gaps, whose median
    step does; consecutive such blocks are one stretch, at their median period. The mean, not
    the median, so a clock coarser than the period (steps of 0 and one tick, 3 periods for
    200 Hz under a 15.6 ms clock) gives its mean rate, and losses of a few messages move it
    by their share. Read in chunks, as check_timing's passes are. tick_ns: the median forward
    step, a stamp clock's tick when it is coarser than the period; a gap is a step over 10
    periods or 10 ticks (a 10 ms clock at 1 kHz steps 10 periods at every tick: taken for
    gaps, every block's mean step was 0, and the whole record was another rate).

    A stretch's ``kind`` is "lost" when its mean step is long and its median step (over half
    its steps) is nominal: many messages lost, between which its segments are sound; else
    "rate", another sample rate (losses make no step shorter, and a clock coarser than the
    period, whose steps are 0 or a tick, cannot tell the two apart: such a stretch is
    taken as another rate).

    grid: the stamps sit on a clock's grid (not jittered), so a block whose median step,
    gaps (over GAP_FACTOR periods) left out, lies over GRID_TOLERANCE from nominal is at
    another rate too, kind "rate" (a grid's steps are exact, and losses only add long
    ones). Before, 5 min at 180, 195 or 220 Hz after 30 min at 200 Hz (within
    PERIOD_TOLERANCE) were analysed as 200 Hz samples, without a word.

    phase: locked_period's (period, coherence^2) of jittered stamps: a run of blocks whose
    stamps' phase runs off the locked clock (_block_coherence under half the record's
    coherence and under 0.14) and locks on its own at another period is at another rate,
    kind "rate", when the record's coherence is over PHASE_RATE_MIN_COHERENCE (jittered
    stamps at 180 Hz after 200 Hz were read as 200 Hz ones with a "gap" every 10 samples;
    at 220 Hz as 200 Hz ones without a gap). A "rate" stretch's first and last
    messages at the other period, ``cut`` = [first, stop), are placed at the step where the
    steps change from one period to the other (_change_point), not at its blocks' edges."""
    n_blocks = (s.size - 1) // PERIOD_BLOCK
    if n_blocks < 2 or not nominal > 0:
        return []
    period = np.zeros(n_blocks)
    median = np.zeros(n_blocks)
    grid_rate = np.zeros(n_blocks, bool)
    locked = np.zeros(n_blocks)         # a run's own locked period, where the phase found it
    big = 10.0 * max(nominal, tick_ns)
    per_chunk = max(1, _CHUNK // PERIOD_BLOCK)
    for b0 in range(0, n_blocks, per_chunk):
        b1 = min(b0 + per_chunk, n_blocks)
        edges = s[b0 * PERIOD_BLOCK:b1 * PERIOD_BLOCK + 1:PERIOD_BLOCK]
        period[b0:b1] = np.diff(edges) / PERIOD_BLOCK        # a block without gaps: its span
        d = np.diff(s[b0 * PERIOD_BLOCK:b1 * PERIOD_BLOCK + 1]).reshape(b1 - b0, PERIOD_BLOCK)
        gappy = np.flatnonzero((d > big).any(axis=1))
        if gappy.size:                                 # the few blocks with gaps: the steps between
            dg = d[gappy]
            small = dg <= big
            count = small.sum(axis=1)
            mean = np.where(small, dg, 0).sum(axis=1) / np.maximum(count, 1)
            sparse = count < PERIOD_BLOCK // 2        # mostly gaps: their median step
            if sparse.any():
                mean[sparse] = np.median(dg[sparse], axis=1)
            period[b0 + gappy] = mean
        off = np.flatnonzero(np.abs(period[b0:b1] / nominal - 1.0) > PERIOD_TOLERANCE)
        if off.size:                                   # the few blocks off: their median step too
            median[b0 + off] = np.median(d[off], axis=1)
        if grid:
            # one cheap pass (a step within GRID_TOLERANCE of nominal: d - lo, as unsigned, at
            # most the band's width) finds the few blocks whose steps are mostly off nominal
            # (check_timing +0.02-0.09 s on 36 M stamps, by hand); their median, gaps left out, decides
            lo = int(np.ceil((1.0 - GRID_TOLERANCE) * nominal))
            width = np.uint64(int((1.0 + GRID_TOLERANCE) * nominal) - lo)
            near = np.count_nonzero((d - lo).view(np.uint64) <= width, axis=1)
            for b in np.flatnonzero(near < PERIOD_BLOCK // 2):
                row = d[b]
                inner = row[(row > 0) & (row <= GAP_FACTOR * nominal)]
                if near[b] >= 0.5 * inner.size or not inner.size:
                    continue
                med = float(np.median(inner))
                if abs(med / nominal - 1.0) > GRID_TOLERANCE:
                    grid_rate[b0 + b] = True
                    period[b0 + b] = median[b0 + b] = med
    if phase is not None and phase[0] is not None and np.sqrt(phase[1]) > PHASE_RATE_MIN_COHERENCE:
        # a run of blocks whose phase runs off the record's clock is at another rate when
        # its own phase locks at another period (over 0.1 % off); a run whose jitter hides
        # its phase (a CPU overloaded for a minute) is no evidence of another rate
        lost = np.concatenate(([False], _block_coherence(s, phase[0], n_blocks)
                               < min(0.5 * np.sqrt(phase[1]), 0.14), [False]))
        edges = np.flatnonzero(np.diff(lost.astype(np.int8)))
        for a, b in zip(edges[::2], edges[1::2]):
            own = locked_period(s[a * PERIOD_BLOCK:b * PERIOD_BLOCK + 1], float(np.median(period[a:b])))[0]
            if own is not None and abs(own / phase[0] - 1.0) > 1e-3:
                grid_rate[a:b] = True
                locked[a:b] = own       # reported; the cut reads the steps' mean (losses in it)
    off = (np.abs(period / nominal - 1.0) > PERIOD_TOLERANCE) | grid_rate
    out: list[dict] = []
    for b in np.flatnonzero(off):
        last = out[-1] if out else None
        if last and last["_stop"] == b:
            last["_stop"] = b + 1
            continue
        out.append({"_start": int(b), "_stop": int(b) + 1})
    t0 = int(s[0])
    found = []
    for r in out:
        a, b = int(r["_start"]), int(r["_stop"])
        p = float(np.median(period[a:b]))
        med = float(np.median(median[a:b]))
        rate = bool(grid_rate[a:b].any()) or not (p > nominal and abs(med / nominal - 1.0) <= PERIOD_TOLERANCE)
        st = {"first_message": a * PERIOD_BLOCK, "messages": (b - a) * PERIOD_BLOCK,
              "from_ns": int(s[a * PERIOD_BLOCK]), "from_s": (int(s[a * PERIOD_BLOCK]) - t0) * 1e-9,
              "duration_s": (int(s[b * PERIOD_BLOCK]) - int(s[a * PERIOD_BLOCK])) * 1e-9,
              "period_ns": float(np.median(locked[a:b])) if locked[a:b].all() else p,
              "kind": "rate" if rate else "lost"}
        if rate:
            first = 0 if a == 0 else _change_point(s, (a - 1) * PERIOD_BLOCK, (a + 1) * PERIOD_BLOCK, nominal, p) + 1
            stop = _change_point(s, (b - 1) * PERIOD_BLOCK, min((b + 1) * PERIOD_BLOCK, s.size - 1), p, nominal)
            if stop == s.size - 1:                     # the other period runs to the record's end
                stop = s.size
            first = min(first, b * PERIOD_BLOCK)
            stop = max(stop, first)
            st.update(first_message=first, messages=stop - first, cut=[first, stop], from_ns=int(s[first]),
                      from_s=(int(s[first]) - t0) * 1e-9,
                      duration_s=(int(s[max(stop - 1, first)]) - int(s[first])) * 1e-9)
        found.append(st)
    return found


def _change_point(s: np.ndarray, lo: int, hi: int, before_ns: float, after_ns: float) -> int:
    """The step i in [lo, hi] (steps s[i+1] - s[i]) from which the steps are at after_ns
    rather than before_ns: the least-squares split, argmin over k of
    sum_{i<k} (d_i - before)^2 + sum_{i>=k} (d_i - after)^2 (Hinkley 1970, with both means
    known). It is (after - before) (2 (s[lo + k] - s[lo]) - k (after + before)) up to a
    constant, so it reads only the stamps, which a clock coarser than the period rounds by one
    tick at most (its steps, 0 or a tick, say nothing one by one); steps are clipped at 10
    periods (or ticks, the median forward step, when the clock is coarser), so a gap moves it
    little."""
    d = np.diff(s[lo:hi + 1]).astype(np.float64)
    np.minimum(d, 10.0 * max(before_ns, after_ns, nominal_step(s[lo:hi + 1])), out=d)
    k = np.arange(d.size + 1)
    cost = (after_ns - before_ns) * (2.0 * np.concatenate(([0.0], np.cumsum(d))) - k * (after_ns + before_ns))
    return lo + int(np.argmin(cost))


#: share of steps that are gaps above which a period from phase steps is said to be unsure
PHASE_STEPS_UNSURE = 0.002


def period_text(report: dict, source: str) -> str | None:
    """One line on the stretches other_periods found (report["other_periods"]), or None:
    what was left out at another rate, and the stretches that lost many messages; and on a
    period from phase steps (phase_step_period) with over PHASE_STEPS_UNSURE of the steps
    gaps, which losses missed make long and bursts of late stamps short (bench_timing,
    seeds 5-9: 0.06 % at 1 % lost with +-0.6 periods of jitter, 0.43 % under a 15.6 ms
    clock at 200 Hz; 2.7 % and 3.8 % at 5 %; 0.24 % with latency of mean 1 period through
    a queue and none lost; below PHASE_STEPS_UNSURE of the steps, 8e-5 at most)."""
    st = report.get("other_periods") or []
    nom = report["nominal_step_ns"]
    share = report.get("gaps", 0) / max(report.get("used", 0) - 1, 1)
    unsure = report.get("nominal_from") == FROM_PHASE_STEPS and share > PHASE_STEPS_UNSURE
    if not st and not unsure:
        return None
    parts = []
    if unsure:
        parts.append(
            f"the stamps jitter by half a period or more, or come from a clock coarser than the period, so the "
            f"sample each stamp belongs to cannot be read off them: {report['gaps']} gaps were found "
            f"({share:.2%} of the steps), a lost sample missed beside another makes the period long by its "
            f"share, and bursts of late stamps can pass for gaps, so {1e9 / nom:.6g} Hz may be off (by 0.06-0.43 % "
            f"where 1 % of the messages were lost, 2.7-3.8 % where 5 %, in bench_timing) — stamp the messages "
            f"with the sensor's clock in the driver (header stamps from its sample counter) or keep the link from "
            f"losing messages")
    rate = [r for r in st if r.get("kind") == "rate"]
    lost = [r for r in st if r.get("kind") != "rate"]
    if rate:
        first = rate[0]
        parts.append(
            f"{len(rate)} stretch(es), {sum(r['messages'] for r in rate)} messages in all, step at another period "
            f"than the record's {nom * 1e-6:.6g} ms (the first {first['duration_s']:.1f} s from "
            f"{first['from_s']:.1f} s into the record, at {first['period_ns'] * 1e-6:.4g} ms): the sample rate "
            f"changed mid-recording; those messages are left out, and the rest is analysed at {1e9 / nom:.6g} Hz "
            f"— analyse the stretch at the other rate on its own (a recording of just those messages)")
    if lost:
        first = lost[0]
        parts.append(
            f"{len(lost)} stretch(es), {sum(r['messages'] for r in lost)} messages in all, where most steps are the "
            f"record's {nom * 1e-6:.6g} ms but the mean step is {first['period_ns'] * 1e-6:.4g} ms (the first "
            f"{first['duration_s']:.1f} s from {first['from_s']:.1f} s into the record): many messages there were "
            f"lost; their gaps are cut out and the samples between them used — check the link or the driver's queue")
    return f"{source}: " + "; and ".join(parts)


def usable_samples(segments: list[tuple[int, int]]) -> int:
    """Samples of the segments that give the Allan variance at least one term: two or more
    (a lone sample between two gaps has no second difference)."""
    return sum(b - a for a, b in segments if b - a >= 2)


def _rate_and_gaps(s: np.ndarray, chans: list[np.ndarray], nominal: float, other_rates: bool = True,
                   source: str = "the stamps"):
    """check_timing's steps on ordered stamps: held samples dropped (drop_held), stretches at
    another period found (other_periods, against the median step or, for stamps that jitter,
    the windows' period) and those at another sample rate dropped, then the period and the
    gaps of what is left (_nominal_and_gaps). The drop comes before the period: a stretch at
    twice the rate had no gap in its phase (it only falls), so its one long segment
    outweighed the record's in the slope (SegmentSlope weighs a segment by its length
    cubed): 2 min's worth at twice the rate in 12 min at 200 Hz, 1 % lost, put the record at
    306-396 Hz (jittered stamps or a 15.6 ms clock, seeds 0-2).
    Returns (s, chans, median step, nominal, gaps, gap seconds, jitter, held, stretches,
    messages dropped at another rate, how the period was found: FROM_*)."""
    s, chans, nominal, held = drop_held(s, chans, nominal)
    windowed = jittered_nominal(s, nominal)
    if windowed is None and held and not held["one_length"] and s.size > 2 * NOMINAL_WINDOW:
        # runs of p and p + 1: a timer not a multiple of the sensor's period, whose first
        # messages are late by up to one of its periods; their median step is p of those
        # (200 Hz on a 430 Hz timer: 4.65 ms, 7 % short, taken for a grid), so they are
        # jittered stamps, at the windows' period to begin with
        windowed = float(np.median(np.diff(s[::NOMINAL_WINDOW]).astype(np.float64))) / NOMINAL_WINDOW
    lock = None                         # jittered stamps' locked_period, unless a stamp clock is coarse
    if windowed is not None and _repeated_share(s) <= _LOCK_MAX_REPEATED:
        lock = locked_period(s, windowed)
    periods = other_periods(s, windowed or nominal, nominal, grid=windowed is None,
                            phase=lock) if other_rates else []
    cuts = [r["cut"] for r in periods if r["kind"] == "rate"]
    dropped = 0
    if cuts:
        windowed = lock = False          # of what is left: _nominal_and_gaps finds them
        keep = np.ones(s.size, bool)
        for c0, c1 in cuts:
            keep[c0:c1] = False
        dropped = int(s.size - np.count_nonzero(keep))
        if s.size - dropped < 2:
            raise InputError(f"{source} step at another period than their median step ({nominal * 1e-6:.6g} ms) "
                             f"everywhere, so no sample rate can be inferred — check the stamps (--stamps receive "
                             f"or header)")
        s, chans = s[keep], [c[keep] for c in chans]
        nominal = nominal_step(s)
    median_step = nominal
    nominal, gaps, gap_s, jitter, how = _nominal_and_gaps(s, nominal, windowed, lock)
    return s, chans, median_step, nominal, gaps, gap_s, jitter, held, periods, dropped, how


#: a run of messages equal in every channel is a stuck output (a serial link that stalled while
#: the driver republished its last sample, a zero-filling driver) from this many messages on,
STUCK_MIN_MESSAGES = 50
#: once a quantised signal's own repeats would make a run that long less often than this over
#: the whole record (geometric runs) ...
STUCK_FALSE_ALARM = 1e-6
#: ... at the share of equal neighbours within this many run lengths on each side of it, or the
#: record's, whichever is larger;
STUCK_CONTEXT = 10
#: and only in a record with at most this share of equal neighbours outside long runs (an LSB up
#: to about the noise's sd) and at most half of them equal in all. A coarser quantiser's runs are
#: no geometric runs: they hold for long where its level lies mid-step, and a test at 1e-6 took
#: them for stuck in 1-9 of 20 records of 1e6 samples at LSB/sd 3-10 (a drifting bias, by
#: hand); with both limits, in none of 20 at LSB/sd 0.1-20 (seeds 0-19)
STUCK_MAX_EQUAL = 1 / 3


def stuck_messages(channels: tuple[np.ndarray, ...] | list[np.ndarray]
                   ) -> tuple[np.ndarray, np.ndarray, int] | None:
    """(the messages to drop, the first repeat of each run, the longest run) of an output stuck
    at one value in every channel, or None. A stuck run is STUCK_MIN_MESSAGES or more equal
    messages in a row, longer than chance repeats of a quantised signal make: with a share p of
    equal neighbours (STUCK_CONTEXT), n messages hold a run of L by chance about n p^(L-1) times,
    which must be under STUCK_FALSE_ALARM (runs of independent trials; Feller 1968, XIII.7). The
    run's first message is the last sample read and is kept; its repeats are dropped, so the run
    is a gap. Before, 200 s of a driver's zeros after 1000 s of 100 Hz noise were analysed as
    samples: N 8.7 % low, its interval 0.3 % wide (by hand). A channel that never changes, or is
    NaN throughout, decides nothing; a record whose output moves in steps coarser than its noise
    (over STUCK_MAX_EQUAL of its neighbours equal outside long runs), or that is more than half
    repeats, is not judged."""
    n = channels[0].shape[0] if len(channels) and channels[0].ndim else 0
    if n < STUCK_MIN_MESSAGES:
        return None
    same = _equal_neighbours(channels, STUCK_MIN_MESSAGES - 1)    # a float record: done after one channel
    if same is None or same.all():
        return None                   # no stall, or nothing varies (a channel that never changes decides nothing)
    starts = np.flatnonzero(np.r_[True, ~same])
    lengths = np.diff(np.r_[starts, n])
    long = np.flatnonzero(lengths >= STUCK_MIN_MESSAGES)
    if not long.size:
        return None
    outside = n - int(lengths[long].sum())
    p_record = float(np.sum(lengths - 1) - np.sum(lengths[long] - 1)) / max(outside - 1, 1)
    if p_record > STUCK_MAX_EQUAL or np.count_nonzero(same) > (n - 1) / 2:
        return None                   # a coarse quantiser's: its runs cannot tell a stuck output
    # each long run against the share p of equal neighbours around it (STUCK_CONTEXT times its
    # length on each side, the run itself left out): where an output's own repeats cluster, its
    # neighbourhood shows it; a stuck output in a finely quantised record stands out from its own
    eq_before = np.r_[0, np.cumsum(same)]           # equal pairs among the first i messages' pairs
    a, k = starts[long], lengths[long]
    lo, hi = np.maximum(a - STUCK_CONTEXT * k, 0), np.minimum(a + k + STUCK_CONTEXT * k, n)
    pairs = (hi - lo - 1) - (k - 1)
    equal = (eq_before[hi - 1] - eq_before[lo]) - (k - 1)
    p = np.maximum(equal / np.maximum(pairs, 1), p_record)
    # n p^(L-1) < STUCK_FALSE_ALARM; none for p = 1 (a neighbourhood as still: nothing to tell)
    with np.errstate(divide="ignore"):
        need = np.where(p <= 0, 0.0, 1 + math.log(STUCK_FALSE_ALARM / n) / np.log(np.clip(p, 1e-300, 1.0)))
    stuck = (k >= np.maximum(need, STUCK_MIN_MESSAGES)) & (pairs >= STUCK_MIN_MESSAGES)
    if not stuck.any():
        return None
    first, size = a[stuck], k[stuck]
    drop = np.concatenate([np.arange(s + 1, s + m) for s, m in zip(first.tolist(), size.tolist())])
    return drop, first + 1, int(size.max())


def stuck_text(report: dict, source: str) -> str | None:
    """One line on the stuck output check_timing dropped (report["stuck_dropped"]), or None."""
    if not report.get("stuck_dropped"):
        return None
    return (f"{source}: the output stayed at one value in every channel for up to {report['stuck_longest']} "
            f"messages in a row ({report['stuck_runs']} run(s), repeating from message(s) {report['stuck_at']}), "
            f"far longer than its quantisation repeats: a stuck or zero-filled output, not noise; its "
            f"{report['stuck_dropped']} repeats were dropped as gaps — check the sensor link and the driver's timeout")


def finite_messages(channels: tuple[np.ndarray, ...] | list[np.ndarray]) -> np.ndarray | None:
    """True for each message whose every value is finite, or None when all are (the usual
    case: one sum per channel decides it). A column that is non-finite in every
    message (a field the IMU fills with NaN) decides nothing: it has no sample to lose."""
    n = channels[0].shape[0] if len(channels) and channels[0].ndim else 0
    mask = None
    if n == 0:
        return None                       # an empty record (no shape to reshape to)
    for c in channels:
        c2 = c.reshape(n, -1)
        if not np.issubdtype(c2.dtype, np.floating):
            continue
        # one flat sum (a sum along axis 0 of an (n, 3) array took 10x longer: 0.6 s on 36 M rows),
        # in memory order: a bag's column-major channels were copied by a C-order ravel (52 MB of
        # the 3 h bag's peak); a NaN or inf anywhere makes the sum non-finite in any order
        with np.errstate(invalid="ignore", over="ignore"):      # inf - inf, or a sum past 1e308
            if np.isfinite(np.add.reduce(c2.ravel(order="K"))):
                continue
        for j in range(c2.shape[1]):
            fin = np.isfinite(c2[:, j])
            if fin.any() and not fin.all():
                mask = fin if mask is None else mask & fin
    return mask


def check_timing(stamp_ns: np.ndarray, *channels: np.ndarray, show: int = 5, source: str = "the stamps",
                 other_rates: bool = True):
    """Sort by stamp, drop duplicate messages, find the gaps and the uniform segments.

    A duplicate is a message stored twice: its stamp and its values repeat the one before.
    A stamp that repeats with other values is a sample of its own whose stamp clock is
    coarser than the sample period (a driver stamping with a 1 ms clock at 2 kHz, or a
    15.6 ms one at 200 Hz): it is kept, in recorded order, and such stamps are jittered
    stamps (jittered_nominal). Before, each was dropped as a duplicate: 2 kHz under 1 ms
    stamps lost every other sample and was analysed as 1000 Hz, so N came out sqrt(2) high.
    Held samples (held_samples: each sample repeated in every channel for p messages) are
    the sensor's samples published p times: the first message of each is kept, so the rate
    is the sensor's (report["held"], held_text). Before, a CRM100-like gyro at 100 Hz
    published twice at 200 Hz was fitted at 200 Hz with N 15 % low (30 % at 4 times).

    other_rates False: no stretch at another period is looked for (a file of a recording,
    which only the whole record can judge).

    A message with a value that is not finite (NaN, inf: a driver's "no reading") is dropped,
    so it is a gap (finite_messages); before, one NaN in a 3 h bag refused that axis with
    "remove or interpolate them", which a bag's user cannot do. So are the repeats of an output
    stuck at one value (stuck_messages, stuck_text).

    Returns (stamp_ns, *channels, report): report holds counts and the first ``show``
    positions (indices into the record as stored) of each finding, and ``segments``, the
    gap-free [start, stop) index pairs of the returned arrays.
    """
    n_in = stamp_ns.size
    finite = finite_messages(channels)
    non_finite = np.zeros(0, np.int64)
    if finite is not None:          # a sample that is not a number is a sample missing: a gap
        non_finite = np.flatnonzero(~finite)
        stamp_ns, channels = stamp_ns[finite], tuple(c[finite] for c in channels)
    stuck = stuck_messages(channels)
    stuck_at, stuck_runs, stuck_longest = np.zeros(0, np.int64), 0, 0
    if stuck is not None:           # a stuck output's repeats are no samples either: a gap
        drop, repeats, stuck_longest = stuck
        keep = np.ones(stamp_ns.size, bool)
        keep[drop] = False
        stored = np.flatnonzero(finite) if finite is not None else np.arange(n_in)
        stuck_at, stuck_runs = stored[repeats], int(repeats.size)
        stamp_ns, channels = stamp_ns[keep], tuple(c[keep] for c in channels)
    n = stamp_ns.size
    ordered, nominal = _ordered_steps(stamp_ns)
    back_kept = repeated = repeated_at = np.zeros(0, np.int64)    # repeated: kept samples, stored positions
    if not ordered:
        step = np.diff(stamp_ns)
        med = nominal_step(stamp_ns, step)
        # stamps that only jitter: each step back is shorter than a period and no message is
        # stored twice; the samples stay in the order they were recorded (sorting would swap them)
        zero = np.flatnonzero(step == 0)
        if med > 0 and step.min() > -med and not np.any(_same_samples(channels, zero, zero + 1)):
            ordered, nominal, back_kept = True, med, np.flatnonzero(step < 0)
            repeated = repeated_at = zero + 1
    median_step = nominal
    if ordered:
        # in order and unique (the usual case): no copies of big arrays, steps in chunks
        s, chans = stamp_ns, list(channels)
        back = order = dup = np.zeros(0, np.int64)
        (s, chans, median_step, nominal, gaps, gap_s, jitter, held, periods,
         other_rate, how) = _rate_and_gaps(s, chans, nominal, other_rates, source)
    else:
        step = np.diff(stamp_ns)
        back = np.flatnonzero(step < 0)
        # the nominal period from the order of storage (see the module docstring)
        nominal = nominal_step(stamp_ns, step)
        order = np.argsort(stamp_ns, kind="stable")
        s = stamp_ns[order]
        chans = [c[order] for c in channels]
        dup = np.flatnonzero(np.diff(s) == 0) + 1
        dup = dup[_same_samples(chans, dup - 1, dup)]   # the stable sort keeps a repeat after its first
        keep = np.ones(n, bool)
        keep[dup] = False
        s = s[keep]
        chans = [c[keep] for c in chans]
        repeated = np.flatnonzero(np.diff(s) == 0) + 1
        repeated_at = order[np.flatnonzero(keep)[repeated]]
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
        (s, chans, median_step, nominal, gaps, gap_s, jitter, held, periods,
         other_rate, how) = _rate_and_gaps(s, chans, nominal, other_rates, source)
    segs = _between(gaps, s.size)
    lengths = [b - a for a, b in segs]
    report = {
        "messages": int(n_in), "used": int(s.size), "median_step_ns": median_step, "nominal_step_ns": nominal,
        "span_ns": int(s[-1] - s[0]) if s.size else 0,
        "nominal_from": how,
        "out_of_order": int(back.size), "out_of_order_at": (back + 1)[:show].tolist(),
        "jittered_back": int(back_kept.size), "jittered_back_at": (back_kept + 1)[:show].tolist(),
        "repeated_stamps": int(repeated.size), "repeated_stamps_at": repeated_at[:show].tolist(),
        "duplicates_dropped": int(dup.size), "duplicates_at": (order[dup][:show].tolist() if dup.size else []),
        "gaps": int(gaps.size), "gaps_at": gaps[:show].tolist(),
        "gap_seconds": gap_s, "step_jitter_relative": jitter, "non_uniform": bool(jitter > 0.05),
        "segments": segs, "longest_segment_samples": max(lengths) if lengths else 0,
        "held_dropped": held["dropped"] if held else 0,
        "other_periods": periods, "other_rate_dropped": other_rate,
        "non_finite_dropped": int(non_finite.size), "non_finite_at": non_finite[:show].tolist(),
        "stuck_dropped": int(stuck[0].size) if stuck else 0, "stuck_at": stuck_at[:show].tolist(),
        "stuck_runs": stuck_runs, "stuck_longest": stuck_longest,
    }
    if held:
        report["held"] = held
    return (s, *chans, report)


class StampStream:
    """The gaps of stamps that arrive in batches (the recorder's quality count and live
    curves), by check_timing's definitions: the grid rule, or for jittered stamps each
    stamp's sample index (lattice, over the last LATTICE_WINDOW stamps and the batch) at
    the period locked onto the last LIVE_HISTORY stamps (locked_period, again every RELOCK
    stamps or a sixteenth of them), or phase_gaps over the last PHASE_WINDOW stamps and the batch until the phase
    locks or where it does not (a batch's last stamps are judged on what has arrived).
    Whether the stamps jitter is decided once PROBE stamps are in (jittered_nominal); until
    then the grid rule applies. Before the index, 5 % lost under +-0.3 periods of jitter
    put the live period 2.8 % long (live curves, stop targets and quality.json's period)
    and counted 2523 of 11470 gaps (400 Hz, 10 min, seed 9, by hand)."""

    PROBE = 4 * NOMINAL_WINDOW
    LIVE_HISTORY = 1 << 18
    RELOCK = 4096

    def __init__(self) -> None:
        self.nominal_ns: float | None = None
        self.jittered: bool | None = None
        self._tail = np.zeros(0, np.int64)
        self._probe: list[np.ndarray] = []
        self._count = 0                 # stamps seen before this batch
        self._slope = SegmentSlope()    # jittered: the period between gaps
        self._last_gap = -(1 << 62)     # stamp index of the last gap reported
        self._history = np.zeros(0, np.int64)   # jittered: the stamps the phase lock reads
        self._locked: float | None = None       # ... its period
        self._since_lock = 0
        self._k_last: float | None = None       # the sample index of the last stamp, when read

    def _index_gaps(self, stamps: np.ndarray) -> np.ndarray | None:
        """True before each stamp of a jittered batch whose sample index skips, or None when
        the phase is not locked or over 1 % of the batch's indices do not advance."""
        if not stamps.size:
            return np.zeros(0, bool)
        self._history = np.concatenate((self._history, stamps))[-self.LIVE_HISTORY:]
        self._since_lock += stamps.size
        if self._since_lock >= max(self.RELOCK, self._history.size // 16):
            self._since_lock = 0
            h = self._history
            self._locked = (locked_period(h, self._locked or self.nominal_ns)[0]
                            if _repeated_share(h) <= _LOCK_MAX_REPEATED else None)
        if self._locked is None:
            self._k_last = None
            return None
        ctx = self._tail[-LATTICE_WINDOW:]
        seq = np.concatenate((ctx, stamps))
        ((_, _, kk),) = _index_chunks(seq, self._locked, chunk=seq.size)
        k = kk[ctx.size:]
        if self._k_last is None or not ctx.size:
            dn = np.concatenate(([1.0], np.diff(k)))
        else:
            k = k + (self._k_last - kk[ctx.size - 1])
            dn = np.diff(np.concatenate(([self._k_last], k)))
        if np.count_nonzero(dn <= 0) > 0.01 * stamps.size + 1:
            self._k_last = None
            return None
        self._k_last = float(k[-1])
        return dn >= 2

    def resume(self, last_ns: int) -> None:
        """Go on after a stamp an earlier run counted (its tail is lost; the step from it is judged)."""
        if not self._tail.size:
            self._tail = np.array([last_ns], np.int64)

    def gaps(self, stamps: np.ndarray, nominal_ns: float | None) -> np.ndarray:
        """True before each stamp of the batch that follows a gap (a step back or a repeated
        stamp counts as one on grid stamps; jittered stamps step back by jitter)."""
        stamps = np.asarray(stamps, np.int64)
        if self.jittered is None:
            self._probe.append(stamps)
            probe = np.concatenate(self._probe)
            if probe.size >= self.PROBE:
                med = nominal_step(probe)
                windowed = jittered_nominal(probe, med) if np.all(np.diff(probe) > -med) else None
                self.jittered = windowed is not None
                self.nominal_ns = windowed
                self._probe = []
        nominal = self.nominal_ns or nominal_ns
        seq = np.concatenate((self._tail, stamps))
        d = np.diff(seq[-stamps.size - 1:])           # the step into each stamp (the first: from the tail)
        out = np.zeros(stamps.size, bool)
        indexed = self._index_gaps(stamps) if nominal and self.jittered else None
        if indexed is not None:
            out = indexed
        elif nominal:
            if self.jittered:
                g = phase_gaps(seq, nominal) + 1 - self._tail.size      # split after g: a gap before g + 1
                g = g[(g >= 0) & (g < stamps.size)]
                # a shift judged at the end of the last batch is not reported again
                g = g[self._count + g - self._last_gap > PHASE_WINDOW // 2]
                out[g] = True
            else:
                out[stamps.size - d.size:] = gap_mask(d, nominal) | (d <= 0)
        hit = np.flatnonzero(out)
        if hit.size:
            self._last_gap = self._count + int(hit[-1])
        if self.jittered:
            # the period as check_timing gives it (the locked phase, or SegmentSlope), so far
            self._slope.add(stamps, out)
            self.nominal_ns = self._locked or self._slope.period_ns or self.nominal_ns
        self._count += stamps.size
        self._tail = seq[-max(PHASE_WINDOW, LATTICE_WINDOW):]
        return out
