"""Greenhall-Riley EDF and lag-1 noise identification."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from gyro_allan.core.allan import angle_from_rate, second_difference_sums
from gyro_allan.core.edf import (_RHO, _TABLE2_D2, MIX_ALPHAS, _pair_kernels, _table2_cross, avar_correlation,
                                 compute_rho_table, edf_allan, edf_cross_inverse, edf_mixture_table,
                                 finite_record_factor, lag1_noise_id)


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



class TestFiniteRecordCorrelation:
    @pytest.mark.parametrize("alpha", [0, -1, -2])
    def test_many_averages_limit_is_the_stored_table(self, alpha):
        for d in range(1, 7):
            assert _pair_kernels(alpha, d)[2] == pytest.approx(_RHO[alpha][4][d - 1], abs=1e-3)
        # and a record with many averages of both taus leaves it alone
        assert finite_record_factor(alpha, 64, 128, (10_000_001,)) == 1.0
        assert finite_record_factor(alpha, 1024, 2048, (500_001,)) == pytest.approx(1.0, abs=0.01)

    @pytest.mark.parametrize("alpha", [0, -1, -2])
    def test_a_last_tau_with_a_few_terms_gives_a_finite_factor(self, alpha):
        # M2 = 1, 2, 3, ... terms of the larger tau: the pieces are shorter than a grid
        # sub-interval (a plan at 2^20 + 3 samples hit a math domain error there)
        m1, m2 = 2**18, 2**19
        factors = [finite_record_factor(alpha, m1, m2, (2 * m2 + extra,)) for extra in
                   (1, 2, 3, 10, 1000, m1 // 8, m1 // 8 + 1, m1, 3 * m1)]
        assert all(math.isfinite(f) and 0.3 < f <= 1.0 + 1e-9 for f in factors), factors
        # smooth across a sub-interval edge (m1 / 8 terms)
        assert factors[5] == pytest.approx(factors[6], rel=1e-4)

    def test_monte_carlo_correlation_of_the_last_taus_of_a_random_walk_rate(self):
        # 2000 recordings (seeds 0..1999) of random-walk rate, 27 400 samples: the last three
        # octaves hold 4.7-11 averages of the smaller tau. Their correlations fall from the
        # many-averages 0.887 / 0.675 to 0.78-0.87 / 0.53-0.62, which the finite-record
        # factor predicts within 0.02 (seeds 1000.. and 5000..; the threshold 0.035)
        from gyro_allan.core.allan import allan_deviation

        n = 27_400
        avar = []
        for s in range(2000):
            res = allan_deviation(np.cumsum(np.random.default_rng(s).standard_normal(n)), 1.0, "octave")
            avar.append(res.avar)
        corr = np.corrcoef(np.array(avar).T)
        ms = res.m.tolist()
        last = len(ms) - 1
        for i, j in ((last - 3, last - 2), (last - 3, last - 1), (last - 2, last - 1), (last - 2, last),
                     (last - 1, last)):
            many = avar_correlation(-2, ms[i], ms[j])
            predicted = many * finite_record_factor(-2, ms[i], ms[j], res.segment_phase_points)
            assert corr[i, j] == pytest.approx(predicted, abs=0.035), (ms[i], ms[j])
        assert corr[last - 1, last] < avar_correlation(-2, ms[last - 1], ms[last]) - 0.05

class TestEdfMixture:
    def test_the_cross_sums_give_back_each_power_law_and_table_2(self):
        # the diagonal is edf_allan itself; the integrals behind the cross terms reproduce
        # Greenhall & Riley's Table 2 (3 digits) when both noises are the same
        for a in (0, -1, -2):
            a0, a1 = _table2_cross(a, a)
            assert (a0, a1) == pytest.approx(_TABLE2_D2[a], abs=6e-4)
        # one white-phase cross sum checked against the same three-lag sum written out:
        # Q's second differences are correlated 1, -4/6, 1/6 at lags 0, m, 2m
        x = edf_mixture_table((1, 8, 64, 4096), (20_001, 3_001), True)
        for i, m in enumerate((1, 8, 64, 4096)):
            for j, a in enumerate(MIX_ALPHAS):
                pooled = sum(c * c / edf_allan(a, m, n) for c, n in ((20_001 - 2 * m, 20_001), (3_001 - 2 * m, 3_001))
                             if c > 0) / sum(max(0, n - 2 * m) for n in (20_001, 3_001)) ** 2
                assert x[j, j, i] == pytest.approx(pooled, rel=1e-12)
            assert np.all(np.linalg.eigvalsh(x[:, :, i]) > 0)  # a variance for every mixture
        assert edf_cross_inverse(0, -2, 64, 10_001) == edf_cross_inverse(-2, 0, 64, 10_001)

    def test_monte_carlo_edf_where_white_and_random_walk_rate_share_the_curve(self):
        # 1000 recordings (seeds 0..999) of white + random-walk rate at 1 Hz, 2^15 samples;
        # K carries 65 % of the AVAR at m = 64 and 88 % at m = 128. The dominant term's EDF
        # (what the fit took before) is 473 at m = 64, where the recordings scatter as an
        # EDF of 670-710 and the mixture's is 667 (thresholds set on seeds 1000.. and 5000..)
        from gyro_allan.core.allan import allan_deviation
        from gyro_allan.core.model import NoiseModel
        from gyro_allan.core.simulate import simulate

        n = 1 << 15
        model = NoiseModel({"angle_random_walk": 1.0, "rate_random_walk": 0.0369})
        avar = np.array([allan_deviation(simulate(model, n, 1.0, np.random.default_rng(s)), 1.0, "octave").avar
                         for s in range(1000)])
        res = allan_deviation(simulate(model, n, 1.0, np.random.default_rng(0)), 1.0, "octave")
        x = edf_mixture_table(tuple(res.m.tolist()), res.segment_phase_points, True)
        for m, share in ((64, 0.65), (128, 0.88)):
            i = int(np.flatnonzero(res.m == m)[0])
            truth = model.avar(np.array([float(m)]))[0]
            k_share = (model.coefficients["rate_random_walk"] ** 2 * m / 3.0) / truth
            assert k_share == pytest.approx(share, abs=0.01)
            p = np.array([0.0, 1.0 - k_share, 0.0, k_share])
            mix = 1.0 / float(p @ x[:, :, i] @ p)
            empirical = 2.0 * truth**2 / np.var(avar[:, i], ddof=1)
            assert empirical == pytest.approx(mix, rel=0.12), m
        i = int(np.flatnonzero(res.m == 64)[0])
        empirical = 2.0 * model.avar(np.array([64.0]))[0] ** 2 / np.var(avar[:, i], ddof=1)
        assert empirical / edf_allan(-2, 64, n + 1) - 1.0 > 0.25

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
