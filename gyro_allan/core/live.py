"""The octave overlapping Allan variance, updated as samples arrive (a live curve in bounded memory).

Each new sample ends one second difference per octave tau: d = (x[j] - x[j-m]) - (x[j-m] - x[j-2m])
with x the running angle sum (IEEE Std 952-1997 eq. C.14, the estimator core.allan runs in
batch), so the sums grow by one term per tau and sample and the curve is exact while the
last 2m angle points are kept. Memory is bounded by keeping them only up to m = exact_m:

- m <= exact_m (level 0): every overlapping term, the batch estimator's result to rounding;
- m = exact_m 2^L, L >= 1: the angle sums kept at every 2^L-th sample (2 exact_m + 1 of them
  per level), so the terms are those whose start is a multiple of 2^L: a stride of m/exact_m
  instead of 1, an unbiased estimator with a few more terms' worth of variance (the
  difference to the batch curve is measured in test/core/test_live.py and the README).

A gap (or excluded motion) ends a segment: its tails are dropped and the next sample starts
a new one; the sums pool every segment, as core.allan does. Memory: (2 exact_m + 1) floats
per level, about 1 + log2(N / exact_m) levels per axis (exact_m = 2^14: 256 KiB per level).
"""

from __future__ import annotations

import math

import numpy as np

from gyro_allan.core.allan import (STEP_PROBE, AllanResult, chi2_interval, heavy_tail_edf, step_to_noise,
                                   white_excess_kurtosis)
from gyro_allan.core.edf import edf_segments

#: default largest exact averaging factor
EXACT_M = 2**14


class LiveAllan:
    """Octave overlapping AVAR of one axis, fed in chunks of consecutive samples."""

    def __init__(self, sample_rate_hz: float, exact_m: int = EXACT_M) -> None:
        if exact_m < 1 or exact_m & (exact_m - 1):
            raise ValueError(f"exact_m {exact_m} must be a power of two")
        self.sample_rate_hz = float(sample_rate_hz)
        self.exact_m = exact_m
        self._k0 = int(math.log2(exact_m))
        self.sums: list[float] = []          # per octave index k (m = 2^k)
        self.counts: list[int] = []
        self.segment_samples: list[int] = []
        self.sum_d4 = 0.0                    # of the lag-1 terms (allan.white_excess_kurtosis)
        self.step = math.inf                 # the smallest nonzero change between samples (allan.step_to_noise)
        self._last_y: float | None = None
        self._ref: float | None = None       # removed from every sample: it cancels in d
        self.break_segment()

    @property
    def n_samples(self) -> int:
        return sum(self.segment_samples) + self._n_seg

    def break_segment(self) -> None:
        """A gap: the next sample starts a new segment."""
        if getattr(self, "_n_seg", 0):
            self.segment_samples.append(self._n_seg)
        self._n_seg = 0
        self._x_end = 0.0
        self._last_y = None
        # per level L: [angle points at stride 2^L (the last 2 exact_m + 1, or all since the
        # segment began while the level has never dropped one), angle index of the next point]
        self._levels: list[list] = [[np.zeros(0), 0]]

    def _add(self, k: int, z: np.ndarray, t: int, lag: int) -> None:
        """Sum the second differences at lag of z that end at index >= t (the new points)."""
        j = np.arange(max(t, 2 * lag), z.size)
        if j.size:
            d = (z[j] - z[j - lag]) - (z[j - lag] - z[j - 2 * lag])
            while len(self.sums) <= k:
                self.sums.append(0.0)
                self.counts.append(0)
            d2 = d * d
            self.sums[k] += float(d2.sum())
            self.counts[k] += int(j.size)
            if k == 0:                      # the rate's first differences: their d^4 for the tails
                self.sum_d4 += float(np.dot(d2, d2))

    def update(self, y: np.ndarray) -> None:
        """Append consecutive samples of the current segment (any unit; SI recommended)."""
        y = np.asarray(y, dtype=np.float64)
        if y.size == 0:
            return
        if self._ref is None:
            self._ref = float(np.mean(y))
        if self._n_seg < STEP_PROBE:             # the output's step: in a segment's first differences, as in batch
            head = y[:STEP_PROBE + 1 - self._n_seg]
            d = np.abs(np.diff(head) if self._last_y is None else np.diff(head, prepend=self._last_y))
            d = d[d > 0]
            if d.size:
                self.step = min(self.step, float(d.min()))
        self._last_y = float(y[-1])
        first = self._n_seg == 0
        new = self._x_end + np.cumsum(y - self._ref)
        if first:
            new = np.concatenate(([0.0], new))   # the segment's angle sums start at x_0 = 0
        g0 = self._n_seg + (0 if first else 1)   # angle index of new[0]
        self._x_end = float(new[-1])
        self._n_seg += y.size
        keep = 2 * self.exact_m + 1
        level = 0
        pts_new: np.ndarray | None = None        # a new level's whole history, from its parent
        while level < len(self._levels):
            tail, nxt = self._levels[level]
            stride = 1 << level
            if pts_new is None:
                pts = new[max(0, nxt - g0)::stride]
            else:
                pts, pts_new = pts_new, None
            z = np.concatenate((tail, pts))
            self._levels[level][1] = nxt + stride * pts.size
            if level == 0:
                for k in range(0, self._k0 + 1):
                    self._add(k, z, tail.size, 1 << k)
            else:
                self._add(self._k0 + level, z, tail.size, self.exact_m)
            if z.size > keep and level + 1 == len(self._levels):
                # about to drop points this level has held since the segment began: the
                # next level takes every other one (angle index multiple of 2^(level+1))
                self._levels.append([np.zeros(0), 0])
                pts_new = z[0::2]
            self._levels[level][0] = z[-keep:]
            level += 1

    def result(self, ci: float = 0.68, alphas: np.ndarray | None = None) -> AllanResult | None:
        """The curve so far on the octave grid (None before a first term); alpha 0 unless given."""
        ks = [k for k, c in enumerate(self.counts) if c > 0]
        if not ks:
            return None
        ms = np.array([1 << k for k in ks], dtype=np.int64)
        sums = np.array([self.sums[k] for k in ks])
        counts = np.array([self.counts[k] for k in ks], dtype=np.int64)
        avar = sums / (2.0 * ms.astype(float) ** 2 * counts)
        segs = tuple(self.segment_samples + ([self._n_seg] if self._n_seg else []))
        alphas = np.zeros(ms.size, dtype=np.int64) if alphas is None else np.asarray(alphas, dtype=np.int64)
        phase = tuple(n + 1 for n in segs)
        edf = np.array([edf_segments(int(a), int(m), phase, True) for a, m in zip(alphas, ms)])
        n_d = self.counts[0] if self.counts else 0
        kurt = white_excess_kurtosis(self.sums[0], self.sum_d4, n_d) if n_d else 0.0
        white_var = self.sums[0] / n_d / 2.0 if n_d else 0.0
        lo, hi = chi2_interval(avar, heavy_tail_edf(avar, edf, ms, white_var, kurt, int(sum(segs))), ci)
        return AllanResult(tau_s=ms / self.sample_rate_hz, adev=np.sqrt(avar), adev_lo=np.sqrt(lo),
                           adev_hi=np.sqrt(hi), n_terms=counts, edf=edf, alpha=alphas, m=ms,
                           sample_rate_hz=self.sample_rate_hz, n_samples=int(sum(segs)), ci=ci,
                           overlapping=True, segment_samples=segs, white_excess_kurtosis=kurt,
                           step_to_noise=step_to_noise(self.step, white_var))

    @property
    def memory_floats(self) -> int:
        """Floats held for the live curve (the tails of every level)."""
        return int(sum(t.size for t, _ in self._levels))
