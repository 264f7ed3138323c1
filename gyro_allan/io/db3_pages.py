"""A rosbag2 .db3's messages read straight from the SQLite file's table b-tree, in blocks.

SQLite file format (sqlite.org/fileformat2.html): a table is a b-tree of pages; interior
pages (type 5) list child page numbers in rowid order, leaf pages (type 13) hold cells
``varint payload size, varint rowid, record`` whose record is ``varint header size, one
varint serial type per column, the values``. rosbag2's ``messages(id INTEGER PRIMARY KEY,
topic_id, timestamp, data BLOB)`` rows are appended in id order, so a leaf page's cells
are usually equal in size and packed at a fixed stride: a run of such pages is one strided
numpy view, and its payloads, rowids, topic ids and receive stamps are columns of it.

Written by hand because any SQL query steps SQLite's rows one by one: on the 3 h bench bag
(2.16 M messages, 809 MB) the concatenating query of bag_raw takes 1.3-1.5 s of one core
and even ``SELECT count(*) ... WHERE length(data) > 0`` 0.6 s, against 0.56 s for the
blocks read here (measured by hand on bench/bench_end_to_end.py's bag). Whatever this
reader does not lay out as a regular run (rows of other sizes, freed space between cells,
overflow pages, a rowid whose varint grows inside a page, an unexpected record) is
fetched by SQL for exactly that rowid range,
so every row comes out once, in id order, as SQLite itself would return it.

Consistency: the caller's connection holds a read transaction (a SHARED lock) for the whole
read, so no writer can commit meanwhile; a database in WAL mode, whose pages may live in
the -wal file, is not read this way (``usable`` says so).
"""

from __future__ import annotations

import os
import sqlite3
import struct
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np

from gyro_allan.io.bag_raw import Block

_HEADER = b"SQLite format 3\x00"
_LEAF, _INTERIOR = 13, 5
#: value bytes of serial types 0..9 (NULL, 1/2/3/4/6/8-byte big-endian ints, float64, 0, 1)
_WIDTH = np.array([0, 1, 2, 3, 4, 6, 8, 8, 0, 0], np.int64)
#: pages per block: 8 MB at 4 KiB pages, a buffer reused for every block
_BATCH_PAGES = 2048

SqlRange = Callable[[int, int], Iterator[Block]]


class Unsupported(Exception):
    """The file is not laid out the way this reader walks it: read it by SQL instead."""


def usable(path: Path) -> bool:
    """True when the file's own pages hold the database (rollback journal mode, no -wal)."""
    wal = path.with_name(path.name + "-wal")
    if wal.exists() and wal.stat().st_size > 0:
        return False
    with open(path, "rb") as fh:
        head = fh.read(100)
    return len(head) == 100 and head[:16] == _HEADER and head[18] == 1 and head[19] == 1


def _page_size(head: bytes) -> tuple[int, int]:
    """(page size, usable bytes per page) from the 100-byte file header."""
    (ps,) = struct.unpack_from(">H", head, 16)
    ps = 65536 if ps == 1 else ps
    return ps, ps - head[20]


def _children(page: bytes) -> list[int]:
    """Child page numbers of a table interior page, in rowid order (right-most pointer last)."""
    (n,) = struct.unpack_from(">H", page, 3)
    b = np.frombuffer(page, np.uint8).astype(np.int64)
    ptrs = np.frombuffer(page, ">u2", n, 12).astype(np.int64)
    child = (b[ptrs] << 24) | (b[ptrs + 1] << 16) | (b[ptrs + 2] << 8) | b[ptrs + 3]     # the 4-byte left child
    return child.tolist() + [struct.unpack_from(">I", page, 8)[0]]


def leaf_pages(fd: int, root: int, page_size: int) -> np.ndarray:
    """The table's leaf page numbers in rowid order. Every leaf of a SQLite b-tree sits at one
    depth, so a level whose first page is a leaf is the leaves (each is checked when read)."""
    level = [root]
    while True:
        first = os.pread(fd, page_size, (level[0] - 1) * page_size)
        if len(first) == page_size and first[0] == _LEAF:
            return np.asarray(level, np.int64)
        pages = [first] + [os.pread(fd, page_size, (p - 1) * page_size) for p in level[1:]]
        if any(len(pg) != page_size or pg[0] != _INTERIOR for pg in pages) or 1 in level:
            raise Unsupported("an interior level holds a page that is not a table interior page")
        level = [c for pg in pages for c in _children(pg)]


def _varint(b: np.ndarray, pos: int) -> tuple[int, int]:
    """(value, position after) of the big-endian base-128 varint at b[pos] (9 bytes at most)."""
    v = 0
    for i in range(8):
        byte = int(b[pos + i])
        v = (v << 7) | (byte & 0x7F)
        if byte < 0x80:
            return v, pos + i + 1
    return (v << 8) | int(b[pos + 8]), pos + 9


def _be_int(cols: np.ndarray, serial: int) -> np.ndarray:
    """Big-endian signed integers of one serial type from (..., width) byte columns."""
    if serial in (8, 9):
        return np.full(cols.shape[:-1], serial - 8, np.int64)
    w = int(_WIDTH[serial])
    v = np.zeros(cols.shape[:-1], np.int64)
    for i in range(w):
        v = (v << 8) | cols[..., i].astype(np.int64)
    if w < 8:
        v = np.where(v >= 1 << (8 * w - 1), v - (1 << (8 * w)), v)
    return v


def _layout(page: np.ndarray, usable_size: int) -> dict | None:
    """The cell layout of a leaf page whose cells are packed at one stride from its first
    (lowest-rowid) cell, read from that cell; None for any other page."""
    if page[0] != _LEAF:
        return None
    c = (int(page[3]) << 8) | int(page[4])
    p0 = (int(page[8]) << 8) | int(page[9])
    if c < 1 or p0 + 64 > page.size:         # the header parse below reads at most 56 bytes
        return None
    pay, a1 = _varint(page, p0)
    _, at = _varint(page, a1)
    lp, lr, h0 = a1 - p0, at - a1, at - p0
    hsz, at = _varint(page, at)
    serial = []
    for _ in range(4):                                    # id (NULL), topic_id, timestamp, data
        st, at = _varint(page, at)
        serial.append(st)
    s0, s1, s2, s3 = serial
    ints = (1, 2, 3, 4, 5, 6, 8, 9)
    if at - p0 != h0 + hsz or s0 != 0 or s1 not in ints or s2 not in ints or s3 < 12 or s3 % 2 or lr > 8:
        return None
    dlen = (s3 - 12) // 2
    cs = lp + lr + pay
    # no overflow page: the payload fits the page (sqlite.org/fileformat2.html, "X = U - 35")
    if pay != hsz + int(_WIDTH[s1]) + int(_WIDTH[s2]) + dlen or pay > usable_size - 35 or p0 + cs > usable_size:
        return None
    # packed: pointer j sits at p0 - j * cs (rowid order, cells written from the page's end down)
    ptrs = (page[8:8 + 2 * c:2].astype(np.int64) << 8) | page[9:9 + 2 * c:2]
    if p0 - (c - 1) * cs < 8 + 2 * c or not np.array_equal(ptrs, p0 - cs * np.arange(c)):
        return None
    return {"ncell": c, "ptr0": p0, "cs": cs, "lp": lp, "lr": lr, "h0": h0, "hsz": hsz, "s1": s1, "s2": s2,
            "dlen": dlen}


def _runs(pages: np.ndarray, usable_size: int) -> list[tuple[int, int, dict | None]]:
    """(first, end, layout or None) for the runs of pages that share a layout: a page whose
    header and cell pointers equal the run's first page's has its cells at the same places
    (what those cells hold is checked by _run_block)."""
    out: list[tuple[int, int, dict | None]] = []
    i = 0
    while i < pages.shape[0]:
        lay = _layout(pages[i], usable_size)
        if lay is None:
            if out and out[-1][2] is None and out[-1][1] == i:
                out[-1] = (out[-1][0], i + 1, None)
            else:
                out.append((i, i + 1, None))
            i += 1
            continue
        w = 8 + 2 * lay["ncell"]
        same = (pages[i + 1:, :w] == pages[i, :w]).all(axis=1)
        end = i + 1 + (int(np.argmin(same)) if not same.all() else same.size)
        out.append((i, end, lay))
        i = end
    return out


def _run_block(buf: np.ndarray, ps: int, lay: dict, a: int, b: int, tid: int) -> tuple[Block | None, int, int] | None:
    """Pages a..b-1 of the buffer, of one layout, as (block of the topic's rows, first rowid,
    last rowid); None when a cell's size, rowid length or record header differs from the
    run's first cell."""
    c, p0, cs, lp, lr = lay["ncell"], lay["ptr0"], lay["cs"], lay["lp"], lay["lr"]
    h0, hsz, s1, s2, dlen = lay["h0"], lay["hsz"], lay["s1"], lay["s2"], lay["dlen"]
    v1 = h0 + hsz
    v2 = v1 + int(_WIDTH[s1])
    v3 = v2 + int(_WIDTH[s2])
    cells = np.lib.stride_tricks.as_strided(buf[a * ps + p0:], shape=(b - a, c, cs), strides=(ps, -cs, 1),
                                            writeable=False)
    n = (b - a) * c
    width = -(-v3 // 8) * 8
    head = np.zeros((n, width), np.uint8)
    head.reshape(b - a, c, width)[..., :v3] = cells[..., :v3]
    # one masked comparison: the payload size and record header bytes equal to the first
    # cell's, and each rowid varint exactly lr bytes (continuation bit on all but its last)
    mask = np.zeros(width, np.uint8)
    mask[:lp] = mask[h0:v1] = 0xFF
    mask[lp:lp + lr] = 0x80
    ref = head[0] & mask
    if not ((head.view("<u8") & mask.view("<u8")) == ref.view("<u8")).all():
        return None
    topic = _be_int(head[:, v1:v2], s1)
    log = (head[:, v2:v3].copy().view(">i8").ravel().astype(np.int64) if v3 - v2 == 8
           else _be_int(head[:, v2:v3], s2))
    keep = topic == tid
    data = np.empty((n, dlen), np.uint8)
    data.reshape(b - a, c, dlen)[...] = cells[..., v3:v3 + dlen]    # the one copy, out of the reused buffer
    if not keep.all():
        log, data = log[keep], data[keep]
    first, _ = _varint(head[0], lp)
    last, _ = _varint(head[-1], lp)
    return ((log, data) if log.size else None), first, last


def _read_pages(fd: int, pages: np.ndarray, ps: int, buf: np.ndarray) -> None:
    """pages (in this order) into buf, one preadv per run of consecutive page numbers."""
    brk = np.flatnonzero(np.diff(pages) != 1) + 1
    view = memoryview(buf)
    for a, b in zip(np.r_[0, brk], np.r_[brk, pages.size]):
        want = (int(b) - int(a)) * ps
        got = os.preadv(fd, [view[int(a) * ps:int(b) * ps]], (int(pages[a]) - 1) * ps)
        if got != want:
            raise Unsupported(f"page {int(pages[a])} lies beyond the end of the file")


def blocks(con: sqlite3.Connection, path: Path, tid: int, sql_range: SqlRange) -> Iterator[Block]:
    """The topic's (receive log_ns, payload) blocks in id order. Regular page runs come from
    the pages; every rowid range between them, and all rows after anything this reader does
    not walk, from ``sql_range(lo, hi)`` (the blocks with lo < id <= hi)."""
    done = 0             # every row with id <= done is yielded or handed to SQL
    try:
        row = con.execute("SELECT rootpage FROM sqlite_master WHERE type = 'table' AND name = 'messages'").fetchone()
        if row is None:
            raise Unsupported("no messages table")
        with open(path, "rb", buffering=0) as fh:
            fd = fh.fileno()
            ps, usable_size = _page_size(os.pread(fd, 100, 0))
            leaves = leaf_pages(fd, int(row[0]), ps)
            buf = np.zeros(_BATCH_PAGES * ps, np.uint8)
            gap = False          # rows after done are not covered yet
            for lo in range(0, leaves.size, _BATCH_PAGES):
                pages = leaves[lo:lo + _BATCH_PAGES]
                _read_pages(fd, pages, ps, buf)
                irregular = 0    # pages of this block left to SQL
                for a, b, lay in _runs(buf[:pages.size * ps].reshape(pages.size, ps), usable_size):
                    got = _run_block(buf, ps, lay, a, b, tid) if lay is not None else None
                    if got is None:
                        gap = True
                        irregular += b - a
                        continue
                    block, first, last = got
                    if first <= done:
                        raise Unsupported(f"rowid {first} out of order")
                    if gap:
                        yield from sql_range(done, first - 1)
                        gap = False
                    if block is not None:
                        yield block
                    done = last
                if irregular > pages.size // 2:
                    raise Unsupported("most pages mix rows of other sizes (several topics?)")
    except (Unsupported, OSError):
        pass                 # the rest by SQL
    yield from sql_range(done, 1 << 62)
