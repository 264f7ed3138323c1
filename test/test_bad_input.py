"""The bad-input contract, case by case (README, "Bad input"): exit 0 with the right answer,
or exit 2 with one line ``error: <what> — <fix>``; no traceback, nothing half-written."""

from __future__ import annotations

import errno
import gzip
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from gyro_allan.io.bag import write_imu_bag

REPO = Path(__file__).resolve().parents[1]


def run(*args, cwd=None, env=None, timeout=300):
    return subprocess.run([sys.executable, "-m", "gyro_allan.cli", *map(str, args)], capture_output=True,
                          text=True, cwd=cwd, env=env, timeout=timeout)


def one_error_line(r) -> str:
    assert r.returncode == 2, r.stdout + r.stderr
    assert "Traceback" not in r.stderr + r.stdout
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: ") and " — " in lines[0], r.stderr
    return lines[0]


def n_of(out: Path) -> float:
    return json.loads((out / "model.json").read_text())["terms"]["angle_random_walk"]["value"]


@pytest.fixture(scope="module")
def white(tmp_path_factory):
    """20 000 white-noise samples at 100 Hz, rad/s, and their analysis as a reference."""
    d = tmp_path_factory.mktemp("white")
    y = np.random.default_rng(4).standard_normal(20_000) * 0.01
    np.save(d / "y.npy", y)
    r = run("analyze", d / "y.npy", "--units", "rad/s", "--rate", 100, "--out", d / "ref", "--no-plot")
    assert r.returncode == 0, r.stderr
    return d, y, n_of(d / "ref")


# --- silent wrong answers ------------------------------------------------------------------
def test_a_decimal_comma_csv_gives_the_same_answer_as_the_dot_file(white, tmp_path):
    d, y, n_ref = white
    p = tmp_path / "comma.csv"
    p.write_text("time_s;rate\n" + "".join(f"{i / 100:.2f};{v:.17g}\n".replace(".", ",") for i, v in enumerate(y)))
    r = run("analyze", p, "--units", "rad/s", "--rate", 100, "--column", "rate", "--out", tmp_path / "o", "--no-plot")
    assert r.returncode == 0, r.stderr
    assert n_of(tmp_path / "o") == pytest.approx(n_ref, rel=1e-12)


def test_a_time_column_rounded_to_milliseconds_gives_the_true_rate(tmp_path):
    # 400 Hz written with 3 decimals: steps of 2 and 3 ms, whose median (3 ms) was taken as
    # the period: analysed at 333.3 Hz, every tau 20 % long, without a word
    n = 400 * 300
    y = np.random.default_rng(3).standard_normal(n) * 0.02
    p = tmp_path / "ms.csv"
    np.savetxt(p, np.column_stack([np.round(np.arange(n) / 400.0, 3), y]), delimiter=",", header="time_s,rate",
               comments="", fmt=["%.3f", "%.9e"])
    r = run("analyze", p, "--units", "rad/s", "--no-plot", "--out", tmp_path / "o")
    assert r.returncode == 0, r.stderr
    doc = json.loads((tmp_path / "o" / "model.json").read_text())
    assert abs(doc["sample_rate_hz"] / 400.0 - 1) < 1e-5 and doc["n_samples"] == n
    assert "period 2.5 ms from the slope of the stamps on their sample index (the steps jitter)" in r.stdout
    assert run("analyze", p, "--units", "rad/s", "--rate", 400, "--no-plot", "--out", tmp_path / "o2").returncode == 0


def test_a_time_column_gives_the_rate_and_a_rate_that_disagrees_is_refused(white, tmp_path):
    d, y, n_ref = white
    p = tmp_path / "t.csv"
    p.write_text("time_s,rate\n" + "".join(f"{i / 100:.2f},{v:.17g}\n" for i, v in enumerate(y)))
    r = run("analyze", p, "--units", "rad/s", "--out", tmp_path / "o", "--no-plot")     # no --rate, no --column
    assert r.returncode == 0, r.stderr
    assert "at 100 Hz (from its time column time_s (s))" in r.stdout and "0 gaps" in r.stdout
    assert n_of(tmp_path / "o") == pytest.approx(n_ref, rel=1e-12)
    # --rate 200 on 100 Hz stamps used to be taken as given: every tau halved, N off by sqrt(2)
    line = one_error_line(run("analyze", p, "--units", "rad/s", "--rate", 200, "--out", tmp_path / "o2", "--no-plot"))
    assert "--rate 200 Hz disagrees" in line and "steps 10 ms, 100 Hz" in line
    assert not (tmp_path / "o2").exists()
    line = one_error_line(run("analyze", p, "--units", "rad/s", "--column", "time_s", "--out", tmp_path / "o3"))
    assert "is the time column" in line


def test_a_ros_csv_gap_is_a_gap_and_its_header_stamps_give_the_rate(white, tmp_path):
    """rostopic echo -p's CSV: %time (receive) and field.header.stamp (header), both in ns."""
    from gyro_allan.core.allan import allan_deviation
    from gyro_allan.core.fit import fit_noise_model

    d, y, _ = white
    st = 1_700_000_000_000_000_000 + np.arange(y.size, dtype=np.int64) * 10_000_000
    keep = np.ones(y.size, bool)
    keep[8000:8500] = False                                      # 5 s without samples
    rows = "".join(f"{t + 777_777},{i},{t},imu,{v:.17g}\n" for i, (t, v) in enumerate(zip(st[keep], y[keep])))
    p = tmp_path / "ros.csv"
    p.write_text("%time,field.header.seq,field.header.stamp,field.header.frame_id,field.angular_velocity.z\n" + rows)
    r = run("analyze", p, "--units", "rad/s", "--column", "field.angular_velocity.z", "--out", tmp_path / "o",
            "--no-plot")
    assert r.returncode == 0, r.stderr
    assert "(from its time column field.header.stamp (ns))" in r.stdout
    assert "1 gaps (5.000 s" in r.stdout and "2 gap-free segment(s) analysed" in r.stdout
    doc = json.loads((tmp_path / "o" / "model.json").read_text())
    assert doc["time_column"]["gaps"] == 1 and doc["time_column"]["segments"] == 2
    # the two stretches pooled, not stitched across the gap
    ref = fit_noise_model(allan_deviation(y[keep], 100.0, "log:10", with_octaves=True,
                                          segments=[(0, 8000), (8000, int(keep.sum()))]).octave())
    assert n_of(tmp_path / "o") == pytest.approx(ref.estimates["angle_random_walk"].value, rel=1e-12)
    line = one_error_line(run("compare", p, "--units", "rad/s", "--column", "field.angular_velocity.z",
                              "--out", tmp_path / "c", "--no-plot"))
    assert "1 gap(s)" in line and "gap-free" in line


def test_ns_stamps_under_a_header_without_a_unit_are_one_line(white, tmp_path):
    d, y, _ = white
    p = tmp_path / "ns.csv"
    p.write_text("timestamp,rate\n" + "".join(f"{1_700_000_000_000_000_000 + i * 10_000_000},{v:.17g}\n"
                                              for i, v in enumerate(y[:1000])))
    line = one_error_line(run("analyze", p, "--units", "rad/s", "--out", tmp_path / "o", "--no-plot"))
    assert "read in s" in line and "stamp_ns" in line
    # ms under a bare name: 0.1 Hz read as seconds, analysed, but never without a word
    p.write_text("time,rate\n" + "".join(f"{i * 10},{v:.17g}\n" for i, v in enumerate(y[:1000])))
    r = run("analyze", p, "--units", "rad/s", "--out", tmp_path / "o2", "--no-plot")
    assert r.returncode == 0, r.stderr
    assert "warning:" in r.stderr and "gives 0.1 Hz" in r.stderr and "(time_ms" in r.stderr


def test_an_npz_rate_and_a_rate_that_disagrees_are_refused(white, tmp_path):
    d, y, n_ref = white
    np.savez(tmp_path / "y.npz", y=y, fs_hz=100.0)
    line = one_error_line(run("analyze", tmp_path / "y.npz", "--units", "rad/s", "--rate", 50, "--out", tmp_path / "o"))
    assert "--rate 50 Hz disagrees" in line and "fs_hz, 100 Hz" in line
    r = run("analyze", tmp_path / "y.npz", "--units", "rad/s", "--rate", 100, "--out", tmp_path / "o2", "--no-plot")
    assert r.returncode == 0, r.stderr
    assert n_of(tmp_path / "o2") == pytest.approx(n_ref, rel=1e-12)


def test_an_empty_column_is_refused_not_replaced_by_the_next(tmp_path):
    p = tmp_path / "gap.csv"
    p.write_text("t,x,y\n" + "".join(f"{i},,{i * 0.1}\n" for i in range(200)))
    line = one_error_line(run("analyze", p, "--units", "rad/s", "--rate", 100, "--column", "x", "--out", tmp_path / "o"))
    assert "is empty" in line and not (tmp_path / "o").exists()


def test_a_bom_is_neither_a_header_nor_part_of_a_name(white, tmp_path):
    d, y, n_ref = white
    p = tmp_path / "bom.csv"
    p.write_bytes(("\ufeff" + "".join(f"{v:.17g}\n" for v in y)).encode())
    r = run("analyze", p, "--units", "rad/s", "--rate", 100, "--out", tmp_path / "o", "--no-plot")
    assert r.returncode == 0 and "20000 samples" in r.stdout, r.stdout + r.stderr
    assert n_of(tmp_path / "o") == pytest.approx(n_ref, rel=1e-12)


def test_raw_counts_get_a_scale_and_integer_input_in_a_physical_unit_a_warning(white, tmp_path):
    d, y, n_ref = white
    counts = np.round(np.degrees(y) * 96).astype(np.int16)       # 96 LSB/(deg/s)
    np.save(tmp_path / "c.npy", counts)
    r = run("analyze", tmp_path / "c.npy", "--units", "counts", "--scale", 96, "--rate", 100, "--out",
            tmp_path / "o", "--no-plot")
    assert r.returncode == 0 and "warning" not in r.stderr, r.stderr
    assert n_of(tmp_path / "o") == pytest.approx(n_ref, rel=0.01)
    r = run("analyze", tmp_path / "c.npy", "--units", "rad/s", "--rate", 100, "--out", tmp_path / "o2", "--no-plot")
    assert r.returncode == 0 and "warning: every sample" in r.stderr and "--units counts" in r.stderr
    line = one_error_line(run("analyze", tmp_path / "c.npy", "--units", "counts", "--rate", 100, "--out", tmp_path / "o3"))
    assert "--scale" in line


# --- any finite scale ----------------------------------------------------------------------
@pytest.mark.parametrize("scale", [1e100, 1e150, 1e-80, 1e-200, 2.0**-1000])
def test_any_finite_amplitude_gives_the_same_digits(white, tmp_path, scale):
    d, y, n_ref = white
    np.save(tmp_path / "s.npy", y * scale)
    r = run("analyze", tmp_path / "s.npy", "--units", "rad/s", "--rate", 100, "--out", tmp_path / "o", "--no-plot")
    assert r.returncode == 0, r.stderr
    assert n_of(tmp_path / "o") / scale == pytest.approx(n_ref, rel=1e-9)


@pytest.mark.parametrize("rate", ["1e-300", "1e300", "0", "-5", "nan", "inf"])
def test_an_absurd_sample_rate_is_one_line(white, tmp_path, rate):
    d, _, _ = white
    line = one_error_line(run("analyze", d / "y.npy", "--units", "rad/s", "--rate", rate, "--out", tmp_path / "o"))
    assert "Hz" in line and not (tmp_path / "o").exists()


# --- outputs: one line, nothing half-written -----------------------------------------------
@pytest.mark.parametrize("out", ["/proc/gyro_allan_out", "/sys/kernel/gyro_allan_out", "/dev/null/x"])
def test_an_unwritable_out_is_one_line(white, out):
    d, _, _ = white
    one_error_line(run("analyze", d / "y.npy", "--units", "rad/s", "--rate", 100, "--out", out, "--no-plot"))


def test_an_output_name_taken_by_a_directory_leaves_every_file_as_it_was(white, tmp_path):
    d, _, _ = white
    out = tmp_path / "o"
    (out / "allan.png").mkdir(parents=True)
    line = one_error_line(run("analyze", d / "y.npy", "--units", "rad/s", "--rate", 100, "--out", out))
    assert "allan.png is a directory" in line
    assert sorted(p.name for p in out.iterdir()) == ["allan.png"]       # no allan.csv, model.json, imu.yaml
    assert not [p for p in tmp_path.iterdir() if ".partial-" in p.name]


def test_a_run_into_an_earlier_runs_out_leaves_only_its_own_answer(tmp_path):
    # six axes with a plot, then one axis without: the five other axes' model.json and the
    # old allan.png stayed beside the new summary, which the node's model_path loaded and simulate --model listed
    imu_bag_with_topics(tmp_path / "b", [("/imu/data_raw", "sensor_msgs/msg/Imu")])
    out = tmp_path / "o"
    assert run("analyze", tmp_path / "b", "--axes", "all", "--out", out).returncode == 0
    assert (out / "allan.png").exists() and (out / "accel_x" / "model.json").exists()
    (out / "notes.txt").write_text("mine")
    (out / "accel_y" / "mine.txt").write_text("mine too")
    r = run("analyze", tmp_path / "b", "--axes", "z", "--no-plot", "--out", out)
    assert r.returncode == 0, r.stderr
    assert r.stderr.startswith(f"note: removed 11 file(s) an earlier run wrote in {out} that this run does not "
                               f"write (accel_x/allan.csv, accel_x/model.json, accel_y/allan.csv, accel_y/model.json, …)")
    assert sorted(p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file()) == [
        ".gyro_allan_outputs.json", "accel_y/mine.txt", "gyro_z/allan.csv", "gyro_z/model.json", "imu.yaml",
        "notes.txt", "summary.json"]
    assert list(json.loads((out / "summary.json").read_text())["axes"]) == ["gyro_z"]
    # a fleet of three bags, then of two: the third bag's directory goes
    for name in ("c", "d"):
        imu_bag_with_topics(tmp_path / name, [("/imu/data_raw", "sensor_msgs/msg/Imu")])
    fleet = tmp_path / "fleet"
    assert run("analyze", tmp_path / "b", tmp_path / "c", tmp_path / "d", "--no-plot", "--out", fleet).returncode == 0
    assert (fleet / "d" / "gyro_z" / "model.json").exists()
    r = run("analyze", tmp_path / "b", tmp_path / "c", "--no-plot", "--out", fleet)
    assert r.returncode == 0 and not (fleet / "d").exists() and (fleet / "c" / "gyro_z" / "model.json").exists()
    assert "note: removed 9 file(s) an earlier run wrote in" in r.stderr and "(d/.gyro_allan_outputs.json, d/gyro_x" in r.stderr
    # simulate writes one named file into a shared directory: the others stay
    model = out / "gyro_z" / "model.json"
    (tmp_path / "sims").mkdir()
    for name in ("one.npy", "two.npy"):
        assert run("simulate", "--model", model, "--duration", 10, "--rate", 100, "--out", tmp_path / "sims" / name
                   ).returncode == 0
    assert sorted(p.name for p in (tmp_path / "sims").iterdir()) == ["one.npy", "two.npy"]


def test_fleet_recordings_of_one_name_get_their_own_directories_and_a_repeated_one_is_refused(tmp_path):
    # robot1/calib and robot2/calib both went to OUT/calib: the second overwrote the first
    for robot, seed in (("robot1", 0), ("robot2", 1)):
        (tmp_path / robot).mkdir()
        write_imu_bag(tmp_path / robot / "calib", "/imu/data_raw", *six_axis(3000, seed))
    out = tmp_path / "fleet"
    r = run("analyze", tmp_path / "robot1" / "calib", tmp_path / "robot2" / "calib", "--no-plot", "--out", out)
    assert r.returncode == 0, r.stderr
    doc = json.loads((out / "fleet_summary.json").read_text())
    assert [b["recording"] for b in doc["bags"]] == ["robot1/calib", "robot2/calib"]
    n = [json.loads((out / d / "gyro_z" / "model.json").read_text())["terms"]["angle_random_walk"]["value"]
         for d in ("robot1_calib", "robot2_calib")]
    assert n[0] != n[1]              # two recordings, two answers
    assert "| robot2/calib | gyro_z |" in (out / "fleet_summary.md").read_text()
    line = one_error_line(run("analyze", tmp_path / "robot1" / "calib", tmp_path / "robot2" / ".." / "robot1" / "calib",
                              "--out", tmp_path / "twice"))
    assert "is given twice" in line and not (tmp_path / "twice").exists()


def test_a_manifest_names_only_files_inside_its_directory(tmp_path):
    from gyro_allan.outputs import MANIFEST, read_manifest
    (tmp_path / MANIFEST).write_text(json.dumps(["a/b.json", "../x", "/etc/passwd", "", 3, "c.txt"]))
    assert read_manifest(tmp_path) == {"a/b.json", "c.txt"}
    (tmp_path / MANIFEST).write_text("{not json")
    assert read_manifest(tmp_path) == set()


def test_bad_input_found_after_the_out_check_creates_no_directory(tmp_path):
    p = tmp_path / "t.csv"
    p.write_text("a,b\n1,2\n3,4\n")
    one_error_line(run("analyze", p, "--units", "rad/s", "--rate", 100, "--column", "c", "--out", tmp_path / "o"))
    assert not (tmp_path / "o").exists()


def test_a_full_disk_leaves_nothing(tmp_path, monkeypatch):
    from gyro_allan import report
    from gyro_allan.cli import analyze_samples
    from gyro_allan.errors import InputError

    def full(path, doc):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
    monkeypatch.setattr(report, "write_model_json", full)
    y = np.random.default_rng(0).standard_normal(5000)
    with pytest.raises(InputError, match="No space left on device"):
        analyze_samples(y, 100.0, tmp_path / "o", taus="octave", overlapping=True, ci=0.68, axis="z",
                        rostopic="/imu", label="x", plot=False, quiet=True)
    assert list(tmp_path.iterdir()) == []


def test_simulate_checks_its_output_before_simulating_and_takes_a_model_directory(tmp_path, white):
    d, _, _ = white
    t0 = time.monotonic()
    line = one_error_line(run("simulate", "--model", d / "ref", "--duration", 4e8, "--rate", 1, "--out",
                              tmp_path / "missing" / "y.npy"))
    assert "does not exist" in line and time.monotonic() - t0 < 30
    r = run("simulate", "--model", d / "ref", "--duration", 10, "--rate", 100, "--out", tmp_path / "y.npy")
    assert r.returncode == 0 and np.load(tmp_path / "y.npy").size == 1000, r.stderr
    line = one_error_line(run("simulate", "--model", tmp_path, "--duration", 10, "--rate", 100, "--out",
                              tmp_path / "z.npy"))
    assert "directory without model.json" in line


def test_simulate_and_plan_say_when_their_model_does_not_describe_its_curve(white, tmp_path):
    # the model's own fit said so in model.json; simulate and plan used it without a word
    d, _, _ = white
    good = d / "ref" / "model.json"
    doc = json.loads(good.read_text())
    assert not doc["fit_statement"]
    doc["fit_statement"] = "no subset of the terms fits this curve: the best, N, has chi2/dof = 37"
    bad = tmp_path / "model.json"
    bad.write_text(json.dumps(doc))
    for model, said in ((good, False), (bad, True)):
        r = run("simulate", "--model", model, "--duration", 10, "--rate", 100, "--out", tmp_path / "s.npy")
        assert r.returncode == 0, r.stderr
        assert ("warning: " in r.stderr and "chi2/dof = 37 — the simulated noise is of this model, not of the "
                "recording" in r.stderr) == said, r.stderr
        r = run("plan", "--model", model, "--target", "angle_random_walk:5%")
        assert r.returncode == 0, r.stderr
        assert ("chi2/dof = 37 — the plan is of this model, not of the recording" in r.stderr) == said, r.stderr
    # bad input stays one line
    one_error_line(run("plan", "--model", bad, "--target", "B:10"))


def test_the_plot_is_skipped_in_one_line_without_matplotlib(white, tmp_path):
    d, _, _ = white
    code = ("import sys; sys.modules['matplotlib'] = None; from gyro_allan.cli import main; "
            f"sys.exit(main(['analyze', '{d / 'y.npy'}', '--units', 'rad/s', '--rate', '100', '--out', '{tmp_path / 'o'}']))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert [ln for ln in r.stderr.splitlines() if ln.strip()] == [
        "note: allan.png not written: matplotlib is not installed — pip install matplotlib"]
    assert {p.name for p in (tmp_path / "o").iterdir()} == {"allan.csv", "model.json", "imu.yaml", ".gyro_allan_outputs.json"}


@pytest.mark.slow
def test_a_plain_pip_install_without_ros_gives_the_cli_and_its_plot(tmp_path, white):
    d, _, _ = white
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True, timeout=120)
    r = subprocess.run([str(venv / "bin" / "pip"), "install", "--quiet", "--disable-pip-version-check", str(REPO)],
                       capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr[-3000:]
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "AMENT_PREFIX_PATH")}
    r = subprocess.run([str(venv / "bin" / "gyro-allan"), "analyze", str(d / "y.npy"), "--units", "rad/s",
                        "--rate", "100", "--out", str(tmp_path / "o")], capture_output=True, text=True,
                       timeout=300, env=env, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "o" / "allan.png").stat().st_size > 10_000
    probe = subprocess.run([str(venv / "bin" / "python"), "-c", "import rclpy"], capture_output=True, env=env)
    assert probe.returncode != 0          # truly without the ROS wheels


def test_output_piped_into_head_still_writes_every_file(white, tmp_path):
    # `gyro-allan analyze ... | head -1`: once head had left, a print raised BrokenPipeError
    # inside the outputs' staging, so the traceback ended the run and not one file was written.
    # The reader that has left, for certain: a stdout whose every write raises it
    d, _, _ = white
    script = ("import sys\n"
              "class Gone:\n"
              "    def write(self, s): raise BrokenPipeError(32, 'Broken pipe')\n"
              "    def flush(self): raise BrokenPipeError(32, 'Broken pipe')\n"
              "sys.stdout = Gone()\n"
              "from gyro_allan.cli import run\n"
              f"sys.argv = ['gyro-allan', 'analyze', {str(d / 'y.npy')!r}, '--units', 'rad/s', '--rate', '100',"
              f" '--no-plot', '--out', {str(tmp_path / 'o')!r}]\n"
              "run()\n")
    r = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr
    assert {p.name for p in (tmp_path / "o").iterdir()} >= {"model.json", "allan.csv", "imu.yaml"}
    # and through a real pipe into head
    cmd = (f"{sys.executable} -m gyro_allan.cli analyze {d / 'y.npy'} --units rad/s --rate 100 --no-plot "
           f"--out {tmp_path / 'p'} | head -1; exit ${{PIPESTATUS[0]}}")
    r = subprocess.run(["bash", "-c", cmd], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and "Traceback" not in r.stderr and len(r.stdout.splitlines()) == 1, r.stderr
    assert (tmp_path / "p" / "model.json").exists()


def test_version_and_one_line_argparse_errors():
    r = run("--version")
    assert r.returncode == 0 and r.stdout.startswith("gyro-allan ")
    line = one_error_line(run("analyze", "x.npy", "--units", "furlongs", "--out", "o"))
    assert "invalid choice" in line


@pytest.mark.parametrize("sub", [None, "analyze", "simulate", "compare", "plan", "demo"])
def test_every_help_text_is_formatted(sub):
    # a bare "%" in a help string is an argparse format: "68 % half" printed a dict there
    r = run(*([sub] if sub else []), "--help")
    assert r.returncode == 0 and r.stderr == ""
    assert "option_strings" not in r.stdout and "%(" not in r.stdout
    if sub is None:
        assert "68 % half-width" in r.stdout


def test_sourcing_env_sh_leaves_the_callers_shell_options_alone():
    r = subprocess.run(["bash", "-c", f"source {REPO / 'scripts' / 'env.sh'} && echo \"$-\" && set -o"],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    flags, *options = r.stdout.splitlines()
    assert "e" not in flags and "u" not in flags
    assert any(o.split() == ["pipefail", "off"] for o in options)


# --- bags -----------------------------------------------------------------------------------
def six_axis(n=20_000, seed=0):
    rng = np.random.default_rng(seed)
    st = 1_700_000_000_000_000_000 + np.arange(n, dtype=np.int64) * 10_000_000
    return st, rng.standard_normal((n, 3)) * 0.01, rng.standard_normal((n, 3)) * 0.02


@pytest.mark.parametrize("storage, compression", [("mcap", "storage"), ("mcap", "file"), ("mcap", "message"),
                                                  ("sqlite3", "file"), ("sqlite3", "message")])
def test_zstd_compressed_bags_are_read(tmp_path, storage, compression):
    from gyro_allan.io.bag import read_imu
    st, g, a = six_axis(5000)
    write_imu_bag(tmp_path / "b", "/imu/data_raw", st, g, a, storage=storage, compression=compression)
    s = read_imu(tmp_path / "b", "/imu/data_raw")
    assert np.array_equal(s.gyro_rad_s, g) and np.array_equal(s.stamp_ns, st)


def test_corrupt_messages_are_skipped_counted_and_gaps(tmp_path):
    import sqlite3
    st, g, a = six_axis()
    write_imu_bag(tmp_path / "b", "/imu/data_raw", st, g, a)
    db = next((tmp_path / "b").glob("*.db3"))
    con = sqlite3.connect(db)
    ids = [r[0] for r in con.execute("SELECT id FROM messages ORDER BY id")]
    for i in ids[500::1000]:
        data = bytearray(con.execute("SELECT data FROM messages WHERE id=?", (i,)).fetchone()[0])
        data[12:16] = (2**31).to_bytes(4, "little")          # a string length of 2^31
        con.execute("UPDATE messages SET data=? WHERE id=?", (bytes(data), i))
    con.commit()
    con.close()
    r = run("analyze", tmp_path / "b", "--out", tmp_path / "o", "--no-plot")
    assert r.returncode == 0, r.stderr
    assert "20 corrupt messages skipped as gaps (first at 500)" in r.stdout
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert summary["timing_check"]["corrupt_messages"] == 20 and summary["timing_check"]["gaps"] == 20


def test_one_corrupt_bag_does_not_stop_the_others(tmp_path):
    st, g, a = six_axis(5000)
    write_imu_bag(tmp_path / "good1", "/imu/data_raw", st, g, a)
    write_imu_bag(tmp_path / "good2", "/imu/data_raw", st, g * 2, a)
    (tmp_path / "bad.mcap").write_bytes(b"\x89MCAP0\r\n" + os.urandom(4000))
    r = run("analyze", tmp_path / "good1", tmp_path / "bad.mcap", tmp_path / "good2", "--out", tmp_path / "o",
            "--no-plot")
    assert r.returncode == 2 and "Traceback" not in r.stderr
    errors = [ln for ln in r.stderr.splitlines() if ln.startswith("error:")]
    assert len(errors) == 2 and "bad.mcap" in errors[0] and "1 of 3 bags" in errors[1]
    table = (tmp_path / "o" / "fleet_summary.md").read_text()
    assert "good1" in table and "good2" in table and "| bad.mcap | — | not analysed |" in table
    assert (tmp_path / "o" / "good2" / "gyro_z" / "model.json").exists()


def imu_bag_with_topics(path, topics, n=3000):
    """A rosbag2 holding each (topic, type) of topics, Imu topics with n messages at 100 Hz."""
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    from gyro_allan.io import imu_cdr
    st, g, a = six_axis(n)
    store = get_typestore(Stores.ROS2_KILTED)
    with Writer(path, version=9) as w:
        for topic, msgtype in topics:
            conn = w.add_connection(topic, msgtype, typestore=store)
            if msgtype == "sensor_msgs/msg/Imu":
                for i, m in enumerate(imu_cdr.encode_cdr(st, g, a, "imu_link")):
                    w.write(conn, int(st[i]), m.data)
    return g


def test_without_topic_the_bags_only_imu_topic_is_read_and_several_are_refused(tmp_path):
    g = imu_bag_with_topics(tmp_path / "one", [("/camera/imu", "sensor_msgs/msg/Imu"),
                                               ("/odom", "nav_msgs/msg/Odometry")])
    r = run("analyze", str(tmp_path / "one"), "--out", str(tmp_path / "o1"), "--no-plot")
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith(f"{tmp_path / 'one'}: /camera/imu [imu_link], 3000 messages")
    summary = json.loads((tmp_path / "o1" / "summary.json").read_text())
    assert summary["topic"] == "/camera/imu" and "rostopic: /camera/imu" in (tmp_path / "o1" / "imu.yaml").read_text()
    assert summary["used"]["samples"] == g.shape[0] and set(summary["axes"]) == {"gyro_x", "gyro_y", "gyro_z"}
    imu_bag_with_topics(tmp_path / "two", [("/imu/data", "sensor_msgs/msg/Imu"),
                                           ("/imu/data_raw", "sensor_msgs/msg/Imu")])
    line = one_error_line(run("analyze", str(tmp_path / "two"), "--out", str(tmp_path / "o2")))
    assert "holds 2 sensor_msgs/Imu topics (/imu/data, /imu/data_raw) — pick one with --topic" in line
    assert not (tmp_path / "o2").exists()
    r = run("analyze", str(tmp_path / "two"), "--topic", "imu/data_raw", "--out", str(tmp_path / "o2"), "--no-plot")
    assert r.returncode == 0 and json.loads((tmp_path / "o2" / "summary.json").read_text())["topic"] == "/imu/data_raw"
    imu_bag_with_topics(tmp_path / "none", [("/odom", "nav_msgs/msg/Odometry")])
    line = one_error_line(run("analyze", str(tmp_path / "none"), "--out", str(tmp_path / "o3")))
    assert "holds no sensor_msgs/Imu topic; topics in the bag: /odom [nav_msgs/msg/Odometry]" in line


def test_bag_options_are_honoured_or_refused(tmp_path):
    st, g, a = six_axis(5000)
    write_imu_bag(tmp_path / "b", "/imu/data_raw", st, g, a)
    for opt in (["--rate", "200"], ["--units", "deg/s"], ["--column", "1"]):
        line = one_error_line(run("analyze", tmp_path / "b", *opt, "--out", tmp_path / "o"))
        assert "does not apply to bags" in line
    r = run("analyze", tmp_path / "b", "--taus", "octave", "--no-overlap", "--ci", "0.9", "--out", tmp_path / "o1",
            "--no-plot", "--axes", "x")
    assert r.returncode == 0, r.stderr
    rows = np.loadtxt(tmp_path / "o1" / "gyro_x" / "allan.csv", delimiter=",", skiprows=1)
    header = (tmp_path / "o1" / "gyro_x" / "allan.csv").read_text().splitlines()[0]
    assert header == "tau_s,adev_rad_s,adev_lo90_rad_s,adev_hi90_rad_s,n_terms"      # the level and the unit
    m = np.round(rows[:, 0] * 100).astype(int)
    assert np.all((m & (m - 1)) == 0)                           # octave taus only
    assert rows[0, 4] == 4999                                   # non-overlapping: N - 1 differences at m = 1
    r = run("analyze", tmp_path / "b", "--out", tmp_path / "o2", "--no-plot", "--axes", "x,accel:z")
    assert (tmp_path / "o2" / "accel_z" / "allan.csv").read_text().startswith(
        "tau_s,adev_m_s2,adev_lo68_m_s2,adev_hi68_m_s2,n_terms\n")
    lo68 = np.loadtxt(tmp_path / "o2" / "gyro_x" / "allan.csv", delimiter=",", skiprows=1)[0, 2]
    assert rows[0, 2] < lo68                                    # the 90 % interval is wider than 68 %


def test_a_bag_whose_stamps_jitter_is_analysed_whole_at_its_rate(tmp_path):
    # a driver stamping on arrival (+-0.4 periods) and 0.1 % lost: the losses are the gaps
    rng = np.random.default_rng(5)
    n, step = 60_000, 2_500_000
    st = 1_700_000_000_000_000_000 + np.arange(n, dtype=np.int64) * step + np.round(
        rng.uniform(-0.4, 0.4, n) * step).astype(np.int64)
    kept = rng.random(n) >= 0.001
    runs = int(np.sum(np.diff(np.flatnonzero(kept)) > 1))
    g = rng.standard_normal((n, 3)) * 1e-3 * 20.0
    write_imu_bag(tmp_path / "b", "/imu/data_raw", st[kept], g[kept], g[kept])
    r = run("analyze", tmp_path / "b", "--axes", "z", "--no-plot", "--out", tmp_path / "o")
    assert r.returncode == 0, r.stderr
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert abs(summary["sample_rate_hz"] / 400.0 - 1) < 5e-4
    assert summary["used"]["samples"] == int(kept.sum()) and abs(summary["used"]["gaps"] - runs) <= 3
    assert "from the slope of the stamps between gaps (the steps jitter)" in r.stdout


@pytest.mark.parametrize("mean, axes, said", [
    ((0.01, -0.02, 1.0), "all", "gravity in g, not in m/s^2 as sensor_msgs/Imu has it (REP 103): every "
                                "accelerometer term is 9.807x too small"),
    ((10.0, 0.0, 1000.0), "accel:z", "gravity in mg, not in m/s^2 as sensor_msgs/Imu has it (REP 103): every "
                                     "accelerometer term is 102x too large"),
    ((0.0, 0.0, 5.0), "all", "the accelerometer's mean |a| is 5 m/s^2, not gravity's 9.807"),
    ((0.1, 0.0, 9.79), "all", None), ((0.0, 0.0, 0.0), "all", None), ((0.0, 0.0, 1.0), "gyro", None)])
def test_an_accelerometer_that_does_not_read_gravity_is_said(tmp_path, mean, axes, said):
    # a driver publishing g as m/s^2: every accelerometer term 9.81x too small, without a word
    st, g, a = six_axis()
    write_imu_bag(tmp_path / "b", "/imu/data_raw", st, g, a * 0.01 + np.array(mean))
    r = run("analyze", tmp_path / "b", "--axes", axes, "--no-plot", "--out", tmp_path / "o")
    assert r.returncode == 0, r.stderr
    warnings = json.loads((tmp_path / "o" / "summary.json").read_text())["warnings"]
    if said is None:
        assert warnings == [] and "warning:" not in r.stderr
    else:
        assert len(warnings) == 1 and said in warnings[0] and f"warning: {warnings[0]}" in r.stderr


def test_an_axis_the_imu_does_not_fill_is_named_as_not_measured_not_as_a_failed_fit(tmp_path):
    # the package's own CRM100 driver (and any gyro-only IMU) publishes 0 on the axes it does
    # not measure; with --axes all they were five "error: ... the signal is constant" lines
    st, g, a = six_axis()
    g[:, :2] = 0.0
    a[:] = 0.0
    a[:, 1] = 0.25                                    # a stuck value that is not 0 stays an error
    write_imu_bag(tmp_path / "b", "/imu/data_raw", st, g, a)
    r = run("analyze", tmp_path / "b", "--axes", "all", "--no-plot", "--out", tmp_path / "o")
    assert r.returncode == 0, r.stderr
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert list(summary["axes"]) == ["gyro_z"]
    assert sorted(summary["not_measured"]) == ["accel_x", "accel_z", "gyro_x", "gyro_y"]
    assert list(summary["errors"]) == ["accel_y"] and "constant" in summary["errors"]["accel_y"]
    assert "gyro_x, gyro_y, accel_x, accel_z: not measured — 0 in every one of 20000 messages" in r.stdout
    assert not (tmp_path / "o" / "gyro_x").exists()
    # nothing measured among the axes asked for: one line, no directory
    line = one_error_line(run("analyze", tmp_path / "b", "--axes", "x,y", "--out", tmp_path / "o2"))
    assert "gyro_x, gyro_y are 0 in every message — nothing to analyse" in line
    assert not (tmp_path / "o2").exists()


def test_a_bag_stamped_by_a_clock_coarser_than_its_period_keeps_its_rate_and_its_samples(tmp_path):
    # 2 kHz stamped with a 1 ms clock: every other stamp repeats. Each was dropped as a
    # duplicate, the bag analysed as 1000 Hz from half its samples, and N came out sqrt(2) high
    n, rate = 240_000, 2000.0
    rng = np.random.default_rng(3)
    st = 1_700_000_000_000_000_000 + (np.arange(n) * 1e9 / rate + 123_456).astype(np.int64) // 1_000_000 * 1_000_000
    g = rng.standard_normal((n, 3)) * 0.01
    write_imu_bag(tmp_path / "b", "/imu/data_raw", st, g, g)
    r = run("analyze", tmp_path / "b", "--axes", "z", "--no-plot", "--out", tmp_path / "o")
    assert r.returncode == 0, r.stderr
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert summary["sample_rate_hz"] == pytest.approx(rate, rel=1e-5)
    assert summary["used"]["samples"] == n and summary["timing_check"]["duplicates_dropped"] == 0
    assert "120000 stamps repeat the one before with another sample" in r.stdout
    arw = summary["axes"]["gyro_z"]["terms"]["angle_random_walk"]["value"]
    assert arw == pytest.approx(0.01 / np.sqrt(rate), rel=0.02)          # sqrt(2) high before


def test_a_bag_in_which_the_imu_turned_is_cut_where_it_moved_and_says_so(tmp_path):
    # 30 min at 200 Hz of white noise (N = 1e-3 rad/s/sqrt(Hz)), a 10 s turn at 0.5 rad/s about
    # z: it was fitted as a bias instability of 4247 deg/h with no angle random walk, no word
    n, rate = 360_000, 200.0
    rng = np.random.default_rng(5)
    st = 1_700_000_000_000_000_000 + np.arange(n, dtype=np.int64) * 5_000_000
    g = rng.standard_normal((n, 3)) * 1e-3 * np.sqrt(rate)
    g[180_000:182_000, 2] += 0.5
    write_imu_bag(tmp_path / "b", "/imu/data_raw", st, g, rng.standard_normal((n, 3)) * 0.01 + [0, 0, 9.81])
    r = run("analyze", tmp_path / "b", "--no-plot", "--out", tmp_path / "o")
    assert r.returncode == 0, r.stderr
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    # the 2000 flagged samples and 1 s (200) more on each side
    assert summary["used"]["motion_samples_excluded"] == 2400 and summary["used"]["segments"] == 2
    (w,) = summary["warnings"]
    assert "the gyro rate left its static level (motion, or spikes) — 1 interval(s), 10.000 s in all" in w
    assert "from 900.000 s into the record, gyro_z up to" in w and f"warning: {w}" in r.stderr
    assert "2400 samples (12.000 s) cut out as the recorder cuts motion (over 10 sigma, 1 s more on each side)" in w
    terms = summary["axes"]["gyro_z"]["terms"]
    assert list(terms) == ["angle_random_walk"]
    assert terms["angle_random_walk"]["value"] == pytest.approx(1e-3, rel=0.02)
    # --keep-motion: every sample, no cut, no warning (and the turn's curve)
    r = run("analyze", tmp_path / "b", "--no-plot", "--keep-motion", "--axes", "z", "--out", tmp_path / "k")
    assert r.returncode == 0, r.stderr
    kept = json.loads((tmp_path / "k" / "summary.json").read_text())
    assert kept["used"]["motion_samples_excluded"] == 0 and kept["warnings"] == []
    assert list(kept["axes"]["gyro_z"]["terms"]) != ["angle_random_walk"]
    # that model does not describe the curve, and the terminal says so beside its values
    assert "no subset of the terms fits this curve" in kept["axes"]["gyro_z"]["fit_statement"]
    assert f"gyro_z    WARNING: {kept['axes']['gyro_z']['fit_statement']}" in r.stdout


def test_a_gyro_with_spikes_keeps_them_as_noise_and_says_so(tmp_path):
    # 20 min at 100 Hz, N = 1e-3 rad/s/sqrt(Hz) on every axis; gyro_z's noise heavy-tailed (1 %
    # of its samples 10x wider, the same variance). Its ~340 one-sample spikes over 10 sigma were
    # cut as motion, each with 1 s more on each side: 51 651 samples (43 %) of all six axes went,
    # 180 segments of at most 24.7 s, and gyro_z's N came out 21 % low
    n, sd = 120_000, 1e-3 * np.sqrt(100.0)
    rng = np.random.default_rng(5)
    st = 1_700_000_000_000_000_000 + np.arange(n, dtype=np.int64) * 10_000_000
    g = rng.standard_normal((n, 3)) * sd
    g[:, 2] = rng.standard_normal(n) * (sd / np.sqrt(0.01 * 100 + 0.99))
    g[rng.random(n) < 0.01, 2] *= 10.0
    write_imu_bag(tmp_path / "b", "/imu/data_raw", st, g, rng.standard_normal((n, 3)) * 0.01 + [0, 0, 9.81])
    r = run("analyze", tmp_path / "b", "--no-plot", "--axes", "gyro", "--out", tmp_path / "o")
    assert r.returncode == 0, r.stderr
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert summary["used"]["motion_samples_excluded"] == 0 and summary["used"]["segments"] == 1
    (w,) = summary["warnings"]
    assert "spikes over 10 sigma of the noise, shorter than 3 samples: gyro_z " in w and "kept as noise" in w
    assert "gyro_x" not in w and f"warning: {w}" in r.stderr
    z = summary["axes"]["gyro_z"]
    assert z["terms"]["angle_random_walk"]["value"] == pytest.approx(1e-3, rel=0.05)
    assert "heavy-tailed" in z["heavy_tail_statement"] and f"gyro_z    note: {z['heavy_tail_statement']}" in r.stdout
    assert summary["axes"]["gyro_x"]["heavy_tail_statement"] is None


def test_a_pick_up_at_the_end_is_cut_with_its_onset(tmp_path):
    # the last 5 s ramp to 1 rad/s on x (the IMU picked up): its first 0.7 s lie under 10 sigma;
    # cut at the flags only, they left x's model outside its curve (chi2/dof 4.9, one seed)
    n, rate = 240_000, 200.0
    rng = np.random.default_rng(1)
    st = 1_700_000_000_000_000_000 + np.arange(n, dtype=np.int64) * 5_000_000
    g = rng.standard_normal((n, 3)) * 1e-3 * np.sqrt(rate)
    g[:600, 2] += 0.3                                   # and handled for the first 3 s
    g[-1000:, 0] += np.linspace(0.0, 1.0, 1000)
    write_imu_bag(tmp_path / "b", "/imu/data_raw", st, g, g)
    r = run("analyze", tmp_path / "b", "--no-plot", "--out", tmp_path / "o")
    assert r.returncode == 0, r.stderr
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert summary["used"]["segments"] == 1 and "WARNING" not in r.stdout
    for axis in "xyz":
        doc = summary["axes"][f"gyro_{axis}"]
        assert list(doc["terms"]) == ["angle_random_walk"] and not doc["fit_statement"], axis
        assert doc["terms"]["angle_random_walk"]["value"] == pytest.approx(1e-3, rel=0.02), axis


def test_a_topic_that_carries_two_imus_is_refused_and_one_is_picked_by_its_frame_id(tmp_path):
    # two IMUs publishing on one topic (frame_ids of one length, so one message size): their
    # messages interleaved into one record at 200 Hz, twice each IMU's rate, without a word
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    from gyro_allan.io import imu_cdr

    n = 20_000
    st = 1_700_000_000_000_000_000 + np.arange(n, dtype=np.int64) * 10_000_000
    rng = np.random.default_rng(6)
    left, right = rng.standard_normal((n, 3)) * 0.01, rng.standard_normal((n, 3)) * 0.05
    store = get_typestore(Stores.ROS2_KILTED)
    with Writer(tmp_path / "b", version=9) as w:
        conn = w.add_connection("/imu/data_raw", "sensor_msgs/msg/Imu", typestore=store)
        a = imu_cdr.encode_cdr(st, left, left, "imu_left")
        b = imu_cdr.encode_cdr(st + 5_000_000, right, right, "imu_rght")
        for i in range(n):
            w.write(conn, int(st[i]), a[i].data)
            w.write(conn, int(st[i]) + 5_000_000, b[i].data)
    line = one_error_line(run("analyze", tmp_path / "b", "--out", tmp_path / "o"))
    assert "carries messages of 2 frames ('imu_left', 'imu_rght')" in line and "--frame-id NAME" in line
    r = run("analyze", tmp_path / "b", "--frame-id", "imu_rght", "--axes", "z", "--no-plot", "--out", tmp_path / "o")
    assert r.returncode == 0, r.stderr
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert summary["sample_rate_hz"] == pytest.approx(100.0) and summary["used"]["samples"] == n
    n_fit = summary["axes"]["gyro_z"]["terms"]["angle_random_walk"]["value"]
    assert n_fit == pytest.approx(0.05 / np.sqrt(100.0), rel=0.03)
    line = one_error_line(run("analyze", tmp_path / "b", "--frame-id", "imu", "--out", tmp_path / "p"))
    assert "has frame_id 'imu'; its frames: 'imu_left', 'imu_rght'" in line
    # a sample file has no frames
    np.save(tmp_path / "y.npy", left[:, 2])
    line = one_error_line(run("analyze", tmp_path / "y.npy", "--units", "rad/s", "--rate", 100, "--frame-id", "a",
                              "--out", tmp_path / "q"))
    assert "--frame-id applies to bags" in line


def test_the_motion_check_cuts_nothing_from_static_noise():
    # false alarms: 3 h of the CRM100 model at 100 Hz, of white + rate random walk at 200 Hz
    # (the Kalibr-like case) and of a gyro quantised to a third of its noise, 3 seeds each
    from gyro_allan.core.model import NoiseModel
    from gyro_allan.core.simulate import simulate
    from gyro_allan.crm100 import crm100_truth
    from gyro_allan.recording import find_motion

    kalibr = NoiseModel({"angle_random_walk": 1e-3, "rate_random_walk": 2e-5})
    for model, rate, lsb in [(crm100_truth(), 100.0, 0.0), (kalibr, 200.0, 0.0), (kalibr, 200.0, 0.0047)]:
        for seed in (20, 21, 22):
            rng = np.random.default_rng(seed)
            g = np.column_stack([simulate(model, 3 * 3600.0, rate, rng) for _ in range(3)])
            if lsb:
                g = np.round(g / lsb) * lsb
            st = np.arange(g.shape[0], dtype=np.int64) * int(1e9 / rate)
            intervals, peak, spikes = find_motion(st, g, rate)
            assert intervals == [] and max(peak.values()) < 8, (rate, lsb, seed, peak)


def test_the_motion_check_cuts_nothing_from_the_real_adis16405(adis_path):
    from gyro_allan.recording import find_motion

    d = np.load(adis_path)
    g = np.radians(d["gyro_dps"])
    st = np.arange(g.shape[0], dtype=np.int64) * 10_000_000
    intervals, peak, spikes = find_motion(st, g, 100.0)
    assert intervals == [] and max(peak.values()) < 8, peak


def test_header_stamps_that_never_advance_point_to_the_receive_times(tmp_path):
    # a driver that leaves header.stamp at 0: "stamps do not advance" named no way out
    st, g, a = six_axis(5000)
    write_imu_bag(tmp_path / "b", "/imu/data_raw", np.zeros_like(st), g, a, log_ns=st)
    line = one_error_line(run("analyze", tmp_path / "b", "--out", tmp_path / "o"))
    assert "its header stamps do not advance (all 5000 equal)" in line and "use --stamps receive" in line
    r = run("analyze", tmp_path / "b", "--stamps", "receive", "--no-plot", "--axes", "z", "--out", tmp_path / "o")
    assert r.returncode == 0 and "100 Hz (receive stamps)" in r.stdout, r.stdout + r.stderr


def test_stamps_in_bursts_are_refused_as_arrival_times(tmp_path):
    # four messages 50 us apart every 10 ms (a USB driver stamping reads): the median step
    # (50 us) is no sample period, and "record longer without interruption" was no reason
    n = 40_000
    st = 1_700_000_000_000_000_000 + (np.arange(n) // 4) * 10_000_000 + (np.arange(n) % 4) * 50_000
    g = np.random.default_rng(0).standard_normal((n, 3)) * 0.01
    write_imu_bag(tmp_path / "b", "/imu/data_raw", st.astype(np.int64), g, g)
    line = one_error_line(run("analyze", tmp_path / "b", "--out", tmp_path / "o"))
    assert "the stamps come in bursts (median step 0.05 ms, mean step 2.5 ms" in line
    assert "they are arrival times, not sample times" in line and not (tmp_path / "o").exists()


def test_a_gap_is_reported_as_a_gap_not_as_step_jitter(tmp_path):
    st, g, a = six_axis(6000)
    st[3000:] += 10_000_000_000                                 # a 10 s gap
    write_imu_bag(tmp_path / "b", "/imu/data_raw", st, g, a)
    r = run("analyze", tmp_path / "b", "--out", tmp_path / "o", "--no-plot", "--axes", "z")
    assert r.returncode == 0, r.stderr
    assert "1 gaps (10.000 s" in r.stdout and "step jitter between gaps 0.00%" in r.stdout
    assert "NON-UNIFORM" not in r.stdout


def test_gz_csv_through_the_cli(white, tmp_path):
    d, y, n_ref = white
    (tmp_path / "y.csv.gz").write_bytes(gzip.compress("".join(f"{v:.17g}\n" for v in y).encode()))
    r = run("analyze", tmp_path / "y.csv.gz", "--units", "rad/s", "--rate", 100, "--out", tmp_path / "o", "--no-plot")
    assert r.returncode == 0, r.stderr
    assert n_of(tmp_path / "o") == pytest.approx(n_ref, rel=1e-12)
    assert math.isfinite(n_ref)


def test_bag_reading_reports_progress_to_the_end(tmp_path):
    from gyro_allan.io.bag import read_imu
    st, g, a = six_axis(5000)
    write_imu_bag(tmp_path / "b", "/imu/data_raw", st, g, a)
    calls = []
    read_imu(tmp_path / "b", "/imu/data_raw", progress=lambda done, total: calls.append((done, total)))
    assert calls and calls[-1] == (5000, 5000) and all(d <= t for d, t in calls)


def test_samples_published_twice_are_analysed_at_the_sensors_rate_and_said(tmp_path):
    # a driver that publishes each 100 Hz sample twice at 200 Hz: fitted at 200 Hz, a
    # CRM100-like gyro's N came out 15 % low (30 % at 4 times) with only a "no subset fits"
    from gyro_allan.core.simulate import simulate
    from gyro_allan.crm100 import crm100_truth

    truth = crm100_truth()
    y = simulate(truth, 1800.0, 100.0, np.random.default_rng(11))
    n = 2 * y.size
    st = 1_700_000_000_000_000_000 + np.arange(n, dtype=np.int64) * 5_000_000
    rng = np.random.default_rng(12)
    g = np.repeat(np.c_[rng.standard_normal((y.size, 2)) * 1e-3, y], 2, axis=0)
    a = np.repeat(rng.standard_normal((y.size, 3)) * 0.01 + [0, 0, 9.81], 2, axis=0)
    write_imu_bag(tmp_path / "b", "/imu/data_raw", st, g, a)
    r = run("analyze", tmp_path / "b", "--no-plot", "--axes", "z", "--out", tmp_path / "o")
    assert r.returncode == 0, r.stderr
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert summary["sample_rate_hz"] == pytest.approx(100.0, rel=1e-9)
    assert summary["used"]["samples"] == y.size and summary["used"]["held_dropped"] == y.size
    (w,) = summary["warnings"]
    assert "every sample repeats in every channel for 2 messages in a row" in w and f"warning: {w}" in r.stderr
    assert "analysed at 100 Hz, the sensor's rate, instead of the 200 Hz the messages come at" in w
    assert f"{y.size} held repeats dropped (each sample published 2 times)" in r.stdout
    terms = summary["axes"]["gyro_z"]["terms"]
    assert terms["angle_random_walk"]["value"] == pytest.approx(truth.coefficients["angle_random_walk"], rel=0.03)
    assert terms["bias_instability"]["value"] == pytest.approx(truth.coefficients["bias_instability"], rel=0.1)
    # a sample file: with its time column (a --rate of the messages' rate is accepted), and
    # with --rate alone, four times over
    p = tmp_path / "held.csv"
    np.savetxt(p, np.c_[(st - st[0]) * 1e-9, g[:, 2]], delimiter=",", header="time,gyro", comments="", fmt="%.6f,%.12e")
    for extra in ((), ("--rate", 200)):
        r = run("analyze", p, "--units", "rad/s", "--column", "gyro", *extra, "--out", tmp_path / "c", "--no-plot")
        assert r.returncode == 0, r.stderr
        assert "warning: held.csv: every sample repeats in every channel for 2 messages in a row" in r.stderr
        assert "at 100 Hz (from its time column" in r.stdout
        assert n_of(tmp_path / "c") == pytest.approx(terms["angle_random_walk"]["value"], rel=1e-9)
    np.save(tmp_path / "held4.npy", np.repeat(y, 4))
    r = run("analyze", tmp_path / "held4.npy", "--units", "rad/s", "--rate", 400, "--out", tmp_path / "n", "--no-plot")
    assert r.returncode == 0, r.stderr
    assert "for 4 messages in a row" in r.stderr and "analysed at 100 Hz" in r.stderr
    assert n_of(tmp_path / "n") == pytest.approx(truth.coefficients["angle_random_walk"], rel=0.03)


def test_a_bag_whose_rate_changes_midway_leaves_that_stretch_out_and_says_so(tmp_path):
    # 15 min at 200 Hz, then 15 min at 100 Hz (the driver reconfigured): every 10 ms step was
    # a gap on the 5 ms grid, so the 100 Hz half added nothing, and the used line said all
    # 270000 samples were used, without a word. With stamps that jitter (a driver stamping on
    # arrival), the 100 Hz samples were taken as 200 Hz ones, either way round: N 8 % low.
    # Now the stretch at the other rate is left out, from the step where the rate changes,
    # and said.
    rng = np.random.default_rng(2)
    t0 = 1_700_000_000_000_000_000
    fast = np.arange(180_000, dtype=np.int64) * 5_000_000
    slow = np.arange(90_000, dtype=np.int64) * 10_000_000
    n_true = 1e-3                                   # rad/s/sqrt(Hz) at both rates
    gf = rng.standard_normal((180_000, 3)) * n_true * np.sqrt(200)
    gs = rng.standard_normal((90_000, 3)) * n_true * np.sqrt(100)
    a = rng.standard_normal((270_000, 3)) * 0.01 + [0, 0, 9.81]
    jitter = rng.integers(-1_500_000, 1_500_000, 270_000)
    cases = {"200 Hz first": (np.r_[fast, fast[-1] + 5_000_000 + slow], np.r_[gf, gs], 180_001, 900.0),
             "100 Hz first": (np.r_[slow, slow[-1] + 10_000_000 + fast], np.r_[gs, gf], 0, 0.0)}
    for name, (st, g, first, from_s) in cases.items():
        for jittered in ((False, True) if name == "200 Hz first" else (True,)):
            k = len(list(tmp_path.iterdir()))
            out = tmp_path / f"o{k}"
            write_imu_bag(tmp_path / f"b{k}", "/imu/data_raw", t0 + st + (jitter if jittered else 0), g, a)
            r = run("analyze", tmp_path / f"b{k}", "--no-plot", "--axes", "z", "--out", out)
            assert r.returncode == 0, r.stderr
            summary = json.loads((out / "summary.json").read_text())
            assert summary["sample_rate_hz"] == pytest.approx(200.0, rel=1e-4), (name, jittered)
            used = summary["used"]
            # the 100 Hz messages, less the one whose step in is the 200 Hz period
            assert 89_990 <= used["other_rate_dropped"] <= 90_000 and used["lone_samples"] == 0, (name, jittered)
            assert used["samples"] == 270_000 - used["other_rate_dropped"] and used["gaps"] == 0
            assert f"{used['other_rate_dropped']} messages at another sample rate" in r.stdout
            (w,) = summary["warnings"]
            assert "step at another period than the record's 5 ms" in w, w
            assert "at 10 ms): the sample rate changed mid-recording; those messages are left out" in w
            assert f"warning: {w}" in r.stderr
            (sp,) = summary["timing_check"]["other_periods"]
            assert sp["kind"] == "rate" and sp["period_ns"] == pytest.approx(10_000_000, rel=1e-3)
            assert abs(sp["first_message"] - first) <= 5 and sp["from_s"] == pytest.approx(from_s, abs=0.05)
            arw = summary["axes"]["gyro_z"]["terms"]["angle_random_walk"]
            assert arw["value"] == pytest.approx(n_true, rel=0.04), (name, jittered, arw["value"])
    # one rate throughout, with 1 % of the messages lost and stamp jitter: no such warning
    keep = rng.random(270_000) >= 0.01
    jit = t0 + np.arange(270_000, dtype=np.int64) * 5_000_000 + rng.integers(-1_500_000, 1_500_000, 270_000)
    write_imu_bag(tmp_path / "one_rate", "/imu/data_raw", jit[keep], g[keep], a[keep])
    r = run("analyze", tmp_path / "one_rate", "--no-plot", "--axes", "z", "--out", tmp_path / "o_one")
    assert r.returncode == 0, r.stderr
    assert json.loads((tmp_path / "o_one" / "summary.json").read_text())["warnings"] == []
    # a stretch that lost 40 % of its messages is not another rate: said, and its segments used
    grid = t0 + np.arange(270_000, dtype=np.int64) * 5_000_000
    keep = (np.arange(270_000) < 100_000) | (np.arange(270_000) >= 190_000) | (rng.random(270_000) >= 0.4)
    write_imu_bag(tmp_path / "lost", "/imu/data_raw", grid[keep], g[keep], a[keep])
    r = run("analyze", tmp_path / "lost", "--no-plot", "--axes", "z", "--out", tmp_path / "o_lost")
    assert r.returncode == 0, r.stderr
    summary = json.loads((tmp_path / "o_lost" / "summary.json").read_text())
    (sp,) = summary["timing_check"]["other_periods"]
    assert sp["kind"] == "lost" and summary["used"]["other_rate_dropped"] == 0
    (w,) = summary["warnings"]
    assert "where most steps are the record's 5 ms but the mean step is" in w and "many messages there were lost" in w
    assert summary["used"]["samples"] + summary["used"]["lone_samples"] == keep.sum()


def test_samples_that_are_not_numbers_are_gaps_where_they_are_and_said(tmp_path):
    # one NaN in a bag's gyro_y refused that axis with "remove or interpolate them before the
    # analysis", which a bag's user cannot do; a field the IMU fills with NaN gave "the
    # accelerometer's mean |a| is nan m/s^2". Now such a message is a gap, counted and said,
    # and a column NaN throughout is an axis not measured. The same for sample files: with a
    # time column, and without one (the row is the clock).
    rng = np.random.default_rng(21)
    n = 120_000
    st = 1_700_000_000_000_000_000 + np.arange(n, dtype=np.int64) * 5_000_000
    g = rng.standard_normal((n, 3)) * 1e-3 * np.sqrt(200)
    a = rng.standard_normal((n, 3)) * 0.01 + [0, 0, 9.81]
    bad = rng.choice(n, 40, replace=False)
    g[bad, 1] = np.nan
    g[bad[:3], 2] = np.inf
    a[:, 0] = np.nan                                 # the IMU fills accel_x with NaN
    write_imu_bag(tmp_path / "b", "/imu/data_raw", st, g, a)
    r = run("analyze", tmp_path / "b", "--no-plot", "--axes", "all", "--out", tmp_path / "o")
    assert r.returncode == 0, r.stderr
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    used = summary["used"]
    assert used["non_finite_dropped"] == 40 and used["samples"] + used["lone_samples"] == n - 40
    assert summary["timing_check"]["non_finite_at"] == sorted(bad)[:5]
    assert "40 messages with non-finite values dropped as gaps" in r.stdout
    assert "40 messages with non-finite values" in r.stdout.split("excluded:")[1]
    assert set(summary["axes"]) == {"gyro_x", "gyro_y", "gyro_z", "accel_y", "accel_z"}
    assert "accel_x" in r.stdout and "not a finite number in any of" in r.stdout
    assert not any("mean |a|" in w for w in summary["warnings"])
    for axis in ("gyro_x", "gyro_y", "gyro_z"):
        arw = summary["axes"][axis]["terms"]["angle_random_walk"]["value"]
        assert arw == pytest.approx(1e-3, rel=0.03), axis
    # a text file with a time column, and an .npy without one: each NaN a gap at its row
    y = g[:, 1]
    p = tmp_path / "nan.csv"
    np.savetxt(p, np.c_[(st - st[0]) * 1e-9, y], delimiter=",", header="time,gyro", comments="", fmt="%.6f,%.12e")
    r = run("analyze", p, "--units", "rad/s", "--column", "gyro", "--no-plot", "--out", tmp_path / "c")
    assert r.returncode == 0, r.stderr
    assert "40 messages with non-finite values dropped as gaps" in r.stdout and "at 200 Hz (from its time column" in r.stdout
    doc = json.loads((tmp_path / "c" / "model.json").read_text())
    assert doc["time_column"]["non_finite_dropped"] == 40
    np.save(tmp_path / "nan.npy", y)
    r = run("analyze", tmp_path / "nan.npy", "--units", "rad/s", "--rate", 200, "--no-plot", "--out", tmp_path / "n")
    assert r.returncode == 0, r.stderr
    row = json.loads((tmp_path / "n" / "model.json").read_text())
    assert row["row_timing"]["non_finite_dropped"] == 40 and row["row_timing"]["gap_seconds"] == pytest.approx(40 / 200)
    assert row["sample_rate_hz"] == 200 and n_of(tmp_path / "n") == pytest.approx(n_of(tmp_path / "c"), rel=1e-9)
    # rows at a rate outside 1 Hz..1 MHz: no time column to warn about (that warning read its name)
    r = run("analyze", tmp_path / "nan.npy", "--units", "rad/s", "--rate", 2e6, "--no-plot", "--out", tmp_path / "m")
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr
    # compare's ARMA needs gap-free samples: one line that says why
    r = run("compare", tmp_path / "nan.npy", "--units", "rad/s", "--rate", 200, "--no-plot", "--out", tmp_path / "k")
    assert r.returncode == 2 and r.stderr.strip().startswith("error: ") and "\n" not in r.stderr.strip()
    assert "non-finite sample(s) leave" in r.stderr and not (tmp_path / "k").exists()


def test_a_bag_from_a_driver_stamping_on_arrival_that_lost_5_percent_keeps_its_rate_and_n(tmp_path):
    # 400 Hz stamped on arrival (+-0.3 periods) over a link that lost 5 % of the messages: two
    # losses within 16 stamps were one gap, so most losses stayed inside segments and their
    # slope put the rate at 389 Hz (2.7 % low) and N 1.4 % low, both without a word
    rng = np.random.default_rng(41)
    n, step, n_true = 360_000, 2_500_000, 1e-3
    st = 1_700_000_000_000_000_000 + np.arange(n, dtype=np.int64) * step + np.round(
        rng.uniform(-0.3, 0.3, n) * step).astype(np.int64)
    keep = rng.random(n) >= 0.05
    g = rng.standard_normal((n, 3)) * n_true * np.sqrt(400.0)
    a = rng.standard_normal((n, 3)) * 0.01 + [0, 0, 9.81]
    write_imu_bag(tmp_path / "b", "/imu/data_raw", st[keep], g[keep], a[keep])
    r = run("analyze", tmp_path / "b", "--axes", "z", "--no-plot", "--out", tmp_path / "o")
    assert r.returncode == 0, r.stderr
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert summary["sample_rate_hz"] == pytest.approx(400.0, rel=1e-6)
    runs = int(np.sum(np.diff(np.flatnonzero(keep)) > 1))
    assert summary["used"]["gaps"] == runs and summary["warnings"] == []
    assert "from the slope of the stamps on their sample index (the steps jitter)" in r.stdout
    arw = summary["axes"]["gyro_z"]["terms"]["angle_random_walk"]
    # its 68 % interval is +-0.13 %: within 0.5 % (the rate 2.7 % low put it 1.4 % low)
    assert arw["value"] == pytest.approx(n_true, rel=0.005), arw


def test_a_bag_under_a_coarse_clock_that_lost_many_messages_says_its_rate_may_be_off(tmp_path):
    # 200 Hz under a 15.6 ms stamp clock, 5 % lost: no sample index can be read off such stamps,
    # and the period between the gaps found is 3.8 % long (bench_timing): said, with the fix
    rng = np.random.default_rng(42)
    n = 120_000
    t = (np.arange(n) * 5e6 + rng.uniform(-0.3, 0.3, n) * 5e6).astype(np.int64)
    st = 1_700_000_000_000_000_000 + t // 15_625_000 * 15_625_000
    keep = rng.random(n) >= 0.05
    g = rng.standard_normal((n, 3)) * 1e-3 * np.sqrt(200.0)
    a = rng.standard_normal((n, 3)) * 0.01 + [0, 0, 9.81]
    write_imu_bag(tmp_path / "b", "/imu/data_raw", st[keep], g[keep], a[keep])
    r = run("analyze", tmp_path / "b", "--axes", "z", "--no-plot", "--out", tmp_path / "o")
    assert r.returncode == 0, r.stderr
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    (w,) = summary["warnings"]
    assert "cannot be read off them" in w and "Hz may be off" in w and "stamp the messages with the sensor's clock" in w
    assert f"warning: {w}" in r.stderr


def test_a_bag_moving_throughout_says_the_static_check_took_every_sample_for_motion(tmp_path):
    # a gyro turning back and forth at 1 Hz for the whole record: the static check cut every
    # sample, and the empty rest was refused with "its header stamps do not advance (all 0 equal)"
    rng = np.random.default_rng(44)
    n = 60_000
    g = rng.standard_normal((n, 3)) * 0.01
    g[:, 2] += np.sin(2 * np.pi * np.arange(n) / 200.0)
    a = rng.standard_normal((n, 3)) * 0.01 + [0, 0, 9.81]
    write_imu_bag(tmp_path / "b", "/imu/data_raw", 1_700_000_000_000_000_000 + np.arange(n, dtype=np.int64) * 5_000_000,
                  g, a)
    r = run("analyze", tmp_path / "b", "--axes", "z", "--no-plot", "--out", tmp_path / "o")
    assert r.returncode == 2 and "Traceback" not in r.stderr
    (line,) = r.stderr.strip().splitlines()
    assert line.startswith("error: /imu/data_raw: the static check took all 60000 samples for motion")
    assert line.endswith("— record the IMU still") and not (tmp_path / "o" / "summary.json").exists()


def test_samples_published_on_a_faster_timer_are_analysed_at_the_sensors_rate(tmp_path):
    # the latest 100 Hz sample published on a 250 Hz timer (runs of 2 and 3), as a file at
    # --rate 250: analysed at 250 Hz, N 6 % low outside its interval; as a bag, refused
    rng = np.random.default_rng(45)
    n, n_true = 180_000, 1e-3
    y = rng.standard_normal((n, 3)) * n_true * np.sqrt(100.0)
    idx = np.floor(np.arange(450_000) / 2.5 + 1e-9).astype(int)
    np.save(tmp_path / "timer.npy", y[idx, 2])
    r = run("analyze", tmp_path / "timer.npy", "--units", "rad/s", "--rate", 250, "--no-plot", "--out", tmp_path / "f")
    assert r.returncode == 0, r.stderr
    assert "for 2 or 3 messages in a row (2.5 on average" in r.stderr and "analysed at 100 Hz" in r.stderr
    assert n_of(tmp_path / "f") == pytest.approx(n_true, rel=0.01)
    a = rng.standard_normal((n, 3))[idx] * 0.01 + [0, 0, 9.81]
    write_imu_bag(tmp_path / "b", "/imu/data_raw", 1_700_000_000_000_000_000 + np.arange(450_000, dtype=np.int64) * 4_000_000,
                  y[idx], a)
    r = run("analyze", tmp_path / "b", "--axes", "z", "--no-plot", "--out", tmp_path / "o")
    assert r.returncode == 0, r.stderr
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert summary["sample_rate_hz"] == pytest.approx(100.0, rel=1e-6) and summary["used"]["samples"] == n
    assert summary["axes"]["gyro_z"]["terms"]["angle_random_walk"]["value"] == pytest.approx(n_true, rel=0.01)


def test_explicit_taus_shorter_than_one_sample_or_beyond_the_record_are_refused(tmp_path):
    # --taus 0.001 at 100 Hz was raised to one sample and written as a 0.01 s row, unsaid
    np.save(tmp_path / "y.npy", 1e-3 * np.random.default_rng(0).standard_normal(20_000))
    for taus, said in [("0.001,1", "tau 0.001 s is shorter than this record's sample period 0.01 s"),
                       ("0.005,1", "tau 0.005 s is shorter than this record's sample period 0.01 s"),
                       ("1,150", "tau 150 s is beyond the longest tau 100 s")]:
        out = tmp_path / taus.replace(",", "_")
        line = one_error_line(run("analyze", tmp_path / "y.npy", "--units", "rad/s", "--rate", 100, "--taus", taus,
                                  "--out", out, "--no-plot"))
        assert said in line, line
        assert not out.exists() or not any(out.iterdir())
    # a tau of one sample or more is rounded to whole samples, as the help says
    r = run("analyze", tmp_path / "y.npy", "--units", "rad/s", "--rate", 100, "--taus", "0.013,0.5",
            "--out", tmp_path / "ok", "--no-plot")
    assert r.returncode == 0, r.stderr
    rows = np.loadtxt(tmp_path / "ok" / "allan.csv", delimiter=",", skiprows=1)
    assert list(rows[:, 0]) == [0.01, 0.5]


def test_a_stuck_output_in_a_bag_and_a_file_is_a_gap_said_in_one_warning(tmp_path):
    # a serial link that stalled for 20 s while the driver republished its last sample, and a
    # driver that zero-filled the last 200 s of a file: analysed as samples, N came out 8.7 %
    # low with an interval 0.3 % wide (the file, by hand)
    n, dens = 120_000, 0.05 / np.sqrt(100.0)
    st, g, a = six_axis(n, seed=41)
    g, a = g * (dens * 10.0 / 0.01), a + [0.0, 0.0, 9.81]
    g[60_001:62_000], a[60_001:62_000] = g[60_000], a[60_000]
    write_imu_bag(tmp_path / "b", "/imu/data_raw", st, g, a)
    r = run("analyze", tmp_path / "b", "--axes", "z", "--out", tmp_path / "o", "--no-plot")
    assert r.returncode == 0, r.stderr
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    said = [w for w in summary["warnings"] if "stayed at one value in every channel" in w]
    assert len(said) == 1 and "1999 repeats were dropped as gaps" in said[0], summary["warnings"]
    assert summary["used"]["stuck_dropped"] == 1999 and summary["timing_check"]["gaps"] == 1
    assert "1999 repeats of a stuck output" in r.stdout
    assert n_of(tmp_path / "o" / "gyro_z") == pytest.approx(dens, rel=0.02)
    # a file whose last sixth is zeros
    y = np.random.default_rng(42).standard_normal(n) * dens * 10.0
    y[100_000:] = 0.0
    np.save(tmp_path / "y.npy", y)
    r = run("analyze", tmp_path / "y.npy", "--units", "rad/s", "--rate", 100, "--out", tmp_path / "f", "--no-plot")
    assert r.returncode == 0, r.stderr
    assert "19999 repeats were dropped as gaps" in r.stderr and r.stderr.count("warning:") == 1, r.stderr
    doc = json.loads((tmp_path / "f" / "model.json").read_text())
    assert doc["n_samples"] == 100_001
    lo, hi = doc["terms"]["angle_random_walk"]["ci68"]
    assert lo * 0.99 < dens < hi * 1.01
    # compare needs gap-free samples: it names what made the gap (it said "0 non-finite sample(s)")
    y[100_000:] = np.random.default_rng(43).standard_normal(n - 100_000) * dens * 10.0
    y[50_000:52_000] = 0.0
    np.save(tmp_path / "m.npy", y)
    r = run("compare", tmp_path / "m.npy", "--units", "rad/s", "--rate", 100, "--out", tmp_path / "c", "--no-plot")
    lines = r.stderr.splitlines()         # the stuck output's warning, then the refusal
    assert r.returncode == 2 and len(lines) == 2 and lines[0].startswith("warning: ") and "Traceback" not in r.stderr
    assert lines[1].startswith("error: ") and "its 1999 repeats of a stuck output leave 1 gap(s)" in lines[1], r.stderr
