"""Simulator: exact Gauss-Markov steps on stiff ratios, flat flicker sum, chunk invariance."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gyro_allan.core.model import FLICKER_ADEV_FACTOR, NoiseModel
from gyro_allan.core.simulate import GaussMarkovStep, flicker_gm_sum, gm_avar, simulate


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
    # candidates span three decades beyond each side; NNLS keeps those it needs, which
    # reach at least one decade beyond
    assert tc.min() <= 0.01 / 10 and tc.max() >= 2e4 * 10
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
