"""The CRM100 driver against the emulator on a real pty, each in its own process."""

from __future__ import annotations

import math
import os
import signal
import time

import numpy as np
import pytest
from rclpy.qos import QoSProfile, ReliabilityPolicy


def collect(listener, depth: int = 50_000):
    from diagnostic_msgs.msg import DiagnosticArray
    from sensor_msgs.msg import Imu, Temperature

    got = {"imu": [], "arrival": [], "temp": [], "diag": []}
    qos = QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE)
    listener.create_subscription(Imu, "imu/data_raw", lambda m: (got["imu"].append(m),
                                                                  got["arrival"].append(time.time())), qos)
    listener.create_subscription(Temperature, "imu/temperature", got["temp"].append, 10)
    listener.create_subscription(DiagnosticArray, "/diagnostics",
                                 lambda m: got["diag"].append({kv.key: kv.value for kv in m.status[0].values}
                                                              | {"_level": m.status[0].level}), 10)
    return got


def start_driver(spawn, listener, port, *params: str):
    drv = spawn("driver", "gyro_allan.nodes.crm100_driver", "--ros-args", "-p", f"port:={port}", *params)
    listener.spin_for(15.0, until=lambda: listener.count_publishers("imu/data_raw") > 0)
    assert listener.count_publishers("imu/data_raw") > 0, drv.text()
    listener.spin_for(0.5)
    return drv


def test_1_khz_for_10_s_with_zero_loss_and_the_specified_fields(spawn, listener, tmp_path):
    got = collect(listener)
    port = tmp_path / "ttyCRM"
    drv = start_driver(spawn, listener, port, "-p", "rate_hz:=1000.0", "-p", "noise_stddev_rad_s:=0.01",
                       "-p", "frame_id:=gyro_link")
    emu = spawn("emulator", "gyro_allan.emulator", "--link", str(port), "--rate-hz", "1000", "--speed", "1",
                "--duration-s", "10", "--record", str(tmp_path / "sent.npz"), "--range-dps", "300")
    done = None
    deadline = time.monotonic() + 40
    while time.monotonic() < deadline and done is None:
        listener.spin_for(0.2)
        ev = emu.events("done")
        done = ev[0] if ev else None
    assert done is not None, emu.text()
    listener.spin_for(10.0, until=lambda: len(got["imu"]) >= done["frames_sent"])
    listener.spin_for(1.5)
    assert done["frames_sent"] == 10_000 - done["frames_unattached"] >= 9_000
    assert len(got["imu"]) == done["frames_sent"], f"frames lost: {got['diag'][-1]}"
    sent = np.load(tmp_path / "sent.npz")
    rates = np.array([m.angular_velocity.z for m in got["imu"]])
    np.testing.assert_allclose(rates, sent["rate_rad_s"][-rates.size:], rtol=0, atol=1e-12)
    m = got["imu"][0]
    assert m.header.frame_id == "gyro_link"
    assert m.angular_velocity.x == 0.0 and m.angular_velocity.y == 0.0
    assert m.orientation_covariance[0] == -1.0 and m.linear_acceleration_covariance[0] == -1.0
    cov = np.array(m.angular_velocity_covariance).reshape(3, 3)
    np.testing.assert_allclose(np.diag(cov), [1e6, 1e6, 1e-4])
    assert np.count_nonzero(cov - np.diag(np.diag(cov))) == 0
    stamps = np.array([x.header.stamp.sec + x.header.stamp.nanosec * 1e-9 for x in got["imu"]])
    steps = np.diff(stamps)
    assert np.all(steps > 0) and abs(np.median(steps) - 1e-3) < 1e-5     # device clock, 1 kHz
    # 0.35 deg/s bias by default, in rad/s: the mean proves the unit
    assert np.mean(rates) == pytest.approx(math.radians(0.35), abs=2e-4)
    assert got["temp"] and got["temp"][0].temperature == pytest.approx(25.0, abs=0.2)
    last = got["diag"][-1]
    assert int(last["frames"]) == done["frames_sent"] and int(last["counter_gaps"]) == 0
    # rate_hz agrees with the bridge's own counter over its clock: no warning
    assert abs(float(next(d for d in reversed(got["diag"]) if d["device_rate_hz"] != "unknown")["device_rate_hz"])
               - 1000.0) < 1.0
    assert "samples at" not in drv.text()
    assert drv.alive()


def test_a_rate_hz_that_is_not_the_bridges_is_a_warning_naming_the_rate_to_set(spawn, listener, tmp_path):
    from diagnostic_msgs.msg import DiagnosticStatus

    got = collect(listener)
    port = tmp_path / "ttyCRM"
    drv = start_driver(spawn, listener, port)                     # rate_hz 100, the default
    # the bridge samples at 200 Hz; at 3x real time, so the check must use the bridge's clock, not the wall's
    emu = spawn("emulator", "gyro_allan.emulator", "--link", str(port), "--rate-hz", "200", "--speed", "3",
                "--duration-s", "30")
    listener.spin_for(20.0, until=lambda: any(d["_level"] == DiagnosticStatus.WARN for d in got["diag"]))
    warn = [d for d in got["diag"] if d["_level"] == DiagnosticStatus.WARN]
    assert warn, (got["diag"][-3:], drv.text()[-2000:])
    assert abs(float(warn[-1]["device_rate_hz"]) - 200.0) < 1.0
    assert float(warn[-1]["frame_rate_hz"]) > 400.0                  # the wall's rate is 3x the bridge's
    lines = [ln for ln in drv.text().splitlines() if "samples at" in ln]
    assert len(lines) == 1 and "samples at 200 Hz" in lines[0] and "set rate_hz:=200" in lines[0], lines
    emu.stop()
    assert drv.alive()


def test_a_megabyte_of_garbage_loses_no_frame_and_is_counted(spawn, listener, tmp_path):
    got = collect(listener)
    port = tmp_path / "ttyCRM"
    drv = start_driver(spawn, listener, port, "-p", "rate_hz:=1000.0")
    # speed 1.5: the emulator waits for the reader (no pty overrun), so any loss is the driver's
    emu = spawn("emulator", "gyro_allan.emulator", "--link", str(port), "--rate-hz", "1000", "--speed", "1.5",
                "--duration-s", "12", "--garbage-bytes", "1000000")
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not emu.events("done"):
        listener.spin_for(0.2)
    done = emu.wait_event("done", 1)
    assert done["garbage_bytes"] == 1_000_000
    listener.spin_for(20.0, until=lambda: len(got["imu"]) >= done["frames_sent"])
    listener.spin_for(1.5)
    assert len(got["imu"]) == done["frames_sent"], got["diag"][-1]
    last = got["diag"][-1]
    assert 1_000_000 <= int(last["junk_bytes"]) <= 1_000_000 + 100
    assert int(last["frames"]) == done["frames_sent"]
    assert drv.alive()


def test_ten_unplug_replug_cycles_resume_within_2_s_each(spawn, listener, tmp_path):
    got = collect(listener)
    port = tmp_path / "ttyCRM"
    drv = start_driver(spawn, listener, port)
    emu = spawn("emulator", "gyro_allan.emulator", "--link", str(port), "--rate-hz", "100", "--speed", "1",
                "--duration-s", "32", "--disconnects", "10", "--disconnect-every-s", "2.5",
                "--disconnect-for-s", "0.5")
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not emu.events("done"):
        listener.spin_for(0.2)
    listener.spin_for(1.0)
    reconnects = emu.events("reconnect")
    assert len(reconnects) == 10, emu.text()
    arrival = np.array(got["arrival"])
    for ev in reconnects:
        after = arrival[arrival > ev["wall_s"]]
        assert after.size and after[0] - ev["wall_s"] < 2.0, f"no data within 2 s of reconnect {ev['n']}"
    assert drv.alive()
    assert int(got["diag"][-1]["reconnects"]) == 10
    # one log line per outage, not one per retry: ten cycles and the emulator's exit
    assert drv.text().count("lost") == 11


def test_missing_port_and_wrong_baud_give_a_clear_line_and_no_crash(spawn, listener, tmp_path):
    got = collect(listener)
    drv = start_driver(spawn, listener, tmp_path / "nothing_here")
    listener.spin_for(3.5)
    assert drv.alive()
    assert drv.text().count("cannot open serial port") == 1
    from diagnostic_msgs.msg import DiagnosticStatus
    assert got["diag"] and got["diag"][-1]["_level"] == DiagnosticStatus.ERROR
    assert got["diag"][-1]["port_open"] == "false"
    drv.stop()

    port = tmp_path / "ttyCRM"
    drv = spawn("driver_115200", "gyro_allan.nodes.crm100_driver", "--ros-args", "-p", f"port:={port}",
                "-p", "baud:=115200")
    emu = spawn("emulator", "gyro_allan.emulator", "--link", str(port), "--rate-hz", "100", "--duration-s", "6")
    emu.wait_event("done", 30)
    assert drv.alive()
    assert "check baud (configured 115200)" in drv.text()
    assert emu.events("done")[0]["scrambled_bytes"] > 0


@pytest.mark.parametrize("value", ["0.0", "-100.0", "nan"])
def test_a_rate_hz_that_is_not_a_positive_number_is_one_line_and_exit_2(spawn, tmp_path, value):
    drv = spawn("driver", "gyro_allan.nodes.crm100_driver", "--ros-args", "-p", f"port:={tmp_path / 'tty'}",
                "-p", f"rate_hz:={value}")
    assert drv.p.wait(30) == 2
    errors = [ln for ln in drv.text().splitlines() if ln.startswith("error:")]
    assert len(errors) == 1 and "rate_hz" in errors[0] and "must be a positive number" in errors[0], drv.text()
    assert "Traceback" not in drv.text()


def test_ctrl_c_while_streaming_stops_cleanly_without_publish_errors(spawn, listener, tmp_path):
    got = collect(listener)
    port = tmp_path / "ttyCRM"
    drv = start_driver(spawn, listener, port, "-p", "rate_hz:=1000")     # an integer for a float parameter
    spawn("emulator", "gyro_allan.emulator", "--link", str(port), "--rate-hz", "1000", "--speed", "1",
          "--duration-s", "60", "--range-dps", "300")
    listener.spin_for(15.0, until=lambda: len(got["imu"]) > 2000)
    assert len(got["imu"]) > 2000, drv.text()
    os.killpg(drv.p.pid, signal.SIGINT)     # the terminal's Ctrl-C, then ros2 launch's own SIGINT
    time.sleep(0.05)
    code = drv.stop()
    text = drv.text()
    assert code == 0, text
    for bad in ("reader error", "context is invalid", "Failed to publish", "Traceback"):
        assert bad not in text, text


@pytest.mark.parametrize("name, args", [
    ("driver", ["gyro_allan.nodes.crm100_driver", "--ros-args", "-p", "port:={tmp}/no_such_tty"]),
    ("recorder", ["gyro_allan.nodes.recorder", "--ros-args", "-p", "output_dir:={tmp}/rec"]),
    ("analysis", ["gyro_allan.nodes.analysis"]),
    ("emulator", ["gyro_allan.emulator", "--link", "{tmp}/ttyCRM", "--duration-s", "60"]),
])
def test_sigint_after_sigint_until_it_has_exited_still_exits_0(spawn, tmp_path, name, args):
    """Python's finalisation put SIG_DFL back: launch's SIGINT a few ms after the terminal's killed
    a process that had already stopped cleanly (exit -2, in CI). Here SIGINT comes every 2 ms until
    the process is gone, so one lands while it is on its way out."""
    proc = spawn(name, *[a.format(tmp=tmp_path) for a in args])
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline and not proc.text().strip():     # up: it has logged or emitted
        time.sleep(0.05)
    assert proc.alive(), proc.text()
    code = proc.interrupt_until_exit()
    assert code == 0, proc.text()
    assert "Traceback" not in proc.text()
