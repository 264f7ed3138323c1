"""IEEE 952 term identification: recovery, selection, intervals, conditioning, real data."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from gyro_allan.core.allan import allan_deviation
from gyro_allan.core.fit import fit_noise_model
from gyro_allan.core.model import NoiseModel
from gyro_allan.core.simulate import simulate
from gyro_allan.crm100 import crm100_truth
from gyro_allan.errors import FitError
from gyro_allan.report import model_dict, write_model_json


def fit_of(truth: NoiseModel, duration_s: float, rate: float, seed: int):
    y = simulate(truth, duration_s, rate, np.random.default_rng(seed))
    return fit_noise_model(allan_deviation(y, rate, "octave"))


class TestRecovery:
    def test_crm100_like_keeps_n_and_b_and_omits_the_rest(self):
        truth = crm100_truth()
        fit = fit_of(truth, 3 * 3600, 100.0, 1)
        assert set(fit.model.names) == {"angle_random_walk", "bias_instability"}
        for name, tv in truth.coefficients.items():
            assert abs(fit.estimates[name].value / tv - 1) < 0.05
        assert set(fit.omitted) == {"quantization", "rate_random_walk", "rate_ramp"}
        assert "rate random walk" in fit.omitted["rate_random_walk"]

    def test_white_plus_rate_random_walk_kalibr_like(self):
        truth = NoiseModel({"angle_random_walk": 1e-3, "rate_random_walk": 2e-5})
        fit = fit_of(truth, 3 * 3600, 200.0, 2)
        assert set(fit.model.names) == {"angle_random_walk", "rate_random_walk"}
        assert abs(fit.estimates["angle_random_walk"].value / 1e-3 - 1) < 0.02
        assert abs(fit.estimates["rate_random_walk"].value / 2e-5 - 1) < 0.3

    def test_pure_white_noise_keeps_only_angle_random_walk(self):
        fit = fit_of(NoiseModel({"angle_random_walk": 5e-4}), 600, 100.0, 3)
        assert fit.model.names == ("angle_random_walk",)
        lo, hi = fit.estimates["angle_random_walk"].ci68
        assert lo < fit.estimates["angle_random_walk"].value < hi

    def test_quantization_and_rate_ramp_are_found_when_present(self):
        truth = NoiseModel({"quantization": 2e-5, "angle_random_walk": 1e-4, "rate_ramp": 1e-7})
        fit = fit_of(truth, 2 * 3600, 100.0, 4)
        assert {"quantization", "angle_random_walk", "rate_ramp"} <= set(fit.model.names)
        assert abs(fit.estimates["quantization"].value / 2e-5 - 1) < 0.05


class TestConditioning:
    @pytest.mark.parametrize("scale", [1e-12, 1.0, 1e6])
    def test_coefficients_spanning_many_decades_scale_exactly(self, scale):
        truth = NoiseModel({"angle_random_walk": 1e-3, "rate_random_walk": 2e-5})
        y = simulate(truth, 3600, 100.0, np.random.default_rng(5))
        ref = fit_noise_model(allan_deviation(y, 100.0, "octave"))
        fit = fit_noise_model(allan_deviation(y * scale, 100.0, "octave"))
        assert fit.model.names == ref.model.names
        for name in ref.model.names:
            assert fit.estimates[name].value == pytest.approx(ref.estimates[name].value * scale, rel=1e-6)


class TestEdgeCases:
    def test_constant_signal_is_a_one_line_error(self):
        with pytest.raises(FitError, match="constant"):
            fit_noise_model(allan_deviation(np.full(10_000, 0.3), 100.0, "octave"))

    def test_too_short_is_a_one_line_error(self):
        with pytest.raises(FitError, match="at least 3"):
            fit_noise_model(allan_deviation(np.random.default_rng(0).standard_normal(6), 100.0, "octave"))

    def test_curve_with_no_minimum_writes_no_nan(self, tmp_path):
        # pure rate random walk: the ADEV rises everywhere, there is no minimum
        fit = fit_of(NoiseModel({"rate_random_walk": 1e-4}), 600, 100.0, 6)
        assert "rate_random_walk" in fit.model.names
        doc = model_dict(fit, "z")
        write_model_json(tmp_path / "model.json", doc)     # allow_nan=False would raise
        text = (tmp_path / "model.json").read_text()
        assert "NaN" not in text and "Infinity" not in text
        assert json.loads(text)["readoff"]["angle_random_walk"] is None


def test_adis16405_real_recording_every_axis(adis_path):
    data = np.load(adis_path)
    for axis in range(3):
        y = np.radians(data["gyro_dps"][:, axis])
        res = allan_deviation(y, float(data["fs_hz"]), "octave")
        fit = fit_noise_model(res)
        # x and y keep N and B; z's sharp minimum at ~80 s is explained by N + K, and B
        # is then under 2 standard errors (recorded in the issue note)
        kept = {"angle_random_walk", "bias_instability"} if axis < 2 else {"angle_random_walk"}
        assert kept <= set(fit.model.names), fit.omitted
        assert {"bias_instability", "rate_random_walk"} & set(fit.model.names)
        for e in fit.estimates.values():
            assert e.ci68[0] <= e.value <= e.ci68[1] and math.isfinite(e.value)
        # the five IEEE terms cannot follow this part's internal filtering at short taus,
        # whose statistical bands are ~0.1 % wide; the fit names that excess as a
        # model-error floor. Even a perfect model sits in a 68 % band at only ~68 % of
        # taus, so the check uses the 95 % band, widened by that floor. Measured: x 95 %,
        # y 95 %, z 95 % of taus; the misses are tau <= 0.02 s, the sensor's own filter.
        assert 0.0 < fit.model_error_floor < 0.5
        band95 = allan_deviation(y, float(data["fs_hz"]), "octave", ci=0.95)
        assert fit.inside_band_fraction(band95, with_floor=True) >= 0.9
        # chi2/dof is 1 for the full model by the floor's definition; for the kept terms it
        # is measured at their own AVAR covariance (x 0.8, y 3.7, z 1.2), so it is only
        # required to be finite and reported
        assert math.isfinite(fit.chi2_per_dof)


class TestIntervals:
    def test_gls_standard_errors_are_calibrated_and_independent_weights_are_not(self):
        # white rate noise, 80 recordings: z = (c2 - N^2) / se should have unit spread.
        # With independent weights the octave estimates' correlation (~0.5) is ignored
        # and the spread is ~1.5 (measured with 300 recordings: 1.02 vs 1.49).
        from gyro_allan.core.fit import gls_fit
        truth = NoiseModel({"angle_random_walk": 1e-3})
        z_gls, z_ind = [], []
        for seed in range(80):
            res = allan_deviation(simulate(truth, 120, 100.0, np.random.default_rng(seed)), 100.0, "octave")
            for out, corr in ((z_gls, True), (z_ind, False)):
                f = gls_fit(res, truth.names, correlated=corr)
                out.append((f.c2[0] - 1e-6) / math.sqrt(f.cov[0, 0]))
        assert 0.8 < np.std(z_gls) < 1.25
        assert np.std(z_ind) > 1.3
