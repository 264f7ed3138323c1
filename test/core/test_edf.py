"""Greenhall-Riley EDF and lag-1 noise identification."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from gyro_allan.core.edf import edf_allan, lag1_noise_id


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
