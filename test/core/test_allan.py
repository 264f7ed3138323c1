"""Allan deviation engine: published values, allantools, precision, grids, intervals, errors."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from gyro_allan.core.allan import allan_deviation, tau_grid
from gyro_allan.core.model import NoiseModel
from gyro_allan.core.simulate import simulate
from gyro_allan.errors import InputError

# NIST SP 1065 Table 30 (NBS14 9 frequency points) and Table 31 (1000 points).
NBS14_F = [892.0, 809.0, 823.0, 798.0, 671.0, 644.0, 883.0, 903.0, 677.0]


def nbs14_1000() -> np.ndarray:
    """NIST SP 1065 sec. 12.4: n_{i+1} = 16807 n_i mod (2^31 - 1), n_0 = 1234567890."""
    n = [1234567890]
    for _ in range(999):
        n.append((16807 * n[-1]) % 2147483647)
    assert n[1:4] == [395529916, 1209410747, 633705974]
    return np.array(n, dtype=float) / 2147483647.0


class TestPublishedValues:
    def test_nbs14_small_set_adev_and_oadev(self):
        adev = allan_deviation(NBS14_F, 1.0, [1, 2], overlapping=False)
        oadev = allan_deviation(NBS14_F, 1.0, [1, 2], overlapping=True)
        assert_allclose(adev.adev, [91.22945, 115.8082], rtol=1e-6)
        assert_allclose(oadev.adev, [91.22945, 85.95287], rtol=1e-6)

    def test_nbs14_1000_point_set(self):
        y = nbs14_1000()
        oadev = allan_deviation(y, 1.0, [1, 10, 100])
        adev = allan_deviation(y, 1.0, [1, 10, 100], overlapping=False)
        assert_allclose(oadev.adev, [2.922319e-01, 9.159953e-02, 3.241343e-02], rtol=2e-6)
        assert_allclose(adev.adev, [2.922319e-01, 9.965736e-02, 3.897804e-02], rtol=2e-6)


class TestAgainstAllantools:
    @pytest.mark.parametrize("grid", ["octave", "decade", "log:10"])
    @pytest.mark.parametrize("overlapping", [True, False])
    def test_random_data_matches_to_1e10(self, grid, overlapping):
        allantools = pytest.importorskip("allantools")
        y = np.random.default_rng(7).standard_normal(50_000) * 3e-3 + 0.2
        ours = allan_deviation(y, 200.0, grid, overlapping=overlapping)
        fn = allantools.oadev if overlapping else allantools.adev
        tau, dev, _, n = fn(y, rate=200.0, data_type="freq", taus=ours.tau_s)
        # allantools drops non-overlapping taus with a single difference; we keep them
        common = np.isin(np.round(ours.tau_s * 200), np.round(tau * 200))
        assert common.sum() == tau.size >= ours.tau_s.size - 1
        assert_allclose(ours.adev[common], dev, rtol=1e-10)
        if overlapping:
            assert_allclose(ours.n_terms, n)


class TestPrecision:
    @pytest.mark.slow
    def test_huge_bias_matches_extended_precision_reference(self):
        n = 10_000_000
        y = 1e3 + 1e-3 * np.random.default_rng(5).standard_normal(n)
        mu = math.fsum(y) / n
        x = np.concatenate([[0.0], np.cumsum((y - mu).astype(np.longdouble))])
        ms = [1, 7, 100, 10_000, 1_000_000, 4_000_000]
        ref = []
        for m in ms:
            d = x[2 * m:] - 2 * x[m:-m] + x[:-2 * m]
            ref.append(float(np.sqrt(np.sum(d * d) / (2.0 * m * m * d.size))))
        res = allan_deviation(y, 100.0, [m / 100.0 for m in ms])
        assert_allclose(res.adev, ref, rtol=1e-12)

    def test_float32_and_integers_are_promoted_not_summed_in_their_type(self):
        rng = np.random.default_rng(3)
        y32 = (1e4 + rng.standard_normal(200_000)).astype(np.float32)
        r32 = allan_deviation(y32, 100.0, "octave")
        r64 = allan_deviation(y32.astype(np.float64), 100.0, "octave")
        assert_allclose(r32.adev, r64.adev, rtol=1e-14)
        # a float32 running sum would be wrong by far more than this at 1e4 bias
        naive = np.cumsum(y32 - np.float32(y32.mean()), dtype=np.float32)
        d = naive[2:] - 2 * naive[1:-1] + naive[:-2]
        assert abs(np.sqrt(np.mean(d.astype(float) ** 2) / 2) / r64.adev[0] - 1) > 1e-6
        yi = rng.integers(-30000, 30000, 100_000).astype(np.int16)
        ri = allan_deviation(yi, 100.0, "octave")
        rf = allan_deviation(yi.astype(np.float64), 100.0, "octave")
        assert_allclose(ri.adev, rf.adev, rtol=1e-14)


class TestGrids:
    def test_octave_decade_and_log(self):
        assert tau_grid("octave", 1000, 1.0).tolist() == [1, 2, 4, 8, 16, 32, 64, 128, 256]
        assert tau_grid("decade", 1000, 1.0).tolist() == [1, 2, 4, 10, 20, 40, 100, 200, 400]
        log = tau_grid("log:10", 1000, 1.0)
        assert log.tolist() == sorted(set(log.tolist()))
        assert log[0] == 1 and 398 <= log[-1] <= 500 and log.size == 24
        assert tau_grid("log:3", 10_000, 1.0).tolist() == [1, 2, 5, 10, 22, 46, 100, 215, 464, 1000, 2154, 4642]

    def test_m_never_leaves_zero_difference_terms(self):
        for n in (3, 4, 5, 1001):
            res = allan_deviation(np.random.default_rng(n).standard_normal(n), 1.0, "log:10")
            assert res.n_terms.min() >= 1
            assert res.m.max() <= n // 2

    def test_explicit_taus_and_bad_grids(self):
        assert tau_grid([0.1, 0.2, 0.2, 1.0], 1000, 10.0).tolist() == [1, 2, 10]
        with pytest.raises(InputError, match="longest tau"):
            tau_grid([1000.0], 1000, 10.0)
        with pytest.raises(InputError, match="unknown tau grid"):
            tau_grid("weekly", 1000, 10.0)
        with pytest.raises(InputError, match="log:K"):
            tau_grid("log:x", 1000, 10.0)


class TestBadInput:
    def test_non_finite_names_count_and_first_index(self):
        y = np.ones(100)
        y[[17, 40]] = [np.nan, np.inf]
        with pytest.raises(InputError, match=r"2 non-finite samples, the first at index 17"):
            allan_deviation(y, 10.0)

    def test_too_few_samples_and_bad_rate(self):
        with pytest.raises(InputError, match="2 samples are too few"):
            allan_deviation([1.0, 2.0], 10.0)
        for rate in (0.0, -5.0, float("nan")):
            with pytest.raises(InputError, match="must be a positive number"):
                allan_deviation(np.ones(10), rate)


def _coverage(truth: NoiseModel, n: int, runs: int, rate: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    hits = None
    for _ in range(runs):
        y = simulate(truth, n / rate, rate, rng)
        res = allan_deviation(y, rate, "octave")
        keep = res.m <= n // 10
        true = truth.adev(res.tau_s[keep])
        inside = (res.adev_lo[keep] <= true) & (true <= res.adev_hi[keep])
        hits = inside.astype(int) if hits is None else hits + inside
    return res.tau_s[keep], hits / runs


class TestConfidenceIntervals:
    @pytest.mark.parametrize("truth", [NoiseModel({"angle_random_walk": 1e-3}),
                                       NoiseModel({"rate_random_walk": 1e-4})],
                             ids=["white-rate", "rate-random-walk"])
    def test_68_percent_interval_covers_the_truth(self, truth):
        tau, cover = _coverage(truth, 4096, 300, 10.0, 11)
        # quick check with a fixed seed; bench/bench_allan_ci.py resolves +-5 % with 2000 runs
        assert np.all(np.abs(cover - 0.68) < 0.10), dict(zip(tau.tolist(), cover.tolist()))


def test_adis16405_real_recording_matches_allantools(adis_path):
    allantools = pytest.importorskip("allantools")
    data = np.load(adis_path)
    y = data["gyro_dps"][:, 2]                     # quantised deg/s, as recorded
    ours = allan_deviation(y, float(data["fs_hz"]), "octave")
    _, dev, _, _ = allantools.oadev(y.astype(float), rate=float(data["fs_hz"]), data_type="freq",
                                    taus=ours.tau_s)
    assert_allclose(ours.adev, dev, rtol=1e-10)
    assert np.all(ours.adev_lo < ours.adev) and np.all(ours.adev < ours.adev_hi)


def test_an_angle_buffer_shared_by_axes_and_segments_changes_no_digit():
    """One scratch buffer for every axis (analysis._analyze_series) and every segment: the
    longest segment's alphas are taken before a later, shorter segment reuses the buffer."""
    rng = np.random.default_rng(11)
    n = 50_000
    segs = [(0, 9_000), (9_500, 40_000), (40_100, n)]           # the longest in the middle
    buf = np.full(31_001, np.nan)
    for y in (rng.standard_normal(n), 1e-3 * np.cumsum(rng.standard_normal(n)) + rng.standard_normal(n)):
        want = allan_deviation(y, 100.0, "log:10", with_octaves=True, segments=segs)
        got = allan_deviation(y, 100.0, "log:10", with_octaves=True, segments=segs, angle_buffer=buf)
        for field in ("adev", "adev_lo", "adev_hi", "edf", "alpha", "n_terms"):
            np.testing.assert_array_equal(getattr(got, field), getattr(want, field), err_msg=field)
    with pytest.raises(InputError, match="at least 30501 elements"):
        allan_deviation(y, 100.0, segments=segs, angle_buffer=np.empty(30_000))
    with pytest.raises(InputError, match="contiguous 1-D float64"):
        allan_deviation(y, 100.0, segments=segs, angle_buffer=np.empty(62_002)[::2])
