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
    assert load_series(p, column="0").values.tolist() == [0.0, 0.01, 0.02]


def test_whitespace_single_column_txt(tmp_path):
    p = tmp_path / "rec.txt"
    p.write_text("1.5\n2.5\n3.5\n")
    assert load_series(p).values.tolist() == [1.5, 2.5, 3.5]


@pytest.mark.parametrize("text, column, message", [
    ("a,b\n1,2\n3,x\n", "b", r"row 2, column 1 holds 'x'"),
    ("a,b\n1,2\n3,4\n", "c", r"column 'c' is not in"),
    ("1,2\n3,4\n", "5", r"--column 5 is out of range"),
    ("1,2\n3,4\n", None, r"has 2 columns"),
    ("1,2\n3\n", "0", r"row 2 has 1 cells"),
    ("# nothing\n", None, r"no numeric rows"),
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
