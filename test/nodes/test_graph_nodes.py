"""Recorder and analysis nodes in their own processes: latched parameters, EKF push, simulated
topic, a SIGKILLed recorder, and a motion burst."""

from __future__ import annotations

import json
import math
import os
import re
import signal
import time
from pathlib import Path

import numpy as np
import pytest
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from gyro_allan.core.simulate import simulate
from gyro_allan.crm100 import crm100_truth
from gyro_allan.io.bag import write_imu_bag

def ekf_script(node: str, parameters: tuple[str, ...]) -> str:
    """A stand-in EKF node: declares the float parameters and prints every SetParameters it gets."""
    return f"""
import rclpy
from rclpy.node import Node
from rcl_interfaces.msg import SetParametersResult
rclpy.init()
n = Node({node!r})
for name in {parameters!r}:
    n.declare_parameter(name, 0.0)
def cb(params):
    for p in params:
        print(f"SET {{p.name}}={{p.value!r}}", flush=True)
    return SetParametersResult(successful=True)
n.add_on_set_parameters_callback(cb)
rclpy.spin(n)
"""


DUMMY_EKF = ekf_script("dummy_ekf", ("gyro_noise_density", "imu0_angular_velocity_variance", "gyro_z_arw_deg_sqrt_h"))


def write_z_bag(path, truth, n: int, seed: int) -> None:
    """n samples at 100 Hz of truth on the z gyro (x, y and the accelerometer zero)."""
    y = simulate(truth, n / 100.0, 100.0, np.random.default_rng(seed))
    st = 1_700_000_000_000_000_000 + np.arange(n, dtype=np.int64) * 10_000_000
    g = np.zeros((n, 3))
    g[:, 2] = y
    write_imu_bag(path, "/imu/data_raw", st, g, np.zeros((n, 3)))


def spawn_analysis(spawn, bag, out, ekf: str, entries: list[str]):
    """noise_analysis on a bag, pushing the map entries to the EKF node (retried each second)."""
    return spawn("analysis", "gyro_allan.nodes.analysis", "--ros-args", "-p", f"bag_path:={bag}",
                 "-p", f"output_dir:={out}", "-p", f"ekf_targets:=[{ekf}]",
                 "-p", "ekf_parameter_map:=[" + ",".join(f"'{e}'" for e in entries) + "]",
                 "-p", "push_retry_period_s:=1.0", "-p", "simulation_seed:=5")


def wait_for(proc, text: str, timeout: float, listener=None) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if text in proc.text():
            return
        if listener is not None:
            listener.spin_for(0.2)
        else:
            time.sleep(0.2)
    raise AssertionError(f"{text!r} not in {proc.log.name} after {timeout} s:\n{proc.text()[-3000:]}")


def test_analysis_node_latches_parameters_pushes_them_and_simulates(spawn, listener, tmp_path):
    from diagnostic_msgs.msg import DiagnosticStatus
    from sensor_msgs.msg import Imu

    from gyro_allan.core.allan import allan_deviation
    from gyro_allan.core.fit import closed_loop_fraction
    from gyro_allan.report import load_model_json

    truth = crm100_truth()
    write_z_bag(tmp_path / "static", truth, 120_000, 3)
    ana = spawn_analysis(spawn, tmp_path / "static", tmp_path / "out", "dummy_ekf",
                         ["angle_random_walk:gyro_noise_density:rad/s/sqrt(Hz)",
                          "imu_variance:imu0_angular_velocity_variance:rad2/s2",
                          "gyro_z.angle_random_walk:gyro_z_arw_deg_sqrt_h:deg/sqrt(h)",
                          "rate_random_walk:gyro_random_walk:rad/s^2/sqrt(Hz)"])
    wait_for(ana, "fitted static", 90)
    # the EKF starts after the fit: the push must be retried until it is there
    ekf = spawn("ekf", "-c", DUMMY_EKF)
    got: dict = {"params": None, "sim": [], "stamps": []}
    latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL, reliability=ReliabilityPolicy.RELIABLE)
    # a late subscriber: the fit was published before this subscription existed
    listener.create_subscription(DiagnosticStatus, "noise/parameters",
                                 lambda m: got.__setitem__("params", {kv.key: kv.value for kv in m.values}), latched)
    listener.create_subscription(Imu, "imu/simulated", lambda m: (got["sim"].append(m.angular_velocity.z),
                                                                   got["stamps"].append(time.monotonic())), 1000)
    listener.spin_for(15.0, until=lambda: got["params"] is not None)
    assert got["params"] is not None, "the late subscriber got no latched parameters"
    p = got["params"]
    assert p["axes"] == "gyro_z"      # the default axes: z, as the CRM100
    n_fit = float(p["gyro_z.angle_random_walk_rad_per_s_per_sqrtHz"])
    assert abs(n_fit / truth.coefficients["angle_random_walk"] - 1) < 0.02
    assert "gyro_z.omitted_rate_random_walk" in p and "gyro_z.bias_instability_ci68_low_rad_per_s" in p
    floor = float(p["gyro_z.bias_stability_floor_rad_per_s"])
    assert abs(floor / float(p["gyro_z.bias_instability_rad_per_s"]) - 0.6643) < 1e-3
    assert float(p["gyro_z.bias_stability_floor_tau_s"]) > 1.0
    got["sim"].clear()
    got["stamps"].clear()
    listener.spin_for(20.0)
    rate = len(got["sim"]) / (got["stamps"][-1] - got["stamps"][0])
    assert abs(rate - 100.0) < 5.0
    model = load_model_json(p["gyro_z.model_json"])
    assert closed_loop_fraction(model, allan_deviation(np.array(got["sim"]), 100.0, "octave")) >= 0.95
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and "SET gyro_z_arw_deg_sqrt_h" not in ekf.text():
        listener.spin_for(0.5)
    sent = float(ekf.text().split("SET gyro_noise_density=")[1].split()[0])
    assert abs(sent / n_fit - 1) < 1e-6
    assert "pushed 3 noise parameters to dummy_ekf" in ana.text()
    # the CRM100 has no rate random walk: not pushed, and said (the EKF keeps its own value)
    wait_for(ana, "did not push gyro_random_walk (rate_random_walk) to dummy_ekf", 10)
    # an axis-prefixed map entry, in the unit it asks for
    arw = float(ekf.text().split("SET gyro_z_arw_deg_sqrt_h=")[1].split()[0])
    assert abs(arw / (math.degrees(n_fit) * 60.0) - 1) < 1e-6
    assert "not available (attempt 1)" in ana.text()

    # imu/data: the live imu/data_raw with the fitted variance on the sensitive axis
    raw_pub = listener.create_publisher(Imu, "imu/data_raw", 10)
    live: list = []
    listener.create_subscription(Imu, "imu/data", live.append, 10)
    # wait for discovery of both ends, not a fixed 2 s: a fresh-clone CI run on a busy
    # machine once got nothing in 2 + 20 x 0.1 s
    listener.spin_for(20.0, until=lambda: raw_pub.get_subscription_count() > 0
                      and listener.count_publishers("imu/data") > 0)
    deadline = time.monotonic() + 20.0
    while not live and time.monotonic() < deadline:
        m = Imu()
        m.angular_velocity.z = 0.01
        m.angular_velocity_covariance[0] = 1e6
        raw_pub.publish(m)
        listener.spin_for(0.1, until=lambda: bool(live))
    assert live, "nothing on imu/data"
    assert live[0].angular_velocity.z == 0.01 and live[0].angular_velocity_covariance[0] == 1e6
    assert abs(live[0].angular_velocity_covariance[8] / float(p["gyro_z.imu_angular_velocity_variance_rad2_s2"]) - 1) < 1e-6

    # ~/analyze on demand answers through std_srvs/Trigger
    from std_srvs.srv import Trigger
    client = listener.create_client(Trigger, "/noise_analysis/analyze")
    assert client.wait_for_service(timeout_sec=10)
    future = client.call_async(Trigger.Request())
    listener.spin_for(10.0, until=future.done)
    assert future.result().success and "started" in future.result().message


MARKOV_EKF = ekf_script("gm_ekf", ("bias_sd", "bias_tc", "gm_sd", "gm_tc", "noise_density"))


def test_a_markov_bias_reaches_the_parameters_the_ekf_push_and_the_simulation(spawn, listener, tmp_path):
    """An N + Gauss-Markov gyro (sd 1e-3 rad/s, T_c 5 s): the fitted Markov term, its T_c and the EKF
    summary on noise/parameters, (sd, T_c) pushed as one axis' pair, imu/simulated inside its band."""
    from diagnostic_msgs.msg import DiagnosticStatus
    from sensor_msgs.msg import Imu

    from gyro_allan.core.allan import allan_deviation
    from gyro_allan.core.fit import closed_loop_fraction
    from gyro_allan.core.model import NoiseModel
    from gyro_allan.report import load_model_json

    truth = NoiseModel({"angle_random_walk": 1e-4, "markov_1": 1e-3}, parameters={"markov_1": 5.0})
    write_z_bag(tmp_path / "gm", truth, 120_000, 2)
    ana = spawn_analysis(spawn, tmp_path / "gm", tmp_path / "out", "gm_ekf",
                         ["markov_1:bias_sd:rad/s", "markov_1_correlation_time:bias_tc:s", "bias_gm_sd:gm_sd:rad/s",
                          "bias_gm_correlation_time:gm_tc:s", "white_noise_density:noise_density:rad/s/sqrt(Hz)"])
    ekf = spawn("ekf", "-c", MARKOV_EKF)
    wait_for(ana, "fitted gm", 180)
    got: dict = {"params": None, "sim": []}
    latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL, reliability=ReliabilityPolicy.RELIABLE)
    listener.create_subscription(DiagnosticStatus, "noise/parameters",
                                 lambda m: got.__setitem__("params", {kv.key: kv.value for kv in m.values}), latched)
    listener.create_subscription(Imu, "imu/simulated", lambda m: got["sim"].append(m.angular_velocity.z), 1000)
    listener.spin_for(15.0, until=lambda: got["params"] is not None)
    p = got["params"]
    assert p is not None, "no latched parameters"
    assert p["gyro_z.selection_chosen"] == "N+M1", p.get("gyro_z.selection_chosen")
    sd = float(p["gyro_z.markov_1_rad_per_s"])
    tc = float(p["gyro_z.markov_1_correlation_time_s"])
    assert abs(sd / 1e-3 - 1) < 0.2 and abs(tc / 5.0 - 1) < 0.3, (sd, tc)
    assert float(p["gyro_z.markov_1_ci68_low_rad_per_s"]) < sd < float(p["gyro_z.markov_1_ci68_high_rad_per_s"])
    assert p["gyro_z.ekf_bias_gm_source"] == "markov_1 fit"
    assert float(p["gyro_z.ekf_bias_gm_correlation_time_s"]) == pytest.approx(tc, rel=1e-8)
    doc = json.loads(Path(p["gyro_z.model_json"]).read_text())
    lo, hi = doc["terms"]["markov_1"]["correlation_time_s_ci68"]
    assert lo < tc < hi and hi / lo < 2.0, (lo, hi)     # an interval, not a point or decades

    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and ekf.text().count("SET ") < 5:
        listener.spin_for(0.5)
    sent = {line.split("=")[0][4:]: float(line.split("=")[1]) for line in ekf.text().splitlines()
            if line.startswith("SET ")}
    assert sent["bias_sd"] == pytest.approx(sd, rel=1e-6) and sent["bias_tc"] == pytest.approx(tc, rel=1e-6)
    assert sent["gm_sd"] == pytest.approx(sd, rel=1e-6) and sent["gm_tc"] == pytest.approx(tc, rel=1e-6)
    assert sent["noise_density"] == pytest.approx(float(p["gyro_z.angle_random_walk_rad_per_s_per_sqrtHz"]), rel=1e-6)

    got["sim"].clear()
    listener.spin_for(40.0, until=lambda: len(got["sim"]) >= 3000)
    assert len(got["sim"]) >= 3000, len(got["sim"])
    model = load_model_json(p["gyro_z.model_json"])
    assert "markov_1" in model.names and model.parameters["markov_1"] == pytest.approx(tc, rel=1e-8)
    assert closed_loop_fraction(model, allan_deviation(np.array(got["sim"]), 100.0, "octave")) >= 0.95


def start_stream(spawn, tmp_path, *emulator_args, speed="5"):
    port = tmp_path / "tty"
    drv = spawn("driver", "gyro_allan.nodes.crm100_driver", "--ros-args", "-p", f"port:={port}",
                "-p", "timestamp_source:=device_unanchored", "-p", "range_dps:=75.0")
    # the delay lets discovery match the driver and the recorder before the first frame
    emu = spawn("emulator", "gyro_allan.emulator", "--link", str(port), "--rate-hz", "100", "--speed", speed,
                "--range-dps", "75", "--start-delay-s", "3", *emulator_args)
    return drv, emu


def test_recorder_killed_with_sigkill_restarts_and_loses_at_most_a_second(spawn, listener, tmp_path):
    from diagnostic_msgs.msg import DiagnosticArray
    from sensor_msgs.msg import Imu

    from gyro_allan.io.bag import read_imu
    from gyro_allan.recording import read_recording, segments

    out = tmp_path / "rec"
    stamps: list[int] = []
    listener.create_subscription(Imu, "imu/data_raw", lambda m: stamps.append(
        m.header.stamp.sec * 10**9 + m.header.stamp.nanosec), QoSProfile(depth=5000))
    rec = spawn("recorder", "gyro_allan.nodes.recorder", "--ros-args", "-p", f"output_dir:={out}",
                "-p", "target_duration_s:=100000.0")
    wait_for(rec, "recording imu/data_raw", 30)
    # real time, as a sensor streams: the flush period is wall time, so at S x real time a
    # SIGKILL may lose S s of data (the recorder's docstring); at 2x the 1 s bound held only
    # when the kill fell early in a flush period (CI: 1.24 s of data lost, 0.62 s of wall time)
    drv, emu = start_stream(spawn, tmp_path, "--duration-s", "100000", speed="1")
    listener.spin_for(12.0)
    os.killpg(rec.p.pid, signal.SIGKILL)
    rec.p.wait(5)
    last_seen_at_kill = stamps[-1]
    recorded: list[int] = []          # the recorder's own sample count over every run, each second
    listener.create_subscription(DiagnosticArray, "/diagnostics", lambda m: recorded.extend(
        int(v.value) for s in m.status if s.name == "gyro_allan: imu_recorder" for v in s.values
        if v.key == "samples"), 10)
    rec2 = spawn("recorder2", "gyro_allan.nodes.recorder", "--ros-args", "-p", f"output_dir:={out}",
                 "-p", "target_duration_s:=100000.0")
    wait_for(rec2, "earlier segment(s)", 30, listener)
    resumed = int(re.search(r"of data \((\d+) samples", rec2.text()).group(1))
    # 6 s of data in the new segment, however long discovery matches the restarted recorder
    # with the driver (under a full suite's load a fixed 8 s of spin once left 4.9 s of data)
    listener.spin_for(40.0, until=lambda: bool(recorded) and recorded[-1] >= resumed + 600)
    assert recorded and recorded[-1] >= resumed + 600, (resumed, recorded[-5:], rec2.text()[-2000:])
    rec2.stop()
    series, info = read_recording(out, "imu/data_raw")
    assert len(info["files"]) == 2
    first_segment_end = load_recording_segment_end(out)
    # everything up to one flush period (1 s) before the kill is on disk, but what reached this
    # listener and not yet the recorder, or came while the last flush ran (allowed: 0.25 s)
    assert last_seen_at_kill - first_segment_end <= int(1.25e9), (last_seen_at_kill - first_segment_end) * 1e-9
    # both runs recorded (the second until its own count rose by 6 s), and the analysis reads both
    sizes = [read_imu(seg, "/imu/data_raw").stamp_ns.size for seg in segments(out)]
    assert min(sizes) >= 100 * 5 and series.stamp_ns.size == sum(sizes), sizes


def load_recording_segment_end(out) -> int:
    from gyro_allan.io.bag import read_imu
    from gyro_allan.recording import segments
    return int(read_imu(segments(out)[0], "/imu/data_raw").stamp_ns[-1])


def test_a_motion_burst_is_flagged_and_excluded(spawn, listener, tmp_path):
    from gyro_allan.recording import read_recording

    out = tmp_path / "rec"
    rec = spawn("recorder", "gyro_allan.nodes.recorder", "--ros-args", "-p", f"output_dir:={out}",
                "-p", "target_duration_s:=60.0")
    wait_for(rec, "recording imu/data_raw", 30)
    start_stream(spawn, tmp_path, "--duration-s", "90", "--motion", "20:3:5")
    wait_for(rec, "target reached", 60, listener)
    q = json.loads((out / "quality.json").read_text())
    assert len(q["motion_intervals_ns"]) == 1
    a, b = q["motion_intervals_ns"][0]
    assert abs((b - a) * 1e-9 - 3.0) < 0.05
    assert abs((a - q["first_stamp_ns"]) * 1e-9 - 20.0) < 0.05
    assert "motion at stamp" in rec.text()
    series, info = read_recording(out, "imu/data_raw")
    # the 3 s burst at 100 Hz and recording.MOTION_PAD_S (1 s) more on each side
    assert abs(info["motion_samples_excluded"] - 500) <= 2
    assert series.timing["gaps"] >= 1        # the excluded interval is a gap, not stitched over
    # memory stays one flush of messages plus the live curves (the design point is hours;
    # bounded by construction: core.live keeps (2 exact_m + 1) floats per level). The live
    # fit and live_allan.png load scipy and matplotlib once: 244 MB measured here, against
    # about 150 MB before the live curve
    rss_mb = int(next(x for x in open(f"/proc/{rec.p.pid}/status") if x.startswith("VmRSS")).split()[1]) / 1024
    assert rss_mb < 300, f"recorder RSS {rss_mb:.0f} MB"


def test_an_unwritable_output_dir_is_one_clear_line_and_no_crash(spawn, listener, tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("not a directory")
    rec = spawn("recorder", "gyro_allan.nodes.recorder", "--ros-args", "-p", f"output_dir:={blocker / 'rec'}")
    wait_for(rec, "choose a writable output_dir", 30, listener)
    listener.spin_for(1.0)
    assert rec.alive()
    assert "Traceback" not in rec.text()


def test_a_bad_parameter_map_is_refused_at_start_in_one_line(spawn):
    ana = spawn("analysis", "gyro_allan.nodes.analysis", "--ros-args",
                "-p", "ekf_parameter_map:=['bias_instability:gyro_bias:deg/sqrt(h)']")
    assert ana.p.wait(30) == 2
    errors = [ln for ln in ana.text().splitlines() if ln.startswith("error:")]
    assert len(errors) == 1 and "bias_instability: rad/s, deg/h" in errors[0]
    assert "Traceback" not in ana.text()


@pytest.mark.parametrize("param, value", [("flush_period_s", "0.0"), ("live_fit_period_s", "-1.0")])
def test_a_recorder_period_that_is_not_positive_is_one_line_and_exit_2(spawn, tmp_path, param, value):
    rec = spawn("recorder", "gyro_allan.nodes.recorder", "--ros-args", "-p", f"output_dir:={tmp_path / 'rec'}",
                "-p", f"{param}:={value}")
    assert rec.p.wait(30) == 2
    errors = [ln for ln in rec.text().splitlines() if ln.startswith("error:")]
    assert len(errors) == 1 and f"{param} {float(value)} must be > 0" in errors[0], rec.text()
    assert "Traceback" not in rec.text() and not (tmp_path / "rec").exists()


def test_the_parameter_map_takes_axis_prefixed_terms_and_refuses_axes_not_analysed():
    import pytest

    from gyro_allan.errors import GyroAllanError
    from gyro_allan.nodes.analysis import parse_parameter_map

    keys = ["gyro_x", "gyro_y", "gyro_z", "accel_x", "accel_y", "accel_z"]
    got = parse_parameter_map(["gyro_x.angle_random_walk:gx:rad/s/sqrt(Hz)",
                               "accel_z.velocity_random_walk:az:m/s^2/sqrt(Hz)",
                               "accel_y.imu_variance:ay_var:m2/s4",
                               "rate_random_walk:k:rad/s^2/sqrt(Hz)"], keys)
    assert got == [("gyro_x", "angle_random_walk", "gx", "rad/s/sqrt(Hz)"),
                   ("accel_z", "velocity_random_walk", "az", "m/s^2/sqrt(Hz)"),
                   ("accel_y", "imu_variance", "ay_var", "m2/s4"),
                   (None, "rate_random_walk", "k", "rad/s^2/sqrt(Hz)")]
    with pytest.raises(GyroAllanError, match="not analysed"):
        parse_parameter_map(["gyro_x.angle_random_walk:gx:rad/s/sqrt(Hz)"], ["gyro_z"])
    with pytest.raises(GyroAllanError, match="must be"):
        parse_parameter_map(["accel_x.angle_random_walk:gx:rad/s/sqrt(Hz)"], keys)   # a gyro name on an accel axis


def test_a_correlation_time_without_an_axis_comes_with_its_amplitude_from_one_axis():
    from types import SimpleNamespace

    from gyro_allan.nodes.analysis import NoiseAnalysis, parse_parameter_map

    def doc(sd, tc):
        return {"terms": {"markov_1": {"value": sd, "correlation_time_s": tc}},
                "ekf": {"bias_gm_sd": sd, "bias_gm_correlation_time_s": tc, "white_noise_density": sd / 10}}

    # x has the larger sd, z the longer T_c: the pushed pair is x's, never (x's sd, z's T_c)
    node = SimpleNamespace(docs={"gyro_x": doc(2e-3, 3.0), "gyro_z": doc(1e-3, 50.0)})
    node._push_value = lambda key, term, unit: NoiseAnalysis._push_value(node, key, term, unit)
    assert node._push_value(None, "markov_1", "rad/s") == 2e-3
    assert node._push_value(None, "markov_1_correlation_time", "s") == 3.0
    assert node._push_value(None, "bias_gm_correlation_time", "s") == 3.0
    assert node._push_value("gyro_z", "bias_gm_correlation_time", "s") == 50.0
    assert node._push_value(None, "bias_gm_sd", "deg/h") == pytest.approx(math.degrees(2e-3) * 3600)
    assert node._push_value(None, "sinusoid_frequency", "Hz") is None       # not fitted: not pushed
    assert parse_parameter_map(["gyro_z.markov_1_correlation_time:tc:s", "sinusoid_frequency:f:Hz"],
                               ["gyro_z"]) == [("gyro_z", "markov_1_correlation_time", "tc", "s"),
                                               (None, "sinusoid_frequency", "f", "Hz")]


def test_a_new_recording_replaces_the_model_everywhere_and_a_failed_one_says_so(spawn, listener, tmp_path):
    """Two analyses in one node's life: the second model replaces the first on noise/parameters,
    imu/data's covariance and imu/simulated (which kept simulating the first model before);
    a third that fails is an ERROR on noise/parameters naming whose values are still in force."""
    from diagnostic_msgs.msg import DiagnosticStatus
    from sensor_msgs.msg import Imu
    from std_msgs.msg import String

    from gyro_allan.core.model import NoiseModel

    quiet = NoiseModel({"angle_random_walk": 1e-4})
    loud = NoiseModel({"angle_random_walk": 1e-2})
    write_z_bag(tmp_path / "first", quiet, 60_000, 11)
    write_z_bag(tmp_path / "rec" / "segment_0000", loud, 60_000, 12)     # a recorder directory
    ana = spawn("analysis", "gyro_allan.nodes.analysis", "--ros-args", "-p", f"bag_path:={tmp_path / 'first'}",
                "-p", f"output_dir:={tmp_path / 'out'}", "-p", "simulation_seed:=5")
    got: dict = {"params": None, "level": None, "message": "", "sim": []}
    latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL, reliability=ReliabilityPolicy.RELIABLE)

    def on_params(m):
        got.update(params={kv.key: kv.value for kv in m.values}, level=m.level, message=m.message)
    listener.create_subscription(DiagnosticStatus, "noise/parameters", on_params, latched)
    listener.create_subscription(Imu, "imu/simulated", lambda m: got["sim"].append(m.angular_velocity.z), 1000)
    done = listener.create_publisher(String, "recording/done", latched)

    def sim_sd(seconds: float = 5.0) -> float:
        got["sim"].clear()
        listener.spin_for(seconds)
        return float(np.std(got["sim"]))

    def per_sample_sd(p) -> float:
        return math.sqrt(float(p["gyro_z.imu_angular_velocity_variance_rad2_s2"]))

    listener.spin_for(90.0, until=lambda: got["params"] is not None and len(got["sim"]) > 100)
    first = got["params"]
    assert first is not None and first["source"] == str((tmp_path / "first").resolve())
    assert abs(sim_sd() / per_sample_sd(first) - 1) < 0.1
    done.publish(String(data=json.dumps({"output_dir": str(tmp_path / "rec"), "recorded_s": 600.0})))
    listener.spin_for(90.0, until=lambda: got["params"] is not first)
    second = got["params"]
    assert second is not first and second["source"] == str((tmp_path / "rec").resolve()), ana.text()[-2000:]
    assert got["level"] == DiagnosticStatus.OK
    assert abs(per_sample_sd(second) / per_sample_sd(first) - 100) < 5
    # the simulation follows the new model (it went on with the first one's: a 100x too quiet topic)
    assert abs(sim_sd() / per_sample_sd(second) - 1) < 0.1
    done.publish(String(data=json.dumps({"output_dir": str(tmp_path / "missing"), "recorded_s": 1.0})))
    listener.spin_for(30.0, until=lambda: got["level"] == DiagnosticStatus.ERROR)
    assert got["level"] == DiagnosticStatus.ERROR, ana.text()[-2000:]
    assert got["message"].startswith(f"analysis of {tmp_path / 'missing'} failed: ")
    assert f"the values are still the previous model's ({(tmp_path / 'rec').resolve()})" in got["message"]
    p = got["params"]
    assert p["failed_source"] == str(tmp_path / "missing") and p["analysis_failed"]
    assert p["gyro_z.angle_random_walk_rad_per_s_per_sqrtHz"] == second["gyro_z.angle_random_walk_rad_per_s_per_sqrtHz"]
    assert ana.alive()


def test_a_recordings_warnings_reach_the_parameters_status(spawn, listener, tmp_path):
    """A bag whose driver publishes each 100 Hz sample twice: the analysis drops the repeats
    and warns; the warning was only logged, and noise/parameters said OK. Now it is WARN with
    the warning in its message and a warning_1 value."""
    from diagnostic_msgs.msg import DiagnosticStatus

    from gyro_allan.core.model import NoiseModel

    y = simulate(NoiseModel({"angle_random_walk": 1e-3}), 300.0, 100.0, np.random.default_rng(31))
    n = 2 * y.size
    st = 1_700_000_000_000_000_000 + np.arange(n, dtype=np.int64) * 5_000_000
    g = np.zeros((n, 3))
    g[:, 2] = np.repeat(y, 2)
    write_imu_bag(tmp_path / "held", "/imu/data_raw", st, g, np.zeros((n, 3)))
    spawn("analysis", "gyro_allan.nodes.analysis", "--ros-args", "-p", f"bag_path:={tmp_path / 'held'}",
          "-p", f"output_dir:={tmp_path / 'out'}", "-p", "publish_simulated:=false")
    got: dict = {"params": None}
    latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL, reliability=ReliabilityPolicy.RELIABLE)
    listener.create_subscription(DiagnosticStatus, "noise/parameters",
                                 lambda m: got.update(params={kv.key: kv.value for kv in m.values}, level=m.level,
                                                      message=m.message), latched)
    listener.spin_for(90.0, until=lambda: got["params"] is not None)
    p = got["params"]
    assert p is not None
    assert got["level"] == DiagnosticStatus.WARN
    assert "every sample repeats in every channel for 2 messages in a row" in p["warning_1"]
    assert p["warning_1"] in got["message"]
    assert float(p["gyro_z.sample_rate_hz"]) == 100.0
    assert abs(float(p["gyro_z.angle_random_walk_rad_per_s_per_sqrtHz"]) / 1e-3 - 1) < 0.05
