"""The gyro-allan command line, run as a user would run it (a subprocess)."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest


def run(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "gyro_allan.cli", *map(str, args)],
                          capture_output=True, text=True, cwd=cwd, timeout=300)


@pytest.fixture
def csv_deg_s(tmp_path):
    rng = np.random.default_rng(4)
    n_dens = math.radians(0.3) / 60.0                       # 0.3 deg/sqrt(h)
    y = rng.standard_normal(100_000) * n_dens * math.sqrt(100.0) + 1e-3
    p = tmp_path / "static.csv"
    np.savetxt(p, np.column_stack([np.arange(y.size) / 100.0, np.degrees(y)]),
               delimiter=",", header="t_s,rate_dps", comments="# recorded still\n")
    return p, n_dens


def test_analyze_writes_csv_plot_model_and_yaml(tmp_path, csv_deg_s):
    path, n_true = csv_deg_s
    out = tmp_path / "out"
    r = run("analyze", path, "--rate", 100, "--units", "deg/s", "--column", "rate_dps",
            "--taus", "octave", "--out", out)
    assert r.returncode == 0, r.stderr
    lines = (out / "allan.csv").read_text().splitlines()
    assert lines[0] == "tau_s,adev_rad_s,adev_lo68_rad_s,adev_hi68_rad_s,n_terms"
    tau, adev, lo, hi, n = np.loadtxt(out / "allan.csv", delimiter=",", skiprows=1).T
    # ADEV in rad/s whatever the input unit: white noise of density N gives N / sqrt(tau)
    assert np.all(lo < adev) and np.all(adev < hi)
    assert abs(adev[0] * math.sqrt(tau[0]) / n_true - 1) < 0.02
    assert n[0] == 99_999
    assert (out / "allan.png").stat().st_size > 10_000
    doc = json.loads((out / "model.json").read_text())
    assert doc["terms"]["angle_random_walk"]["unit"] == "rad/s/sqrt(Hz)"
    assert "deg/sqrt(h)" in r.stdout and "adev_deg_h" in r.stdout


@pytest.mark.parametrize("args, message", [
    (["analyze", "missing.csv", "--rate", "100", "--units", "rad/s", "--out", "o"], "does not exist"),
    (["analyze", "{csv}", "--rate", "100", "--units", "rad/s", "--column", "9", "--out", "o"], "out of range"),
    (["analyze", "{csv}", "--rate", "0", "--units", "rad/s", "--column", "1", "--out", "o"], "positive number"),
    (["analyze", "{csv}", "--rate", "100", "--units", "furlong/s", "--out", "o"], "invalid choice"),
    (["analyze", "{bad}", "--rate", "100", "--units", "rad/s", "--out", "o"], "not a number"),
])
def test_bad_input_is_one_line_and_exit_2(tmp_path, csv_deg_s, args, message):
    bad = tmp_path / "bad.csv"
    bad.write_text("0.1\n0.2\nabc\n")
    args = [a.format(csv=csv_deg_s[0], bad=bad) for a in args]
    r = run(*args, cwd=tmp_path)
    assert r.returncode == 2
    assert message in r.stderr
    assert "Traceback" not in r.stderr
    assert len([ln for ln in r.stderr.splitlines() if "error:" in ln]) == 1


def _model_file(tmp_path, terms, **extra):
    doc = {"terms": {k: {"value": v} for k, v in terms.items()}, **extra}
    p = tmp_path / "model.json"
    p.write_text(json.dumps(doc))
    return p


@pytest.mark.parametrize("terms, extra, rate, message", [
    ({"angle_random_walk": -1e-4}, {}, 100, "not a non-negative finite number"),
    ({"angle_random_wobble": 1e-4}, {}, 100, "unknown term 'angle_random_wobble'"),
    ({"angle_random_walk": None}, {}, 100, "has no 'value'"),
    ({"quantization": 1e-6, "angle_random_walk": 1e-4}, {"tau_range_s": [0.01, 100]}, 10,
     "cannot resolve quantization"),
])
def test_simulate_rejects_bad_models_in_one_line(tmp_path, terms, extra, rate, message):
    model = _model_file(tmp_path, terms, **extra)
    r = run("simulate", "--model", model, "--duration", 10, "--rate", rate, "--out", tmp_path / "y.npy")
    assert r.returncode == 2, r.stdout
    assert message in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_simulate_writes_rad_s_with_the_selected_options(tmp_path):
    model = _model_file(tmp_path, {"angle_random_walk": 1e-4, "bias_instability": 1e-5, "rate_ramp": 1e-7},
                        tau_range_s=[0.01, 300.0])
    for opts in ([], ["--bias-instability", "first-order", "--rate-ramp", "second-order", "--ramp-omega0", "0.05"]):
        r = run("simulate", "--model", model, "--duration", 600, "--rate", 100, "--seed", 3,
                "--out", tmp_path / "y.npy", *opts)
        assert r.returncode == 0, r.stderr
        y = np.load(tmp_path / "y.npy")
        assert y.shape == (60_000,) and np.all(np.isfinite(y))
        # white part: per-sample std N sqrt(fs) = 1e-3 rad/s dominates the first difference
        assert np.std(np.diff(y)) / math.sqrt(2) == pytest.approx(1e-3, rel=0.05)


def test_compare_writes_the_table_json_and_plot(tmp_path):
    from gyro_allan.core.simulate import simulate
    from gyro_allan.crm100 import crm100_truth
    y = simulate(crm100_truth(), 900.0, 100.0, np.random.default_rng(1))
    np.save(tmp_path / "rec.npy", y)
    r = run("compare", tmp_path / "rec.npy", "--rate", 100, "--units", "rad/s",
            "--arma-max-samples", 6000, "--out", tmp_path / "cmp")
    assert r.returncode == 0, r.stderr
    doc = json.loads((tmp_path / "cmp" / "compare.json").read_text())
    assert set(doc["terms"]) == {"angle_random_walk", "bias_instability"}
    assert doc["arma"]["decimation"] == 15 and doc["timing_s"]["arma"]["model_fit"] > 0
    md = (tmp_path / "cmp" / "compare.md").read_text()
    assert "| bias instability | deg/h |" in md and "block-averaging by 15" in md
    assert (tmp_path / "cmp" / "compare.png").stat().st_size > 10_000
    assert "raw" not in doc["fit_statements"] and "WARNING (raw data)" not in md


def test_compare_says_when_the_raw_datas_model_does_not_describe_its_curve(tmp_path):
    # a 10 s turn in 15 min of white noise: the model misses the curve, and the table showed the values alone
    y = np.random.default_rng(2).standard_normal(90_000) * 0.01
    y[45_000:46_000] += 0.5
    np.save(tmp_path / "rec.npy", y)
    r = run("compare", tmp_path / "rec.npy", "--rate", 100, "--units", "rad/s", "--no-plot",
            "--arma-max-samples", 6000, "--out", tmp_path / "cmp")
    assert r.returncode == 0, r.stderr
    doc = json.loads((tmp_path / "cmp" / "compare.json").read_text())
    assert "the model does not describe" in doc["fit_statements"]["raw"]
    assert f"WARNING (raw data): {doc['fit_statements']['raw']}" in r.stdout


def test_plan_prints_the_table_the_lengths_and_json(tmp_path, capsys):
    from gyro_allan.cli import main as cli_main

    assert cli_main(["plan", "--term", "N=0.2209deg/sqrt(h)", "--term", "B=24.4691 deg/h", "--target", "B:3%",
                     "--target", "angle_random_walk:0.5%", "--rate", "100", "--out", str(tmp_path / "p")]) == 0
    text = capsys.readouterr().out
    assert "0.25 h" in text and "16 h" in text and "B = 24.47 deg/h" in text
    assert "bias_instability to 3 %: record 10.4 min" in text and "every target: record 10.4 min" in text
    assert (tmp_path / "p" / "plan.png").stat().st_size > 10_000
    assert cli_main(["plan", "--term", "N=0.2209deg/sqrt(h)", "--term", "B=24.4691 deg/h", "--target", "B:3%",
                     "--rate", "100", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert set(doc) >= {"duration_s", "per_term", "table"} and 600 < doc["duration_s"] < 640
    assert doc["per_term"]["bias_instability"] == doc["duration_s"]
    assert len(doc["table"]["length_s"]) == 7 and len(doc["table"]["half_width_relative"]["angle_random_walk"]) == 7


def test_plan_from_a_model_json_and_an_unreachable_target(tmp_path, capsys):
    from gyro_allan.cli import main as cli_main

    assert cli_main(["demo", "--out", str(tmp_path / "d"), "--duration", "1800"]) == 0
    capsys.readouterr()
    model = next((tmp_path / "d").rglob("model.json"))
    assert cli_main(["plan", "--model", str(model), "--target", "B:2%"]) == 0      # the rate of model.json
    assert "at 100 Hz" in capsys.readouterr().out
    # a fit range that starts above tau0 does not change the rate
    doc = json.loads(model.read_text())
    doc["tau_range_s"] = [0.04, doc["tau_range_s"][1]]
    (tmp_path / "trimmed.json").write_text(json.dumps(doc))
    assert cli_main(["plan", "--model", str(tmp_path / "trimmed.json"), "--target", "B:2%"]) == 0
    assert "at 100 Hz" in capsys.readouterr().out
    del doc["sample_rate_hz"]
    (tmp_path / "norate.json").write_text(json.dumps(doc))
    assert cli_main(["plan", "--model", str(tmp_path / "norate.json"), "--target", "B:2%"]) == 2
    assert "the sample rate is unknown — give --rate HZ" in capsys.readouterr().err
    assert cli_main(["plan", "--model", str(model), "--target", "B:0.001%", "--out", str(tmp_path / "never")]) == 2
    out, err = capsys.readouterr()
    assert "0.25 h" in out and err.startswith("error: not reachable within 1000 h: bias_instability to 0.001 %")
    assert not (tmp_path / "never").exists()


def test_plan_from_a_heavy_tailed_model_json_widens_n_as_the_fit_does(tmp_path, capsys):
    # the fit widened N's interval for heavy-tailed white noise; planned from its model.json,
    # N's half-width at the recording's length is the one the fit reported, not 7.7x narrower
    from gyro_allan.cli import main as cli_main
    from gyro_allan.core.allan import allan_deviation
    from gyro_allan.core.fit import fit_noise_model
    from gyro_allan.report import model_dict, write_model_json

    rng = np.random.default_rng(3)
    y = rng.standard_normal(360_000) * (0.01 / math.sqrt(1.99))
    y[rng.random(y.size) < 0.01] *= 10.0
    fit = fit_noise_model(allan_deviation(y, 100.0, "octave"))
    write_model_json(tmp_path / "model.json", model_dict(fit, "z"))
    e = fit.estimates["angle_random_walk"]
    reported = (e.ci68[1] - e.ci68[0]) / 2 / e.value
    assert cli_main(["plan", "--model", str(tmp_path / "model.json"), "--target", "N:1%", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    planned = doc["table"]["half_width_relative"]["angle_random_walk"][2]        # at 1 h
    assert planned == pytest.approx(reported, rel=0.1) and doc["white_noise_excess_kurtosis"] > 40
    assert cli_main(["plan", "--model", str(tmp_path / "model.json"), "--target", "N:1%"]) == 0
    assert "the model's white noise is heavy-tailed (excess kurtosis" in capsys.readouterr().out
    # the same model without its kurtosis plans for Gaussian noise, several times narrower
    doc = json.loads((tmp_path / "model.json").read_text())
    del doc["white_noise_excess_kurtosis"]
    (tmp_path / "gauss.json").write_text(json.dumps(doc))
    assert cli_main(["plan", "--model", str(tmp_path / "gauss.json"), "--target", "N:1%", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["table"]["half_width_relative"]["angle_random_walk"][2] < planned / 3


def test_plan_says_when_a_target_leaves_the_term_at_the_edge_of_the_selection(capsys):
    from gyro_allan.cli import main as cli_main

    argv = ["plan", "--term", "N=1.6968e-4 rad/s/sqrt(Hz)", "--term", "K=1.9393e-5 rad/s^2/sqrt(Hz)", "--rate", "200"]
    assert cli_main(argv + ["--target", "K:20%"]) == 0
    out, err = capsys.readouterr()
    assert "rate_random_walk to 20 %: record" in out
    assert err.startswith("note: rate_random_walk to 20 % is looser than 15 %") and "may leave" in err
    assert cli_main(argv + ["--target", "K:10%", "--json"]) == 0
    out, err = capsys.readouterr()
    assert json.loads(out)["may_be_left_out"] == [] and not err


def test_progress_line_is_updated_at_most_every_tenth_of_a_second_and_ends_with_the_total(capsys):
    # a 10 h bag calls the reading progress once per MCAP chunk, some 12 000 times
    from gyro_allan.cli import Progress

    p = Progress("reading x", after_s=0.0, unit="messages")
    for i in range(1, 5001):
        p(i, 5000)
    err = capsys.readouterr().err
    updates = err.split("\r")[1:]
    assert 1 <= len(updates) <= 3, updates
    assert updates[-1].startswith("reading x: 5000/5000 messages") and err.endswith("\n")


def test_an_accelerometer_file_is_analysed_as_one(tmp_path):
    # a sample file could only be a gyro's: an accelerometer's samples given as "rad/s" came out
    # as angle random walk in deg/sqrt(h) and a gyroscope_noise_density
    rng = np.random.default_rng(8)
    vrw = 1.5e-3                                              # m/s^2/sqrt(Hz)
    a_m_s2 = rng.standard_normal(120_000) * vrw * math.sqrt(100.0) - 9.81
    np.savez(tmp_path / "acc.npz", a_g=a_m_s2 / 9.80665, a_mg=a_m_s2 / 9.80665e-3, fs_hz=100.0)
    np.save(tmp_path / "counts.npy", np.round(a_m_s2 / 9.80665 * 16384.0).astype(np.int32))   # 16384 LSB/g
    values = {}
    for name, args in {"g": ["--key", "a_g", "--units", "g"], "mg": ["--key", "a_mg", "--units", "mg"],
                       "counts": ["--units", "counts", "--scale", 16384, "--scale-unit", "g", "--rate", 100]}.items():
        src = tmp_path / ("counts.npy" if name == "counts" else "acc.npz")
        out = tmp_path / name
        r = run("analyze", src, *args, "--axis", "x", "--out", out, "--no-plot")
        assert r.returncode == 0, r.stderr
        doc = json.loads((out / "model.json").read_text())
        assert doc["quantity"] == "accel" and doc["axis"] == "x"
        t = doc["terms"]["velocity_random_walk"]
        assert t["unit"] == "m/s^2/sqrt(Hz)" and t["display_unit"] == "m/s/sqrt(h)"
        values[name] = t["value"]
        assert t["ci68"][0] < vrw * 1.01 and vrw * 0.99 < t["ci68"][1]
        yaml = (out / "imu.yaml").read_text()
        assert "accelerometer_noise_density:" in yaml and "gyroscope" not in yaml
        assert (out / "allan.csv").read_text().startswith("tau_s,adev_m_s2,")
        assert "velocity_random_walk" in r.stdout and "adev_ug" in r.stdout and "deg" not in r.stdout
        # the omission reasons in an accelerometer's words, on the terminal and in model.json
        said = " ".join(doc["omitted"].values()) + r.stdout
        assert "acceleration ramp:" in said and "rate ramp" not in said and "rate random walk" not in said
    assert values["g"] == pytest.approx(values["mg"], rel=1e-9)
    assert values["counts"] == pytest.approx(values["g"], rel=0.01)       # the counts' rounding
    r = run("simulate", "--model", tmp_path / "g", "--duration", 600, "--rate", 100, "--out", tmp_path / "sim.csv")
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "sim.csv").read_text().startswith("accel_m_s2\n")
    sim = np.loadtxt(tmp_path / "sim.csv", skiprows=1)
    assert abs(np.std(sim) / (vrw * math.sqrt(100.0)) - 1) < 0.05
    # plan on an accelerometer's model: its names and units (it printed N in deg/sqrt(h))
    r = run("plan", "--model", tmp_path / "g" / "model.json", "--target", "velocity_random_walk:1%", "--out",
            tmp_path / "plan")
    assert r.returncode == 0, r.stderr
    assert "m/s/sqrt(h)" in r.stdout and "deg" not in r.stdout and "velocity_random_walk to 1 %" in r.stdout
    doc = json.loads((tmp_path / "plan" / "plan.json").read_text())
    assert doc["quantity"] == "accel" and list(doc["targets"]) == ["velocity_random_walk"]
    assert doc["model_si_unit"]["velocity_random_walk"] == "m/s^2/sqrt(Hz)"
    r = run("compare", tmp_path / "acc.npz", "--key", "a_g", "--units", "g", "--out", tmp_path / "cmp")
    assert r.returncode == 2 and r.stderr.startswith("error: compare models a gyro's rate; --units g is an accelerometer's")
