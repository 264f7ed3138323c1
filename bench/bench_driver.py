"""Sustained frame rate and CPU of the CRM100 driver node, against a bare pyserial reader.

    python bench/bench_driver.py [--frames 200000]

The emulator streams as fast as the reader takes (speed 0) into a pty. Two readers, each
in its own process, same run: the baseline reads the bytes with pyserial and throws
them away; the driver node parses, stamps and publishes sensor_msgs/Imu (no subscriber,
so the number is the node's own cost). Reported: frames per second (wall) and CPU
seconds per 1000 frames of the reader process, and the driver / baseline ratios.
Loopback DDS with a random domain.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import subprocess
import sys
import tempfile
import time
from pathlib import Path

BASELINE = r"""
import sys, time, serial, os
port, n_bytes = sys.argv[1], int(sys.argv[2])
while not os.path.exists(port): time.sleep(0.01)
s = serial.Serial(port, 460800, timeout=0.05)
got = 0
while got < n_bytes:
    b = s.read(1)
    got += len(b) + len(s.read(s.in_waiting)) if b else 0
"""


def cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def run(kind: str, frames: int, env: dict) -> dict:
    tmp = Path(tempfile.mkdtemp())
    link = tmp / "tty"
    rate = 1000.0
    if kind == "baseline":
        reader = subprocess.Popen([sys.executable, "-c", BASELINE, str(link), str(frames * 20)], env=env)
    else:
        reader = subprocess.Popen([sys.executable, "-m", "gyro_allan.nodes.crm100_driver", "--ros-args",
                                   "-p", f"port:={link}", "-p", f"rate_hz:={rate}"], env=env,
                                  stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    time.sleep(1.5)
    c0 = cpu_s(reader.pid)
    t0 = time.perf_counter()
    emu = subprocess.run([sys.executable, "-m", "gyro_allan.emulator", "--link", str(link), "--rate-hz", str(rate),
                          "--speed", "0", "--duration-s", str(frames / rate)], env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    c1 = cpu_s(reader.pid)
    done = [json.loads(x) for x in emu.stdout.splitlines() if '"done"' in x][0]
    if kind == "baseline":
        reader.wait(30)
    else:
        reader.terminate()
        reader.wait(30)
    return {"frames": done["frames_sent"], "wall_s": wall, "fps": done["frames_sent"] / wall,
            "cpu_ms_per_1000": 1e6 * (c1 - c0) / done["frames_sent"]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=200_000)
    args = ap.parse_args()
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_DOMAIN_ID=str(random.randint(1, 100)))
    base = run("baseline", args.frames, env)
    drv = run("driver", args.frames, env)
    print("| reader | frames | wall (s) | frames/s | CPU ms per 1000 frames |")
    print("|---|---|---|---|---|")
    for name, r in (("pyserial read only (baseline)", base), ("crm100_driver (parse + stamp + publish)", drv)):
        print(f"| {name} | {r['frames']} | {r['wall_s']:.1f} | {r['fps']:.0f} | {r['cpu_ms_per_1000']:.1f} |")
    print(f"driver / baseline: frame rate {drv['fps'] / base['fps']:.2f}x, CPU per frame "
          f"{drv['cpu_ms_per_1000'] / max(base['cpu_ms_per_1000'], 1e-9):.1f}x; "
          f"1 kHz needs {drv['cpu_ms_per_1000']:.0f} ms of CPU per second "
          f"({drv['cpu_ms_per_1000'] / 10:.0f} % of one core)")


if __name__ == "__main__":
    main()
