"""The .db3 page reader against SQLite's own answer, on files that break its regular layout."""

from __future__ import annotations

import shutil
import sqlite3
from pathlib import Path

import numpy as np
import pytest

from gyro_allan.io import bag_raw, db3_pages, imu_cdr
from gyro_allan.io.bag import read_imu, write_imu_bag

T0 = 1_700_000_000_000_000_000


def imu(n: int, seed: int, frame_id: str = "imu") -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    st = T0 + np.arange(n, dtype=np.int64) * 5_000_000
    return st, imu_cdr.encode_cdr(st, rng.standard_normal((n, 3)), rng.standard_normal((n, 3)), frame_id)


def write_mixed(path: Path, n: int) -> None:
    """First /b and /d alternating (equal sizes and topic-id widths: regular pages that hold
    two topics), then /a, /b and /c (other sizes) mixed in every page, and one /a message
    larger than a page (an overflow chain)."""
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_KILTED)
    st, a = imu(n, 1)
    _, b = imu(n, 2)
    _, c = imu(n, 3, frame_id="a_much_longer_frame_id")
    _, big = imu(1, 4, frame_id="x" * 5000)
    with Writer(path, version=9) as w:
        ca = w.add_connection("/a", "sensor_msgs/msg/Imu", typestore=store)
        cb = w.add_connection("/b", "sensor_msgs/msg/Imu", typestore=store)
        cc = w.add_connection("/c", "sensor_msgs/msg/Imu", typestore=store)
        cd = w.add_connection("/d", "sensor_msgs/msg/Imu", typestore=store)
        for i in range(n):
            w.write(cb, int(st[i]), b[i].tobytes())
            if i < n // 2:
                w.write(cd, int(st[i]), a[i].tobytes())
                continue
            w.write(ca, int(st[i]), a[i].tobytes())
            if i < 7000 or 9000 <= i < 9100:
                w.write(cc, int(st[i]), c[i].tobytes())
            if i == 8000:
                w.write(ca, int(st[i]) + 1, big[0].tobytes())


def rows(blocks) -> tuple[np.ndarray, list[bytes]]:
    logs, data = [], []
    for log, payload in blocks:
        logs.append(log)
        data += [bytes(r) for r in payload]
    return np.concatenate(logs), data


def by_sql(db: Path, topic: str) -> tuple[np.ndarray, list[bytes]]:
    con = bag_raw.open_db3(db)
    tid = con.execute("SELECT id FROM topics WHERE name = ?", (topic,)).fetchone()[0]
    (first,), (last,) = (con.execute(f"SELECT {agg}(id) FROM messages").fetchone() for agg in ("min", "max"))
    try:
        return rows(bag_raw._sqlite_threaded(db, con, tid, first, last, True, 20_000, 2))
    finally:
        con.close()


def counted(monkeypatch) -> list[int]:
    """Rows that sqlite_blocks fetches by SQL, recorded per call."""
    got: list[int] = []
    real = bag_raw._sqlite_block

    def spy(*args):
        block = real(*args)
        got.append(0 if block is None else len(block[0]))
        return block
    monkeypatch.setattr(bag_raw, "_sqlite_block", spy)
    return got


def test_a_plain_bag_comes_from_its_pages_equal_to_sql(tmp_path, monkeypatch):
    st, raw = imu(40_000, 0)          # rowids cross 2^14, where their varint grows inside a page
    rng = np.random.default_rng(5)
    bag = tmp_path / "plain"
    write_imu_bag(bag, "/imu", st, rng.standard_normal((st.size, 3)), rng.standard_normal((st.size, 3)))
    db = next(bag.glob("*.db3"))
    ref = by_sql(db, "/imu")
    via_sql = counted(monkeypatch)
    got = rows(bag_raw.sqlite_blocks([db], "/imu"))
    np.testing.assert_array_equal(got[0], ref[0])
    assert got[1] == ref[1]
    assert sum(via_sql) <= 30, via_sql          # the page where rowids reach 16384, and the last one


def test_mixed_topics_deleted_rows_and_an_overflow_page_equal_sql(tmp_path, monkeypatch):
    bag = tmp_path / "mixed"
    write_mixed(bag, 12_000)
    db = next(bag.glob("*.db3"))
    con = sqlite3.connect(db)
    con.execute("DELETE FROM messages WHERE id % 97 = 0 AND id BETWEEN 20000 AND 22000")   # freed cells
    con.commit()
    con.close()
    for topic in ("/a", "/b", "/c", "/d"):
        ref = by_sql(db, topic)
        via_sql = counted(monkeypatch)
        got = rows(bag_raw.sqlite_blocks([db], topic))
        np.testing.assert_array_equal(got[0], ref[0])
        assert got[1] == ref[1], topic
        assert len(got[1]) == len(ref[1]) > 0
        if topic == "/d":      # all of /d, and half of /b, sit in regular pages that hold both
            assert sum(via_sql) < 0.05 * len(ref[1]), sum(via_sql)
    assert any(len(r) > 4096 for r in by_sql(db, "/a")[1])          # the overflow message is there


def test_wal_mode_is_read_by_sql_and_a_writer_waits_for_the_read(tmp_path, monkeypatch):
    st, raw = imu(5000, 0)
    rng = np.random.default_rng(6)
    bag = tmp_path / "w"
    write_imu_bag(bag, "/imu", st, rng.standard_normal((st.size, 3)), rng.standard_normal((st.size, 3)))
    db = next(bag.glob("*.db3"))
    assert db3_pages.usable(db)
    # a reader holds its read transaction: a writer cannot commit until the read ends
    blocks = bag_raw.sqlite_blocks([db], "/imu")
    first = next(blocks)
    writer = sqlite3.connect(db, timeout=0)
    with pytest.raises(sqlite3.OperationalError, match="locked"):
        writer.execute("DELETE FROM messages WHERE id = 4000")
        writer.commit()
    writer.rollback()
    rest = rows(blocks)
    assert first[0].size + rest[0].size == 5000
    writer.close()
    # WAL: pages may live in the -wal file, so SQL reads it
    wal = tmp_path / "wal.db3"
    shutil.copy(db, wal)
    con = sqlite3.connect(wal)
    con.execute("PRAGMA journal_mode=WAL")
    con.execute("DELETE FROM messages WHERE id <= 10")
    con.commit()
    assert not db3_pages.usable(wal)
    via_sql = counted(monkeypatch)
    got = rows(bag_raw.sqlite_blocks([wal], "/imu"))
    con.close()
    assert got[0].size == 4990 == sum(via_sql)


def test_read_imu_of_a_mixed_bag_equals_rosbags(tmp_path):
    from test_bag import rosbags_reference      # test/io is on the path (no __init__.py)

    bag = tmp_path / "mixed"
    write_mixed(bag, 6000)
    for topic in ("/a", "/c", "/d"):
        s = read_imu(bag, topic)
        ref = rosbags_reference(bag, topic)
        np.testing.assert_array_equal(s.stamp_ns, ref[0])
        np.testing.assert_array_equal(s.gyro_rad_s, ref[1])
