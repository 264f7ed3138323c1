"""sensor_msgs/Imu as bytes, many messages at once with numpy (no per-message Python).

ROS 2 (CDR, little-endian, XCDR1 encapsulation 00 01 00 00), offsets after the 4-byte
encapsulation header, float64 aligned to 8 from there (OMG DDS-XTypes 1.3, sec. 7.4.3):

    0  int32 stamp.sec, 4 uint32 stamp.nanosec, 8 uint32 len(frame_id) + 1, 12 frame_id + NUL,
    then pad to 8: orientation (4 f8), orientation_covariance (9 f8), angular_velocity (3 f8),
    angular_velocity_covariance (9 f8), linear_acceleration (3 f8), linear_acceleration_covariance (9 f8)

ROS 1 (little-endian, packed): uint32 seq, uint32 sec, uint32 nsec, uint32 len + frame_id
(no NUL), then the same 37 float64 without padding.

Written by hand because it is the fast path: rosbags deserialises one message at a time
(about 7 us each); this reads a million fixed-layout messages in one numpy view.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

CDR_LE = b"\x00\x01\x00\x00"
N_F8 = 37
#: float64 index of each block within the 37
ORIENTATION, ANGULAR_VELOCITY, LINEAR_ACCELERATION = 0, 13, 25
ANGULAR_VELOCITY_COV, LINEAR_ACCELERATION_COV = 16, 28


@dataclass(frozen=True)
class Layout:
    """Where the fields sit in one message of a given frame_id length."""

    size: int
    stamp: int          # byte offset of sec (int32/uint32) then nanosec (uint32)
    f8: int             # byte offset of the first float64
    ros1: bool


def cdr_layout(frame_id_len: int) -> Layout:
    """CDR layout for a frame_id of frame_id_len bytes (without NUL)."""
    body = 12 + frame_id_len + 1
    body += (-body) % 8
    return Layout(4 + body + 8 * N_F8, 4, 4 + body, False)


def ros1_layout(frame_id_len: int) -> Layout:
    """ROS 1 layout for a frame_id of frame_id_len bytes."""
    body = 16 + frame_id_len
    return Layout(body + 8 * N_F8, 4, body, True)


def frame_id_len(raw: bytes | memoryview, ros1: bool) -> int:
    """frame_id length of one serialised message."""
    n = int.from_bytes(raw[12:16], "little")          # the length word sits at 12 in both
    return n if ros1 else n - 1


Columns = tuple[np.ndarray, np.ndarray, np.ndarray]


def decode_block(buf: np.ndarray, layout: Layout, out: Columns | None = None) -> Columns:
    """(stamp_ns int64, gyro (n,3), accel (n,3)) from an (n, size) uint8 array, written into
    ``out`` when given (e.g. the rows of a recording's column-major arrays).

    Column views of buf (its rows may be strided, as an MCAP chunk's records are), copied
    once into the results; the 37 floats are never copied whole.
    """
    n = buf.shape[0]
    stamp, gyro, accel = out if out is not None else (np.empty(n, np.int64), np.empty((n, 3)), np.empty((n, 3)))
    if n == 0:
        return stamp, gyro, accel

    def view(offset: int, dtype: str, width: int) -> np.ndarray:
        return buf[:, offset:offset + width * np.dtype(dtype).itemsize].view(dtype)

    sec = view(layout.stamp, "<u4" if layout.ros1 else "<i4", 1)[:, 0].astype(np.int64)
    nsec = view(layout.stamp + 4, "<u4", 1)[:, 0]
    np.multiply(sec, 1_000_000_000, out=stamp)
    stamp += nsec
    f8 = layout.f8
    gyro[...] = view(f8 + 8 * ANGULAR_VELOCITY, "<f8", 3)
    accel[...] = view(f8 + 8 * LINEAR_ACCELERATION, "<f8", 3)
    return stamp, gyro, accel


def encode_cdr(stamp_ns: np.ndarray, gyro: np.ndarray, accel: np.ndarray, frame_id: str,
               gyro_cov_diag: np.ndarray | None = None) -> np.ndarray:
    """(n, size) uint8 CDR messages; orientation and linear-acceleration covariance unset (-1)."""
    fid = frame_id.encode()
    lay = cdr_layout(len(fid))
    n = int(stamp_ns.size)
    out = np.zeros((n, lay.size), np.uint8)
    out[:, :4] = np.frombuffer(CDR_LE, np.uint8)
    sec = (stamp_ns // 1_000_000_000).astype("<i4")
    nsec = (stamp_ns % 1_000_000_000).astype("<u4")
    out[:, 4:8] = sec.view(np.uint8).reshape(n, 4)
    out[:, 8:12] = nsec.view(np.uint8).reshape(n, 4)
    out[:, 12:16] = np.frombuffer(np.uint32(len(fid) + 1).tobytes(), np.uint8)
    out[:, 16:16 + len(fid)] = np.frombuffer(fid, np.uint8)
    f8 = np.zeros((n, N_F8), "<f8")
    f8[:, 4] = -1.0                                   # orientation_covariance[0]: not provided
    f8[:, ANGULAR_VELOCITY:ANGULAR_VELOCITY + 3] = gyro
    if gyro_cov_diag is not None:
        f8[:, ANGULAR_VELOCITY_COV:ANGULAR_VELOCITY_COV + 9:4] = gyro_cov_diag
    f8[:, LINEAR_ACCELERATION:LINEAR_ACCELERATION + 3] = accel
    out[:, lay.f8:] = f8.view(np.uint8).reshape(n, 8 * N_F8)
    return out


def encode_ros1(stamp_ns: np.ndarray, gyro: np.ndarray, accel: np.ndarray, frame_id: str) -> np.ndarray:
    """(n, size) uint8 ROS 1 messages (seq = index)."""
    fid = frame_id.encode()
    lay = ros1_layout(len(fid))
    n = int(stamp_ns.size)
    out = np.zeros((n, lay.size), np.uint8)
    head = np.empty((n, 4), "<u4")
    head[:, 0] = np.arange(n) & 0xFFFFFFFF
    head[:, 1] = stamp_ns // 1_000_000_000
    head[:, 2] = stamp_ns % 1_000_000_000
    head[:, 3] = len(fid)
    out[:, :16] = head.view(np.uint8).reshape(n, 16)
    out[:, 16:16 + len(fid)] = np.frombuffer(fid, np.uint8)
    f8 = np.zeros((n, N_F8), "<f8")
    f8[:, 4] = -1.0
    f8[:, ANGULAR_VELOCITY:ANGULAR_VELOCITY + 3] = gyro
    f8[:, LINEAR_ACCELERATION:LINEAR_ACCELERATION + 3] = accel
    out[:, lay.f8:] = f8.view(np.uint8).reshape(n, 8 * N_F8)
    return out
