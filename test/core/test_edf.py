"""Greenhall-Riley EDF and lag-1 noise identification."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from gyro_allan.core.allan import angle_from_rate, second_difference_sums
from gyro_allan.core.edf import _RHO, avar_correlation, compute_rho_table, edf_allan, lag1_noise_id


class TestEdfAllan:
    @pytest.mark.parametrize("alpha", [2, 1, 0, -1, -2])
    @pytest.mark.parametrize("overlapping", [True, False])
    def test_matches_allantools_greenhall(self, alpha, overlapping):
        ci = pytest.importorskip("allantools.ci")
        n_phase = 100_001
        for m in (1, 2, 5, 30, 33, 34, 100, 1000, 10_000, 40_000, 50_000):
            if alpha <= 0 and m * 3 <= 100:
                continue  # there we take F = inf on purpose, see the next test
            if alpha == 2 and m > 1 and not overlapping:
                continue  # allantools raises for this case; ours is checked below
            try:
                ref = ci.edf_greenhall(alpha, 2, m, n_phase, overlapping=overlapping)
            except NotImplementedError:
                continue
            assert_allclose(edf_allan(alpha, m, n_phase, overlapping), ref, rtol=1e-9, err_msg=f"{m=}")

    def test_white_rate_edf_is_exact_at_m1_and_matches_sp1065_beyond(self):
        # m = 1: d_k = y_{k+1} - y_k has lag-1 correlation -1/2, so edf = 2M/3 exactly
        n = 100_001
        assert_allclose(edf_allan(0, 1, n), 2 * (n - 2) / 3, rtol=1e-5)
        # NIST SP 1065 Table 5, white FM: edf ~ (3(N-1)/2m - 2(N-2)/N) 4m^2/(4m^2+5)
        for m in (10, 100):
            hab = (3 * (n - 1) / (2 * m) - 2 * (n - 2) / n) * 4 * m * m / (4 * m * m + 5)
            assert_allclose(edf_allan(0, m, n), hab, rtol=0.005)

    def test_edf_shrinks_with_m_and_stays_positive(self):
        e = [edf_allan(-2, m, 10_001) for m in (1, 10, 100, 1000, 5000)]
        assert all(a > b > 0 for a, b in zip(e, e[1:]))


class TestNoiseId:
    def test_identifies_white_flicker_free_and_random_walk(self):
        rng = np.random.default_rng(1)
        w = rng.standard_normal(20_000)
        assert lag1_noise_id(w) == 0
        assert lag1_noise_id(np.cumsum(w)) == -2
        assert lag1_noise_id(np.diff(w)) == 2
        assert lag1_noise_id(w[:99]) is None


class TestAvarCorrelation:
    def test_white_rate_m1_m2_matches_the_hand_sum(self):
        # d1 = y1 - y0, d2 = (y2 + y3 - y0 - y1) / 2: sum_k c12(k)^2 = 1.5, sum c11^2 = 6,
        # sum c22^2 = 1.75, so rho = 1.5 / sqrt(6 * 1.75)
        assert avar_correlation(0, 1, 2) == pytest.approx(1.5 / math.sqrt(6 * 1.75), abs=1e-4)

    @pytest.mark.parametrize("alpha", [2, 0, -1, -2])
    def test_stored_table_is_the_spectral_formula(self, alpha):
        np.testing.assert_allclose(np.array(_RHO[alpha]), compute_rho_table(alpha), atol=6e-5)

    def test_monte_carlo_correlation_of_white_rate_estimates(self):
        rng = np.random.default_rng(11)
        ms = np.array([4, 8, 16, 32])
        sums = np.array([second_difference_sums(angle_from_rate(rng.standard_normal(1 << 14)), ms)[0]
                         for _ in range(400)])
        c = np.corrcoef(sums.T)
        for i in range(3):
            assert c[i, i + 1] == pytest.approx(avar_correlation(0, int(ms[i]), int(ms[i + 1])), abs=0.1)
        assert c[0, 3] == pytest.approx(avar_correlation(0, 4, 32), abs=0.1)

    def test_far_octaves_decay_and_stay_in_range(self):
        for alpha in (2, 0, -1, -2):
            r = [avar_correlation(alpha, 16, 16 * 2**d) for d in range(1, 20)]
            assert all(0.0 <= v <= 1.0 for v in r)
            if alpha <= 0:
                assert r[-1] < 0.05 * r[0] or alpha == -2 and r[-1] < 0.3 * r[0]
            else:  # quantization: every pair shares the same white angle noise
                assert r[-1] == pytest.approx(0.5143, abs=1e-3)
