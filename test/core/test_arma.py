"""ARMA baseline: recovery of known coefficients, decimation, simulation, comparison."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.signal import lfilter

from gyro_allan.compare import compare_models, comparison_dict, comparison_markdown
from gyro_allan.core.arma import block_average, fit_arma, simulate_arma
from gyro_allan.core.simulate import simulate
from gyro_allan.crm100 import crm100_truth
from gyro_allan.errors import FitError


def test_recovers_a_known_arma_1_1_and_picks_its_order_by_bic():
    rng = np.random.default_rng(3)
    e = rng.standard_normal(20_000) * 1e-4                  # rad/s, the scale a gyro has
    y = lfilter([1.0, -0.4], [1.0, -0.9], e) + 0.02
    fit = fit_arma(y, 100.0, orders=((1, 0), (1, 1), (2, 1)))
    assert fit.order == (1, 1)
    assert fit.ar[0] == pytest.approx(0.9, abs=0.02)
    assert fit.ma[0] == pytest.approx(-0.4, abs=0.03)
    assert fit.sigma2 == pytest.approx(1e-8, rel=0.03)
    assert fit.mean == pytest.approx(0.02, abs=1e-4)
    assert fit.decimation == 1 and set(fit.tried) == {"(1,0)", "(1,1)", "(2,1)"}


def test_long_records_are_block_averaged_and_say_so():
    y = np.random.default_rng(4).standard_normal(25_000)
    fit = fit_arma(y, 100.0, orders=((1, 0),), max_samples=10_000)
    assert fit.decimation == 3 and fit.sample_rate_hz == pytest.approx(100.0 / 3)
    np.testing.assert_allclose(block_average(np.arange(7.0), 3), [1.0, 4.0])


def test_simulation_reproduces_the_fitted_variance():
    rng = np.random.default_rng(5)
    y = lfilter([1.0], [1.0, -0.8], rng.standard_normal(20_000))
    fit = fit_arma(y, 10.0, orders=((1, 0),))
    sim = simulate_arma(fit, 5000.0, np.random.default_rng(6))
    assert sim.size == 50_000
    # AR(1) variance sigma2 / (1 - phi^2)
    assert np.var(sim) == pytest.approx(fit.sigma2 / (1 - fit.ar[0] ** 2), rel=0.05)


def test_constant_and_short_records_give_one_line_errors():
    with pytest.raises(FitError, match="constant"):
        fit_arma(np.full(1000, 0.1), 100.0)
    with pytest.raises(FitError, match="at least 100"):
        fit_arma(np.zeros(10), 100.0)


def test_allan_model_reproduces_the_raw_terms_better_than_arma():
    # the seed's Table 2 on a 1 h CRM100-like record; simulations 4x as long so their own
    # scatter (about 0.8 % in B for 1 h) does not decide the comparison
    truth = crm100_truth()
    y = simulate(truth, 3600.0, 100.0, np.random.default_rng(7))
    found, arma = compare_models(y, 100.0, np.random.default_rng(8), arma_max_samples=12_000,
                                 simulation_factor=4.0)
    doc = comparison_dict(found, arma, "crm100-like")
    for name in ("angle_random_walk", "bias_instability"):
        assert abs(doc["terms"][name]["allan-model"]["relative_error_to_raw"]) < 0.05
    # the flicker floor over four decades of tau an ARMA(2, 2) cannot follow (measured
    # here: +10.7 % against -0.1 %; on 20-minute records it often can)
    b = doc["terms"]["bias_instability"]
    arma_b = b["arma"]["relative_error_to_raw"] if b["arma"]["value"] is not None else math.inf
    assert abs(b["allan-model"]["relative_error_to_raw"]) < abs(arma_b)
    assert doc["arma"]["decimation"] == math.ceil(y.size / 12_000)
    md = comparison_markdown(doc)
    assert "| angle random walk | deg/sqrt(h) |" in md and "ARMA" in md
