"""Crash-safe static recordings of sensor_msgs/Imu as rosbag2 segments, and the static-scene check.

No rclpy: the recorder node feeds serialised messages in; this module writes them with
rosbags' rosbag2 writer (sqlite3 storage, so standard tools open it) and commits every
flush, so a SIGKILL loses at most the last flush period. A restart opens a new segment;
a segment killed before its close has no metadata.yaml but its .db3 is complete up to
the last commit, and io.bag reads a .db3 directly. The quality report (gaps, disorder,
duplicates, motion) is written next to the segments as quality.json at every flush.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from gyro_allan.errors import InputError
from gyro_allan.io import imu_cdr

SEGMENT_PREFIX = "segment_"


def segments(output_dir: str | Path) -> list[Path]:
    """The recording's segments, oldest first (each a rosbag2 directory)."""
    return sorted(p for p in Path(output_dir).glob(f"{SEGMENT_PREFIX}*") if p.is_dir())


@dataclass
class StaticCheck:
    """Flags samples whose rate departs from the static reference by more than k sigma.

    sigma: per-sample noise from the first ``warmup`` samples (MAD of first differences /
    sqrt(2), robust to a bias); reference: median of the clean samples of each flush,
    followed with a time constant of ``follow_s`` (bias drift is not motion).
    """

    k_sigma: float = 10.0
    warmup: int = 500
    follow_s: float = 60.0
    sigma: float | None = None
    reference: float | None = None
    _warm: list[np.ndarray] = field(default_factory=list)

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
        moving = np.abs(rate - self.reference) > self.k_sigma * self.sigma
        clean = rate[~moving]
        if clean.size and t_s.size > 1:
            span = float(t_s[-1] - t_s[0]) or 1.0
            w = min(1.0, span / self.follow_s)
            self.reference += w * (float(np.median(clean)) - self.reference)
        return moving


@dataclass
class Quality:
    """Everything the recorder noticed, by sample stamp (ns)."""

    samples: int = 0
    gaps: int = 0
    gap_s: float = 0.0
    out_of_order: int = 0
    duplicates: int = 0
    motion_intervals_ns: list[list[int]] = field(default_factory=list)
    motion_samples: int = 0
    first_ns: int | None = None
    last_ns: int | None = None
    nominal_step_ns: float | None = None

    def to_dict(self) -> dict:
        return {"samples": self.samples, "gaps": self.gaps, "gap_s": self.gap_s,
                "out_of_order": self.out_of_order, "duplicates": self.duplicates,
                "motion_intervals_ns": self.motion_intervals_ns, "motion_samples": self.motion_samples,
                "first_stamp_ns": self.first_ns, "last_stamp_ns": self.last_ns,
                "recorded_s": self.recorded_s}

    @property
    def recorded_s(self) -> float:
        if self.first_ns is None or self.last_ns is None:
            return 0.0
        return (self.last_ns - self.first_ns) * 1e-9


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


def decode_raw(raws: list[bytes]) -> tuple[np.ndarray, np.ndarray]:
    """Header stamps (ns) and angular velocities (n x 3, rad/s) of serialised Imu messages."""
    if not raws:
        return np.zeros(0, np.int64), np.zeros((0, 3))
    size = len(raws[0])
    if all(len(r) == size for r in raws):
        buf = np.frombuffer(b"".join(raws), np.uint8).reshape(len(raws), size)
        flen = imu_cdr.frame_id_len(raws[0], False)
        st, g, _ = imu_cdr.decode_block(buf, imu_cdr.cdr_layout(flen))
        return st, g
    out = [decode_raw([r]) for r in raws]
    return np.concatenate([o[0] for o in out]), np.concatenate([o[1] for o in out])


def write_quality(output_dir: Path, quality: Quality, extra: dict) -> None:
    tmp = output_dir / "quality.json.tmp"
    tmp.write_text(json.dumps({**quality.to_dict(), **extra}, indent=1))
    tmp.replace(output_dir / "quality.json")
