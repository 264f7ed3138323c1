"""Read sensor_msgs/Imu from ROS 1 bags and rosbag2 (sqlite3, mcap) with rosbags, fast.

Every format goes through rosbags' AnyReader, which yields each message's raw bytes.
The fast path does not deserialise: messages of one topic share one layout once the
frame_id length is known (io.imu_cdr), so their bytes are stacked into an (n, size)
array and the stamps, angular velocities and accelerations are numpy views of it.
Messages whose size differs (a frame_id that changes) are decoded by their own layout;
a message no layout explains falls back to rosbags' deserialiser. test_bag.py checks the
fast path against rosbags' deserialisation on all three formats.

Stamps: ``header`` (the sensor's) or ``receive`` (the bag's log time). The series is
checked for duplicates, out-of-order stamps and gaps (io.timing); it is sorted and
de-duplicated, split into uniform segments at its gaps, and every finding is reported
with counts and positions, never dropped silently.
"""

from __future__ import annotations

import mmap
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from gyro_allan.errors import InputError, NoMessagesError
from gyro_allan.io import imu_cdr, read_ahead
from gyro_allan.io.timing import check_timing

IMU_TYPES = {"sensor_msgs/msg/Imu", "sensor_msgs/Imu"}
BAG_SUFFIXES = (".bag", ".mcap", ".db3")


def is_bag(path: str | Path) -> bool:
    """A ROS 1 bag, a rosbag2 directory, a single .mcap/.db3 file, or a rosbag2 directory
    whose writer was killed (a .db3 without metadata.yaml: a recorder's segment)."""
    p = Path(path)
    if p.suffix in BAG_SUFFIXES:
        return True
    return p.is_dir() and ((p / "metadata.yaml").exists() or any(p.glob("*.db3")))


@dataclass(frozen=True)
class ImuSeries:
    """Samples of one Imu topic, sorted by the chosen stamps (SI units)."""

    topic: str
    frame_id: str
    stamp_ns: np.ndarray
    gyro_rad_s: np.ndarray
    accel_m_s2: np.ndarray
    sample_rate_hz: float
    stamps: str
    #: what the timing check found: counts and the first positions (sample indices)
    timing: dict = field(default_factory=dict)
    read_s: float = 0.0
    decoded_fast: int = 0
    decoded_slow: int = 0
    #: every header.frame_id of the topic's messages, in order of appearance
    frame_ids: tuple[str, ...] = ()


def _open(path: Path):
    from rosbags.highlevel import AnyReader
    from rosbags.rosbag1 import ReaderError as Reader1Error
    from rosbags.rosbag2 import ReaderError as Reader2Error

    if not path.exists():
        raise InputError(f"bag {path} does not exist — check the path")
    target = path
    if path.suffix in (".mcap", ".db3") and path.is_file():
        target = path.parent if (path.parent / "metadata.yaml").exists() else path
    try:
        reader = AnyReader([target])
        reader.open()
    except (Reader1Error, Reader2Error, OSError, ValueError, KeyError) as exc:
        raise InputError(f"cannot read bag {path} ({type(exc).__name__}: {exc}) — is it a complete "
                         f"ROS 1 bag or rosbag2 (sqlite3/mcap)? try 'ros2 bag reindex'") from None
    except Exception as exc:  # noqa: BLE001 - rosbags raises plain errors on corrupt files
        raise InputError(f"cannot read bag {path} ({type(exc).__name__}: {exc}) — the file looks corrupt") from None
    return reader


def _topics_text(topics: dict) -> str:
    """The bag's topics and their types, for an error line."""
    return ", ".join(f"{t} [{m}]" for t, (m, _) in topics.items()) or "none"


def imu_topic(topics: dict, topic: str | None, path: Path) -> str:
    """The topic to read: ``topic`` as given ("/" prefixed), or with None the bag's only
    sensor_msgs/Imu topic; a bag with none or several is one line naming them."""
    if topic is not None:
        return "/" + topic.lstrip("/")
    imu = [t for t, (m, _) in topics.items() if m in IMU_TYPES]
    if len(imu) == 1:
        return imu[0]
    have = _topics_text(topics)
    if not imu:
        # no topic at all: a segment killed before its first commit (NoMessagesError)
        raise (InputError if topics else NoMessagesError)(
            f"{path} holds no sensor_msgs/Imu topic; topics in the bag: {have} — record the IMU's "
            f"sensor_msgs/Imu topic, or pass --topic")
    raise InputError(f"{path} holds {len(imu)} sensor_msgs/Imu topics ({', '.join(imu)}) — "
                     f"pick one with --topic")


def read_imu(path: str | Path, topic: str | None, stamps: str = "header", progress=None,
             frame_id: str | None = None, other_rates: bool = True) -> ImuSeries:
    """All sensor_msgs/Imu messages of ``topic`` in the bag at ``path`` (None: its only Imu
    topic, imu_topic), with frame_id only those of that header.frame_id (a topic whose
    messages come from several frames is refused without it); ``progress(done, total)`` is
    called after every block of messages. other_rates False: a part of a recording, whose
    stretches at another rate only the whole record can judge (check_timing)."""
    import time

    if stamps not in ("header", "receive"):
        raise InputError(f"--stamps {stamps!r} is not a stamp source — give header or receive")
    path = Path(path)
    t0 = time.perf_counter()
    topics, reader = _bag_info(path)
    prefault = None
    try:
        topic = imu_topic(topics, topic, path)
        if topic not in topics:
            raise InputError(f"topic {topic} is not in {path}; topics in the bag: {_topics_text(topics)} — pass --topic (the analysis node: imu_topic)")
        msgtype, expected = topics[topic]
        if msgtype not in IMU_TYPES:
            raise InputError(f"topic {topic} in {path} carries {msgtype}, not sensor_msgs/Imu — pick an Imu topic")
        ros1 = path.suffix == ".bag"          # rosbags names ROS 1 types the ROS 2 way
        conns = [c for c in reader.connections if c.topic == topic] if reader is not None else []
        deserialize = _deserializer(reader, ros1)
        # preallocated from the bag's message count, so a 36 M-message bag is not held twice
        cap = expected if expected > 0 else 1 << 16
        want_log = stamps == "receive"
        receive = _sample_array((cap if want_log else 0,), np.int64)
        header_ns = _sample_array((cap,), np.int64)
        # column-major: each axis is one contiguous column, analysed without a copy
        gyro = _sample_array((cap, 3), np.float64, "F")
        accel = _sample_array((cap, 3), np.float64, "F")
        prefault = _Prefault((receive, header_ns, gyro, accel), cap)
        frames: dict[str, None] = {}
        n_fast = n_slow = 0
        count = corrupt = seen = 0
        corrupt_at = None
        try:
            for log, payload in _blocks(path, topic, reader, conns, stamps == "receive"):
                m = len(payload)
                if count + m > cap:
                    cap = max(2 * cap, count + m)
                    receive = np.resize(receive, cap if want_log else 0)
                    header_ns = np.resize(header_ns, cap)
                    gyro, accel = _grown(gyro, count, cap), _grown(accel, count, cap)
                rows = slice(count, count + m)
                # decoded straight into the recording's rows
                h, g, a, fids, nf, ns, bad, dropped = _decode(payload, ros1, deserialize, msgtype,
                                                             (header_ns[rows], gyro[rows], accel[rows]), frame_id)
                if bad.size:
                    if not corrupt:
                        corrupt_at = seen + int(bad[0])      # message index in the topic
                    corrupt += int(bad.size)
                if dropped.size and want_log:
                    log = np.delete(log, dropped)
                k = len(h)
                if want_log:
                    receive[count:count + k] = log
                if dropped.size:               # compacted copies: shift them into place
                    header_ns[count:count + k] = h
                    gyro[count:count + k], accel[count:count + k] = g, a
                frames.update(fids)
                n_fast += nf
                n_slow += ns
                count += k
                seen += m
                if progress is not None:
                    progress(seen, max(expected, seen))
        except InputError:
            raise
        except Exception as exc:  # noqa: BLE001 - a truncated chunk surfaces as any error
            raise InputError(f"bag {path} is corrupt after {count} messages of {topic} "
                             f"({type(exc).__name__}: {exc}) — re-record or reindex it") from None
        if progress is not None and count:
            progress(seen, seen)
        listed = ", ".join(repr(f) for f in frames)
        if frame_id is not None and frame_id not in frames:
            raise InputError(f"no message of {topic} in {path} has frame_id {frame_id!r}; its frames: {listed} — "
                             f"give one of them to --frame-id")
        if frame_id is None and len(frames) > 1:
            # two IMUs on one topic interleave into one record at the sum of their rates
            raise InputError(f"{topic} in {path} carries messages of {len(frames)} frames ({listed}): more than "
                             f"one IMU (or one renamed), which analysed as one record give a wrong sample rate "
                             f"and noise — pick one with --frame-id NAME (the analysis node: imu_frame_id)")
        if not count:
            raise (InputError if corrupt else NoMessagesError)(
                f"topic {topic} in {path} has no " + (f"readable messages ({corrupt} corrupt)"
                                                                   if corrupt else "messages"))
    finally:
        if prefault is not None:
            prefault.stop()
        if reader is not None:
            reader.close()
    receive, header_ns, gyro, accel = receive[:count], header_ns[:count], gyro[:count], accel[:count]
    if want_log and receive.size != count:
        raise InputError(f"{path}: the storage gave no receive times — use --stamps header")
    stamp = header_ns if stamps == "header" else receive
    del receive, header_ns
    stamp, gyro, accel, timing = check_timing(stamp, gyro, accel, source=f"{path}: the {stamps} stamps of {topic}",
                                              other_rates=other_rates)
    # corrupt messages are skipped: their stamps are missing, so they are gaps to the analysis
    timing["corrupt_messages"], timing["corrupt_at"] = corrupt, corrupt_at
    rate = 1e9 / timing["nominal_step_ns"] if timing["nominal_step_ns"] > 0 else 0.0
    return ImuSeries(topic, frame_id if frame_id is not None else next(iter(frames), ""), stamp, gyro, accel,
                     rate, stamps, timing,
                     time.perf_counter() - t0, n_fast, n_slow, tuple(frames))


#: arrays from this size on are mapped by _sample_array (numpy madvises from 4 MiB on)
_MAPPED_BYTES = 4 << 20


def _sample_array(shape: tuple[int, ...], dtype, order: str = "C") -> np.ndarray:
    """An uninitialised array for decoded samples, in ordinary 4 KiB pages.

    numpy asks the kernel for transparent huge pages (madvise MADV_HUGEPAGE) on every array
    from 4 MiB on; while a bag is read the page cache fills most of memory, and with this
    kernel's THP defrag setting (madvise) such a 2 MiB fault may compact memory first. The
    samples are written once, in order, so huge pages buy nothing here: a private anonymous
    map, never madvised, is used instead (where mmap has MAP_PRIVATE, i.e. POSIX; in a
    read_ahead child a memfd's shared map, which its parent maps after it). Timed by
    hand on the 10 h bench bag in the page cache, read_imu alone, three alternating runs:
    8.5-9.5 s (5.6-6.4 s system time) with numpy's arrays, 5.1-5.6 s (2.7-3.1 s) with these.
    """
    dtype = np.dtype(dtype)
    nbytes = int(np.prod(shape)) * dtype.itemsize
    if nbytes == 0 or nbytes < _MAPPED_BYTES or not hasattr(mmap, "MAP_PRIVATE"):
        return np.empty(shape, dtype, order=order)
    return np.ndarray(shape, dtype, buffer=read_ahead.shared_buffer(nbytes), order=order)


#: rows whose pages _Prefault populates in one madvise call per column
_PREFAULT_ROWS = 1 << 18
#: madvise(2) MADV_POPULATE_WRITE (Linux >= 5.14; Python's mmap module has no name for it)
_MADV_POPULATE_WRITE = 23


class _Prefault:
    """Populate the pages of the mapped sample arrays (_sample_array) on a thread, in row
    order, while the decoder fills them: MADV_POPULATE_WRITE faults a range in without
    touching its contents, so rows already decoded are left as they are, and the call runs
    through ctypes, which releases the GIL. The first-touch faults of 2 GB of samples (10 h
    at 1 kHz) are then taken on the other core: read_imu of the 10 h bench bag in the page
    cache 5.1-6.2 s -> 3.4-4.0 s, of the 3 h .db3 1.07-1.32 s -> 0.85-0.88 s (timed by hand,
    alternating runs, four and two pairs). Without that madvise (older kernels, other
    systems) it stops at its first refusal and the decoder takes the faults itself."""

    def __init__(self, arrays: tuple[np.ndarray, ...], rows: int) -> None:
        import threading

        # (address of row 0, bytes a row, the map kept alive) of each column: the arrays are
        # (rows,) or column-major (rows, k), as read_imu makes them
        self._columns = [(a.ctypes.data + j * a.strides[-1] if a.ndim == 2 else a.ctypes.data, a.itemsize, a.base)
                         for a in arrays if isinstance(a.base, mmap.mmap)
                         for j in range(a.shape[1] if a.ndim == 2 else 1)]
        self._rows = rows
        self._halt = threading.Event()
        self._thread = None
        if self._columns and sys.platform.startswith("linux"):
            self._thread = threading.Thread(target=self._run, name="prefault", daemon=True)
            self._thread.start()

    def _run(self) -> None:
        import ctypes

        madvise = ctypes.CDLL(None, use_errno=True).madvise
        madvise.argtypes = (ctypes.c_void_p, ctypes.c_size_t, ctypes.c_int)
        page = mmap.PAGESIZE
        for r0 in range(0, self._rows, _PREFAULT_ROWS):
            r1 = min(r0 + _PREFAULT_ROWS, self._rows)
            for addr, width, _ in self._columns:
                if self._halt.is_set():
                    return
                lo = (addr + r0 * width) // page * page
                hi = addr + r1 * width
                if madvise(lo, hi - lo, _MADV_POPULATE_WRITE) != 0:
                    return

    def stop(self) -> None:
        """End the thread (the arrays' pages stay as they are)."""
        self._halt.set()
        if self._thread is not None:
            self._thread.join()


def _grown(a: np.ndarray, count: int, cap: int) -> np.ndarray:
    """a's first count rows in a column-major (cap, 3) array."""
    out = _sample_array((cap, 3), np.float64, "F")
    out[:count] = a[:count]
    return out


def _bag_info(path: Path):
    """{topic: (msgtype, message count)} and, where rosbags is needed to read, its open reader.

    rosbag2 directories answer from metadata.yaml and single .db3 files from their topics
    table, without opening rosbags' reader (a third of a second per bag); a single .mcap
    and ROS 1 bags go through AnyReader.
    """
    import sqlite3

    import yaml

    if not path.exists():
        raise InputError(f"bag {path} does not exist — check the path")
    meta = path / "metadata.yaml" if path.is_dir() else None
    if meta is not None and meta.exists():
        try:
            info = yaml.safe_load(meta.read_text())["rosbag2_bagfile_information"]
            topics = {t["topic_metadata"]["name"]: (t["topic_metadata"]["type"], int(t.get("message_count", 0)))
                      for t in info["topics_with_message_count"]}
        except (yaml.YAMLError, KeyError, TypeError) as exc:
            raise InputError(f"{meta} is not a rosbag2 metadata file ({type(exc).__name__}) — "
                             f"repair it with 'ros2 bag reindex'") from None
        if info.get("compression_format") and str(info.get("compression_mode", "")).upper() in ("FILE", "MESSAGE"):
            # zstd-compressed files or messages: rosbags' reader decompresses them
            return topics, _open(path)
        return topics, None
    db3 = path if path.suffix == ".db3" and path.is_file() else None
    if db3 is None and path.is_dir() and not (path / "metadata.yaml").exists():
        # a segment whose writer was killed: no metadata.yaml, the .db3 holds every commit
        found = sorted(path.glob("*.db3"))
        db3 = found[0] if found else None
    if db3 is not None:
        try:
            from gyro_allan.io.bag_raw import open_db3
            con = open_db3(db3)
            rows = con.execute("SELECT t.name, t.type, COUNT(m.id) FROM topics t LEFT JOIN messages m "
                               "ON m.topic_id = t.id GROUP BY t.id").fetchall()
            con.close()
        except sqlite3.DatabaseError as exc:
            raise InputError(f"{db3} is not a readable rosbag2 sqlite3 file ({exc}) — re-record or repair it") from None
        return {name: (typ, int(cnt)) for name, typ, cnt in rows}, None
    reader = _open(path)
    topics: dict[str, tuple[str, int]] = {}
    for c in reader.connections:
        typ, cnt = topics.get(c.topic, (c.msgtype, 0))
        topics[c.topic] = (typ, cnt + int(getattr(c, "msgcount", 0) or 0))
    return topics, reader


def _deserializer(reader, ros1: bool):
    """rosbags' deserialiser for the slow path; without a reader its type store is built on
    the first message that needs it (most bags have none: 0.1 s saved)."""
    if reader is not None:
        return reader.deserialize
    store = None

    def deserialize(raw: bytes, msgtype: str):
        nonlocal store
        if store is None:
            from rosbags.typesys import Stores, get_typestore
            store = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_KILTED)
        return store.deserialize_ros1(raw, msgtype) if ros1 else store.deserialize_cdr(raw, msgtype)
    return deserialize


def _blocks(path: Path, topic: str, reader, conns, with_log: bool):
    """(log_ns or None, payload) blocks: rosbag2 storage read directly, others through rosbags."""
    from gyro_allan.io import bag_raw

    if reader is None or path.suffix == ".mcap":
        kind, files = bag_raw.storage_files(path)
        if kind == "sqlite3":
            # reader threads fetch the next blocks while this one decodes
            yield from bag_raw.sqlite_blocks(files, topic, with_log)
        else:
            yield from bag_raw.mcap_blocks(files, topic)
        return
    logs: list[int] = []
    raws: list[bytes] = []
    for _, ts, raw in reader.messages(connections=conns):
        logs.append(ts)
        raws.append(raw)
        if len(raws) >= 200_000:
            yield np.array(logs, np.int64), raws
            logs, raws = [], []
    if raws:
        yield np.array(logs, np.int64), raws


def _rows_equal(block: np.ndarray, start: int, ref: np.ndarray) -> np.ndarray:
    """Which rows of the (n, size) uint8 block hold the bytes ref at start: compared as
    little-endian 8-byte words (the last one masked), which reads each row's bytes once;
    np.all(block[:, start:start + len(ref)] == ref, axis=1) reduced a short axis per row,
    0.66 s of the 10 h bag's read (by hand). Rows too short for whole words: that."""
    width = len(ref)
    words = -(-width // 8)
    if width == 0 or start + 8 * words > block.shape[1] or block.strides[1] != 1:
        return np.all(block[:, start:start + width] == ref, axis=1)
    w = block[:, start:start + 8 * words].view("<u8")
    pad = np.zeros(8 * words, np.uint8)
    pad[:width] = ref
    mask = np.zeros(8 * words, np.uint8)
    mask[:width] = 0xFF
    r, m = pad.view("<u8"), mask.view("<u8")
    same = (w[:, 0] & m[0]) == r[0]
    for j in range(1, words):
        same &= (w[:, j] & m[j]) == r[j]
    return same


def _decode(payload, ros1: bool, deserialize, msgtype: str, out=None, frame_id: str | None = None):
    """Decode one block: an (n, size) uint8 array of equal-size messages, or a list of bytes;
    into ``out`` (stamps, gyro, accel of n rows) when given, and then the arrays returned are
    those unless messages were left out: corrupt ones, and with frame_id those of another
    frame. Returns (stamps, gyro, accel, every frame_id seen, n fast, n slow, the corrupt
    messages' indices, the indices of every message left out)."""
    if not isinstance(payload, np.ndarray) and payload:
        # the common case: every message the same size, one join and one view
        joined = b"".join(payload)
        size = len(payload[0])
        if len(joined) == size * len(payload):
            candidate = np.frombuffer(joined, np.uint8).reshape(len(payload), size)
            expect = imu_cdr.frame_id_len(payload[0], ros1) + (0 if ros1 else 1)
            if np.all(np.ascontiguousarray(candidate[:, 12:16]).view("<u4") == expect):
                payload = candidate
    if isinstance(payload, np.ndarray):
        n, size = payload.shape
        rows = {size: np.arange(n)}
        first = {size: bytes(payload[0, :32])} if n else {}
    else:
        n = len(payload)
        sizes = np.fromiter((len(r) for r in payload), dtype=np.int64, count=n)
        # in order of each size's first message, so frame_ids are met in the order they appear
        rows = dict(sorted(((int(sz), np.flatnonzero(sizes == sz)) for sz in np.unique(sizes)),
                           key=lambda kv: kv[1][0]))
        first = {sz: payload[idx[0]] for sz, idx in rows.items()}
    header_ns, gyro, accel = out if out is not None else (np.empty(n, np.int64), np.empty((n, 3)), np.empty((n, 3)))
    valid = np.ones(n, bool)
    frames: dict[str, None] = {}            # every frame_id seen, in order
    corrupt_at: list[int] = []
    n_fast = n_slow = 0
    for size, idx in rows.items():
        head = first[size]
        flen = imu_cdr.frame_id_len(head, ros1)
        lay = imu_cdr.ros1_layout(flen) if ros1 else imu_cdr.cdr_layout(flen)
        rest = idx
        if lay.size == size and (ros1 or bytes(head[:4]) == imu_cdr.CDR_LE):
            if isinstance(payload, np.ndarray):
                buf = payload
            else:
                buf = np.frombuffer(b"".join(payload[i] for i in idx), np.uint8).reshape(idx.size, size)
            lens = np.ascontiguousarray(buf[:, 12:16]).view("<u4").ravel()
            ok = lens == (flen if ros1 else flen + 1)
            if ok.all():                       # the usual case: no copy of the block
                if idx.size == n and idx[0] == 0 and idx[-1] == n - 1:
                    imu_cdr.decode_block(buf, lay, (header_ns, gyro, accel))
                else:
                    header_ns[idx], gyro[idx], accel[idx] = imu_cdr.decode_block(buf, lay)
            else:
                s, g, a = imu_cdr.decode_block(buf[ok], lay)
                header_ns[idx[ok]], gyro[idx[ok]], accel[idx[ok]] = s, g, a
            n_fast += int(ok.sum())
            if ok.any():
                # two IMUs on one topic share a size when their frame_ids are as long: compare the bytes
                fb = buf[:, 16:16 + flen]
                ref = fb[int(np.argmax(ok))]
                same = _rows_equal(buf, 16, ref)
                found = [ref, *(np.unique(fb[ok & ~same], axis=0) if not same[ok].all() else ())]
                names = [bytes(f).decode(errors="replace") for f in found]
                frames.update(dict.fromkeys(names))
                if frame_id is not None:
                    want = np.frombuffer(frame_id.encode(), np.uint8)
                    match = _rows_equal(buf, 16, want) if want.size == flen else np.zeros(len(fb), bool)
                    valid[idx[ok & ~match]] = False
            rest = idx[~ok]
        for i in rest:
            # fallback: a layout the fast path does not know (big-endian CDR, odd sizes)
            raw = bytes(payload[i]) if isinstance(payload, np.ndarray) else payload[i]
            try:
                msg = deserialize(raw, msgtype)
            except Exception:  # noqa: BLE001 - a corrupt message (any deserialiser error) is counted, not fatal
                valid[i] = False
                corrupt_at.append(int(i))
                continue
            stamp = msg.header.stamp
            header_ns[i] = stamp.sec * 1_000_000_000 + getattr(stamp, "nanosec", getattr(stamp, "nsec", 0))
            gyro[i] = (msg.angular_velocity.x, msg.angular_velocity.y, msg.angular_velocity.z)
            accel[i] = (msg.linear_acceleration.x, msg.linear_acceleration.y, msg.linear_acceleration.z)
            frames[msg.header.frame_id] = None
            n_slow += 1
            if frame_id is not None and msg.header.frame_id != frame_id:
                valid[i] = False
    corrupt = np.asarray(corrupt_at, np.int64)
    if not valid.all():
        header_ns, gyro, accel = header_ns[valid], gyro[valid], accel[valid]
    return header_ns, gyro, accel, frames, n_fast, n_slow, corrupt, np.flatnonzero(~valid)


def write_imu_bag(path: str | Path, topic: str, stamp_ns: np.ndarray, gyro: np.ndarray, accel: np.ndarray,
                  frame_id: str = "imu_link", storage: str = "sqlite3", chunk: int = 100_000,
                  compression: str = "", log_ns: np.ndarray | None = None) -> Path:
    """Write sensor_msgs/Imu messages as a rosbag2 (storage sqlite3 or mcap) or, for a
    ``.bag`` path, a ROS 1 bag; log time = log_ns (default: the header stamp). For tests,
    benchmarks and demos.

    compression (rosbag2, zstd): ``file``, ``message`` or ``storage`` (MCAP's zstd chunks)."""
    from rosbags.typesys import Stores, get_typestore

    path = Path(path)
    n = int(stamp_ns.size)
    log_ns = stamp_ns if log_ns is None else log_ns
    if path.suffix == ".bag":
        from rosbags.rosbag1 import Writer as Writer1
        store = get_typestore(Stores.ROS1_NOETIC)
        with Writer1(path) as w:
            conn = w.add_connection(topic, "sensor_msgs/msg/Imu", typestore=store)
            for a in range(0, n, chunk):
                b = min(n, a + chunk)
                raw = imu_cdr.encode_ros1(stamp_ns[a:b], gyro[a:b], accel[a:b], frame_id)
                for i in range(b - a):
                    w.write(conn, int(log_ns[a + i]), raw[i].tobytes())
        return path
    from rosbags.rosbag2 import StoragePlugin, Writer
    plugin = {"sqlite3": StoragePlugin.SQLITE3, "mcap": StoragePlugin.MCAP}[storage]
    store = get_typestore(Stores.ROS2_KILTED)
    from rosbags.rosbag2 import CompressionFormat, CompressionMode
    w = Writer(path, version=9, storage_plugin=plugin)
    if compression:
        w.set_compression(CompressionMode[compression.upper()], CompressionFormat.ZSTD)
    with w:
        conn = w.add_connection(topic, "sensor_msgs/msg/Imu", typestore=store)
        for a in range(0, n, chunk):
            b = min(n, a + chunk)
            cdr = imu_cdr.encode_cdr(stamp_ns[a:b], gyro[a:b], accel[a:b], frame_id)
            for i in range(b - a):
                w.write(conn, int(log_ns[a + i]), cdr[i].data)
    return path
