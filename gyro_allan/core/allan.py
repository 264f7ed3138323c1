"""Allan deviation of gyro rate samples, with tau grids and chi-square confidence intervals.

Overlapping Allan variance of rate samples y_k at interval tau0 (IEEE Std 952-1997 annex C,
eq. C.14; NIST SP 1065 eq. 11, p. 16), written with the angle x_k = tau0 * sum_{i<k} y_i:

    AVAR(tau) = 1 / (2 tau^2 (N - 2m)) * sum_{k=0}^{N-2m-1} (x_{k+2m} - 2 x_{k+m} + x_k)^2

with tau = m tau0 and N + 1 angle points. The non-overlapping form (NIST SP 1065 eq. 6,
p. 14) strides k by m. Intervals: chi-square with the Greenhall-Riley EDF
(NIST SP 1065 sec. 5.3, eq. 43): AVAR * edf / chi2_{(1±p)/2}(edf).

A record with gaps is a list of uniform segments: every segment contributes its own
second differences (none straddles a gap), the sums and their counts add up, and the EDF
pools the segments' EDFs (edf.edf_segments). A segment too short for a tau adds nothing
there (the IEEE 952 / NIST SP 1065 estimator per segment, pooled by term count).
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from gyro_allan.core.edf import chi2_ppf, edf_segments, lag1_noise_id
from gyro_allan.core.kernels import angle_sums, lag1_power_sums, overlapping_sums, smallest_step
from gyro_allan.errors import InputError

#: chunk length of the running sum: the chunk stays in cache
_CHUNK = 1 << 16
#: at most this many tau-averages feed the lag-1 noise identification
_ID_MAX_AVERAGES = 100_000

ProgressFn = Callable[[int, int], None]
#: sample rates accepted: taus (1/rate .. record length) then stay within 1e-12..1e15 s, where
#: every term's basis (tau^-2 .. tau^2) and its square in the fit's covariance stay finite
MIN_RATE_HZ = 1e-6
MAX_RATE_HZ = 1e12


@dataclass(frozen=True)
class AllanResult:
    """Allan deviation at each tau; every rate-like quantity is in rad/s (or the input unit)."""

    tau_s: np.ndarray
    adev: np.ndarray
    adev_lo: np.ndarray
    adev_hi: np.ndarray
    n_terms: np.ndarray
    edf: np.ndarray
    alpha: np.ndarray
    m: np.ndarray
    sample_rate_hz: float
    n_samples: int
    ci: float
    overlapping: bool
    #: samples of each uniform segment the curve pools (one segment: (n_samples,))
    segment_samples: tuple[int, ...] = ()
    #: excess kurtosis of the white rate noise (0 for Gaussian; heavy tails, spikes: > 0), from
    #: the samples' first differences (white_excess_kurtosis); widens N's interval in the fit
    white_excess_kurtosis: float = 0.0
    #: the output's smallest step (LSB) over the white noise's sd (allan.step_to_noise); 0: none
    step_to_noise: float = 0.0

    def __post_init__(self) -> None:
        if not self.segment_samples:
            object.__setattr__(self, "segment_samples", (int(self.n_samples),))

    @property
    def avar(self) -> np.ndarray:
        """Allan variance, (rad/s)^2."""
        return self.adev**2

    def subset(self, keep: np.ndarray) -> AllanResult:
        """The same result on the taus where ``keep`` (bool mask or indices) selects."""
        return AllanResult(self.tau_s[keep], self.adev[keep], self.adev_lo[keep], self.adev_hi[keep],
                           self.n_terms[keep], self.edf[keep], self.alpha[keep], self.m[keep],
                           self.sample_rate_hz, self.n_samples, self.ci, self.overlapping,
                           self.segment_samples, self.white_excess_kurtosis, self.step_to_noise)

    def octave(self) -> AllanResult:
        """The taus whose m is a power of two (the grid the fit uses)."""
        return self.subset((self.m & (self.m - 1)) == 0)

    @property
    def duration_s(self) -> float:
        """Data the curve was computed from, s (the segments' samples; gaps not counted)."""
        return self.n_samples / self.sample_rate_hz

    @property
    def segment_phase_points(self) -> tuple[int, ...]:
        """Angle points of each segment (samples + 1), the EDF's N."""
        return tuple(n + 1 for n in self.segment_samples)

    @cached_property
    def grid_key(self) -> tuple[tuple[int, ...], tuple[int, ...], tuple[float, ...]]:
        """(m, segment_phase_points, tau_s) as tuples: the key of the fit's caches per tau grid
        (computed once per result; a selection asks ~10^4 times)."""
        return tuple(self.m.tolist()), self.segment_phase_points, tuple(self.tau_s.tolist())

    @cached_property
    def overlapping_octaves(self) -> bool:
        """Overlapping estimates on an octave grid (m powers of two): the grid whose AVAR
        correlations between taus are tabulated (fit.avar_covariance)."""
        return bool(self.overlapping and np.all(self.m & (self.m - 1) == 0))


def check_sample_rate(sample_rate_hz: float) -> None:
    """Reject a sample rate no Allan variance can be computed at (not positive, not finite, or
    outside MIN_RATE_HZ..MAX_RATE_HZ, where a unit mistake lies)."""
    if not (isinstance(sample_rate_hz, (int, float)) and math.isfinite(sample_rate_hz)
            and sample_rate_hz > 0):
        raise InputError(f"sample rate {sample_rate_hz!r} Hz must be a positive number — "
                         "pass --rate HZ")
    if not MIN_RATE_HZ <= sample_rate_hz <= MAX_RATE_HZ:
        raise InputError(f"sample rate {sample_rate_hz:g} Hz is outside {MIN_RATE_HZ:g}..{MAX_RATE_HZ:g} Hz, where "
                         f"the noise terms' tau^-2..tau^2 stay finite — give the rate in Hz (not the period)")


def validate_rate(rate: np.ndarray, sample_rate_hz: float) -> np.ndarray:
    """Promote samples to float64 and reject what no Allan variance can be computed from."""
    check_sample_rate(sample_rate_hz)
    y = np.asarray(rate)
    if y.ndim != 1:
        raise InputError(f"rate samples must be one-dimensional, got shape {y.shape} — "
                         "pick one column or axis")
    if not (np.issubdtype(y.dtype, np.number) or y.dtype == bool):
        raise InputError(f"rate samples have non-numeric dtype {y.dtype} — give numbers")
    y = y.astype(np.float64, copy=False)
    if y.size < 3:
        raise InputError(f"{y.size} samples are too few — an Allan variance needs at least 3")
    finite = np.isfinite(y)
    if not finite.all():
        bad = np.flatnonzero(~finite)
        raise InputError(f"{bad.size} non-finite samples, the first at index {bad[0]} — "
                         "remove or interpolate them before the analysis")
    return y


def angle_from_rate(y: np.ndarray, inv_k: float = 1.0, out: np.ndarray | None = None) -> np.ndarray:
    """Angle sums x_k = sum_{i<k} (y_i inv_k - mean), k = 0..N, in units of rate samples.

    The mean is removed first (it cancels exactly in a second difference but would
    dominate the sums), from a sum with one refinement pass over y - mean (which removes
    the first sum's rounding). The running sum restarts in every cache-sized chunk and the
    chunk's offset is added once per point, so rounding grows with the partial sums of
    one chunk rather than with the whole record (float64 throughout; a bias of 1e6
    times the noise over 1e7 samples matches an extended-precision reference to 1e-12,
    see test_allan.py). inv_k, an exact power of two, scales the samples on the way (no
    scaled copy). Compiled (kernels.angle_sums): numpy's mean, refinement and chunked
    cumsum took 0.29 s of one core per 10 h, 1 kHz axis (by hand). out: a float64 buffer of
    at least N + 1 elements to write them into (its first N + 1 are returned).
    """
    x = np.empty(y.size + 1, dtype=np.float64) if out is None else out[:y.size + 1]
    angle_sums(y, inv_k, _CHUNK, x)
    return x


def tau_grid(spec: str | Sequence[float], n_samples: int, sample_rate_hz: float,
             with_octaves: bool = False) -> np.ndarray:
    """Averaging factors m for a grid name or explicit taus; at least one difference remains.

    ``octave``: m = 1, 2, 4, ...; ``decade``: 1, 2, 4 x 10^k; ``log:K``: K per decade
    (integer m de-duplicated); a sequence: explicit taus in seconds, rounded to whole m.
    m never exceeds N/2 so that N + 1 - 2m >= 1 difference term exists.
    """
    m_max = n_samples // 2
    if m_max < 1:
        raise InputError(f"{n_samples} samples leave no tau with a difference term — record longer")
    if isinstance(spec, str):
        name = spec.strip().lower()
        if name == "octave":
            ms = 2 ** np.arange(0, int(math.log2(m_max)) + 1)
        elif name == "decade":
            ms = np.array([b * 10**k for k in range(0, int(math.log10(m_max)) + 2) for b in (1, 2, 4)])
        elif name.startswith("log"):
            _, _, per = name.partition(":")
            try:
                k = int(per) if per else 10
            except ValueError:
                raise InputError(f"tau grid {spec!r} is not log:K with an integer K — "
                                 "write e.g. log:10") from None
            if k < 1:
                raise InputError(f"tau grid {spec!r} needs K >= 1 points per decade — e.g. log:10")
            exps = np.arange(0, math.log10(m_max) * k + 1) / k
            ms = np.unique(np.round(10.0**exps).astype(np.int64))
        else:
            raise InputError(f"unknown tau grid {spec!r} — use octave, decade, log:K or a list of taus")
    else:
        taus = np.asarray(list(spec), dtype=float)
        if taus.size == 0 or not np.all(np.isfinite(taus)) or np.any(taus <= 0):
            raise InputError("explicit taus must be positive finite seconds — e.g. --taus 0.1,1,10")
        ms = np.round(taus * sample_rate_hz)
        if ms.min() < 1:
            # it was raised to one sample quietly: 0.001 s at 100 Hz came out as a 0.01 s row
            raise InputError(f"tau {np.min(taus):g} s is shorter than this record's sample period "
                             f"{1.0 / sample_rate_hz:g} s, the shortest tau — drop it")
        ms = np.unique(ms.astype(np.int64))
        if ms[-1] > m_max:
            raise InputError(f"tau {ms[-1] / sample_rate_hz:g} s is beyond the longest tau "
                             f"{m_max / sample_rate_hz:g} s this record allows — drop it or record longer")
    ms = np.asarray(ms, dtype=np.int64)
    if with_octaves:
        ms = np.union1d(ms, 2 ** np.arange(0, int(math.log2(m_max)) + 1))
    return ms[(ms >= 1) & (ms <= m_max)]


#: pieces of the record per thread pool
_PIECES = 16
#: differences of each segment the output's step is looked for in: a quantiser's one-LSB changes
#: are among the first 2^20, and the branch that finds the least does not vectorise (over the
#: whole record it tripled the lag-1 pass, 0.021 -> 0.064 s for 36 M samples)
STEP_PROBE = 1 << 20


def white_excess_kurtosis(sum_d2: float, sum_d4: float, count: int) -> float:
    """Excess kurtosis of white rate noise y from its first differences d (sums of d^2, d^4).

    For independent y, cum4(d) = 2 cum4(y) and var(d) = 2 var(y), so kappa_y = 2 kappa_d with
    kappa_d = E d^4 / (E d^2)^2 - 3 (cumulants of independent terms add; Cramer 1946, ch. 15).
    Slow terms (B, K, R) hardly move a first difference, so they do not dilute it as they
    dilute the samples' own."""
    if count < 2 or not sum_d2 > 0:
        return 0.0
    m2 = sum_d2 / count
    return 2.0 * (sum_d4 / count / (m2 * m2) - 3.0)


def step_to_noise(step: float, white_var: float) -> float:
    """The smallest nonzero change between consecutive samples (a quantised output's LSB) over
    the sd of the white noise; 0 when no two samples differ or the noise is 0. Continuous
    samples give << 1 (the least of up to 2^20 differences: 6e-6 on the Xsens record; the test
    holds it under 1e-3); a quantiser whose step is the noise's sd gives ~1 or a little less."""
    if not (math.isfinite(step) and white_var > 0):
        return 0.0
    return step / math.sqrt(white_var)


def heavy_tail_edf(avar: np.ndarray, edf: np.ndarray, m: np.ndarray, white_var: float, kurtosis: float,
                   n_samples: int) -> np.ndarray:
    """The EDF of each AVAR point once the white noise's fourth cumulant is counted.

    A chi-square EDF assumes Gaussian noise. White noise of variance s^2 and excess kurtosis
    kappa adds kappa s^4 / (N m^2) to the variance of the overlapping or non-overlapping AVAR
    at every m (each sample enters 2 terms of weight 1/m, or 2m of weight 1/m^2, in the
    fourth-cumulant part of the variance of a sum of squares; Cramer 1946, ch. 27), against
    the Gaussian 2 AVAR^2 / edf. The expected AVAR is at least the white part s^2 / m, so a
    point that came out below it (by chance, at the longest taus) is weighed against that, not
    against itself. A platykurtic kappa < 0 (uniform quantisation) keeps the Gaussian EDF,
    which is then conservative."""
    white = white_var / m.astype(float)
    if not (kurtosis > 0 and white_var > 0):
        return edf
    ref = np.maximum(avar, white)
    return edf / (1.0 + edf * kurtosis * (white / ref) ** 2 / (2.0 * n_samples))


def second_difference_sums(x: np.ndarray, ms: np.ndarray, overlapping: bool = True,
                           progress: ProgressFn | None = None,
                           workers: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Sum of squared second differences of x at lag m, and how many were summed.

    The overlapping sums run in pieces of the record, every tau in each, on a thread pool
    (the compiled kernel releases the GIL); the pieces are added in record order, so the
    result does not depend on which thread finished first.
    """
    n_phase = x.size
    ms_list = [int(m) for m in ms]
    if overlapping:
        counts = np.array([n_phase - 2 * m for m in ms_list], dtype=np.int64)
        m_arr = np.asarray(ms_list, dtype=np.int64)
        n_terms = int(counts.max()) if counts.size else 0
        if n_phase < _CHUNK:
            # a short segment: a thread pool costs more than the sums
            sums = overlapping_sums(x, m_arr, 0, n_terms)
            if progress is not None:
                progress(len(ms_list), len(ms_list))
            return sums, counts
        workers = workers or os.cpu_count() or 1
        # pieces of the terms (all taus in each), more than the threads so progress moves
        cuts = np.linspace(0, n_terms, _PIECES + 1).astype(np.int64)
        done = 0
        with ThreadPoolExecutor(max_workers=max(1, workers)) as pool:
            futures = [pool.submit(overlapping_sums, x, m_arr, int(a), int(b)) for a, b in zip(cuts[:-1], cuts[1:])]
            for _ in as_completed(futures):
                done += 1
                if progress is not None:
                    progress(done * len(ms_list) // _PIECES, len(ms_list))
        sums = np.sum([f.result() for f in futures], axis=0)
        return sums, counts
    sums = np.zeros(len(ms_list))
    counts = np.zeros(len(ms_list), dtype=np.int64)
    for i, m in enumerate(ms_list):
        xs = x[::m]
        d = (xs[2:] - xs[1:-1]) - (xs[1:-1] - xs[:-2])
        sums[i] = float(np.dot(d, d))
        counts[i] = d.size
        if progress is not None:
            progress(i + 1, len(ms_list))
    return sums, counts


def identify_alphas(x: np.ndarray, ms: np.ndarray) -> np.ndarray:
    """Dominant power-law alpha at each m (lag-1 ACF of tau-averages, from the angle sums).

    Where too few averages exist the last identified alpha is carried on;
    white rate noise (alpha = 0) is assumed until one is identified.
    """
    alphas = np.zeros(ms.size, dtype=np.int64)
    last = 0
    for i, m in enumerate(ms.tolist()):
        # 1e5 averages resolve r1 to about 0.003; more would only cost memory
        stop = min(x.size, _ID_MAX_AVERAGES * m + 1)
        means = np.diff(x[:stop:m]) / m
        a = lag1_noise_id(means)
        if a is not None:
            last = a
        alphas[i] = last
    return alphas


def chi2_interval(avar: np.ndarray, edf: np.ndarray, ci: float) -> tuple[np.ndarray, np.ndarray]:
    """Chi-square interval of AVAR at two-sided level ci (NIST SP 1065 eq. 43, p. 45)."""
    edf = np.maximum(np.asarray(edf, dtype=float), 1e-3)
    lo = avar * edf / chi2_ppf(0.5 + ci / 2.0, edf)
    hi = avar * edf / chi2_ppf(0.5 - ci / 2.0, edf)
    return lo, hi


def check_segments(segments: Sequence[tuple[int, int]] | None, n: int) -> list[tuple[int, int]]:
    """Uniform segments as [start, stop) sample indices: in order, within 0..n, not overlapping."""
    if segments is None:
        return [(0, n)]
    out = [(int(a), int(b)) for a, b in segments]
    last = 0
    for a, b in out:
        if not (last <= a < b <= n):
            raise InputError(f"segment [{a}, {b}) is empty, out of order or beyond the {n} samples — "
                             f"give ordered, non-overlapping [start, stop) index pairs")
        last = b
    if not out:
        raise InputError("no segment given — give at least one [start, stop) index pair")
    return out


def allan_deviation(rate: np.ndarray, sample_rate_hz: float,
                    taus: str | Sequence[float] = "log:10", overlapping: bool = True,
                    ci: float = 0.68, alphas: np.ndarray | None = None,
                    progress: ProgressFn | None = None, with_octaves: bool = False,
                    segments: Sequence[tuple[int, int]] | None = None,
                    angle_buffer: np.ndarray | None = None) -> AllanResult:
    """Overlapping (default) or non-overlapping Allan deviation of rate samples.

    IEEE Std 952-1997 eq. C.14 / NIST SP 1065 eq. 11 (overlapping), eq. 6 (non-overlapping),
    per uniform segment, pooled by term count.

    Args:
        rate: rate samples in any unit (rad/s recommended); float32 and integers are
            promoted to float64, never summed in their own type.
        sample_rate_hz: sampling rate, Hz (tau0 = 1 / sample_rate_hz).
        taus: ``octave``, ``decade``, ``log:K`` or explicit taus in s.
        overlapping: overlapping estimator (stride 1) or not (stride m).
        ci: two-sided confidence level of the intervals, in (0, 1).
        alphas: power-law exponent per tau for the EDF; identified from the data if None.
        progress: called with (taus done, taus total).
        with_octaves: add the octave taus (m = 2^k) the fit uses to the grid.
        segments: uniform stretches as [start, stop) indices into rate (samples outside
            them are not used); None is the whole record. The longest sets the longest tau.
        angle_buffer: contiguous float64 scratch of at least (longest segment + 1) elements
            for the angle sums, which a caller analysing several axes of one record passes to
            each (a fresh record's 288 MB at 10 h, 1 kHz is faulted in, and its first huge
            pages compacted, anew for every axis otherwise: 0.1-1 s each, by hand).

    Returns:
        AllanResult with ADEV and bounds in the input unit; n_terms and the EDF count
        every segment that reaches the tau.
    """
    if not 0.0 < ci < 1.0:
        raise InputError(f"confidence level {ci=} must lie strictly between 0 and 1 — e.g. 0.68")
    y = validate_rate(rate, sample_rate_hz)
    segs = check_segments(segments, y.size)
    lengths = [b - a for a, b in segs]
    longest = int(np.argmax(lengths))
    ms = tau_grid(taus, lengths[longest], sample_rate_hz, with_octaves)
    # any finite scale: far from 1, the samples are divided by a power of two (exact, the
    # same digits) so that squared differences neither overflow nor underflow
    peak = max(max(float(np.max(y[a:b])), -float(np.min(y[a:b]))) for a, b in segs)   # no |y| temporary
    k = math.ldexp(1.0, math.frexp(peak)[1]) if peak > 0 and not 2.0**-60 < peak < 2.0**60 else 1.0
    sums = np.zeros(ms.size)
    counts = np.zeros(ms.size, dtype=np.int64)
    lag1 = np.zeros(2)             # sum d^2, d^4 of the rate's first differences (heavy tails)
    step = math.inf                # their smallest nonzero size (a quantiser's LSB)
    n_d = n_lag1 = 0               # those differences, and the samples they come from
    for j, (a, b) in enumerate(segs):
        reach = ms <= (b - a) // 2          # a segment adds terms only at the taus it spans
        if not reach.any():
            continue
        ys = y[a:b]
        if angle_buffer is not None and (angle_buffer.dtype != np.float64 or angle_buffer.ndim != 1
                                         or not angle_buffer.flags.c_contiguous or angle_buffer.size < b - a + 1):
            raise InputError(f"angle_buffer must be contiguous 1-D float64 of at least {b - a + 1} elements — "
                             f"allocate np.empty(longest segment + 1)")
        x = angle_from_rate(ys, 1.0 / k, angle_buffer)
        # progress: taus of a single segment, segments of several
        s_j, c_j = second_difference_sums(x, ms[reach], overlapping, progress if len(segs) == 1 else None)
        if progress is not None and len(segs) > 1:
            progress(j + 1, len(segs))
        sums[reach] += s_j
        counts[reach] += c_j
        lag1 += lag1_power_sums(ys, 1.0 / k)
        step = min(step, smallest_step(ys[:STEP_PROBE + 1], 1.0 / k))
        n_d += b - a - 1
        n_lag1 += b - a
        if j == longest and alphas is None:
            # identified on the longest segment, which reaches every tau of the grid (here,
            # before a later segment's angle sums may take its buffer)
            alphas = identify_alphas(x, ms)
    m_f = ms.astype(float)
    avar = sums / (2.0 * m_f**2 * counts)
    alphas = np.asarray(alphas, dtype=np.int64)
    phase = tuple(n + 1 for n in lengths)
    edf = np.array([edf_segments(int(a), int(m), phase, overlapping) for a, m in zip(alphas, ms)])
    kurt = white_excess_kurtosis(float(lag1[0]), float(lag1[1]), n_d)
    white_var = float(lag1[0]) / max(n_d, 1) / 2.0      # var(y) = var(d) / 2, in the scaled unit
    lo, hi = chi2_interval(avar, heavy_tail_edf(avar, edf, ms, white_var, kurt, n_lag1), ci)
    tau0 = 1.0 / sample_rate_hz
    return AllanResult(tau_s=m_f * tau0, adev=np.sqrt(avar) * k, adev_lo=np.sqrt(lo) * k,
                       adev_hi=np.sqrt(hi) * k, n_terms=counts, edf=edf, alpha=alphas, m=ms,
                       sample_rate_hz=float(sample_rate_hz), n_samples=int(sum(lengths)), ci=ci,
                       overlapping=overlapping, segment_samples=tuple(lengths), white_excess_kurtosis=kurt,
                       step_to_noise=step_to_noise(step, white_var))
