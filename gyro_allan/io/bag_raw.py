"""Raw message bytes straight from rosbag2 storage, in blocks, for the Imu fast path.

sqlite3: the stdlib sqlite3 module fetches (timestamp, data) rows in batches.
MCAP: the file's records are walked (MCAP spec, mcap.dev/spec: opcode u8, length u64);
inside a chunk, messages of one fixed size sit at a fixed stride, so a whole chunk is one
numpy view; any other record mix is walked record by record. Chunks compressed with lz4
use lz4.frame (rosbags' own dependency); zstd the stdlib's compression.zstd (3.14) or backports.zstd.

Written by hand (no well-kept library reads MCAP without per-message Python objects);
each yields blocks of (log_time_ns int64 array, list of payloads or an (n, size) uint8 array).
"""

from __future__ import annotations

import sqlite3
import struct
import threading
from itertools import islice
from operator import itemgetter
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from gyro_allan.errors import InputError

Block = tuple[np.ndarray, "list[bytes] | np.ndarray"]
_MAGIC = b"\x89MCAP0\r\n"
_OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK = 0x03, 0x04, 0x05, 0x06
_MSG_HEAD = 1 + 8 + 2 + 4 + 8 + 8      # opcode, length, channel, sequence, log_time, publish_time


def storage_files(path: Path) -> tuple[str, list[Path]]:
    """('sqlite3' | 'mcap', files) of a rosbag2 directory or a single .db3/.mcap file."""
    if path.is_file():
        kind = {".db3": "sqlite3", ".mcap": "mcap"}.get(path.suffix)
        if kind is None:
            raise InputError(f"{path} is not a .db3 or .mcap file — give a rosbag2 storage file")
        return kind, [path]
    files = sorted(path.glob("*.db3")) or sorted(path.glob("*.mcap"))
    if not files:
        raise InputError(f"{path} holds no .db3 or .mcap file — is it a rosbag2 directory?")
    return ("sqlite3" if files[0].suffix == ".db3" else "mcap"), files


def open_db3(path: Path, check_same_thread: bool = True) -> sqlite3.Connection:
    """A rosbag2 .db3 opened read-only, or read-write when a hot journal is left by a killed
    writer (SQLite rolls it back on that open, keeping everything committed)."""
    mode = "rw" if path.with_name(path.name + "-journal").exists() else "ro"
    return sqlite3.connect(f"file:{path}?mode={mode}", uri=True, check_same_thread=check_same_thread)


_CONCAT = ("SELECT count(*), min(length(data)), max(length(data)), CAST(group_concat(data, x'') AS BLOB) "
           "FROM messages WHERE topic_id = ? AND id > ? AND id <= ?")
_ROWS = "SELECT {} FROM messages WHERE topic_id = ? AND id > ? AND id <= ? ORDER BY id"


def _sqlite_block(con: sqlite3.Connection, tid: int, lo: int, hi: int, with_log: bool) -> Block | None:
    """The topic's messages with lo < id <= hi: (log_ns or None, payload), None when none.

    group_concat over a rowid range scan visits rows in id order; a block whose sizes
    differ is fetched row by row instead."""
    count, short, long, blob = con.execute(_CONCAT, (tid, lo, hi)).fetchone()
    if not count:
        return None
    if short == long and blob is not None and len(blob) == count * short:
        payload: list[bytes] | np.ndarray = np.frombuffer(blob, np.uint8).reshape(count, short)
    else:
        payload = list(map(itemgetter(0), con.execute(_ROWS.format("data"), (tid, lo, hi))))
    log = None
    if with_log:
        log = np.fromiter(map(itemgetter(0), con.execute(_ROWS.format("timestamp"), (tid, lo, hi))), np.int64, count)
    return log, payload


def sqlite_blocks(files: list[Path], topic: str, with_log: bool = True, batch: int = 20_000,
                  readers: int = 2) -> Iterator[Block]:
    """Blocks of (log_ns or None, payload) in insertion (id) order.

    A file in rollback-journal mode is read from its pages (io.db3_pages) under a read
    transaction that keeps writers out; SQL fetches what those pages do not lay out
    regularly, and every file in WAL mode. SQL: one query per range of ``batch`` ids
    concatenates the topic's payloads inside SQLite (_sqlite_block): 2.16 M messages in
    1.2 s, against 2.9 s for an ordered LIMIT subquery and 1.6 s to merely step through a
    row object per message (measured by hand on the bench_end_to_end 3 h bag); 20 000 ids
    keep a block in cache. ``readers`` threads, each with its own read-only connection, run
    the queries (SQLite releases the GIL) a few ranges ahead of the consumer, which
    receives them in order.
    """
    from gyro_allan.io import db3_pages

    for f in files:
        con = open_db3(f)
        try:
            row = con.execute("SELECT id FROM topics WHERE name = ?", (topic,)).fetchone()
            if row is None:
                continue
            tid = row[0]
            # two queries: SQLite answers a lone min() or max() from the b-tree's ends, both in one by a scan
            (first,), (last,) = (con.execute(f"SELECT {agg}(id) FROM messages").fetchone() for agg in ("min", "max"))
            if first is None:
                continue
            if db3_pages.usable(f) and not f.with_name(f.name + "-journal").exists():
                con.execute("BEGIN")                  # a SHARED lock until the end of the read
                con.execute("SELECT 1 FROM messages LIMIT 1").fetchall()

                def sql_range(lo: int, hi: int) -> Iterator[Block]:
                    for a in range(max(lo, first - 1), min(hi, last), batch):
                        got = _sqlite_block(con, tid, a, min(a + batch, hi), with_log)
                        if got is not None:
                            yield got
                yield from db3_pages.blocks(con, f, tid, sql_range)
            else:
                yield from _sqlite_threaded(f, con, tid, first, last, with_log, batch, readers)
        except sqlite3.DatabaseError as exc:
            raise InputError(f"{f} is not a readable rosbag2 sqlite3 file ({exc}) — re-record or repair it") from None
        finally:
            con.close()


def _sqlite_threaded(f: Path, con: sqlite3.Connection, tid: int, first: int, last: int, with_log: bool,
                     batch: int, readers: int) -> Iterator[Block]:
    """sqlite_blocks' SQL path: ``readers`` threads run the range queries ahead of the consumer."""
    from collections import deque
    from concurrent.futures import ThreadPoolExecutor

    local = threading.local()
    opened: list[sqlite3.Connection] = []

    def block(lo: int) -> Block | None:
        c = getattr(local, "con", None)
        if c is None:
            c = local.con = open_db3(f, check_same_thread=False)
            opened.append(c)
        return _sqlite_block(c, tid, lo, lo + batch, with_log)

    try:
        with ThreadPoolExecutor(max_workers=readers) as pool:
            starts = iter(range(first - 1, last, batch))
            ahead = deque(pool.submit(block, lo) for lo in islice(starts, 2 * readers))
            while ahead:
                got = ahead.popleft().result()
                nxt = next(starts, None)
                if nxt is not None:
                    ahead.append(pool.submit(block, nxt))
                if got is not None:
                    yield got
    finally:
        for c in opened:
            c.close()


def _decompress(kind: str, data: bytes, size: int) -> bytes:
    if kind == "":
        return data
    if kind == "lz4":
        from lz4.frame import decompress
        return decompress(data)
    if kind == "zstd":
        try:
            from compression import zstd  # type: ignore[import-not-found]  # Python >= 3.14
        except ImportError:
            try:
                from backports import zstd  # type: ignore[no-redef]  # the same API before 3.14 (rosbags' dependency)
            except ImportError:
                raise InputError("this MCAP uses zstd chunks and no zstd module is installed — "
                                 "pip install backports.zstd or re-record with lz4") from None
        return zstd.decompress(data)
    raise InputError(f"MCAP chunk compression {kind!r} is not supported — re-record with zstd, lz4 or none")


def _string(buf: bytes | memoryview, pos: int) -> tuple[str, int]:
    (n,) = struct.unpack_from("<I", buf, pos)
    return bytes(buf[pos + 4:pos + 4 + n]).decode(), pos + 4 + n


def _note_channel(buf: bytes | memoryview, body: int, channels: dict[int, str], wanted: set[int], topic: str) -> None:
    (cid,) = struct.unpack_from("<H", buf, body)
    name, _ = _string(buf, body + 4)
    channels[cid] = name
    if name == topic:
        wanted.add(cid)


def _records(buf: bytes, start: int, end: int) -> Iterator[tuple[int, int, int]]:
    """(opcode, body start, body length) of each record in buf[start:end]."""
    pos = start
    while pos + 9 <= end:
        op = buf[pos]
        (ln,) = struct.unpack_from("<Q", buf, pos + 1)
        body = pos + 9
        if body + ln > end:
            raise InputError("an MCAP record runs past its end — the bag is truncated; re-record or recover it")
        yield op, body, ln
        pos = body + ln


def _chunk_messages(chunk: memoryview, channels: dict[int, str], wanted: set[int], topic: str) -> Block | None:
    """Messages of the wanted channels in one decompressed chunk (views into it)."""
    n = len(chunk)
    pos = 0
    while pos + 9 <= n and chunk[pos] != _OP_MESSAGE:      # schema/channel records first
        (ln,) = struct.unpack_from("<Q", chunk, pos + 1)
        if chunk[pos] == _OP_CHANNEL:
            _note_channel(chunk, pos + 9, channels, wanted, topic)
        pos += 9 + ln
    if pos + 9 > n:
        return None
    (ln,) = struct.unpack_from("<Q", chunk, pos + 1)
    stride = 9 + ln
    m = (n - pos) // stride
    if m * stride == n - pos:
        rows = np.frombuffer(chunk, np.uint8)[pos:].reshape(m, stride)
        head = np.ndarray((m,), "<u2", chunk, pos + 9, (stride,))      # channel ids, a strided view
        # every record a message of this one length: its opcode and length fields all equal
        same = (rows[:, :9] == rows[0, :9]).all()
        if same:
            keep = head == min(wanted) if len(wanted) == 1 else np.isin(head, list(wanted))
            log = np.ndarray((m,), "<u8", chunk, pos + 15, (stride,))
            if keep.all():           # one channel per chunk (the usual case): views, no copy
                return log.astype(np.int64), rows[:, _MSG_HEAD:]
            return log[keep].astype(np.int64), rows[keep, _MSG_HEAD:]
    logs, datas = [], []                                    # mixed records: walk them
    for op, body, ln in _records(chunk, pos, n):
        if op == _OP_CHANNEL:
            _note_channel(chunk, body, channels, wanted, topic)
        elif op == _OP_MESSAGE:
            cid, _, log, _ = struct.unpack_from("<HIQQ", chunk, body)
            if cid in wanted:
                logs.append(log)
                datas.append(bytes(chunk[body + 22:body + ln]))
    return np.array(logs, np.int64), datas


def mcap_blocks(files: list[Path], topic: str) -> Iterator[Block]:
    """Blocks per chunk (or per loose message) of the wanted topic's messages.

    Each chunk record is read into one buffer reused for every chunk, and an uncompressed
    chunk's messages are views into it: a block is valid until the next one is asked for
    (read_imu copies its columns at once). Plain reads, not mmap: mapped pages of a 13 GB
    bag would count as the process' own memory; read pages stay in the page cache instead.
    """
    for f in files:
        with open(f, "rb", buffering=0) as fh:
            if fh.read(len(_MAGIC)) != _MAGIC:
                raise InputError(f"{f} is not an MCAP file (bad magic) — the bag is corrupt")
            size = f.stat().st_size
            channels: dict[int, str] = {}
            wanted: set[int] = set()
            buf = bytearray(1 << 20)
            head = bytearray(9)
            pos = len(_MAGIC)
            while pos + 9 <= size - len(_MAGIC):
                if fh.readinto(head) < 9:
                    raise InputError(f"{f} ends inside a record — the bag is truncated; re-record or recover it")
                op = head[0]
                (ln,) = struct.unpack_from("<Q", head, 1)
                if pos + 9 + ln > size:
                    raise InputError(f"{f}: a record runs past the end of the file — the bag is truncated")
                if op in (_OP_CHANNEL, _OP_CHUNK, _OP_MESSAGE):
                    if ln > len(buf):
                        buf = bytearray(ln)
                    body = memoryview(buf)[:ln]
                    if fh.readinto(body) < ln:
                        raise InputError(f"{f} ends inside a record — the bag is truncated; re-record or recover it")
                    if op == _OP_CHANNEL:
                        _note_channel(body, 0, channels, wanted, topic)
                    elif op == _OP_CHUNK:
                        _, _, usize, _ = struct.unpack_from("<QQQI", body, 0)
                        kind, p = _string(body, 28)
                        (rec_len,) = struct.unpack_from("<Q", body, p)
                        records = body[p + 8:p + 8 + rec_len]
                        chunk = records if kind == "" else memoryview(_decompress(kind, bytes(records), usize))
                        block = _chunk_messages(chunk, channels, wanted, topic)
                        if block is not None and len(block[0]):
                            yield block
                    else:
                        cid, _, log, _ = struct.unpack_from("<HIQQ", body, 0)
                        if cid in wanted:
                            yield np.array([log], np.int64), [bytes(body[22:])]
                else:
                    fh.seek(ln, 1)
                pos += 9 + ln
