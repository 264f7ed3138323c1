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
    # the length the deciding refit saw; what arrived while it ran is kept too. The target was
    # reached in the data between the last refit short of it and that one: at 40x each second
    # a refit takes adds 40 s of data between refits (a loaded machine's refits were 150-400 s
    # of data apart, where an idle one's are 20-60 s), so the band is asked of that interval
    reached = d["targets_reached_at_s"]
    short = [p for p in progress if not p.get("targets_reached") and p["recorded_s"] < reached]
    assert short, progress
    before = max(p["recorded_s"] for p in short)
    half = next(p for p in short if p["recorded_s"] == before)["axes"]["gyro_z"]["terms"]["bias_instability"]
    print(f"reached between {before:.0f} s (+-{100 * half['half_width_relative']:.2f} %) and {reached:.0f} s "
          f"({before / planned:.2f}-{reached / planned:.2f}x the plan of {planned:.0f} s), "
          f"{d['duration_s']:.0f} s kept")          # the README's numbers (pytest -s)
    assert half["half_width_relative"] > 0.03
    assert before <= 1.4 * planned and reached >= 0.7 * planned, (before, reached, planned)
    assert d["duration_s"] >= reached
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
