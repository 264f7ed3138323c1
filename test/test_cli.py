"""The gyro-allan command line, run as a user would run it (a subprocess)."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest


def run(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "gyro_allan.cli", *map(str, args)],
                          capture_output=True, text=True, cwd=cwd, timeout=300)


@pytest.fixture
def csv_deg_s(tmp_path):
    rng = np.random.default_rng(4)
    n_dens = math.radians(0.3) / 60.0                       # 0.3 deg/sqrt(h)
    y = rng.standard_normal(100_000) * n_dens * math.sqrt(100.0) + 1e-3
    p = tmp_path / "static.csv"
    np.savetxt(p, np.column_stack([np.arange(y.size) / 100.0, np.degrees(y)]),
               delimiter=",", header="t_s,rate_dps", comments="# recorded still\n")
    return p, n_dens


def test_analyze_writes_csv_plot_model_and_yaml(tmp_path, csv_deg_s):
    path, n_true = csv_deg_s
    out = tmp_path / "out"
    r = run("analyze", path, "--rate", 100, "--units", "deg/s", "--column", "rate_dps",
            "--taus", "octave", "--out", out)
    assert r.returncode == 0, r.stderr
    lines = (out / "allan.csv").read_text().splitlines()
    assert lines[0] == "tau_s,adev,adev_lo,adev_hi,n_terms"
    tau, adev, lo, hi, n = np.loadtxt(out / "allan.csv", delimiter=",", skiprows=1).T
    # ADEV in rad/s whatever the input unit: white noise of density N gives N / sqrt(tau)
    assert np.all(lo < adev) and np.all(adev < hi)
    assert abs(adev[0] * math.sqrt(tau[0]) / n_true - 1) < 0.02
    assert n[0] == 99_999
    assert (out / "allan.png").stat().st_size > 10_000
    doc = json.loads((out / "model.json").read_text())
    assert doc["terms"]["angle_random_walk"]["unit"] == "rad/s/sqrt(Hz)"
    assert "deg/sqrt(h)" in r.stdout and "adev_deg_h" in r.stdout


@pytest.mark.parametrize("args, message", [
    (["analyze", "missing.csv", "--rate", "100", "--units", "rad/s", "--out", "o"], "does not exist"),
    (["analyze", "{csv}", "--rate", "100", "--units", "rad/s", "--column", "9", "--out", "o"], "out of range"),
    (["analyze", "{csv}", "--rate", "0", "--units", "rad/s", "--column", "1", "--out", "o"], "positive number"),
    (["analyze", "{csv}", "--rate", "100", "--units", "furlong/s", "--out", "o"], "invalid choice"),
    (["analyze", "{bad}", "--rate", "100", "--units", "rad/s", "--out", "o"], "not a number"),
])
def test_bad_input_is_one_line_and_exit_2(tmp_path, csv_deg_s, args, message):
    bad = tmp_path / "bad.csv"
    bad.write_text("0.1\n0.2\nabc\n")
    args = [a.format(csv=csv_deg_s[0], bad=bad) for a in args]
    r = run(*args, cwd=tmp_path)
    assert r.returncode == 2
    assert message in r.stderr
    assert "Traceback" not in r.stderr
    assert len([ln for ln in r.stderr.splitlines() if "error:" in ln]) == 1
