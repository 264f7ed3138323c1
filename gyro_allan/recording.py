"""Crash-safe static recordings of sensor_msgs/Imu as rosbag2 segments, and the static-scene check.

No rclpy: the recorder node feeds serialised messages in; this module writes them with
rosbags' rosbag2 writer (sqlite3 storage, so standard tools open it) and commits every
flush, so a SIGKILL loses at most the last flush period. A restart opens a new segment;
a segment killed before its close has no metadata.yaml but its .db3 is complete up to
the last commit, and io.bag reads a .db3 directly. The quality report (gaps, disorder,
duplicates, motion) is written next to the segments as quality.json at every flush and
carried over restarts (Quality.load, unaccounted); read_recording reads the directory
back as one recording for the analysis.
"""

from __future__ import annotations

import json
import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from gyro_allan.core.kernels import batch_medians
from gyro_allan.errors import InputError, NoMessagesError
from gyro_allan.io import imu_cdr
from gyro_allan.io.timing import StampStream

SEGMENT_PREFIX = "segment_"


def segments(output_dir: str | Path) -> list[Path]:
    """The recording's segments, oldest first (each a rosbag2 directory)."""
    return sorted(p for p in Path(output_dir).glob(f"{SEGMENT_PREFIX}*") if p.is_dir())


def is_recording_dir(path: str | Path) -> bool:
    """A recorder output directory: segment directories (and usually quality.json)."""
    p = Path(path)
    return p.is_dir() and not (p / "metadata.yaml").exists() and bool(segments(p))


def read_recording(output_dir: str | Path, topic: str | None, stamps: str = "header", progress=None,
                   frame_id: str | None = None):
    """Every segment of a recorder output directory, motion intervals (quality.json) cut out.

    Returns (io.bag.ImuSeries, info). Segment files are joined in order; where a file's
    stamps start before the previous file's end (a clock that restarted), the two are
    not merged by sorting: each keeps its own uniform segments. Cutting a motion interval
    out leaves a gap, so the analysis never stitches across it (io.timing).
    """
    from gyro_allan.io.bag import ImuSeries, read_imu
    from gyro_allan.io.timing import check_timing

    out = Path(output_dir)
    files = segments(out)
    if not files:
        raise InputError(f"no recording segments in {out} — record first (imu_recorder) or pass a bag")
    quality: dict = {}
    qpath = out / "quality.json"
    if qpath.exists():
        try:
            quality = json.loads(qpath.read_text())
        except (OSError, ValueError) as exc:
            raise InputError(f"{qpath} is not readable JSON ({exc}) — restore it, or move it away to analyse "
                             f"without its motion intervals") from None
    motion = np.array(quality.get("motion_intervals_ns", []), dtype=np.int64).reshape(-1, 2)
    topic = None if topic is None else "/" + topic.lstrip("/")
    parts, used_files, empty = [], [], []
    for f in files:
        try:
            parts.append(read_imu(f, topic, stamps, progress=progress, frame_id=frame_id, other_rates=False))
            used_files.append(f)
        except NoMessagesError:
            empty.append(f.name)        # killed before its first commit: nothing to lose
    if not parts:
        raise InputError(f"the segments of {out} hold no {topic or 'sensor_msgs/Imu'} messages — check the "
                         f"topic or record first")
    if len({p.topic for p in parts}) > 1:     # topic None: each segment's only Imu topic
        raise InputError(f"the segments of {out} hold different Imu topics "
                         f"({', '.join(sorted({p.topic for p in parts}))}) — pick one with --topic")
    files = used_files
    # chains: runs of files each starting after the previous one ends
    chains: list[list] = [[parts[0]]]
    overlaps = []
    for prev, part, f in zip(parts, parts[1:], files[1:]):
        if part.stamp_ns[0] <= prev.stamp_ns[-1]:
            overlaps.append(f.name)
            chains.append([part])
        else:
            chains[-1].append(part)
    stamp_l, gyro_l, accel_l, segs, timings = [], [], [], [], []
    excluded = 0
    offset = 0
    for chain in chains:
        st = np.concatenate([p.stamp_ns for p in chain])
        keep = ~in_motion(st, motion)
        excluded += int((~keep).sum())
        st, g, a, tm = check_timing(st[keep], np.concatenate([p.gyro_rad_s for p in chain])[keep],
                                    np.concatenate([p.accel_m_s2 for p in chain])[keep],
                                    source=f"the stamps of {out}")
        stamp_l.append(st)
        gyro_l.append(g)
        accel_l.append(a)
        segs += [(i + offset, j + offset) for i, j in tm["segments"]]
        timings.append(tm)
        offset += st.size
    steps = np.array([tm["nominal_step_ns"] for tm in timings])
    if np.any(np.abs(steps / steps[0] - 1.0) > 0.01):
        raise InputError(f"the segments of {out} have different sample periods ({', '.join(f'{s * 1e-6:.4g}' for s in steps)} ms) "
                         f"— analyse each segment directory on its own")
    timing = dict(timings[0]) if len(timings) == 1 else {
        "messages": sum(t["messages"] for t in timings), "used": sum(t["used"] for t in timings),
        "median_step_ns": timings[0]["median_step_ns"], "nominal_step_ns": float(steps[0]),
        "nominal_from": timings[0]["nominal_from"], "span_ns": sum(t["span_ns"] for t in timings),
        **{k: sum(t[k] for t in timings) for k in ("out_of_order", "duplicates_dropped", "gaps", "gap_seconds",
                                                   "jittered_back", "repeated_stamps", "other_rate_dropped")},
        **{k: timings[0][k] for k in ("out_of_order_at", "duplicates_at", "gaps_at", "jittered_back_at",
                                      "repeated_stamps_at")},
        "step_jitter_relative": max(t["step_jitter_relative"] for t in timings),
        "non_uniform": any(t["non_uniform"] for t in timings),
        "other_periods": [r for t in timings for r in t["other_periods"]]}
    timing["messages"] = sum(p.timing["messages"] for p in parts)      # as read, before the motion cut
    timing["segments"] = segs
    timing["longest_segment_samples"] = max(b - a for a, b in segs)
    timing["corrupt_messages"] = sum(p.timing.get("corrupt_messages", 0) for p in parts)
    timing["corrupt_at"] = next((p.timing["corrupt_at"] for p in parts if p.timing.get("corrupt_messages")), None)
    held = [p.timing["held"] for p in parts if p.timing.get("held")]
    if held:    # each file's held samples were dropped as it was read (io.timing.check_timing)
        timing["held"] = {**held[0], "dropped": sum(h["dropped"] for h in held), "kept": sum(h["kept"] for h in held)}
    timing["held_dropped"] = sum(p.timing.get("held_dropped", 0) for p in parts)
    # the stretches at another period are the chains' (a file's own check leaves them to the
    # record: a file half at each rate cannot tell which is the record's), each placed from
    # the record's first stamp; the non-finite messages each file dropped as it was read
    t0 = min([int(p.stamp_ns[0]) for p in parts] + [r["from_ns"] for r in timing["other_periods"]])
    timing["other_periods"] = [{**r, "from_s": (r["from_ns"] - t0) * 1e-9} for r in timing["other_periods"]]
    timing["non_finite_dropped"] = sum(p.timing.get("non_finite_dropped", 0) for p in parts)
    timing["non_finite_at"] = next((p.timing["non_finite_at"] for p in parts if p.timing.get("non_finite_dropped")), [])
    for key, add in (("stuck_dropped", sum), ("stuck_runs", sum), ("stuck_longest", max)):
        timing[key] = add([p.timing.get(key, 0) for p in parts])
    timing["stuck_at"] = next((p.timing["stuck_at"] for p in parts if p.timing.get("stuck_dropped")), [])
    timing["motion_samples_excluded"] = excluded
    spikes = {a: {"spikes": int(c["spikes"]), "peak_sigma": float(c.get("spike_peak_sigma", 0.0))}
              for a, c in quality.get("static_check", {}).items() if c.get("spikes")}
    if spikes:      # what the recorder's static check kept as noise (analysis.spike_warning)
        timing["spikes"] = spikes
    timing["files"] = len(files)
    timing["empty_files"] = len(empty)
    series = ImuSeries(parts[0].topic, parts[0].frame_id, np.concatenate(stamp_l), np.concatenate(gyro_l),
                       np.concatenate(accel_l), 1e9 / float(steps[0]), stamps, timing,
                       sum(p.read_s for p in parts), sum(p.decoded_fast for p in parts),
                       sum(p.decoded_slow for p in parts))
    info = {"files": [str(f) for f in files], "empty_files": empty, "motion_intervals": int(motion.shape[0]),
            "motion_samples_excluded": excluded, "overlapping_files": overlaps, "quality": quality}
    return series, info


#: a gyro rate this many sigma of its noise from the static reference is motion (StaticCheck)
MOTION_K_SIGMA = 10.0
#: ... once it has lasted this many samples in a row; a shorter departure is a spike, kept as noise.
#: Cut with the pad, the spikes of a heavy-tailed gyro (1 % of its samples 10x wider) took 43 % of
#: a 20-min bag and left N 21 % low; a turn, a pick-up or a knock lasts longer than two samples
MOTION_MIN_SAMPLES = 3


@dataclass
class StaticCheck:
    """Flags samples whose rate departs from the static reference by more than k sigma for
    ``min_run`` samples in a row or more; shorter departures are spikes, counted, not flagged.

    sigma: per-sample noise from the first ``warmup`` samples (MAD of first differences /
    sqrt(2), robust to a bias); reference: median of the clean samples of each flush,
    followed with a time constant of ``follow_s`` (bias drift is not motion). A motion is
    flagged from its first sample when that lies in the same batch; else the cut's pad
    (MOTION_PAD_S) covers the min_run - 1 samples the last batch could not yet judge.
    """

    k_sigma: float = MOTION_K_SIGMA
    warmup: int = 500
    follow_s: float = 60.0
    min_run: int = MOTION_MIN_SAMPLES
    sigma: float | None = None
    reference: float | None = None
    #: departures shorter than min_run that have ended, and the largest of them, in sigma
    spikes: int = 0
    spike_peak_sigma: float = 0.0
    _warm: list[np.ndarray] = field(default_factory=list)
    _run: int = 0                   # departed samples in a row at the end of the last batch
    _run_peak: float = 0.0          # their largest departure, sigma

    def update(self, t_s: np.ndarray, rate: np.ndarray) -> np.ndarray:
        """Motion mask for this batch."""
        if self.sigma is None:
            self._warm.append(rate)
            warm = np.concatenate(self._warm)
            if warm.size < self.warmup:
                return np.zeros(rate.size, bool)
            d = np.diff(warm)
            self.sigma = max(1.4826 * float(np.median(np.abs(d - np.median(d)))) / math.sqrt(2.0), 1e-12)
            self.reference = float(np.median(warm))
            self._warm.clear()
        dev = np.abs(rate - self.reference) / self.sigma
        over = dev > self.k_sigma
        moving = self._long_runs(over, dev)
        clean = rate[~over]
        if clean.size and t_s.size > 1:
            self.follow(float(np.median(clean)), float(t_s[-1] - t_s[0]))
        return moving

    def departure(self, lo: float, hi: float) -> float:
        """The largest departure from the reference, in sigma, of rates within [lo, hi]:
        max |rate - reference| is max(hi - ref, ref - lo), rounding being monotonic."""
        return max(hi - self.reference, self.reference - lo) / self.sigma

    def quiet(self, lo: float, hi: float) -> bool:
        """Whether update() would find nothing in a batch whose rates lie within [lo, hi], with
        nothing carried in (update()'s own comparison, on departure()); then follow() is all it
        would do."""
        return self.sigma is not None and not self._run and self.departure(lo, hi) <= self.k_sigma

    def follow(self, median: float, span_s: float) -> None:
        """The reference follows a batch's median of clean samples, with time constant follow_s."""
        self.reference += min(1.0, (span_s or 1.0) / self.follow_s) * (median - self.reference)

    def _long_runs(self, over: np.ndarray, dev: np.ndarray) -> np.ndarray:
        """The samples of ``over`` in a run of min_run or more (the run so far, across batches);
        runs that ended shorter are counted as spikes."""
        idx = np.arange(over.size)
        # the last index at or before i that was not over; a run carried in starts before 0
        last_not = np.maximum.accumulate(np.where(over, -1 - self._run, idx))
        run = np.where(over, idx - last_not, 0)
        if over.size and not over[0] and 0 < self._run < self.min_run:
            self._count_spike(self._run_peak)               # the last batch's trailing run ended here
        ends = np.flatnonzero(over[:-1] & ~over[1:])
        ends = ends[run[ends] < self.min_run]               # short runs that ended: spikes
        if ends.size:
            # each spike's peak, vectorised (a heavy-tailed gyro has ~1e5 of them in 10 h): its
            # samples in this batch, and the carried run's peak for one that began before it
            peaks = dev[ends]
            for back in range(1, self.min_run - 1):
                inside = (run[ends] > back) & (ends >= back)
                peaks[inside] = np.maximum(peaks[inside], dev[ends[inside] - back])
            peaks[ends - run[ends] + 1 < 0] = np.maximum(peaks[ends - run[ends] + 1 < 0], self._run_peak)
            self.spikes += int(ends.size)
            self.spike_peak_sigma = max(self.spike_peak_sigma, float(peaks.max()))
        if over.size:
            tail = int(run[-1])
            first = over.size - min(tail, over.size)
            peak = float(dev[first:].max()) if tail else 0.0
            self._run_peak = max(peak, self._run_peak) if tail > over.size else peak
            self._run = tail
        moving = over & (run >= self.min_run)
        qualified = np.flatnonzero(run == self.min_run)     # a run that just became motion: from its start
        for back in range(1, self.min_run):
            moving[qualified[qualified >= back] - back] = True
        return moving

    def close(self) -> None:
        """The record ended: a departure still under way that is shorter than min_run is a spike."""
        if 0 < self._run < self.min_run:
            self._count_spike(self._run_peak)
        self._run, self._run_peak = 0, 0.0

    def _count_spike(self, peak_sigma: float) -> None:
        self.spikes += 1
        self.spike_peak_sigma = max(self.spike_peak_sigma, peak_sigma)


@dataclass
class Quality:
    """Everything the recorder noticed over the whole recording (every run), by sample stamp (ns).

    It persists in quality.json: a restarted recorder loads it (Quality.load), counts what
    the disk holds beyond it (unaccounted) and goes on; nothing is reset by a restart.
    """

    samples: int = 0
    gaps: int = 0
    gap_s: float = 0.0
    out_of_order: int = 0
    #: messages stored twice (stamp and gyro repeat the one before: io.timing drops them)
    duplicates: int = 0
    #: stamps that repeat the one before with another sample (a coarse stamp clock: kept)
    repeated_stamps: int = 0
    motion_intervals_ns: list[list[int]] = field(default_factory=list)
    motion_samples: int = 0
    first_ns: int | None = None
    last_ns: int | None = None
    nominal_step_ns: float | None = None
    #: recorder starts that wrote into this directory (1 for an uninterrupted recording)
    runs: int = 0
    #: stamp where the current motion interval began, None when static
    motion_since_ns: int | None = None
    #: the static check's learned state per gyro axis: {"x": {"sigma": .., "reference": ..}}
    static_check: dict = field(default_factory=dict)
    #: the gaps of the stamps as they arrive (io.timing's definitions; not saved: a restart
    #: begins after a gap, and the stamps are probed again)
    stream: StampStream = field(default_factory=StampStream, repr=False, compare=False)
    #: the last sample's gyro (rad/s), to tell a duplicate from a repeated stamp (not saved)
    last_gyro: np.ndarray | None = field(default=None, repr=False, compare=False)

    @property
    def recorded_s(self) -> float:
        """Data held, s: samples times the nominal period (gaps and restarts not counted)."""
        if not self.samples or not self.nominal_step_ns:
            return 0.0
        return self.samples * self.nominal_step_ns * 1e-9

    @property
    def span_s(self) -> float:
        """From the first to the last stamp, s (gaps included)."""
        if self.first_ns is None or self.last_ns is None:
            return 0.0
        return (self.last_ns - self.first_ns) * 1e-9

    def intervals(self) -> list[list[int]]:
        """Motion intervals [start, stop) ns; one still open ends one period after the last stamp."""
        if self.motion_since_ns is None or self.last_ns is None:
            return list(self.motion_intervals_ns)
        return self.motion_intervals_ns + [[self.motion_since_ns, self.last_ns + int(self.nominal_step_ns or 1)]]

    def in_motion(self, stamps: np.ndarray) -> np.ndarray:
        """Which stamps (ns) lie in a motion interval [start, stop), the open one included."""
        out = np.zeros(stamps.size, bool)
        for a, b in self.intervals():
            out |= (stamps >= a) & (stamps < b)
        return out

    def to_dict(self) -> dict:
        return {"samples": self.samples, "gaps": self.gaps, "gap_s": self.gap_s,
                "out_of_order": self.out_of_order, "duplicates": self.duplicates,
                "repeated_stamps": self.repeated_stamps, "motion_intervals_ns": self.intervals(),
                "motion_samples": self.motion_samples,
                "motion_since_ns": self.motion_since_ns,
                "first_stamp_ns": self.first_ns, "last_stamp_ns": self.last_ns,
                "nominal_step_ns": self.nominal_step_ns, "recorded_s": self.recorded_s,
                "span_s": self.span_s, "runs": self.runs, "static_check": self.static_check}

    @classmethod
    def load(cls, output_dir: Path) -> Quality:
        """The quality.json of an earlier run, or a new Quality when there is none."""
        path = Path(output_dir) / "quality.json"
        if not path.exists():
            return cls()
        try:
            d = json.loads(path.read_text())
            since = d.get("motion_since_ns")
            intervals = [[int(a), int(b)] for a, b in d.get("motion_intervals_ns", [])]
            if since is not None and intervals and intervals[-1][0] == since:
                intervals = intervals[:-1]        # the open interval goes on in this run
            return cls(samples=int(d["samples"]), gaps=int(d["gaps"]), gap_s=float(d["gap_s"]),
                       out_of_order=int(d["out_of_order"]), duplicates=int(d["duplicates"]),
                       repeated_stamps=int(d.get("repeated_stamps", 0)),
                       motion_intervals_ns=intervals, motion_samples=int(d["motion_samples"]),
                       first_ns=d["first_stamp_ns"], last_ns=d["last_stamp_ns"],
                       nominal_step_ns=d.get("nominal_step_ns"), runs=int(d.get("runs", 1)),
                       motion_since_ns=since, static_check=dict(d.get("static_check", {})))
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise InputError(f"{path} of an earlier run is unreadable ({type(exc).__name__}: {exc}) — move it "
                             f"away (its recording is then re-checked from the segments) or choose a new "
                             f"output_dir") from None

    def update(self, stamps: np.ndarray, gyro: np.ndarray, checks: dict[int, StaticCheck]) -> list[tuple[int, int, float]]:
        """Count one batch (stamps ns, gyro n x 3 rad/s); returns the motion onsets it found as
        (stamp ns, axis index, rate rad/s)."""
        from gyro_allan.io.timing import nominal_step

        seq = stamps if self.last_ns is None else np.concatenate(([self.last_ns], stamps))
        d = np.diff(seq)
        if self.nominal_step_ns is None and d.size > 10:
            self.nominal_step_ns = nominal_step(seq) or None
        if self.last_ns is not None:
            self.stream.resume(self.last_ns)
        gap = self.stream.gaps(stamps, self.nominal_step_ns)
        if self.stream.nominal_ns:              # jittered stamps: the slope between gaps, not the median step
            self.nominal_step_ns = self.stream.nominal_ns
        # a step into a stamp (the first: from the last one counted)
        into = np.concatenate((np.zeros(stamps.size - d.size, np.int64), d))
        back = into < (-self.nominal_step_ns if self.stream.jittered and self.nominal_step_ns else 0)
        self.out_of_order += int(np.sum(back))
        same = np.zeros(stamps.size, bool)         # this sample's gyro repeats the one before
        same[1:] = np.all(gyro[1:] == gyro[:-1], axis=1)
        if self.last_gyro is not None:
            same[0] = bool(np.all(gyro[0] == self.last_gyro))
        zero = np.zeros(stamps.size, bool)
        zero[stamps.size - d.size:] = d == 0
        self.duplicates += int(np.sum(zero & same))
        self.repeated_stamps += int(np.sum(zero & ~same))
        self.last_gyro = np.array(gyro[-1], dtype=float)
        if self.nominal_step_ns:
            big = gap & (into > 0)
            self.gaps += int(big.sum())
            self.gap_s += float(np.sum(into[big] - self.nominal_step_ns)) * 1e-9
        self.samples += stamps.size
        self.first_ns = int(stamps.min()) if self.first_ns is None else min(self.first_ns, int(stamps.min()))
        self.last_ns = int(stamps.max()) if self.last_ns is None else max(self.last_ns, int(stamps.max()))
        return self.track_motion(stamps, gyro, checks)

    def track_motion(self, stamps: np.ndarray, gyro: np.ndarray, checks: dict[int, StaticCheck]
                     ) -> list[tuple[int, int, float]]:
        """The static checks on one batch in stamp order: motion intervals and samples; returns
        the onsets found as (stamp ns, axis index, rate rad/s)."""
        flags = {k: c.update(stamps * 1e-9, gyro[:, k]) for k, c in checks.items()}
        for k, c in checks.items():
            if c.sigma is not None:
                self.static_check["xyz"[k]] = {"sigma": c.sigma, "reference": c.reference, "spikes": c.spikes,
                                               "spike_peak_sigma": c.spike_peak_sigma}
        moving = np.logical_or.reduce(list(flags.values())) if flags else np.zeros(stamps.size, bool)
        self.motion_samples += int(moving.sum())
        # contiguous flagged runs, merged across batches (and runs: motion_since_ns persists)
        prev = self.motion_since_ns is not None
        change = np.flatnonzero(np.diff(np.concatenate(([prev], moving)).astype(np.int8)))
        onsets = []
        for i in change:
            if moving[i]:
                self.motion_since_ns = int(stamps[i])
                k = next(k for k, f in flags.items() if f[i])
                onsets.append((int(stamps[i]), k, float(gyro[i, k])))
            else:
                self.motion_intervals_ns.append([self.motion_since_ns, int(stamps[i])])
                self.motion_since_ns = None
        return onsets


#: a motion interval is cut this much wider on each side (s): a turn's onset and end lie
#: below the threshold (a 5 s pick-up ramp to 1 rad/s at 200 Hz: 0.7 s of it under 10 sigma,
#: which left that axis' model outside its curve, chi2/dof 4.9)
MOTION_PAD_S = 1.0


def in_motion(stamp_ns: np.ndarray, intervals, pad_s: float = MOTION_PAD_S) -> np.ndarray:
    """True for the stamps (ns, any order) inside a motion interval [start, stop) widened by
    pad_s on each side; the one definition of the cut (read_recording, analysis.cut_motion)."""
    iv = np.asarray(intervals, dtype=np.int64).reshape(-1, 2)
    if not iv.shape[0]:
        return np.zeros(stamp_ns.size, bool)
    pad = int(round(pad_s * 1e9))
    iv = iv[np.argsort(iv[:, 0])]
    starts, stops = iv[:, 0] - pad, np.maximum.accumulate(iv[:, 1] + pad)    # stops: the furthest so far
    i = np.searchsorted(starts, stamp_ns, side="right") - 1
    return (i >= 0) & (stamp_ns < stops[np.maximum(i, 0)])


def find_motion(stamp_ns: np.ndarray, gyro: np.ndarray, rate_hz: float, k_sigma: float = MOTION_K_SIGMA,
                batch_s: float = 10.0) -> tuple[list[list[int]], dict[str, float], dict[str, dict]]:
    """The recorder's static check over a whole record in stamp order (a bag analysed after
    the fact): StaticCheck per gyro axis on batches of batch_s, Quality's motion runs.
    Returns the motion intervals [start, stop) ns, each axis' largest departure in sigma
    ({"x": 35.2}) and the spikes it kept ({"z": {"spikes": 384, "peak_sigma": 61.0}}, axes
    with none left out). An axis that is 0 throughout flags nothing (its reference is 0)."""
    q = Quality()
    checks = {k: StaticCheck(k_sigma=k_sigma) for k in range(3)}
    step = max(1, int(round(batch_s * rate_hz)))
    peak = {k: 0.0 for k in checks}
    # the full batches' extremes and medians in one pass each: a static batch then costs a few
    # scalar operations (StaticCheck.quiet and follow) where update() takes a dozen array ones
    # per axis, 0.45 s of a 3 h, 200 Hz bag's analysis; batches with a departure, a motion or a
    # run carried in still go through update()
    # (float64 rates only: update() compares a float32 batch in float32)
    full = stamp_ns.size // step if step > 1 and gyro.dtype == np.float64 else 0
    # per axis: a bag's column-major column reshapes without a copy; the medians by selection
    # on every core (kernels.batch_medians, numpy.median's values: 1.44 s of the 10 h, 1 kHz
    # bag's read with numpy.median)
    cols = [gyro[:full * step, k].reshape(full, step) for k in range(gyro.shape[1])]
    lo = np.column_stack([c.min(axis=1) for c in cols]).tolist()
    hi = np.column_stack([c.max(axis=1) for c in cols]).tolist()
    med = np.column_stack([batch_medians(gyro[:, k], step, full, os.cpu_count() or 1)
                           for k in range(gyro.shape[1])]).tolist()
    span_s = (stamp_ns[step - 1:full * step:step] * 1e-9 - stamp_ns[:full * step:step] * 1e-9).tolist()
    for j, a in enumerate(range(0, stamp_ns.size, step)):
        if j < full and q.motion_since_ns is None and all(c.quiet(lo[j][k], hi[j][k]) for k, c in checks.items()):
            for k, c in checks.items():
                peak[k] = max(peak[k], c.departure(lo[j][k], hi[j][k]))
                c.follow(med[j][k], span_s[j])
            continue
        st, g = stamp_ns[a:a + step], gyro[a:a + step]
        known = {k: (c.sigma, c.reference) for k, c in checks.items() if c.sigma is not None}
        q.track_motion(st, g, checks)
        for k, c in checks.items():
            sigma, ref = known.get(k, (c.sigma, c.reference))     # what the batch was judged against
            if sigma is not None:
                peak[k] = max(peak[k], float(np.max(np.abs(g[:, k] - ref))) / sigma)
    if q.motion_since_ns is not None:
        q.motion_intervals_ns.append([q.motion_since_ns, int(stamp_ns[-1]) + 1])
    for c in checks.values():
        c.close()                                # a spike at the very end of the record
    spikes = {"xyz"[k]: {"spikes": c.spikes, "peak_sigma": c.spike_peak_sigma} for k, c in checks.items() if c.spikes}
    return q.motion_intervals_ns, {"xyz"[k]: v for k, v in peak.items()}, spikes


def restore_checks(quality: Quality, checks: dict[int, StaticCheck]) -> None:
    """Give the static checks what an earlier run learned (sigma, reference) of their axis."""
    for k, c in checks.items():
        state = quality.static_check.get("xyz"[k])
        if state:
            c.sigma, c.reference = float(state["sigma"]), float(state["reference"])
            c.spikes, c.spike_peak_sigma = int(state.get("spikes", 0)), float(state.get("spike_peak_sigma", 0.0))


def unaccounted(output_dir: Path, after_ns: int | None, block: int = 100_000):
    """Messages on disk stamped after ``after_ns`` (all when None), as (stamps ns, raws) blocks:
    what a killed run committed but did not count in quality.json yet."""
    import sqlite3

    from gyro_allan.io.bag_raw import open_db3

    for seg in segments(output_dir):
        for db3 in sorted(seg.glob("*.db3")):
            con = open_db3(db3)
            try:
                cur = con.execute("SELECT timestamp, data FROM messages WHERE timestamp > ? ORDER BY timestamp",
                                  (-1 << 62 if after_ns is None else int(after_ns),))
                while rows := cur.fetchmany(block):
                    yield np.array([r[0] for r in rows], np.int64), [bytes(r[1]) for r in rows]
            except sqlite3.DatabaseError as exc:
                raise InputError(f"{db3} of an earlier run is unreadable ({exc}) — move that segment away "
                                 f"or choose a new output_dir") from None
            finally:
                con.close()


class SegmentWriter:
    """One rosbag2 (sqlite3) segment; commit() makes everything written so far durable."""

    def __init__(self, output_dir: Path, topic: str) -> None:
        from rosbags.rosbag2 import Writer
        from rosbags.typesys import Stores, get_typestore

        try:
            output_dir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise InputError(f"cannot create output directory {output_dir} ({exc.strerror}) — "
                             f"choose a writable output_dir") from None
        index = len(segments(output_dir))
        self.path = output_dir / f"{SEGMENT_PREFIX}{index:04d}_{time.strftime('%Y%m%dT%H%M%S')}"
        self.writer = Writer(self.path, version=9)
        try:
            self.writer.open()
        except OSError as exc:
            raise InputError(f"cannot write to {output_dir} ({exc.strerror or exc}) — choose a writable output_dir") from None
        self.conn = self.writer.add_connection(topic, "sensor_msgs/msg/Imu", typestore=get_typestore(Stores.ROS2_KILTED))
        self.messages = 0

    def write(self, stamps_ns: np.ndarray, raws: list[bytes]) -> None:
        for t, raw in zip(stamps_ns, raws):
            self.writer.write(self.conn, int(t), raw)
        self.messages += len(raws)

    def commit(self) -> None:
        # rosbags' sqlite3 storage keeps one open transaction until close; committing it
        # here is what bounds the loss on a SIGKILL (rosbags has no public flush)
        conn = getattr(getattr(self.writer, "storage", None), "conn", None)
        if conn is not None:
            conn.commit()

    def close(self) -> None:
        self.writer.close()


def decode_raw(raws: list[bytes]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Header stamps (ns), angular velocities (n x 3, rad/s) and accelerations (n x 3, m/s^2)
    of serialised Imu messages."""
    if not raws:
        return np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros((0, 3))
    size = len(raws[0])
    if all(len(r) == size for r in raws):
        buf = np.frombuffer(b"".join(raws), np.uint8).reshape(len(raws), size)
        flen = imu_cdr.frame_id_len(raws[0], False)
        return imu_cdr.decode_block(buf, imu_cdr.cdr_layout(flen))
    out = [decode_raw([r]) for r in raws]
    return tuple(np.concatenate([o[i] for o in out]) for i in range(3))


def write_quality(output_dir: Path, quality: Quality, extra: dict) -> None:
    """quality.json replaced atomically (a kill leaves the previous complete version)."""
    import os

    tmp = output_dir / "quality.json.tmp"
    with open(tmp, "w") as f:
        f.write(json.dumps({**quality.to_dict(), **extra}, indent=1))
        f.flush()
        os.fsync(f.fileno())
    tmp.replace(output_dir / "quality.json")
