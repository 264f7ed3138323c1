"""The fit bench's coverage verdicts: the band counted in runs, and the calibration line
against what calibrated intervals give (bench/bench_fit_accuracy.py)."""

import importlib.util
import math
import os
import re
from pathlib import Path

import numpy as np

_PATH = Path(__file__).resolve().parents[1] / "bench" / "bench_fit_accuracy.py"


def _bench():
    env = dict(os.environ)       # the bench pins BLAS threads for its workers: not for this session's
    spec = importlib.util.spec_from_file_location("bench_fit_accuracy", _PATH)
    mod = importlib.util.module_from_spec(spec)
    try:
        spec.loader.exec_module(mod)
    finally:
        os.environ.clear()
        os.environ.update(env)
    return mod


def _rows(cover: np.ndarray, n: int) -> list:
    return [({"runs": n}, "angle_random_walk", {"coverage68": c, "coverage_runs": n, "wrongly_omitted": 0.0})
            for c in cover]


def test_the_band_is_counted_in_runs_so_both_edges_are_inside():
    b = _bench()
    assert not b._outside_band(63, 100) and not b._outside_band(73, 100)
    assert b._outside_band(62, 100) and b._outside_band(74, 100)
    assert not b._outside_band(189, 300) and b._outside_band(188, 300)


def test_calibrated_rows_pass_and_narrow_intervals_fail():
    b = _bench()
    rng = np.random.default_rng(952)
    n, rows = 100, 40
    calibrated = rng.binomial(n, 0.68, rows) / n
    line = b.coverage_calibration(_rows(calibrated, n), 0)
    p = float(re.search(r"\(p = ([0-9.e+-]+)\)", line).group(1))
    expected = float(re.search(r"would leave ([0-9.]+) \+-", line).group(1))
    assert p > 0.01
    # Binomial(100, 0.68) outside 63..73 hits, summed here from the pmf by hand
    outside = sum(math.comb(n, x) * 0.68**x * 0.32**(n - x) for x in range(n + 1) if not 63 <= x <= 73)
    assert abs(expected - rows * outside) < 0.05
    narrow = rng.binomial(n, 0.62, rows) / n          # intervals ~12 % too narrow
    p_narrow = float(re.search(r"\(p = ([0-9.e+-]+)\)", b.coverage_calibration(_rows(narrow, n), 0)).group(1))
    assert p_narrow < 1e-6
