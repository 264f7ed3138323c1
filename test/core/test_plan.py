"""The planner: its predictions against the fits of Monte Carlo recordings, and its inputs."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gyro_allan.core.allan import allan_deviation
from gyro_allan.core.fit import fit_noise_model
from gyro_allan.core.model import NoiseModel
from gyro_allan.core.simulate import simulate
from gyro_allan.core.plan import halfwidths, parse_target, parse_term, plan, required_duration
from gyro_allan.crm100 import crm100_truth
from gyro_allan.errors import InputError


def test_half_widths_fall_as_one_over_sqrt_length_for_white_noise():
    m = NoiseModel({"angle_random_walk": 1e-4})
    a, b = halfwidths(m, 3600, 100)["angle_random_walk"], halfwidths(m, 4 * 3600, 100)["angle_random_walk"]
    assert b == pytest.approx(a / 2, rel=0.03)


def test_the_prediction_is_the_half_width_the_fit_reports_on_average():
    """Seeds 500..529, the analysis' own path (bench/bench_plan.py reports on 10000 and up)."""
    truth = crm100_truth()
    t = required_duration(truth, 100.0, "bias_instability", 0.05)
    half, err = [], []
    for seed in range(500, 530):
        y = simulate(truth, t, 100.0, np.random.default_rng(seed))
        est = fit_noise_model(allan_deviation(y, 100.0, "log:10", with_octaves=True).octave()).estimates
        e = est["bias_instability"]
        half.append((e.ci68[1] - e.ci68[0]) / (2 * e.value))
        err.append(abs(e.value / truth.coefficients["bias_instability"] - 1))
    half, err = np.array(half), np.array(err)
    assert np.all(np.isfinite(half))
    assert np.median(half) == pytest.approx(0.05, rel=0.15)
    assert 0.45 <= np.mean(err <= 0.05) <= 0.9


def test_a_term_the_length_cannot_resolve_is_said_to_be_unreachable():
    p = plan(crm100_truth(), 100.0, {"bias_instability": 1e-4, "angle_random_walk": 0.01})
    assert p.per_term_s["bias_instability"] is None and p.duration_s is None
    assert p.per_term_s["angle_random_walk"] < 3600


def test_scale_does_not_change_the_plan():
    base = crm100_truth()
    for k in (2.0**-600, 1e-9, 1e9, 2.0**500):
        m = NoiseModel({n: v * k for n, v in base.coefficients.items()})
        a, b = halfwidths(m, 1800, 100), halfwidths(base, 1800, 100)
        assert a == pytest.approx(b, rel=1e-9)


def test_datasheet_terms_and_targets_parse_with_their_units():
    n, v = parse_term("angle_random_walk=0.2209deg/sqrt(h)")
    assert n == "angle_random_walk" and v == pytest.approx(crm100_truth().coefficients[n], rel=1e-12)
    assert parse_term("B=24.4691 deg/h")[1] == pytest.approx(crm100_truth().coefficients["bias_instability"])
    assert parse_term("K=1e-6 rad/s^2/sqrt(Hz)") == ("rate_random_walk", 1e-6)
    assert parse_target("bias_instability:3%") == ("bias_instability", 0.03)
    assert parse_target("N:0.5%") == ("angle_random_walk", 0.005)
    for bad in ("N=0.22", "N=0.22 furlongs", "X=1 deg/h", "N=-1 deg/sqrt(h)", "markov_1=1 deg/h"):
        with pytest.raises(InputError):
            parse_term(bad)
    for bad in ("B:3", "B:0%", "B:150%", "B", "Z:3%", "B:x%"):
        with pytest.raises(InputError):
            parse_target(bad)
    assert math.isfinite(required_duration(crm100_truth(), 100.0, "angle_random_walk", 0.01))
    with pytest.raises(InputError, match="not in the model"):
        required_duration(crm100_truth(), 100.0, "rate_random_walk", 0.1)
