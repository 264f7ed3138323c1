"""The fit bench's coverage verdicts: the band counted in runs, and the calibration line
against what calibrated intervals give (bench/bench_fit_accuracy.py)."""

import importlib.util
import math
import os
import re
from pathlib import Path

import numpy as np

_PATH = Path(__file__).resolve().parents[1] / "bench" / "bench_fit_accuracy.py"


def _bench(path: Path = _PATH):
    """A bench module, imported as the benches import each other (their folder on sys.path),
    with the environment its import pins (BLAS threads for its workers) restored after."""
    import sys
    env, sys_path = dict(os.environ), list(sys.path)
    sys.path.insert(0, str(path.parent))
    spec = importlib.util.spec_from_file_location(path.stem, path)
    mod = importlib.util.module_from_spec(spec)
    try:
        spec.loader.exec_module(mod)
    finally:
        os.environ.clear()
        os.environ.update(env)
        sys.path[:] = sys_path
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


def test_coverage_is_split_by_whether_the_true_subset_was_chosen():
    b = _bench()
    truth = b.CASES["N+K"][0]
    iv = {"angle_random_walk": [0.0, 1.0], "rate_random_walk": [0.0, 1.0]}
    miss = {"angle_random_walk": [0.0, 1.0], "rate_random_walk": [1.0, 2.0]}   # misses K's 2e-5

    def run(true_subset: bool, ci: dict) -> dict:
        return {"case": "N+K", "hours": 1.0, "allan_s": 0.0,
                "dominant": {n: True for n in truth.names},
                "selection": {"chosen": "N+K" if true_subset else "N+B+K", "true_subset": true_subset,
                              "statement": False, "chi2_per_dof": 1.0},
                "methods": {m: {"time_s": 0.0, "ieee_selection_s": 0.0,
                                "values": {"angle_random_walk": 1e-3, "rate_random_walk": 2e-5}, "ci68": ci,
                                "params": {}, "param_ci68": {}} for m in b.METHODS}}

    runs = [run(True, iv)] * 6 + [run(True, miss)] * 2 + [run(False, miss)] * 2
    k = next(r for r in b.summarise(runs) if r["method"] == "allan-gls")["terms"]["rate_random_walk"]
    assert k["coverage68"] == 0.6 and k["coverage_runs"] == 10
    assert k["coverage68_true_subset"] == 0.75 and k["coverage_runs_true_subset"] == 8
    assert k["coverage68_other_subset"] == 0.0 and k["coverage_runs_other_subset"] == 2
    assert b._split_text(k) == " (true subset chosen: 75 % of 8; other: 0 % of 2)"


def test_the_exact_gaussian_covariance_reproduces_the_avar_and_greenhalls_variances():
    # the covariance bench's exact reference (Isserlis' theorem over every pair of Allan
    # differences): its lag-0 kernel is each term's AVAR, a Markov term's included, and for
    # power laws its diagonal is that of Greenhall & Riley's EDF, which the fit uses (they
    # agree to 3e-4 here: past 100 terms the EDF takes the paper's large-M forms)
    from gyro_allan.core.allan import allan_deviation
    from gyro_allan.core.fit import _model_stats, avar_covariance
    from gyro_allan.core.model import NoiseModel, avar_basis
    b = _bench(_PATH.parent / "bench_avar_covariance.py")
    rate = 100.0
    markov = NoiseModel({"angle_random_walk": 1e-4, "markov_1": 3e-4}, parameters={"markov_1": 3.0})
    tau = np.array([0.01, 0.32, 2.56, 10.24, 81.92])
    c0 = [b.difference_covariance(markov, np.zeros(1, dtype=np.int64), int(round(t * rate)), int(round(t * rate)),
                                  1.0 / rate)[0] for t in tau]
    np.testing.assert_allclose(c0, markov.avar(tau), rtol=1e-9)
    truth = NoiseModel({"angle_random_walk": 1e-3, "rate_random_walk": 2e-5})
    y = np.random.default_rng(3).standard_normal(30_000)
    res = allan_deviation(y, rate, "log:10", with_octaves=True).octave()
    names = truth.names
    c2 = np.array([truth.coefficients[n] ** 2 for n in names])
    g = avar_basis(res.tau_s, names, None)
    edf, shares = _model_stats(c2, names, res, None, g)
    model = avar_covariance(g @ c2, edf, shares, names, res)
    exact = b.exact_covariance(truth, res)
    np.testing.assert_allclose(np.diag(exact), np.diag(model), rtol=1e-3)
    # and a term without a closed-form C (bias instability) has no exact reference here
    assert b.exact_covariance(NoiseModel({"angle_random_walk": 1e-3, "bias_instability": 1e-4}), res) is None
