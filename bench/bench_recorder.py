"""Messages lost between the CRM100 driver and the recorder, with and without a CPU hog.

    python bench/bench_recorder.py [--wall-s 40] [--scenes 40x,1khz] [--hogs 1] [--out FILE.md]

Scenes: the emulated CRM100 at 100 Hz streamed at 40x real time (4000 messages/s, device
stamps) and a 1 kHz device at real time (device-anchored stamps). In each scene the
driver publishes sensor_msgs/Imu and one subscriber process takes them:

- ``count only`` (the baseline): a bare rclpy node, the recorder's QoS (reliable, depth
  5000, raw messages, EventsExecutor), that only counts what it receives;
- ``imu_recorder``: the recorder node as shipped (rosbag2 segments, commits, motion check);
- ``imu_recorder, SingleThreadedExecutor``: the same node spun by rclpy's Python executor,
  what the nodes used before they moved to the EventsExecutor.

Each runs once alone and once beside ``--hogs`` CPU hogs (processes spinning on a core
each; 1 = one of this machine's two cores busy, 2 = both).
Reported: frames the emulator sent, messages the subscriber kept, the loss, gaps in the
recording, and the subscriber's CPU (% of one core). Loopback DDS with a random domain.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

COUNTER = r"""
import sys, time, rclpy
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import Imu
import signal
stop = []
signal.signal(signal.SIGINT, lambda *a: stop.append(1))
rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
n = Node("count_only")
got = [0]
n.create_subscription(Imu, "imu/data_raw", lambda raw: got.__setitem__(0, got[0] + 1),
                      QoSProfile(depth=5000, reliability=ReliabilityPolicy.RELIABLE), raw=True)
ex = EventsExecutor()
ex.add_node(n)
print("recording imu/data_raw", flush=True)
while not stop:
    ex.spin_once(timeout_sec=0.1)
print("COUNT", got[0], flush=True)
"""

SINGLE = r"""
import sys
import rclpy.executors
import gyro_allan.nodes as nodes
nodes.EventsExecutor = rclpy.executors.SingleThreadedExecutor
from gyro_allan.nodes.recorder import main
sys.argv = ["imu_recorder"] + sys.argv[1:]
main(sys.argv[1:])
"""

HOG = "while True: pass"

SCENES = {
    "40x": {"rate_hz": 100.0, "speed": 40.0, "stamps": "device_unanchored"},
    "1khz": {"rate_hz": 1000.0, "speed": 1.0, "stamps": "device"},
}


def cpu_s(pid: int) -> float:
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def wait_text(log: Path, text: str, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if log.exists() and text in log.read_text(errors="replace"):
            return
        time.sleep(0.1)
    raise RuntimeError(f"no {text!r} in {log}:\n{log.read_text(errors='replace')[-2000:]}")


def run(scene: str, subscriber: str, hogs: int, wall_s: float, env: dict) -> dict:
    cfg = SCENES[scene]
    tmp = Path(tempfile.mkdtemp(prefix="bench_rec_"))
    link, out, log = tmp / "tty", tmp / "rec", tmp / "sub.log"
    rec_args = ["--ros-args", "-p", f"output_dir:={out}", "-p", "target_duration_s:=1e9"]
    if subscriber == "count":
        cmd = [sys.executable, "-c", COUNTER]
    elif subscriber == "single":
        cmd = [sys.executable, "-c", SINGLE, *rec_args]
    else:
        cmd = [sys.executable, "-m", "gyro_allan.nodes.recorder", *rec_args]
    procs = []
    hog_ps = [subprocess.Popen([sys.executable, "-c", HOG]) for _ in range(hogs)]
    try:
        with open(log, "w") as fh:
            sub = subprocess.Popen(cmd, env=env, stdout=fh, stderr=subprocess.STDOUT, start_new_session=True)
        procs.append(sub)
        wait_text(log, "recording imu/data_raw", 30)
        drv = subprocess.Popen([sys.executable, "-m", "gyro_allan.nodes.crm100_driver", "--ros-args",
                                "-p", f"port:={link}", "-p", f"rate_hz:={cfg['rate_hz']}",
                                "-p", f"timestamp_source:={cfg['stamps']}", "-p", "range_dps:=75.0"],
                               env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
        procs.append(drv)
        duration = wall_s * cfg["speed"]
        c0, t0 = cpu_s(sub.pid), time.monotonic()
        emu = subprocess.run([sys.executable, "-m", "gyro_allan.emulator", "--link", str(link),
                              "--rate-hz", str(cfg["rate_hz"]), "--speed", str(cfg["speed"]), "--range-dps", "75",
                              "--duration-s", str(duration), "--start-delay-s", "3"],
                             env=env, capture_output=True, text=True, timeout=wall_s * 3 + 120)
        time.sleep(3.0)                  # the subscriber drains its queue, the recorder its last flush
        c1, t1 = cpu_s(sub.pid), time.monotonic()
        os.killpg(sub.pid, signal.SIGINT)
        sub.wait(30)
        done = [json.loads(x) for x in emu.stdout.splitlines() if '"done"' in x][0]
        sent = int(done["frames_sent"])
        text = log.read_text(errors="replace")
        if subscriber == "count":
            kept = int(next(x for x in text.splitlines() if x.startswith("COUNT")).split()[1])
            gaps = None
        else:
            q = json.loads((out / "quality.json").read_text())
            kept, gaps = int(q["samples"]), int(q["gaps"])
        return {"scene": scene, "subscriber": subscriber, "hogs": hogs, "sent": sent, "kept": kept,
                "lost": sent - kept, "loss": (sent - kept) / sent, "gaps": gaps,
                "cpu_pct": 100.0 * (c1 - c0) / max(t1 - t0 - 3.0, 1e-9)}
    finally:
        for p in procs:
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait(5)
        for h in hog_ps:
            h.kill()
            h.wait(5)


NAMES = {"count": "count only (baseline)", "recorder": "imu_recorder",
         "single": "imu_recorder, SingleThreadedExecutor"}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--wall-s", type=float, default=40.0, help="wall seconds streamed per run")
    ap.add_argument("--scenes", default="40x,1khz")
    ap.add_argument("--subscribers", default="count,recorder,single")
    ap.add_argument("--hogs", type=int, default=1, help="CPU hogs beside the second run of each scene")
    ap.add_argument("--out", help="also write the table to this markdown file")
    args = ap.parse_args()
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_DOMAIN_ID=str(random.randint(1, 100)),
               PYTHONUNBUFFERED="1")
    rows = []
    for scene in args.scenes.split(","):
        for hogs in (0, args.hogs):
            for sub in args.subscribers.split(","):
                r = run(scene, sub, hogs, args.wall_s, env)
                rows.append(r)
                print(json.dumps(r), file=sys.stderr, flush=True)
    lines = [f"Recorder loss, {args.wall_s:g} s of wall time per run, {os.cpu_count()} cores "
             f"(`python bench/bench_recorder.py --wall-s {args.wall_s:g} --scenes {args.scenes} --hogs {args.hogs}`)", "",
             "| scene | CPU hogs | subscriber | sent | kept | lost | loss | gaps | subscriber CPU (% of a core) |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['scene']} | {r['hogs']} | {NAMES[r['subscriber']]} | {r['sent']} | "
                     f"{r['kept']} | {r['lost']} | {r['loss']:.3%} | {'' if r['gaps'] is None else r['gaps']} | "
                     f"{r['cpu_pct']:.0f} |")
    text = "\n".join(lines)
    print(text)
    if args.out:
        Path(args.out).write_text(text + "\n")


if __name__ == "__main__":
    main()
