"""IEEE 952 term identification: recovery, selection, intervals, conditioning, real data."""

from __future__ import annotations

import json
import math
import re

import numpy as np
import pytest

from gyro_allan.core.allan import allan_deviation
from gyro_allan.core.fit import fit_noise_model
from gyro_allan import report
from gyro_allan.core.model import TERM_BY_NAME, NoiseModel, avar_basis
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
        assert set(fit.omitted) == {"quantization", "rate_random_walk", "rate_ramp", "markov_1", "markov_2",
                                    "sinusoid"}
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
        assert "angle_random_walk" in fit.model.names, fit.omitted
        assert {"bias_instability", "rate_random_walk"} & set(fit.model.names)
        for e in fit.estimates.values():
            assert e.ci68[0] <= e.value <= e.ci68[1] and math.isfinite(e.value)
        # the part's internal filter shapes tau <= 0.02 s, whose bands are ~0.1 % wide: no
        # subset of the five terms fits (chi2/dof ~ 1e3), and the output must say so
        # rather than hide it behind the model-error floor
        assert fit.chi2_per_dof > 3
        assert not fit.selection.fits and fit.selection.statement.startswith("no subset")
        assert 0.0 < fit.model_error_floor < 0.5
        # the annex-C terms were tried without the floor and fitted no better: said so, not "not needed"
        assert all("tried without the model-error floor" in fit.omitted[n] for n in ("markov_1", "sinusoid"))
        assert not fit.adequate and fit.inadequate_taus_s and fit.adequacy_statement
        doc = model_dict(fit, "xyz"[axis])
        assert doc["fit_adequate"] is False and doc["fit_statement"]
        # with the floor the model is inside the widened 95 % band at >= 90 % of the taus
        band95 = allan_deviation(y, float(data["fs_hz"]), "octave", ci=0.95)
        assert fit.inside_band_fraction(band95, with_floor=True) >= 0.9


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

    def test_a_term_interval_is_wald_in_log_c2(self):
        from gyro_allan.core.fit import term_interval
        lo, hi = term_interval(4.0, 0.64)              # K = 2, sd(K^2) = 0.8: ln K +- 0.8 / 8
        assert lo == pytest.approx(2.0 * math.exp(-0.1), rel=1e-15)
        assert hi == pytest.approx(2.0 * math.exp(0.1), rel=1e-15)
        assert lo * hi == pytest.approx(4.0, rel=1e-15)
        lo, hi = term_interval(1e-30, 1e40)            # any scale: finite, never below 0
        assert 0.0 < lo < 1e-15 < hi < math.inf
        assert term_interval(0.0, 4.0) == (0.0, 2.0)

    def test_rate_random_walk_interval_covers_68_percent(self):
        # N + K at 200 Hz, 1 h, 120 recordings (seeds 7000..): the shipped path's K interval.
        # The Wald interval in K^2 missed the truth above it twice as often as below and
        # covered 64.7 % of 187 kept K (tuning seeds 0..199, bench_fit_accuracy's seeding);
        # in ln K^2 69.0 %. sd of a coverage from 120 runs: 4.3 points.
        inside = []
        for seed in range(7000, 7120):
            y = simulate(KALIBR, 3600.0, 200.0, np.random.default_rng([seed, 3600, 41]))
            fit = fit_noise_model(allan_deviation(y, 200.0, "log:10", with_octaves=True).octave())
            e = fit.estimates.get("rate_random_walk")
            if e is not None:
                inside.append(e.ci68[0] <= 2e-5 <= e.ci68[1])
        assert len(inside) >= 100
        assert 0.60 <= np.mean(inside) <= 0.78


    @staticmethod
    def _spiky(seed: int, n: int, share: float, wider: float, sd: float) -> np.ndarray:
        """White noise of sd, a share of its samples `wider` times wider (a contaminated normal)."""
        rng = np.random.default_rng([seed, 77])
        w = rng.standard_normal(n) * (sd / math.sqrt(share * wider**2 + 1.0 - share))
        w[rng.random(n) < share] *= wider
        return w

    def test_heavy_tailed_white_noise_widens_the_angle_random_walk_interval_until_it_covers(self):
        """The Xsens record's white noise has excess kurtosis 116; its N claimed +-0.1 % while
        ten stretches of it scatter by 3 %. Here 1 % of the samples are 10x wider (kurtosis 73),
        20 min at 100 Hz, 40 recordings (seeds 500..; the formula has no tuned constant, the
        bench reports seeds 1000..): the Gaussian interval covers N in about 10 %, the reported
        one near 68 % (sd of a coverage from 40 runs: 7 points). The AVAR point at tau0 widens
        alike. Gaussian noise of the same seeds is left as it was, and says nothing."""
        from gyro_allan.core.fit import term_interval
        n_true, fs, n = 1e-3, 100.0, 120_000
        sd = n_true * math.sqrt(fs)
        cover, cover_gauss, cover_tau0 = [], [], []
        for seed in range(500, 540):
            res = allan_deviation(self._spiky(seed, n, 0.01, 10.0, sd), fs, "octave")
            fit = fit_noise_model(res)
            e = fit.estimates["angle_random_walk"]
            cover.append(e.ci68[0] <= n_true <= e.ci68[1])
            sel = fit.selection.chosen
            i = sel.names.index("angle_random_walk")
            lo, hi = (fit.internal_scale * v for v in term_interval(float(sel.gls.c2[i]), float(sel.gls.cov[i, i])))
            cover_gauss.append(lo <= n_true <= hi)
            cover_tau0.append(res.adev_lo[0] <= sd <= res.adev_hi[0])      # AVAR(tau0) of white = sd^2
            assert res.white_excess_kurtosis > 40 and fit.heavy_tail_widening > 3
            assert "heavy-tailed" in fit.heavy_tail_statement
            assert "heavy-tailed" in model_dict(fit, "z")["heavy_tail_statement"]
            g = fit_noise_model(allan_deviation(self._spiky(seed, n, 0.0, 1.0, sd), fs, "octave"))
            assert g.heavy_tail_widening < 1.02 and g.heavy_tail_statement is None
        assert 0.5 <= np.mean(cover) <= 0.85, np.mean(cover)
        assert 0.5 <= np.mean(cover_tau0) <= 0.85, np.mean(cover_tau0)
        assert np.mean(cover_gauss) <= 0.3, np.mean(cover_gauss)

    def test_the_real_xsens_record_is_heavy_tailed_and_its_stretches_agree_with_their_intervals(self, adis_path):
        """Ten stretches of the Xsens MTi-G record: their N scatter by ~3 %, and each claimed a
        68 % half-width of 0.32 % before the kurtosis term; now about 2.2 %."""
        g = np.asarray(np.load(adis_path.parent / "xsens_mtig_gyro_x.npz")["gyro"], float)
        n = g.size // 10
        vals, half = [], []
        for j in range(10):
            fit = fit_noise_model(allan_deviation(g[j * n:(j + 1) * n], 100.0, "octave"))
            e = fit.estimates["angle_random_walk"]
            vals.append(e.value)
            half.append((e.ci68[1] - e.ci68[0]) / 2 / e.value)
            assert fit.heavy_tail_statement is not None
        scatter = np.std(vals, ddof=1) / np.mean(vals)
        assert 0.5 * scatter <= np.median(half) <= 2.0 * scatter, (scatter, np.median(half))


    def test_an_output_step_larger_than_its_noise_is_said_where_n_spreads_beyond_its_interval(self):
        """A CRM100 at its 900 deg/s range steps 3.2x its white noise's sd: N then spreads 6.6 %
        between recordings while each claimed +-0.3 %, and read 20-60 % high, without a word.
        CRM100 model, 30 min at 100 Hz, 20 recordings per step (seeds 300..; STEP_STATED was
        set on seeds 200..229): a step of 3 sd is said in every recording and N's spread is many
        times the interval; at 1 sd N's spread is its interval's and nothing is said, and
        continuous samples have a step ratio of ~0."""
        truth = crm100_truth()
        sd = truth.coefficients["angle_random_walk"] * 10.0
        for ratio, said in ((3.0, True), (1.0, False), (0.0, False)):
            vals, half = [], []
            for seed in range(300, 320):
                y = simulate(truth, 1800.0, 100.0, np.random.default_rng(seed)) + 0.006
                if ratio:
                    y = np.round(y / (ratio * sd)) * (ratio * sd)
                fit = fit_noise_model(allan_deviation(y, 100.0, "octave"))
                e = fit.estimates["angle_random_walk"]
                vals.append(e.value)
                half.append((e.ci68[1] - e.ci68[0]) / 2 / e.value)
                assert (fit.quantiser_statement is not None) == said, (ratio, seed, fit.allan.step_to_noise)
                if said:
                    assert "x the sd of its white noise" in model_dict(fit, "z")["quantiser_statement"]
                if not ratio:
                    assert fit.allan.step_to_noise < 1e-3
            spread = np.std(vals, ddof=1) / np.mean(vals)
            assert (spread > 5 * np.median(half)) if said else (spread < 2 * np.median(half)), (ratio, spread)


KALIBR = NoiseModel({"angle_random_walk": 1e-3, "rate_random_walk": 2e-5})


class TestSelection:
    def test_every_subset_is_tried_scored_and_written(self, tmp_path):
        fit = fit_of(KALIBR, 2400, 200.0, 11)
        sel = fit.selection
        ieee = {s.names for s in sel.subsets if not s.params}
        assert len(ieee) == 31     # every subset of the five IEEE terms
        # a subset of them fits, so the annex-C terms are not needed and not tried
        assert len(sel.subsets) == 31 and all(not s.params for s in sel.subsets)
        assert sel.chosen.identifiable and sel.chosen.fits and sel.statement is None
        assert fit.model_error_floor == 0.0
        # the winner has the lowest score among the eligible subsets
        eligible = [s for s in sel.subsets if s.identifiable and s.fits]
        assert sel.chosen.score == min(s.score for s in eligible)
        doc = model_dict(fit, "z")
        write_model_json(tmp_path / "model.json", doc)
        rows = json.loads((tmp_path / "model.json").read_text())["selection"]["subsets"]
        assert len(rows) == len(sel.subsets) and sum(r["chosen"] for r in rows) == 1
        assert {"chi2", "dof", "p_value", "score", "identifiable"} <= set(rows[0])
        text = report.fit_table(fit)
        assert f"model      {sel.chosen.label}:" in text and "runner-up" in text

    def test_rate_random_walk_is_kept_at_40_min(self):
        # the new user's case (200 Hz, 40 min): backward elimination omitted K in 8 of 16
        # recordings with reasons that were false. Seeds 300..315 are not the tuning seeds.
        kept = sum("rate_random_walk" in fit_of(KALIBR, 2400, 200.0, 300 + s).model.names
                   for s in range(16))
        # tuning seeds: K omitted in 1-4 of 30 (it loses to N+R or N+B by < 2 in BIC, the
        # data barely tell them apart); 8 of 16 with backward elimination
        assert kept >= 12

    def test_omission_reasons_are_true_by_construction(self):
        for seed in (11, 12, 13):
            fit = fit_of(KALIBR, 2400, 200.0, seed)
            sel = fit.selection
            for name, why in fit.omitted.items():
                plus = sel.by_names(sel.chosen.names + (name,))
                if "not tried beside" in why or "not needed" in why:
                    assert plus is None
                    continue
                i = plus.names.index(name)
                if "does not lower chi2" in why:
                    assert plus.gls.c2[i] == 0.0
                elif "would carry at most" in why:
                    pct = float(re.search(r"at most ([0-9.]+)%", why).group(1))
                    model = avar_basis(fit.allan.tau_s, plus.names, plus.params) @ plus.gls.c2
                    own = plus.gls.c2[i] * avar_basis(fit.allan.tau_s, (name,), plus.params)[:, 0]
                    assert np.max(own / model) * 100 == pytest.approx(pct, abs=0.05)
                    assert pct < 30.0
                elif "lowers chi2 by" in why:
                    bic = [float(v) for v in re.search(r"BIC (\S+) against (\S+)$", why).groups()]
                    assert bic == pytest.approx([plus.score, sel.chosen.score], abs=0.05)
                    assert bic[0] > bic[1]      # adding it does not pay for its parameter
                else:
                    assert "would no longer be identifiable" in why and not plus.identifiable

    def test_an_annex_c_term_left_out_under_the_floor_says_it_was_tried_without_it(self):
        # white noise plus two sinusoids (0.02 and 0.7 Hz): one sinusoid term cannot follow both
        # bumps, so no subset fits even with the annex-C terms, and the floor's selection tries
        # only the IEEE terms. Their reason read "not needed, a subset of the five IEEE terms
        # fits", beside the statement that none does (so did every axis of the real ADIS16405)
        from gyro_allan.core.fit import TERM_NAMES, _select

        rng = np.random.default_rng(21)
        t = np.arange(360_000) / 100.0
        y = (5e-3 * rng.standard_normal(t.size) + 2e-3 * np.sin(2 * np.pi * 0.02 * t)
             + 3e-3 * np.sin(2 * np.pi * 0.7 * t + 1))
        res = allan_deviation(y, 100.0, "octave")
        fit = fit_noise_model(res)
        assert not fit.selection.fits and fit.model_error_floor > 0
        unfloored = _select(res, TERM_NAMES, 0.0, True)[0]
        for name in ("markov_1", "markov_2", "sinusoid"):
            why = fit.omitted[name]
            assert "not needed" not in why and "tried without the model-error floor" in why, why
            label, ratio = re.search(r"the best, (\S+), has chi2/dof = (\S+),", why).groups()
            best = min((s for s in unfloored if name in s.names), key=lambda s: s.score)
            assert label == best.label and float(ratio) == pytest.approx(best.chi2 / best.dof, rel=5e-3)
            assert not any(s.fits for s in unfloored if name in s.names)
        # a curve an IEEE subset fits keeps the old reason, which is then true
        quiet = fit_noise_model(allan_deviation(5e-3 * rng.standard_normal(t.size), 100.0, "octave"))
        assert quiet.selection.fits and quiet.omitted["sinusoid"].startswith("sinusoid: not needed")

    def test_a_curve_no_subset_describes_is_said_and_only_then_floored(self):
        # white noise plus a 0.02 Hz sinusoid: no subset of the five IEEE terms follows its
        # bumps; with the parametric terms, the sinusoid does
        rng = np.random.default_rng(21)
        t = np.arange(360_000) / 100.0
        y = 5e-3 * rng.standard_normal(t.size) + 2e-3 * np.sin(2 * np.pi * 0.02 * t)
        res = allan_deviation(y, 100.0, "octave")
        fit = fit_noise_model(res, parametric=False)
        sel = fit.selection
        assert not sel.fits and sel.statement.startswith("no subset of the terms fits")
        assert fit.model_error_floor > 0 and fit.chi2_per_dof > 3 and not fit.adequate
        assert "WARNING" in report.fit_table(fit)
        full = fit_noise_model(res)
        assert full.selection.fits and full.model_error_floor == 0.0 and full.selection.statement is None
        assert "sinusoid" in full.model.names
        lo, hi = full.estimates["sinusoid"].param_ci68
        assert abs(full.estimates["sinusoid"].param / 0.02 - 1) < 0.02 and lo < hi

    def test_accelerometer_velocity_random_walk_unit(self):
        fit = fit_of(NoiseModel({"angle_random_walk": 1e-3}), 600, 100.0, 3)
        doc = model_dict(fit, "z", quantity="accel")
        assert doc["terms"]["velocity_random_walk"]["unit"] == "m/s^2/sqrt(Hz)"


class TestAnnexCTerms:
    TRUTH = NoiseModel({"angle_random_walk": 1e-4, "markov_1": 3e-4}, parameters={"markov_1": 30.0})

    def test_a_markov_term_is_found_with_its_correlation_time(self):
        # tuning seeds: N+M1 chosen in 23 of 24, T_c median |error| 11 %
        found, errs = 0, []
        for seed in range(6):
            fit = fit_of(self.TRUTH, 3600, 100.0, 40 + seed)
            if "markov_1" in fit.model.names:
                found += 1
                errs.append(abs(fit.estimates["markov_1"].param / 30.0 - 1))
        assert found >= 5 and np.median(errs) < 0.3

    def test_the_markov_profile_reaches_the_grids_best_correlation_time(self):
        # N + M1 is profiled from the covariance of an N-only fit, which ranks the longest
        # T_c first: in 4 of these 12 recordings (seeds 40..51) the profile stopped at
        # T_c = 33-67 s with -2 ln L 0.6-11 above the best grid point (31-43 s), and in 3 of
        # them N + K + M1 won with an absent K (by hand, before the profile screened again).
        # The profile must end no worse than any grid point.
        from gyro_allan.core.fit import _param_grid, _subset_fit, select_model
        names = ("angle_random_walk", "markov_1")
        for seed in range(40, 52):
            y = simulate(self.TRUTH, 3600, 100.0, np.random.default_rng(seed))
            res = allan_deviation(y, 100.0, "log:10", with_octaves=True).octave()
            sel = select_model(res)
            profiled = sel.by_names(names)
            grid = min(_subset_fit(res, names, 0.0, {"markov_1": float(t)}).neg2_log_l
                       for t in _param_grid("markov_1", res))
            assert profiled.neg2_log_l <= grid + 1e-6, (seed, profiled.params, profiled.neg2_log_l, grid)

    def test_model_json_carries_the_parameter_and_the_ekf_summary(self, tmp_path):
        from gyro_allan.report import load_model_json
        fit = fit_of(self.TRUTH, 3600, 100.0, 41)
        assert "markov_1" in fit.model.names
        doc = model_dict(fit, "z")
        write_model_json(tmp_path / "model.json", doc)
        m = json.loads((tmp_path / "model.json").read_text())["terms"]["markov_1"]
        assert m["unit"] == "rad/s" and m["correlation_time_s"] > 0 and len(m["correlation_time_s_ci68"]) == 2
        ekf = doc["ekf"]
        assert ekf["bias_gm_source"] == "markov_1 fit"
        assert ekf["bias_gm_correlation_time_s"] == pytest.approx(fit.estimates["markov_1"].param)
        model = load_model_json(tmp_path / "model.json")
        assert model.parameters["markov_1"] == pytest.approx(fit.estimates["markov_1"].param)
        np.testing.assert_allclose(model.avar(fit.allan.tau_s), fit.model.avar(fit.allan.tau_s), rtol=1e-12)

    def test_the_markov_profile_is_smooth_so_its_interval_is_honest(self):
        # -2 ln L against T_c on a fine grid: the EDF and the correlations follow T_c smoothly.
        # With alpha stepped at tau/T_c = 1.2 and 4.6 this profile jumped by 4 and by 2.6e5
        # between neighbouring points, and the interval collapsed to a grid point (+-0.01 %;
        # 68 % intervals covered T_c in 43 % of 100 recordings)
        from gyro_allan.core.fit import _scaled_allan, _subset_fit, power_of_two_scale
        res = allan_deviation(simulate(self.TRUTH, 3600, 100.0, np.random.default_rng(41)), 100.0, "octave")
        fit = fit_noise_model(res)
        names = fit.selection.chosen.names
        assert "markov_1" in names
        scaled = _scaled_allan(res, 1.0 / power_of_two_scale(res.adev))
        grid = np.geomspace(12.0, 60.0, 71)
        nll = np.array([_subset_fit(scaled, names, 0.0, {"markov_1": t}).neg2_log_l for t in grid])
        assert np.max(np.abs(np.diff(nll, 2))) < 1.5   # 0.62 here: a kink where K meets zero
        # the fit's interval (from the curvature at its best) is the profile's own: where
        # -2 ln L has risen by 1 on the grid
        lo, hi = fit.estimates["markov_1"].param_ci68
        inside = grid[nll <= nll.min() + 1.0]
        assert inside.min() > grid[0] and inside.max() < grid[-1]
        assert lo == pytest.approx(inside.min(), rel=0.06) and hi == pytest.approx(inside.max(), rel=0.06)

    def test_two_markov_terms_keep_both_intervals(self):
        # the second term's interval (profiled first, with the first held) survives the
        # first term's re-profile, and so does its share of the coefficient covariance
        from gyro_allan.core.fit import _param_grid, _parametric_fits, select_model
        truth = NoiseModel({"angle_random_walk": 1e-4, "markov_1": 1e-3, "markov_2": 5e-4},
                           parameters={"markov_1": 2.0, "markov_2": 100.0})
        res = allan_deviation(simulate(truth, 3600, 100.0, np.random.default_rng(3)), 100.0, "octave")
        sel = select_model(res, parametric=False)
        assert _param_grid("markov_1", res).size > 4
        two = [s for s in _parametric_fits(res, [sel.chosen], 0.0, []) if len(s.params) == 2]
        assert two, "no two-Markov fit tried"
        s = two[0]
        assert set(s.param_ci68) == {"markov_1", "markov_2"}
        for name, (lo, hi) in s.param_ci68.items():
            assert lo <= s.params[name] <= hi and hi > lo
        assert s.param_spread is not None and np.all(np.diag(s.param_spread) >= 0)
        assert np.all(np.diag(s.gls.cov) >= np.diag(s.param_spread))

    def test_ekf_summary_of_a_flicker_floor_is_an_equivalent_gm(self):
        fit = fit_of(crm100_truth(), 1800, 100.0, 7)
        ekf = model_dict(fit, "z")["ekf"]
        assert ekf["bias_gm_source"].startswith("equivalent")
        # its AVAR peak equals the flicker floor 0.4413 B^2
        from gyro_allan.core.model import markov_basis
        b = fit.estimates["bias_instability"].value
        tc = ekf["bias_gm_correlation_time_s"]
        peak = ekf["bias_gm_sd"] ** 2 * float(np.max(markov_basis(np.geomspace(tc / 10, tc * 10, 2001), tc)))
        assert peak == pytest.approx(2 * math.log(2) / math.pi * b * b, rel=1e-3)


def test_every_real_axis_is_described_or_says_where_not(adis_path):
    """Each axis in ../shared/data: the model lies inside the data's simultaneous 95 % band at
    >= 90 % of the taus of its fit range, or fit_adequate is false with the reason in words."""
    xsens = np.load(adis_path.parent / "xsens_mtig_gyro_x.npz")
    adis = np.load(adis_path)
    channels = [("xsens x", np.asarray(xsens["gyro"], float), float(xsens["fs_hz"]))]
    channels += [(f"adis {a}", np.radians(adis["gyro_dps"][:, i]), float(adis["fs_hz"])) for i, a in enumerate("xyz")]
    for label, y, fs in channels:
        fit = fit_noise_model(allan_deviation(y, fs, "octave"))
        inside = 1.0 - len(fit.inadequate_taus_s) / fit.allan.tau_s.size
        if fit.adequate:
            assert inside >= 0.9, label
        else:
            assert fit.adequacy_statement and model_dict(fit, "x")["fit_adequate"] is False, label
    # the Xsens hump (5-200 s) is a Markov term, and with it N matches the read-off (1.94
    # deg/sqrt(h)); the five-term fit had N alone at 2.36 behind a 40 % floor
    fit = fit_noise_model(allan_deviation(channels[0][1], channels[0][2], "octave"))
    assert fit.adequate and "markov_1" in fit.model.names and fit.model_error_floor == 0.0
    n = TERM_BY_NAME["angle_random_walk"].to_display(fit.estimates["angle_random_walk"].value)
    assert abs(n / 1.94 - 1) < 0.02


def test_an_omitted_term_beside_a_parametric_one_at_its_edge_gets_a_true_reason():
    """bench_end_to_end's fleet bag 3, accel y (1 h at 200 Hz, white + rate random walk):
    N + Markov won there, and adding rate ramp put the Markov T_c at its grid's edge. The
    reason for leaving out rate ramp named rate ramp's own parameter, which it has none of
    (a KeyError that stopped the whole fleet). Since the mixture EDF and the finite-record
    correlations, N + K fits that recording and wins, so the same two subsets are built
    here from it: N + Markov chosen, N + R + Markov with its T_c at the edge."""
    from dataclasses import replace

    from gyro_allan.core.fit import _omit_reason, _subset_fit

    n, dt = 3600 * 200, 1.0 / 200
    rng = np.random.default_rng(103)
    for _ in range(2):                     # the gyro's three axes are drawn first
        white = rng.standard_normal((n, 3)) * (1e-3 / np.sqrt(dt))
        walk = np.cumsum(rng.standard_normal((n, 3)) * (2e-5 * np.sqrt(dt)), axis=0)
    y = (white + walk)[:, 1] * 10.0
    res = allan_deviation(y, 200.0, "log:10", with_octaves=True).octave()
    assert fit_noise_model(res).model.names == ("angle_random_walk", "rate_random_walk")
    t_c = 2000.0
    chosen = _subset_fit(res, ("angle_random_walk", "markov_1"), 0.0, {"markov_1": t_c})
    with_it = replace(_subset_fit(res, ("angle_random_walk", "rate_ramp", "markov_1"), 0.0, {"markov_1": t_c}),
                      param_at_edge=True)
    i = with_it.names.index("rate_ramp")
    assert with_it.gls.c2[i] > 0 and with_it.max_share[i] >= 0.3   # the reason gets as far as the edge
    reason = _omit_reason("rate_ramp", chosen, [chosen, with_it])
    assert "edge" in reason and "markov 1 correlation_time_s 2000" in reason


class TestFastPaths:
    """The selection's shortcuts compute the same numbers as the general definitions."""

    def test_markov_g_series_matches_exact_rational_arithmetic(self):
        from fractions import Fraction

        from gyro_allan.core.model import markov_g
        u = np.geomspace(1e-9, 0.49, 40)

        def exact(x: float) -> float:
            # g(u) = sum_{n>=3} (-u)^n (2 - 2^(n-1)) / n!, summed far past double precision
            q, total, term = Fraction(x), Fraction(0), Fraction(1)
            for n in range(1, 60):
                term = term * -q / n
                if n >= 3:
                    total += term * (2 - 2 ** (n - 1))
            return float(total)

        ref = np.array([exact(float(x)) for x in u])
        assert np.max(np.abs(markov_g(u) / ref - 1.0)) < 4e-16
        # and it joins the direct form at the switch without a step
        assert markov_g(np.array([0.5 - 1e-12]))[0] == pytest.approx(markov_g(np.array([0.5]))[0], rel=1e-11)

    def test_cached_parametric_basis_is_read_only_and_equal_to_the_formula(self):
        from gyro_allan.core.model import markov_basis, sinusoid_basis, term_basis
        tau = 0.01 * 2.0 ** np.arange(18)
        got = term_basis("markov_1", tau, {"markov_1": 7.5})
        assert not got.flags.writeable
        np.testing.assert_array_equal(got, markov_basis(tau, 7.5))
        np.testing.assert_array_equal(term_basis("sinusoid", tau, {"sinusoid": 0.3}), sinusoid_basis(tau, 0.3))

    def test_independent_weights_are_the_covariance_diagonal(self):
        from gyro_allan.core.fit import _model_stats, avar_covariance, avar_sd
        truth = NoiseModel({"angle_random_walk": 1e-3, "bias_instability": 2e-4, "markov_1": 3e-4},
                           parameters={"markov_1": 12.0})
        res = allan_deviation(simulate(truth, 1800.0, 100.0, np.random.default_rng(3)), 100.0, "octave")
        names = truth.names
        c2 = np.array([truth.coefficients[n] ** 2 for n in names])
        edf, shares = _model_stats(c2, names, res, truth.parameters)
        model = truth.avar(res.tau_s)
        for floor in (0.0, 0.07):
            cov = avar_covariance(model, edf, shares, names, res, floor, truth.parameters)
            np.testing.assert_allclose(avar_sd(model, edf, floor), np.sqrt(np.diag(cov)), rtol=1e-14)


def _truth_avar_covariance(truth: NoiseModel, res, ramp_cross: bool = False):
    """(names, model AVAR, shares, AVAR covariance) of the true model on res's taus."""
    from gyro_allan.core.fit import _model_stats, avar_covariance
    names, model = truth.names, truth.avar(res.tau_s)
    c2 = np.array([truth.coefficients[n] ** 2 for n in names])
    edf, shares = _model_stats(c2, names, res, truth.parameters, ramp_cross=ramp_cross)
    return names, model, shares, avar_covariance(model, edf, shares, names, res, 0.0, truth.parameters, c2,
                                                 ramp_cross=ramp_cross)


def _assert_dominated_scatter(avar: np.ndarray, res, truth: NoiseModel, term: str, share: float, rtol: float,
                              naive_term: str, ramp_cross: bool = False):
    """Where term carries > share of the true model's AVAR (at least two taus): the
    predicted sd matches the recordings' within rtol, and naive_term's chi-square sd alone
    is > 1.5x theirs. Returns (names, dominated taus, the predicted covariance)."""
    names, model, shares, cov = _truth_avar_covariance(truth, res, ramp_cross=ramp_cross)
    dominated = np.flatnonzero(shares[:, names.index(term)] > share)
    assert dominated.size >= 2
    emp_sd = avar[:, dominated].std(axis=0, ddof=1)
    np.testing.assert_allclose(np.sqrt(np.diag(cov))[dominated], emp_sd, rtol=rtol)
    from gyro_allan.core.fit import _model_stats
    edf_naive = _model_stats(np.ones(1), (naive_term,), res)[0]
    assert np.all((model * np.sqrt(2.0 / edf_naive))[dominated] > 1.5 * emp_sd)
    return names, dominated, cov


def test_sinusoid_avar_scatter_is_its_cross_term_with_the_noise():
    """Monte Carlo (seeds [r, 4243], r < 120): an AVAR estimate of a sinusoid in white noise
    scatters as the noise's chi-square part plus one cross-term factor common to every tau
    (fit._sinusoid_cross), not as white noise of the sinusoid's share. Where the sinusoid
    carries > 80 % of the AVAR, the predicted sd is within 20 % of the Monte Carlo's
    (counted as white noise it was 2-3x too large) and neighbouring taus correlate > 0.85."""
    truth = NoiseModel({"angle_random_walk": 1e-4, "sinusoid": 4e-4}, parameters={"sinusoid": 0.1})
    rate, reps = 100.0, 120
    avar = np.array([allan_deviation(simulate(truth, 1200.0, rate, np.random.default_rng([r, 4243])), rate,
                                     "octave").avar for r in range(reps)])
    res = allan_deviation(simulate(truth, 1200.0, rate, np.random.default_rng(0)), rate, "octave")
    # the sinusoid counted as white noise: the EDF of white noise alone at every tau
    _, dominated, cov = _assert_dominated_scatter(avar, res, truth, "sinusoid", 0.8, 0.2, "angle_random_walk")
    i, j = dominated[0], dominated[1]
    assert np.corrcoef(avar[:, i], avar[:, j])[0, 1] > 0.85
    assert cov[i, j] / math.sqrt(cov[i, i] * cov[j, j]) > 0.85


@pytest.mark.parametrize("truth, duration_s", [
    (NoiseModel({"angle_random_walk": 1e-3, "rate_random_walk": 4e-5, "rate_ramp": 3e-6}), 7200.0),
    (NoiseModel({"angle_random_walk": 6.4e-5, "bias_instability": 1.19e-4, "rate_ramp": 2e-6}), 3600.0),
], ids=["N+K+R", "N+B+R"])
def test_a_rate_ramps_avar_scatters_as_its_cross_term_with_the_noise(truth, duration_s):
    """Monte Carlo (seeds [r, 4244], r < 120, 20 Hz): the AVAR of a deterministic ramp R t in
    noise scatters only through its cross term with the noise (fit._ramp_cross: K's walk,
    B's flicker and N over the record), one factor nearly common to the last taus. Where R
    carries > 85 % of the AVAR the predicted sd is within 25 % of the Monte Carlo's (within
    6 % by hand; 19 % at every tau), the first two such taus' correlation within 0.15 (0.94 against 0.95 for
    N+K+R, 0.81 against 0.70 for N+B+R: 2 standard errors); a random walk's chi-square
    share, as the fit's weights count it, is 1.8-3.9x (N+K+R) and 6-22x (N+B+R) too large
    there. The R^2 a fit reports scatters as its sandwich covariance says."""
    from gyro_allan.core.fit import gls_fit
    rate, reps = 20.0, 120
    curves = [allan_deviation(simulate(truth, duration_s, rate, np.random.default_rng([r, 4244])), rate, "octave")
              for r in range(reps)]
    avar = np.array([c.avar for c in curves])
    res = allan_deviation(simulate(truth, duration_s, rate, np.random.default_rng(0)), rate, "octave")
    names, dominated, cov = _assert_dominated_scatter(avar, res, truth, "rate_ramp", 0.85, 0.25, "rate_random_walk",
                                                      ramp_cross=True)
    i, j = dominated[0], dominated[1]
    assert cov[i, j] / math.sqrt(cov[i, i] * cov[j, j]) == pytest.approx(np.corrcoef(avar[:, i], avar[:, j])[0, 1],
                                                                         abs=0.15)
    # the fit's weights keep R as a random walk's share (coefficient_covariance says why);
    # the R^2 it reports scatters as its sandwich says (median sd 1.03x and 0.93x the
    # scatter, by hand), where the weights' own (G^T C^-1 G)^-1 was 1.19x and 2.59x
    r = names.index("rate_ramp")
    fits = [gls_fit(c, names) for c in curves]
    emp = np.std([f.c2[r] for f in fits], ddof=1)
    reported = np.median([math.sqrt(f.cov[r, r]) for f in fits])
    assert reported == pytest.approx(emp, rel=0.25)


def test_the_read_off_reads_n_on_the_first_descent_and_k_where_the_curve_rises_from_its_minimum():
    """The slope read-off took each term where the slope was nearest its own anywhere: the
    sparse longest taus of a half-hour N+B record fell again at -1/2 and gave N 14x the truth
    (bench_readoff.py; on the real ADIS16405's z accelerometer 37x the fit's). N is read on
    the curve's first descent now, K and R where it rises from its minimum."""
    import dataclasses

    from gyro_allan.core.fit import _local_slopes, readoff

    n, b, k = 6.4e-5, 1.2e-4, 1e-5
    res = allan_deviation(np.random.default_rng(3).standard_normal(180_000), 100.0, "log:10")
    tau = res.tau_s
    curve = NoiseModel({"angle_random_walk": n, "bias_instability": b, "rate_random_walk": k}).avar(tau) ** 0.5
    tail = tau > tau[-1] / 2                         # the last octave falls at -1/2 from a bump
    curve[tail] = curve[tail][0] * 1.3 * (tau[tail] / tau[tail][0]) ** -0.5
    res = dataclasses.replace(res, adev=curve)
    slopes = _local_slopes(res)
    # the tail's slopes are nearer -1/2 than any of the first descent's: read anywhere, N came from there
    assert np.min(np.abs(slopes[tail] + 0.5)) < np.min(np.abs(slopes[tau < 1.0] + 0.5))
    got, points = readoff(res)
    assert got["angle_random_walk"] == pytest.approx(n, rel=0.02)
    assert points["angle_random_walk"][0] == 1.0
    # K rises after the minimum, before the bump: read there, within the slope's tolerance
    assert got["rate_random_walk"] is not None and got["rate_random_walk"] == pytest.approx(k, rel=0.6)
    # a plateau that never rises and whose last octave falls at -1/2 again (a half-hour N+B
    # record's sparse longest taus): the whole curve is one descent; N comes from its first
    # stretch at -1/2, not from the last
    flat = NoiseModel({"angle_random_walk": n, "bias_instability": b}).avar(tau) ** 0.5
    flat[tail] = flat[tail][0] * (tau[tail] / tau[tail][0]) ** -0.5
    flat_res = dataclasses.replace(res, adev=flat)
    assert np.all(_local_slopes(flat_res) < 0)
    assert readoff(flat_res)[0]["angle_random_walk"] == pytest.approx(n, rel=0.02)
    # a curve that rises from its first tau has no descent to read N on
    rising = dataclasses.replace(res, adev=NoiseModel({"rate_random_walk": k}).avar(tau) ** 0.5)
    assert readoff(rising)[0]["angle_random_walk"] is None


def test_kalibr_yaml_says_which_axis_model_does_not_describe_its_curve(tmp_path):
    """imu.yaml carried the fields of a floored model as plain "(fit)": a Kalibr user never
    saw the statement that no subset of the terms fits that axis' curve."""
    import yaml

    rng = np.random.default_rng(21)
    t = np.arange(360_000) / 100.0
    bumpy = (5e-3 * rng.standard_normal(t.size) + 2e-3 * np.sin(2 * np.pi * 0.02 * t)
             + 3e-3 * np.sin(2 * np.pi * 0.7 * t + 1))
    fits = {("gyro", "x"): fit_noise_model(allan_deviation(5e-3 * rng.standard_normal(t.size), 100.0, "octave")),
            ("gyro", "y"): fit_noise_model(allan_deviation(bumpy, 100.0, "octave"))}
    assert fits[("gyro", "x")].adequate and not fits[("gyro", "y")].adequate
    text = report.write_kalibr_yaml(tmp_path / "imu.yaml", fits, "/imu", "two axes").read_text()
    warnings = [line for line in text.splitlines() if line.startswith("# WARNING")]
    assert warnings == [f"# WARNING gyro_y: {fits[('gyro', 'y')].adequacy_statement}"]
    assert "no subset of the terms fits" in warnings[0]
    density = next(line for line in text.splitlines() if line.startswith("# gyroscope_noise_density per axis"))
    # the adequate axis stays plain "(fit)"; the other points to its warning
    assert re.search(r"x \S+ \(fit\), y \S+ \(fit; see the WARNING above\)$", density), density
    doc = yaml.safe_load(text)                                  # still a Kalibr file: the fields parse
    assert doc["gyroscope_noise_density"] > 0 and doc["rostopic"] == "/imu"


def test_the_read_off_of_the_real_adis16405_z_accelerometer_stays_near_its_fit(adis_path):
    # its longest taus fall at -1/2 after a hump: read anywhere, N came out 37x the fit's
    d = np.load(adis_path)
    a = d["accel_g"][:, 2] * 9.80665
    # (its octave curve, as analyze fits it and reads it off)
    fit = fit_noise_model(allan_deviation(a, float(d["fs_hz"]), "log:10", with_octaves=True).octave())
    n = fit.estimates["angle_random_walk"].value
    ratio = fit.readoff["angle_random_walk"] / n
    assert 0.5 < ratio < 2.0, ratio
    from gyro_allan.core.fit import _local_slopes
    i = int(np.argmin(np.abs(_local_slopes(fit.allan) + 0.5)))          # the rule before: anywhere
    assert fit.allan.adev[i] * math.sqrt(fit.allan.tau_s[i]) > 30 * n
