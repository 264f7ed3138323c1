"""Recordings that survive faults: a recorder SIGKILLed twice during a motion-burst stream, and a
bridge unplugged three times at 10x; `gyro-allan analyze REC_DIR` must use (nearly) every
recorded sample and find the gap-free record's N and B."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time

import numpy as np
from test_graph_nodes import start_stream, wait_for

from gyro_allan.core.allan import allan_deviation
from gyro_allan.core.fit import fit_noise_model
from gyro_allan.crm100 import scale_lsb_per_dps
from gyro_allan.io.bag import read_imu
from gyro_allan.recording import segments

RATE_HZ = 100.0


def _quality(out) -> dict:
    try:
        return json.loads((out / "quality.json").read_text())
    except (OSError, ValueError):
        return {}


def _wait_samples(out, n: int, timeout: float, procs) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if _quality(out).get("samples", 0) >= n:
            return
        for p in procs:
            assert p.alive(), p.text()[-2000:]
        time.sleep(0.2)
    raise AssertionError(f"the recording did not reach {n} samples in {timeout} s: {_quality(out)}")


def _reference(sent_npz, cut: list[tuple[int, int]]) -> dict:
    """N and B (with 68 % intervals) of everything the emulator sent, gap-free but for ``cut``."""
    d = np.load(sent_npz)
    order = np.argsort(d["counter"])
    y = np.radians(d["rate_lsb"][order] / scale_lsb_per_dps(75.0))
    edges = [0] + [x for ab in cut for x in ab] + [y.size]
    segs = [(a, b) for a, b in zip(edges[::2], edges[1::2]) if b > a]
    fit = fit_noise_model(allan_deviation(y, RATE_HZ, "octave", segments=segs))
    return {k: (v.value, v.ci68) for k, v in fit.estimates.items()}


def _analyze(out, where) -> tuple[dict, dict, str]:
    r = subprocess.run([sys.executable, "-m", "gyro_allan.cli", "analyze", str(out), "--out", str(where),
                        "--axes", "z", "--no-plot"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    model = json.loads((where / "gyro_z" / "model.json").read_text())
    summary = json.loads((where / "summary.json").read_text())
    return model, summary, r.stdout


def _on_disk(out) -> int:
    return sum(read_imu(s, "/imu/data_raw").stamp_ns.size for s in segments(out))


def _within(model: dict, ref: dict, names=("angle_random_walk", "bias_instability")) -> None:
    for name in names:
        got = model["terms"][name]["value"]
        value, (lo, hi) = ref[name]
        assert lo <= got <= hi, f"{name}: {got:.4g} outside the gap-free record's [{lo:.4g}, {hi:.4g}]"


def test_recorder_killed_twice_during_a_motion_stream_loses_nothing_it_committed(spawn, tmp_path):
    out = tmp_path / "rec"
    sent = tmp_path / "sent.npz"
    args = ("--ros-args", "-p", f"output_dir:={out}", "-p", "target_duration_s:=100000.0")
    rec = spawn("recorder", "gyro_allan.nodes.recorder", *args)
    wait_for(rec, "recording imu/data_raw", 30)
    # 30 min of device time at 20x, with a 5 s motion burst at 600 s
    drv, emu = start_stream(spawn, tmp_path, "--duration-s", "1800", "--motion", "600:5:5", "--record", str(sent),
                            speed="20")
    _wait_samples(out, 40_000, 120, [rec, drv])
    os.killpg(rec.p.pid, signal.SIGKILL)
    rec.p.wait(5)
    rec2 = spawn("recorder2", "gyro_allan.nodes.recorder", *args)
    wait_for(rec2, "earlier segment(s)", 30)
    _wait_samples(out, 110_000, 120, [rec2, drv])
    os.killpg(rec2.p.pid, signal.SIGKILL)
    rec2.p.wait(5)
    rec3 = spawn("recorder3", "gyro_allan.nodes.recorder", *args)
    wait_for(rec3, "earlier segment(s)", 30)
    emu.wait_event("done", 200)
    time.sleep(3.0)                       # the last flush
    assert rec3.stop() == 0
    assert "resuming at" in rec3.text()

    q = _quality(out)
    disk = _on_disk(out)
    # quality.json describes the whole recording: every sample on disk, all three runs, the burst
    assert q["samples"] == disk and q["runs"] == 3 and len(segments(out)) == 3
    assert q["gaps"] >= 2
    assert len(q["motion_intervals_ns"]) == 1
    a, b = q["motion_intervals_ns"][0]
    assert abs((b - a) * 1e-9 - 5.0) < 0.1

    model, summary, text = _analyze(out, tmp_path / "an")
    used = summary["used"]
    assert "motion samples" in text and f"in {used['segments']} uniform segment(s)" in text
    # the 5 s burst and recording.MOTION_PAD_S (1 s) more on each side
    assert abs(used["motion_samples_excluded"] - 700) <= 10
    # the analysis uses every recorded sample but the motion: >= 95 % of what is on disk
    assert model["duration_s"] * RATE_HZ >= 0.95 * disk, (model["duration_s"], disk)
    assert used["samples"] == disk - used["motion_samples_excluded"]
    assert abs(summary["sample_rate_hz"] - RATE_HZ) < 1e-3
    # the gap-free truth: everything the emulator sent, only the motion cut out
    start = int(round(599 * RATE_HZ))
    _within(model, _reference(sent, [(start, start + 700)]))


def test_three_disconnects_at_10x_keep_the_sample_rate_and_the_noise(spawn, tmp_path):
    out = tmp_path / "rec"
    sent = tmp_path / "sent.npz"
    rec = spawn("recorder", "gyro_allan.nodes.recorder", "--ros-args", "-p", f"output_dir:={out}",
                "-p", "target_duration_s:=100000.0")
    wait_for(rec, "recording imu/data_raw", 30)
    drv, emu = start_stream(spawn, tmp_path, "--duration-s", "1200", "--disconnects", "3",
                            "--disconnect-every-s", "25", "--record", str(sent), speed="10")
    emu.wait_event("done", 240)
    time.sleep(3.0)
    assert len(emu.events("reconnect")) == 3
    assert rec.stop() == 0
    model, summary, text = _analyze(out, tmp_path / "an")
    # the right rate: 100 Hz, not the 239 Hz that overlapping re-anchored stretches gave
    assert abs(summary["sample_rate_hz"] - RATE_HZ) < 1e-3 and abs(model["sample_rate_hz"] - RATE_HZ) < 1e-3
    used = summary["used"]
    # an unplug loses at most the frames in flight (at 10x the emulator waits for its reader):
    # at most one gap each, nothing out of order, no overlap
    assert used["gaps"] <= 3 and summary["timing_check"]["out_of_order"] == 0
    # stamps follow the device: every uniform segment steps by exactly one period
    series = read_imu(segments(out)[0], "/imu/data_raw")
    steps = np.diff(series.stamp_ns)
    assert np.median(steps) == 10_000_000 and np.all(steps > 0)
    assert used["duration_s"] >= 0.99 * 1200, used
    sent_n = np.load(sent)["counter"].size
    assert math.isclose(sent_n, 1200 * RATE_HZ, rel_tol=1e-3)
    _within(model, _reference(sent, []))


def test_a_restart_over_an_unreadable_quality_json_is_one_line_and_overwrites_nothing(spawn, tmp_path):
    out = tmp_path / "rec"
    (out / "segment_0000_20260101T000000").mkdir(parents=True)
    (out / "quality.json").write_text('{"samples": 12')
    rec = spawn("recorder", "gyro_allan.nodes.recorder", "--ros-args", "-p", f"output_dir:={out}")
    assert rec.p.wait(60) == 2
    text = rec.text()
    assert "error: " in text and "quality.json of an earlier run is unreadable" in text and "Traceback" not in text
    assert (out / "quality.json").read_text() == '{"samples": 12'
