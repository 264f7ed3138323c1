"""Simulator: exact Gauss-Markov steps on stiff ratios, flat flicker sum, chunk invariance."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gyro_allan.core.model import FLICKER_ADEV_FACTOR, NoiseModel
from gyro_allan.core.allan import allan_deviation
from gyro_allan.core.fit import closed_loop_fraction, fit_noise_model
from gyro_allan.core.simulate import (RAMP_ZETA, GaussMarkovStep, SecondOrderStep, flicker_gm_sum,
                                      gm_avar, simulate)
from gyro_allan.crm100 import crm100_truth


@pytest.mark.parametrize("a", [1e-9, 1e-6, 1e-3, 0.3, 1.0, 30.0, 1e3, 1e6])
def test_gm_step_gives_exact_stationary_variance_and_lag1(a):
    step = GaussMarkovStep.from_ratio(a)
    assert all(math.isfinite(v) for v in (step.phi, step.c, step.l11, step.l21, step.l22))
    rng = np.random.default_rng(int(-math.log10(a) * 10 + 100))
    n = 400_000
    x0 = rng.standard_normal(n)                        # stationary start, variance 1
    z = rng.standard_normal((2, n, 2))
    y1 = step.c * x0 + step.l21 * z[0, :, 0] + step.l22 * z[0, :, 1]
    x1 = step.phi * x0 + step.l11 * z[0, :, 0]
    y2 = step.c * x1 + step.l21 * z[1, :, 0] + step.l22 * z[1, :, 1]
    var, lag1 = step.stationary_variance(a), step.lag1_covariance(a)
    se = 4.0 * var * math.sqrt(2.0 / n)
    assert abs(np.mean(y1 * y1) - var) < se
    assert abs(np.mean(y2 * y2) - var) < se
    assert abs(np.mean(y1 * y2) - lag1) < se


def test_flicker_sum_is_flat_at_0_6643_b_within_1_percent():
    tc, v = flicker_gm_sum(1e-4, 0.01, 2e4)
    # the kept time constants reach at least three decades beyond the range on each side
    assert tc.min() <= 0.01 / 1e3 and tc.max() >= 2e4 * 1e3
    tau = np.logspace(-2, math.log10(2e4), 400)
    ratio = np.sqrt(gm_avar(tau[:, None], v[None, :], tc[None, :]).sum(axis=1)) / 1e-4
    assert np.all(np.abs(ratio / FLICKER_ADEV_FACTOR - 1) < 0.01)


def test_same_seed_gives_the_same_samples_whatever_the_chunk_size():
    model = NoiseModel({"quantization": 1e-6, "angle_random_walk": 1e-4, "bias_instability": 1e-5,
                        "rate_random_walk": 1e-6, "rate_ramp": 1e-9})
    ref = simulate(model, 100.0, 100.0, np.random.default_rng(9))
    for chunk in (1, 7, 1000, 1 << 20):
        # the same normals in the same order; carried filter states round differently
        got = simulate(model, 100.0, 100.0, np.random.default_rng(9), chunk=chunk)
        np.testing.assert_allclose(got, ref, rtol=1e-9, atol=1e-15)


ANNEX_C = NoiseModel({"angle_random_walk": 1e-4, "markov_1": 3e-4, "markov_2": 1e-4, "sinusoid": 2e-4},
                    parameters={"markov_1": 30.0, "markov_2": 0.5, "sinusoid": 0.05})


def test_markov_and_sinusoid_are_chunk_invariant_and_leave_the_five_terms_unchanged():
    ref = simulate(ANNEX_C, 100.0, 100.0, np.random.default_rng(9))
    for chunk in (1, 7, 1000):
        got = simulate(ANNEX_C, 100.0, 100.0, np.random.default_rng(9), chunk=chunk)
        np.testing.assert_allclose(got, ref, rtol=1e-9, atol=1e-15)
    # the annex-C terms draw from further children: the white part is the same samples
    only_n = NoiseModel({"angle_random_walk": 1e-4})
    a = simulate(only_n, 100.0, 100.0, np.random.default_rng(9))
    b = simulate(NoiseModel({"angle_random_walk": 1e-4, "sinusoid": 1e-12}, parameters={"sinusoid": 0.05}),
                 100.0, 100.0, np.random.default_rng(9))
    np.testing.assert_allclose(a, b, atol=1e-11)


def test_markov_and_sinusoid_average_to_their_annex_c_avar():
    # 40 draws of 2000 s: the mean AVAR over draws has sd ~ 1/sqrt(40 edf)
    taus = [0.1, 1.0, 5.0, 20.0, 60.0, 200.0]
    acc = 0.0
    for seed in range(40):
        y = simulate(ANNEX_C, 2000.0, 100.0, np.random.default_rng(seed))
        acc = acc + allan_deviation(y, 100.0, taus).avar
    ratio = acc / 40 / ANNEX_C.avar(np.array(taus))
    np.testing.assert_allclose(ratio, 1.0, atol=0.12)


def _second_order_exact(h: float) -> tuple[float, float]:
    """Var and lag-1 covariance of the interval average of x'' + 2 z w0 x' + w0^2 x = w,
    by quadrature of its autocovariance (time in units of 1/w0, Var(x) = 1)."""
    from scipy.integrate import quad
    z = RAMP_ZETA
    wd = math.sqrt(1.0 - z * z)

    def r(s: float) -> float:
        s = abs(s)
        return math.exp(-z * s) * (math.cos(wd * s) + z / wd * math.sin(wd * s))

    pts = [p for p in (1.0, 10.0, 50.0) if p < h]
    var = 2.0 / h**2 * quad(lambda s: (h - s) * r(s), 0.0, h, points=pts or None, limit=500,
                            epsabs=0, epsrel=1e-12)[0]
    lag1 = quad(lambda s: (h - abs(s)) * r(h + s), -h, h, limit=500, epsabs=0, epsrel=1e-12)[0] / h**2
    return var, lag1


@pytest.mark.parametrize("h", [1e-6, 1e-3, 0.3, 3.0, 1e3, 1e6])
def test_second_order_ramp_step_has_the_exact_law(h):
    # with w0 = 1 and dt = h: propagate the stationary law one step and compare the
    # interval average's variance and lag-1 covariance with direct quadrature
    q = math.sqrt(4.0 * RAMP_ZETA)                       # Var(x) = q^2 / (4 z w0^3) = 1
    step = SecondOrderStep.build(1.0, h, q)
    assert np.all(np.isfinite(step.phi)) and np.all(np.isfinite(step.chol))
    sd = step.stationary_state(1.0, q)
    p0 = np.diag([sd[0] ** 2, sd[1] ** 2, 0.0])
    cov_noise = step.chol @ step.chol.T
    p1 = step.phi @ p0 @ step.phi.T + cov_noise           # law of (x_k, v_k, y_k n_sub)
    np.testing.assert_allclose(p1[:2, :2], p0[:2, :2], rtol=1e-7, atol=1e-12 * sd[1] ** 2)
    n = step.n_sub
    var = p1[2, 2] / n**2
    # Cov(y_{k+1}, y_k) = phi[2, :2] Cov((x_k, v_k), y_k) / n^2
    lag1 = float(step.phi[2, :2] @ p1[:2, 2]) / n**2
    var_ref, lag1_ref = _second_order_exact(h)
    assert var == pytest.approx(var_ref, rel=1e-6, abs=1e-14)
    assert lag1 == pytest.approx(lag1_ref, rel=1e-5, abs=1e-11)  # ~1e-12 at h = 1e6


def test_second_order_ramp_averages_to_r2_tau2_over_2_below_the_corner():
    # one recording holds a single random slope, so average the AVAR over recordings
    model = NoiseModel({"rate_ramp": 1e-6})
    acc = 0.0
    for seed in range(200):
        y = simulate(model, 20.0, 100.0, np.random.default_rng(seed), rate_ramp="second-order",
                     ramp_omega0_rad_s=0.005)
        res = allan_deviation(y, 100.0, [0.1, 0.5, 2.0])
        acc = acc + res.avar
    ratio = acc / 200 / model.avar(res.tau_s)
    np.testing.assert_allclose(ratio, 1.0, atol=0.25)   # chi2_1 mean over 200 draws: sd 0.1


class TestClosedLoop:
    @pytest.mark.parametrize("seed", range(3))
    def test_crm100_like_simulation_lies_in_the_expected_band(self, seed):
        truth = crm100_truth()
        y = simulate(truth, 3600.0, 100.0, np.random.default_rng(seed))
        assert closed_loop_fraction(truth, allan_deviation(y, 100.0, "log:10")) >= 0.95

    def test_adis16405_fit_simulation_lies_in_the_expected_band(self, adis_path):
        data = np.load(adis_path)
        fs = float(data["fs_hz"])
        for axis in range(3):
            y = np.radians(data["gyro_dps"][:, axis])
            fit = fit_noise_model(allan_deviation(y, fs, "octave"))
            sim = simulate(fit.model, y.size / fs, fs, np.random.default_rng(axis))
            assert closed_loop_fraction(fit.model, allan_deviation(sim, fs, "log:10")) >= 0.95

    def test_a_wrong_model_is_caught(self):
        truth = crm100_truth()
        y = simulate(truth, 3600.0, 100.0, np.random.default_rng(0)) * 1.03   # 3 % too noisy
        # measured: 1 % too noisy leaves 88 % of taus inside, 3 % leaves 70 %
        assert closed_loop_fraction(truth, allan_deviation(y, 100.0, "log:10")) < 0.8


def test_ten_hours_at_1_khz_streams_in_constant_memory(tmp_path):
    # 3.6e7 samples in chunks, in a fresh process: the peak RSS must not grow with the
    # duration (a 36 M-sample float64 array alone would be 288 MB)
    import subprocess
    import sys
    code = """
import resource, sys, numpy as np
from gyro_allan.core.model import NoiseModel
from gyro_allan.core.simulate import Simulator
m = NoiseModel({"quantization": 1e-6, "angle_random_walk": 1e-4, "rate_random_walk": 1e-6,
                "rate_ramp": 1e-8})
sim = Simulator(m, 1000.0, np.random.default_rng(1), rate_ramp="second-order")
n_total = int(sys.argv[1]); chunk = 1 << 18; done = 0; s = 0.0
sim.generate(chunk); base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
while done < n_total:
    y = sim.generate(min(chunk, n_total - done)); s += float(y[-1]); done += y.size
print(done, (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - base) / 1024.0)
"""
    out = subprocess.run([sys.executable, "-c", code, str(36_000_000)], capture_output=True,
                         text=True, timeout=600, check=True).stdout.split()
    assert int(out[0]) == 36_000_000
    assert float(out[1]) < 50.0, f"peak RSS grew by {out[1]} MB"
