"""Property-based: generated files, arrays, options and model.json documents thrown at every
subcommand. The contract (README, "Bad input"): exit 0 with complete, finite outputs, or exit 2
with one line ``error: <what> — <fix>`` (a ``warning:`` line may precede it), no traceback (any
other exception fails the test), and nothing half-written (no output directory created, no
staging directory left). Derandomized: CI runs the same examples every time."""

from __future__ import annotations

import contextlib
import io
import json
import math
import tempfile
from pathlib import Path

import numpy as np
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from gyro_allan.cli import main

SETTINGS = settings(max_examples=60, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


def contract(argv: list[str], tmp: Path, out: Path, kind: str = "dir") -> int:
    existed = out.exists()
    stdout, stderr = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
        try:
            code = main(argv)
        except SystemExit as exc:        # argparse (one line through cli.Parser) and --version
            code = exc.code
    lines = [ln for ln in stderr.getvalue().replace("\r", "\n").splitlines()
             if ln.strip() and not ln.startswith(("warning: ", "note: ", "allan: ", "reading ", "simulate: "))]
    assert code in (0, 2), (code, argv, stderr.getvalue())
    assert not [p for p in tmp.rglob("*") if ".partial-" in p.name], "a staging directory was left behind"
    if code == 2:
        assert len(lines) == 1 and lines[0].startswith("error: ") and " — " in lines[0], (argv, stderr.getvalue())
        assert out.exists() == existed, f"{out} was created by a failing run"
        return code
    assert not lines, (argv, stderr.getvalue())
    if kind == "dir":
        doc = json.loads((out / "model.json").read_text())
        assert doc["terms"] and all(math.isfinite(t["value"]) and t["value"] > 0 for t in doc["terms"].values())
        rows = np.loadtxt(out / "allan.csv", delimiter=",", skiprows=1, ndmin=2)
        assert rows.size and np.all(np.isfinite(rows))
        assert "gyroscope_noise_density:" in (out / "imu.yaml").read_text()
    elif kind == "file":
        y = np.load(out) if out.suffix == ".npy" else np.loadtxt(out, skiprows=1)
        assert y.size and np.all(np.isfinite(y))
    return code


# --- text files -------------------------------------------------------------------------
numbers = st.one_of(st.floats(allow_nan=True, allow_infinity=True, width=64),
                    st.floats(min_value=-1e3, max_value=1e3), st.integers(-40000, 40000))
cells = st.one_of(numbers.map(repr), numbers.map(str), st.just(""), st.sampled_from(["abc", "1+2j", "nan", "0,5",
                                                                                    "1e400", "-", "x y"]))


@st.composite
def text_files(draw):
    ncol = draw(st.integers(1, 4))
    delim = draw(st.sampled_from([",", ";", "\t", " "]))
    n = draw(st.sampled_from([0, 2, 50, 300, 400, 400, 400]))
    noise = draw(st.sampled_from(["gauss", "gauss", "gauss", "cells"]))
    if noise == "gauss":        # mostly valid data, so that the success branch is exercised too
        scale = 10.0 ** draw(st.integers(-250, 250))
        y = np.random.default_rng(draw(st.integers(0, 2**32 - 1))).standard_normal((n, ncol)) * scale
        rows = [[repr(float(v)) for v in r] for r in y]
        if draw(st.sampled_from([True, False, False])) and rows:
            i, j = draw(st.integers(0, n - 1)), draw(st.integers(0, ncol - 1))
            rows[i][j] = draw(cells)
    else:
        rows = [[draw(cells) for _ in range(ncol)] for _ in range(min(n, 30))]
    header = [f"c{k}" for k in range(ncol)] if draw(st.booleans()) else None
    if header and ncol >= 2 and draw(st.booleans()):
        # a time column: 100 Hz stamps in its header's unit, sometimes with a gap, shuffled or a bad cell
        name, per_s = draw(st.sampled_from([("time_s", 1), ("t [ms]", 10**3), ("stamp_ns", 10**9), ("%time", 10**9),
                                            ("timestamp", 1), ("Time (us)", 10**6)]))
        header[0] = name
        t_ms = np.arange(len(rows), dtype=np.int64) * 10
        how = draw(st.sampled_from(["uniform", "uniform", "gap", "shuffled", "cell"]))
        if how == "gap":
            t_ms[len(rows) // 2:] += 5000
        elif how == "shuffled":
            t_ms = np.random.default_rng(len(rows)).permutation(t_ms)
        for r, v in zip(rows, t_ms):
            r[0] = str(int(v) * per_s // 1000) if per_s >= 1000 else repr(int(v) / 1000)
        if how == "cell" and rows:
            rows[draw(st.integers(0, len(rows) - 1))][0] = draw(cells)
    lines = ([delim.join(header)] if header else []) + [delim.join(r) for r in rows]
    text = "\n".join(lines) + "\n"
    if draw(st.booleans()):
        text = "\ufeff" + text
    valid = ["0", str(ncol - 1)] + (header or []) + ([None] if ncol == 1 or header and header[0] != "c0" else [])
    column = draw(st.sampled_from(valid * 4 + [None, "-1", "5", "zz"]))
    return text, column


@SETTINGS
@given(text_files(), st.sampled_from(["rad/s", "deg/s", "deg/h"]),
       st.sampled_from([100.0] * 8 + [1.0, 1e-7, None, math.nan, math.inf, -1.0, 1e300, 5e-324]))
def test_analyze_on_generated_text_files(file, units, rate):
    text, column = file
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        p = tmp / "in.csv"
        p.write_text(text, encoding="utf-8")
        argv = ["analyze", str(p), "--units", units, "--out", str(tmp / "out"), "--no-plot"]
        argv += [f"--rate={rate!r}"] if rate is not None else []
        argv += ["--column", column] if column is not None else []
        contract(argv, tmp, tmp / "out")


# --- arrays -------------------------------------------------------------------------------
@st.composite
def arrays(draw):
    n = draw(st.sampled_from([0, 1, 5, 500, 3000, 3000, 3000]))
    width = draw(st.sampled_from([None, None, 1, 3]))
    dtype = draw(st.sampled_from(["float64"] * 4 + ["float32", "float32", "int16", "int64", "complex128", "bool",
                                                     "uint8"]))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    shape = (n,) if width is None else (n, width)
    scale = 10.0 ** draw(st.integers(-300, 300)) if dtype.startswith("float") or dtype == "complex128" else 1000
    a = rng.standard_normal(shape) * scale + draw(st.sampled_from([0.0, 1e6, -1e12])) * (scale if scale < 1e290 else 0)
    with np.errstate(all="ignore"):
        arr = a.astype(dtype)
    if n and draw(st.sampled_from([True, False, False, False])) and dtype.startswith("float"):
        arr.flat[draw(st.integers(0, arr.size - 1))] = draw(st.sampled_from([np.nan, np.inf, -np.inf]))
    return arr


@SETTINGS
@given(arrays(), st.sampled_from([".npy", ".npz"]), st.one_of(st.none(), st.floats(1e-3, 1e4)),
       st.sampled_from(["rad/s", "deg/s", "counts"]), st.sampled_from(["ok"] * 6 + ["2", "x", "-1"]),
       st.sampled_from(["log:10"] * 5 + ["octave", "decade", "0.1,1,10", "log:0", "bogus", "-1"]), st.booleans(),
       st.sampled_from([0.68] * 5 + [0.95, 0.9, 1.5, 0.0]))
def test_analyze_on_generated_arrays_and_options(arr, suffix, rate, units, column, taus, overlap, ci):
    if column == "ok":
        column = None if arr.ndim == 1 or arr.shape[1] == 1 else "1"
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        p = tmp / f"in{suffix}"
        if suffix == ".npy":
            np.save(p, arr)
        else:
            np.savez(p, gyro=arr, **({"fs_hz": np.array(rate)} if rate is not None else {}))
        argv = ["analyze", str(p), "--units", units, "--out", str(tmp / "out"), "--no-plot", "--taus", taus,
                f"--ci={ci!r}"]
        argv += [f"--rate={rate if rate is not None else 100.0!r}"] if suffix == ".npy" else []
        argv += ["--scale", "96"] if units == "counts" else []
        argv += ["--column", column] if column is not None else []
        argv += [] if overlap else ["--no-overlap"]
        contract(argv, tmp, tmp / "out")


# --- model.json documents -------------------------------------------------------------------
term_names = st.sampled_from(["angle_random_walk", "bias_instability", "rate_random_walk", "quantization",
                              "rate_ramp", "markov_1", "sinusoid", "wobble"])
values = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-5, 5), st.none(), st.text(max_size=3),
                   st.booleans(), st.lists(st.floats(0, 1), max_size=2))
entries = st.one_of(st.fixed_dictionaries({"value": values}, optional={"correlation_time_s": values,
                                                                        "frequency_hz": values}),
                    values)
valid_documents = st.fixed_dictionaries(
    {"terms": st.dictionaries(st.sampled_from(["angle_random_walk", "bias_instability", "rate_random_walk",
                                               "quantization", "rate_ramp"]),
                              st.fixed_dictionaries({"value": st.floats(1e-12, 1e-2)}), min_size=1, max_size=3)},
    optional={"tau_range_s": st.just([0.01, 100.0]), "bias_instability_tau_s": st.floats(0.1, 1000.0)})
documents = st.one_of(
    valid_documents, valid_documents, valid_documents,
    st.fixed_dictionaries({"terms": st.dictionaries(term_names, entries, max_size=4)},
                          optional={"tau_range_s": values, "bias_instability_tau_s": values,
                                    "quantity": st.sampled_from(["gyro", "accel", 3])}),
    values, st.dictionaries(st.text(max_size=4), values, max_size=3))


@SETTINGS
@given(documents, st.sampled_from([".npy"] * 4 + [".csv", ".txt", ".bin"]),
       st.sampled_from([10.0] * 6 + [1.0, math.nan, math.inf, 0.0, -1.0, 1e-9, 1e12]),
       st.sampled_from([100.0] * 6 + [0.0, -1.0, math.nan]))
def test_simulate_on_generated_model_documents(doc, suffix, duration, rate):
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        (tmp / "model.json").write_text(json.dumps(doc))
        duration = duration if not (isinstance(duration, float) and math.isfinite(duration)) else \
            math.copysign(min(abs(duration), 20.0), duration)
        out = tmp / f"y{suffix}"
        argv = ["simulate", "--model", str(tmp / "model.json"), f"--duration={duration!r}", f"--rate={rate!r}",
                "--out", str(out)]
        contract(argv, tmp, out, kind="file")


# --- the other subcommands: compare, demo, bags ----------------------------------------------
@settings(max_examples=15, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(arrays(), st.sampled_from(["rad/s", "deg/h"]), st.sampled_from([100.0] * 4 + [0.0, -3.0]),
       st.sampled_from(["bic", "aic"]), st.sampled_from([2000, 2000, 0, -1]))
# what a fresh clone's run found (the samples' non-finite values became gaps, which let
# these arrays reach the ARMA fit): every value infinite, some or all; a scale of 1e152
# whose AR coefficients underflow to 0; --arma-max-samples 0 (a division by zero)
@example(np.array([np.inf, -np.inf, np.inf] * 40), "rad/s", 100.0, "bic", 2000)
@example(np.full(120, -np.inf), "rad/s", 100.0, "bic", 2000)
@example(np.r_[np.random.default_rng(0).standard_normal(119) * 1e152, np.inf], "rad/s", 100.0, "bic", 2000)
@example(np.r_[np.random.default_rng(0).standard_normal(119), np.inf], "rad/s", 100.0, "aic", 0)
@example(np.random.default_rng(0).standard_normal(120) * 1e152, "rad/s", 100.0, "bic", 2000)
def test_compare_on_generated_arrays(arr, units, rate, criterion, arma_max):
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        np.save(tmp / "in.npy", arr if arr.ndim == 1 else arr[:, 0])
        argv = ["compare", str(tmp / "in.npy"), "--units", units, f"--rate={rate!r}", "--out", str(tmp / "out"),
                "--no-plot", "--criterion", criterion, f"--arma-max-samples={arma_max}"]
        code = contract(argv, tmp, tmp / "out", kind="compare")
        if code == 0:
            assert json.loads((tmp / "out" / "compare.json").read_text())


@settings(max_examples=10, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(st.sampled_from([60.0, 60.0, 0.0, -5.0, math.nan, 1e-3]), st.sampled_from([100.0, 100.0, 0.0, math.inf]),
       st.sampled_from([0.35, 0.0, 1e6, math.nan]))
def test_demo_on_generated_options(duration, rate, bias):
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        argv = ["demo", "--out", str(tmp / "out"), f"--duration={duration!r}", f"--rate={rate!r}",
                f"--bias-dps={bias!r}"]
        contract(argv, tmp, tmp / "out")


@settings(max_examples=20, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(st.sampled_from(["all", "gyro", "accel", "x,z", "accel:z", "q", "x,,z", "gyro:w", ""]),
       st.sampled_from(["/imu/data_raw"] * 2 + [None, "/nope", "imu/data_raw", ""]), st.sampled_from(["header", "receive"]),
       st.sampled_from(["log:10", "octave", "nonsense"]))
def test_bags_with_generated_options(axes, topic, stamps, taus):
    from gyro_allan.io.bag import write_imu_bag
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        n = 3000
        rng = np.random.default_rng(1)
        st_ns = 1_700_000_000_000_000_000 + np.arange(n, dtype=np.int64) * 10_000_000
        write_imu_bag(tmp / "bag", "/imu/data_raw", st_ns, rng.standard_normal((n, 3)), rng.standard_normal((n, 3)))
        argv = ["analyze", str(tmp / "bag"), f"--axes={axes}", *([f"--topic={topic}"] if topic is not None else []),
                "--stamps", stamps,
                f"--taus={taus}", "--out", str(tmp / "out"), "--no-plot"]
        code = contract(argv, tmp, tmp / "out", kind="bag")
        if code == 0:
            summary = json.loads((tmp / "out" / "summary.json").read_text())
            assert summary["axes"] and "gyroscope_noise_density" in (tmp / "out" / "imu.yaml").read_text() or \
                "accelerometer_noise_density" in (tmp / "out" / "imu.yaml").read_text()


@settings(max_examples=40, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.sampled_from(["N=0.2209deg/sqrt(h)", "B=24.47 deg/h", "K=1e-6 rad/s^2/sqrt(Hz)", "N=0.22",
                                 "B=-1deg/h", "X=1deg/h", "N=nan deg/sqrt(h)", "Q=1e300 rad", "N=1e-300deg/sqrt(h)"]),
                min_size=0, max_size=3),
       st.lists(st.sampled_from(["B:3%", "N:1%", "K:10%", "B:0.0001%", "B:3", "B:0%", "Z:1%", "N:99%"]),
                min_size=1, max_size=2),
       st.sampled_from(["--rate=100", "--rate=0", "--rate=nan", "--rate=1e9", ""]))
def test_plan_on_generated_models_and_targets(terms, targets, rate):
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        argv = ["plan", *[f"--term={t}" for t in terms], *[f"--target={t}" for t in targets],
                *([rate] if rate else []), "--out", str(tmp / "out")]
        code = contract(argv, tmp, tmp / "out", kind="plan")
        if code == 0:
            doc = json.loads((tmp / "out" / "plan.json").read_text())
            assert doc["duration_s"] > 0 and (tmp / "out" / "plan.png").stat().st_size > 0
            assert all(v > 0 and math.isfinite(v) for v in doc["per_term"].values())
