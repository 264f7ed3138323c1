"""Loading samples from CSV/TXT, .npy and .npz."""

from __future__ import annotations

import numpy as np
import pytest

from gyro_allan.errors import InputError
from gyro_allan.io.series import load_series


def test_csv_with_comments_header_and_named_column(tmp_path):
    p = tmp_path / "rec.csv"
    p.write_text("# static run\ntime_s,rate_dps\n0.00,0.5\n0.01,0.25  # spike?\n\n0.02,-0.125\n")
    s = load_series(p, column="rate_dps")
    assert s.values.tolist() == [0.5, 0.25, -0.125]
    # the time column is read as stamps beside the samples, never as samples
    assert s.stamp_ns.tolist() == [0, 10_000_000, 20_000_000] and s.time_column == "time_s (s)"
    assert load_series(p).values.tolist() == [0.5, 0.25, -0.125]        # the one column beside it
    with pytest.raises(InputError, match=r"column 0 \('time_s'\) is the time column"):
        load_series(p, column="0")


@pytest.mark.parametrize("header, cells, unit, expected_ns", [
    ("t [ms]", ["0", "2.5"], "ms", [0, 2_500_000]),
    ("Time (s)", ["1.5", "1.51"], "s", [1_500_000_000, 1_510_000_000]),
    ("stamp_ns", ["1700000000000000001", "1700000000010000001"], "ns",
     [1_700_000_000_000_000_001, 1_700_000_000_010_000_001]),              # exact beyond float's 53 bits
    ("%time", ["5", "7"], "ns", [5, 7]),                                  # rostopic echo -p: ns
    ("\ufefftimestamp_us", ["10", "20"], "us", [10_000, 20_000]),         # a BOM is not part of the name
])
def test_a_time_column_is_read_in_the_unit_its_header_names(tmp_path, header, cells, unit, expected_ns):
    p = tmp_path / "t.csv"
    p.write_bytes((f"{header},rate\n" + "".join(f"{c},0.5\n" for c in cells)).encode("utf-8"))
    s = load_series(p)
    assert s.stamp_ns.tolist() == expected_ns and s.time_column.endswith(f"({unit})")
    assert s.values.tolist() == [0.5] * len(cells)


def test_a_column_that_only_looks_like_time_is_a_sample_column(tmp_path):
    p = tmp_path / "t.csv"
    p.write_text("tau,temperature,rate\n1,20,0.5\n2,21,0.25\n")
    s = load_series(p, column="rate")
    assert s.stamp_ns is None and s.values.tolist() == [0.5, 0.25]


def test_whitespace_single_column_txt(tmp_path):
    p = tmp_path / "rec.txt"
    p.write_text("1.5\n2.5\n3.5\n")
    assert load_series(p).values.tolist() == [1.5, 2.5, 3.5]


@pytest.mark.parametrize("text, column, message", [
    ("a,b\n1,2\n3,x\n", "b", r"line 3, column 1 \('b'\) holds 'x'"),
    ("a,b\n1,2\n3,4\n", "c", r"column 'c' is not in"),
    ("1,2\n3,4\n", "5", r"--column 5 is out of range"),
    ("1,2\n3,4\n", None, r"has 2 columns"),
    ("1,2\n3\n", "0", r"line 2 has 1 cells, the first row has 2"),
    ("# nothing\n", None, r"holds no rows"),
    ("t,x\n1\n", "x", r"line 2 has 1 cells, the header has 2"),           # a header wider than the data
    ("t,x,y\n1,,3\n2,,4\n", "x", r"line 2, column 1 \('x'\) is empty"),    # never the next column
    ("1+2j\n3+4j\n", None, r"holds the complex number '1\+2j'"),
])
def test_bad_text_files_give_one_line_errors(tmp_path, text, column, message):
    p = tmp_path / "bad.csv"
    p.write_text(text)
    with pytest.raises(InputError, match=message) as info:
        load_series(p, column=column)
    assert "\n" not in str(info.value)


def test_npy_and_npz(tmp_path):
    np.save(tmp_path / "a.npy", np.arange(6.0).reshape(3, 2))
    assert load_series(tmp_path / "a.npy", column=1).values.tolist() == [1.0, 3.0, 5.0]
    np.savez(tmp_path / "b.npz", gyro=np.ones((4, 3)), accel=np.zeros((4, 3)), fs_hz=100.0)
    s = load_series(tmp_path / "b.npz", key="gyro", column=2)
    assert s.sample_rate_hz == 100.0 and s.values.tolist() == [1.0] * 4
    with pytest.raises(InputError, match="pick one with --key"):
        load_series(tmp_path / "b.npz")
    with pytest.raises(InputError, match="--key 'mag' is not in"):
        load_series(tmp_path / "b.npz", key="mag")


def test_missing_file(tmp_path):
    with pytest.raises(InputError, match="does not exist"):
        load_series(tmp_path / "nope.csv")


@pytest.mark.parametrize("text, column, expected", [
    ("t;x\n0,01;0,003456\n0,02;-0,5\n", "x", [0.003456, -0.5]),        # decimal comma, ';' separated
    ("0,01;0,003456\n0,02;-0,5\n", "1", [0.003456, -0.5]),
    ("\ufeffa_s,x\n0,1.5\n1,2.5\n", "a_s", [0.0, 1.0]),                # a UTF-8 BOM is not part of the name
    ("\ufeff1.5\n2.5\n", None, [1.5, 2.5]),                               # nor makes the first sample a header
    ("name,x\nabc,1\ndef,2\n", "x", [1.0, 2.0]),                          # a text column elsewhere is fine
    ("a\tb\n1,5\t2,5\n", "b", [2.5]),                                     # tab separated, decimal comma
])
def test_odd_but_valid_text_files_give_the_right_column(tmp_path, text, column, expected):
    p = tmp_path / "odd.csv"
    p.write_bytes(text.encode("utf-8"))
    assert load_series(p, column=column).values.tolist() == expected


def test_gzip_text_is_read_and_unknown_or_binary_files_are_refused_by_name(tmp_path):
    import gzip
    (tmp_path / "r.csv.gz").write_bytes(gzip.compress(b"x\n1.5\n2.5\n"))
    assert load_series(tmp_path / "r.csv.gz").values.tolist() == [1.5, 2.5]
    (tmp_path / "r.bin").write_bytes(b"1.5\n")
    with pytest.raises(InputError, match=r"unknown file type \.bin"):
        load_series(tmp_path / "r.bin")
    (tmp_path / "g.csv").write_bytes(bytes(range(256)))
    with pytest.raises(InputError, match="binary data"):
        load_series(tmp_path / "g.csv")
    (tmp_path / "l.csv").write_bytes("1.5\n\xe9\n".encode("latin-1"))
    with pytest.raises(InputError, match="not UTF-8 text"):
        load_series(tmp_path / "l.csv")
    (tmp_path / "bad.csv.gz").write_bytes(b"not gzip")
    with pytest.raises(InputError, match="not a readable gzip file"):
        load_series(tmp_path / "bad.csv.gz")


def test_complex_and_object_arrays_are_refused(tmp_path):
    np.save(tmp_path / "c.npy", np.array([1 + 2j, 3 + 0j]))
    with pytest.raises(InputError, match="complex"):
        load_series(tmp_path / "c.npy")
    np.savez(tmp_path / "o.npz", x=np.array([1, "a", None], dtype=object))
    with pytest.raises(InputError, match="without pickle"):
        load_series(tmp_path / "o.npz")
