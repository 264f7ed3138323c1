"""Through the graph: emulator at 40x -> driver -> recorder with stop_when, which stops by itself."""

from __future__ import annotations

import json

import numpy as np
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from gyro_allan.core.live import EXACT_M
from gyro_allan.core.plan import required_duration
from gyro_allan.crm100 import crm100_truth
from test_graph_nodes import start_stream, wait_for


def test_the_recorder_stops_when_bias_instability_reaches_3_percent(spawn, listener, tmp_path):
    from std_msgs.msg import String

    from gyro_allan.core.allan import allan_deviation
    from gyro_allan.recording import read_recording

    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    done, progress = [], []
    listener.create_subscription(String, "recording/done", lambda m: done.append(json.loads(m.data)), latched)
    listener.create_subscription(String, "recording/progress", lambda m: progress.append(json.loads(m.data)),
                                 latched)
    out = tmp_path / "rec"
    planned = required_duration(crm100_truth(), 100.0, "bias_instability", 0.03)
    rec = spawn("recorder", "gyro_allan.nodes.recorder", "--ros-args", "-p", f"output_dir:={out}",
                "-p", "target_duration_s:=3000.0", "-p", "stop_when:=['bias_instability:3%']",
                "-p", "live_fit_period_s:=10.0", "-p", "subscriber_depth:=20000",
                # at 40x a 1 s flush is 40 s of data: a quarter second keeps the stop within 10 s
                "-p", "flush_period_s:=0.25")
    wait_for(rec, "recording imu/data_raw", 30)
    start_stream(spawn, tmp_path, "--duration-s", "3000", speed="40")
    listener.spin_for(120.0, until=lambda: bool(done))
    assert done, rec.text()[-3000:]
    d = done[-1]
    assert d["reason"] == "targets reached", d
    # the length the deciding refit saw; what arrived while it ran is kept too (at 40x each
    # second of fitting adds 40 s of data, more on a loaded machine)
    print(f"reached at {d['targets_reached_at_s']:.0f} s ({d['targets_reached_at_s'] / planned:.2f}x the plan of "
          f"{planned:.0f} s), {d['duration_s']:.0f} s kept")          # the README's numbers (pytest -s)
    assert 0.7 <= d["targets_reached_at_s"] / planned <= 1.4, (d["targets_reached_at_s"], planned)
    assert d["duration_s"] >= d["targets_reached_at_s"]
    listener.spin_for(3.0, until=lambda: any(p.get("final") for p in progress))
    final = next(p for p in progress if p.get("final"))
    b = final["axes"]["gyro_z"]["terms"]["bias_instability"]
    assert b["reached"] and b["half_width_relative"] <= 0.03 and final["targets_reached"]
    assert (out / "live_allan.png").stat().st_size > 10_000
    # the live curve at the end is the batch curve of the same recording at every exact tau
    series, _ = read_recording(out, "imu/data_raw")
    ref = allan_deviation(series.gyro_rad_s[:, 2], series.sample_rate_hz, "octave",
                          segments=series.timing["segments"])
    curve = final["curves"]["gyro_z"]
    tau, adev = np.array(curve["tau_s"]), np.array(curve["adev"])
    exact = np.round(tau * 100.0).astype(int) <= EXACT_M
    np.testing.assert_allclose(tau, ref.tau_s[:tau.size], rtol=1e-12)
    np.testing.assert_allclose(adev[exact], ref.adev[:tau.size][exact], rtol=1e-9)
    assert np.all(np.abs(adev[~exact] / ref.adev[:tau.size][~exact] - 1) < 0.02)
    assert "every stop_when target is reached" in rec.text()
