"""Bags: the numpy fast path against rosbags' deserialiser, timing checks, bad bags."""

from __future__ import annotations

import json
import mmap
import platform
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from gyro_allan.errors import InputError
from gyro_allan.io import bag, imu_cdr
from gyro_allan.io.bag import read_imu, write_imu_bag

N = 4000
T0 = 1_700_000_000_000_000_000


def data(n=N, seed=0):
    rng = np.random.default_rng(seed)
    st = T0 + np.arange(n, dtype=np.int64) * 10_000_000
    return st, rng.standard_normal((n, 3)) * 1e-3, rng.standard_normal((n, 3)) * 1e-2 + [0, 0, 9.81]


def rosbags_reference(path: Path, topic: str):
    from rosbags.highlevel import AnyReader
    with AnyReader([path]) as r:
        conns = [c for c in r.connections if c.topic == topic]
        msgs = [r.deserialize(raw, c.msgtype) for c, _, raw in r.messages(connections=conns)]
    st = np.array([m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in msgs])
    g = np.array([[m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z] for m in msgs])
    a = np.array([[m.linear_acceleration.x, m.linear_acceleration.y, m.linear_acceleration.z] for m in msgs])
    return st, g, a


@pytest.mark.parametrize("mapped", [False, True])
@pytest.mark.parametrize("kind", ["sqlite3", "mcap", "ros1"])
def test_fast_path_equals_rosbags_deserialisation(tmp_path, kind, mapped, monkeypatch):
    # mapped: every sample array in an anonymous map, as a large bag's are (_sample_array)
    if mapped:
        monkeypatch.setattr(bag, "_MAPPED_BYTES", 1)
    st, g, a = data()
    path = tmp_path / ("imu.bag" if kind == "ros1" else f"imu_{kind}")
    write_imu_bag(path, "/imu/data_raw", st, g, a, frame_id="base_imu", storage="mcap" if kind == "mcap" else "sqlite3")
    s = read_imu(path, "/imu/data_raw")
    ref_st, ref_g, ref_a = rosbags_reference(path, "/imu/data_raw")
    assert s.decoded_fast == N and s.decoded_slow == 0
    np.testing.assert_array_equal(s.stamp_ns, ref_st)
    np.testing.assert_array_equal(s.gyro_rad_s, ref_g)
    np.testing.assert_array_equal(s.accel_m_s2, ref_a)
    assert s.frame_id == "base_imu" and s.sample_rate_hz == pytest.approx(100.0)


def test_large_sample_arrays_are_anonymous_maps_in_the_order_asked():
    a = bag._sample_array((1 << 20, 3), np.float64, "F")
    assert isinstance(a.base, mmap.mmap) and a.flags.f_contiguous and a.flags.writeable
    a[:, 1] = 2.5
    assert a[123, 1] == 2.5 and a.shape == (1 << 20, 3)
    small = bag._sample_array((10,), np.int64)
    assert not isinstance(small.base, mmap.mmap) and small.shape == (10,)
    assert bag._sample_array((0,), np.int64).size == 0


def _resident_share(a: np.ndarray) -> float:
    """Share of a mapped array's pages in memory (mincore(2) through ctypes)."""
    import ctypes

    libc = ctypes.CDLL(None, use_errno=True)
    libc.mincore.argtypes = (ctypes.c_void_p, ctypes.c_size_t, ctypes.c_char_p)
    vec = ctypes.create_string_buffer(-(-a.nbytes // mmap.PAGESIZE))
    assert libc.mincore(a.ctypes.data, a.nbytes, vec) == 0, ctypes.get_errno()
    return float(np.mean(np.frombuffer(vec.raw, np.uint8) & 1))


@pytest.mark.skipif(not sys.platform.startswith("linux") or tuple(map(int, platform.release().split(".")[:2])) < (5, 14),
                    reason="MADV_POPULATE_WRITE needs Linux >= 5.14")
def test_prefault_populates_the_sample_pages_and_leaves_decoded_rows_as_they_are():
    rows = 1 << 20
    a = bag._sample_array((rows, 3), np.float64, "F")
    b = bag._sample_array((rows,), np.int64)
    a[:1000] = 7.5                      # rows the decoder has already written
    b[:1000] = 3
    assert _resident_share(a) < 0.05 and _resident_share(b) < 0.05
    p = bag._Prefault((a, b), rows)
    p._thread.join()                    # let it finish rather than stop it
    p.stop()
    assert _resident_share(a) == 1.0 and _resident_share(b) == 1.0
    assert np.all(a[:1000] == 7.5) and np.all(b[:1000] == 3)
    assert np.all(a[1000:] == 0.0) and np.all(b[1000:] == 0)   # fresh anonymous pages are zero


def two_frame_mcap(d, st, g, a, frame_of) -> Path:
    """An mcap bag of the N samples on /imu, message i with header.frame_id frame_of(i)."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore
    store = get_typestore(Stores.ROS2_KILTED)
    with Writer(d, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        c = w.add_connection("/imu", "sensor_msgs/msg/Imu", typestore=store)
        for i in range(N):
            w.write(c, int(st[i]), imu_cdr.encode_cdr(st[i:i + 1], g[i:i + 1], a[i:i + 1], frame_of(i))[0].tobytes())
    return next(d.glob("*.mcap"))


def test_single_mcap_file_and_frame_id_that_changes_within_the_topic(tmp_path):
    st, g, a = data()
    d = tmp_path / "two_ids"
    f = two_frame_mcap(d, st, g, a, lambda i: "imu" if i % 3 else "imu_link_long_name")
    # two frames on one topic are two IMUs, or one renamed: refused, each read by its frame_id
    with pytest.raises(InputError, match=r"carries messages of 2 frames \('imu_link_long_name', 'imu'\)"):
        read_imu(f, "/imu")
    ref = rosbags_reference(d, "/imu")
    for fid, rows in (("imu", np.arange(N) % 3 != 0), ("imu_link_long_name", np.arange(N) % 3 == 0)):
        s = read_imu(f, "/imu", frame_id=fid)
        np.testing.assert_array_equal(s.gyro_rad_s, g[rows])
        np.testing.assert_array_equal(s.stamp_ns, ref[0][rows])
        assert s.frame_id == fid and s.frame_ids == ("imu_link_long_name", "imu")


@pytest.mark.parametrize("pair", [("imu_a", "imu_b"), ("imu_link_left_0001", "imu_link_left_0002"),
                                  ("left_imu_link_x", "rght_imu_link_x")])
def test_two_frames_of_one_length_are_told_apart_by_every_byte(tmp_path, pair):
    """Same-size messages: the frame ids are compared in 8-byte words (io.bag._rows_equal);
    a difference in the first byte, the last byte of a last partial word, or a whole word."""
    st, g, a = data()
    f = two_frame_mcap(tmp_path / "same_length_ids", st, g, a, lambda i: pair[1] if i % 5 == 2 else pair[0])
    with pytest.raises(InputError, match=rf"carries messages of 2 frames \('{pair[0]}', '{pair[1]}'\)"):
        read_imu(f, "/imu")
    for fid, rows in ((pair[0], np.arange(N) % 5 != 2), (pair[1], np.arange(N) % 5 == 2)):
        s = read_imu(f, "/imu", frame_id=fid)
        np.testing.assert_array_equal(s.gyro_rad_s, g[rows])


def test_rows_equal_is_the_byte_comparison_on_any_width_and_row_stride():
    rng = np.random.default_rng(0)
    for width in (0, 1, 7, 8, 9, 16, 17, 40):
        for size in (16 + width, 16 + width + 3, 300):              # too short for whole words, or not
            blk = rng.integers(0, 3, (500, size + 5)).astype(np.uint8)[:, :size]     # strided rows
            ref = blk[3, 16:16 + width].copy()
            blk[::7, 16:16 + width] = ref
            np.testing.assert_array_equal(bag._rows_equal(blk, 16, ref), np.all(blk[:, 16:16 + width] == ref, axis=1))


def test_disorder_duplicates_and_gaps_are_reported_with_positions(tmp_path):
    st, g, a = data()
    st = st.copy()
    st[[100, 101]] = st[[101, 100]]                 # out of order
    st[200] = st[199]                               # a message stored twice
    g, a = g.copy(), a.copy()
    g[200], a[200] = g[199], a[199]
    st[3000:] += 5_000_000_000                      # a 5 s gap
    path = tmp_path / "messy"
    write_imu_bag(path, "/imu/data_raw", st, g, a)
    s = read_imu(path, "/imu/data_raw")
    tm = s.timing
    assert tm["out_of_order"] == 1 and tm["out_of_order_at"] == [101]
    assert tm["duplicates_dropped"] == 1 and tm["used"] == N - 1 and tm["repeated_stamps"] == 0
    # the duplicate took sample 200's place, so 199 -> 201 is a one-sample gap too
    assert tm["gaps"] == 2 and tm["gaps_at"] == [199, 2998]   # indices after de-duplication
    assert tm["gap_seconds"] == pytest.approx(5.01, abs=1e-6)
    assert np.all(np.diff(s.stamp_ns) > 0)


def test_missing_topic_lists_what_is_there_and_wrong_type_is_refused(tmp_path):
    st, g, a = data(100)
    path = tmp_path / "b"
    write_imu_bag(path, "/imu/data_raw", st, g, a)
    with pytest.raises(InputError, match=r"topics in the bag: /imu/data_raw \[sensor_msgs/msg/Imu\]"):
        read_imu(path, "/gyro")
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore
    store = get_typestore(Stores.ROS2_KILTED)
    other = tmp_path / "str"
    with Writer(other, version=9) as w:
        c = w.add_connection("/imu/data_raw", "std_msgs/msg/String", typestore=store)
        w.write(c, 1, store.serialize_cdr(store.types["std_msgs/msg/String"](data="x"), "std_msgs/msg/String"))
    with pytest.raises(InputError, match="not sensor_msgs/Imu"):
        read_imu(other, "/imu/data_raw")


@pytest.mark.parametrize("kind", ["mcap", "ros1"])
def test_a_corrupt_bag_is_one_line_error(tmp_path, kind):
    st, g, a = data()
    path = tmp_path / ("c.bag" if kind == "ros1" else "c")
    write_imu_bag(path, "/imu/data_raw", st, g, a, storage="mcap")
    f = path if kind == "ros1" else next(path.glob("*.mcap"))
    raw = f.read_bytes()
    f.write_bytes(raw[: len(raw) // 2])
    with pytest.raises(InputError) as exc:
        read_imu(path, "/imu/data_raw")
    assert "\n" not in str(exc.value)


def test_cli_analyzes_every_axis_of_several_bags(tmp_path):
    paths = []
    for k in range(2):
        st, g, a = data(20_000, seed=k)
        p = tmp_path / f"rec{k}.bag" if k else tmp_path / "rec0"
        write_imu_bag(p, "/imu/data_raw", st, g, a, storage="mcap")
        paths.append(p)
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", "gyro_allan.cli", "analyze", *map(str, paths), "--axes", "all",
                        "--no-plot", "--out", str(out)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    sub = out / "rec0"
    doc = json.loads((sub / "gyro_z" / "model.json").read_text())
    assert doc["terms"]["angle_random_walk"]["value"] == pytest.approx(1e-3 / 10, rel=0.05)
    acc = json.loads((sub / "accel_x" / "model.json").read_text())
    assert acc["quantity"] == "accel" and acc["terms"]["velocity_random_walk"]["unit"] == "m/s^2/sqrt(Hz)"
    yaml = (sub / "imu.yaml").read_text()
    for key in ("gyroscope_noise_density", "gyroscope_random_walk", "accelerometer_noise_density",
                "accelerometer_random_walk"):
        assert f"\n{key}: " in yaml
    assert "| rec1.bag | accel_z | velocity_random_walk |" in (out / "fleet_summary.md").read_text()


@pytest.mark.parametrize("name", ["b", "b.bag"])
def test_a_frame_id_longer_than_16_bytes_is_read_whole(tmp_path, name):
    # the fast path took the frame_id from the first 32 bytes of a block: 'base_link_front_'
    st, g, a = data(1000)
    write_imu_bag(tmp_path / name, "/imu", st, g, a, frame_id="base_link_front_imu_optical_frame")
    s = read_imu(tmp_path / name, "/imu")
    assert s.frame_id == "base_link_front_imu_optical_frame" and s.frame_ids == (s.frame_id,)
