"""The demo graph without the launch system: emulator, driver, recorder and analysis as processes.

The same executables and config/crm100.yaml as launch/demo.launch.py, started as separate
processes on loopback DDS with a random domain. The emulator runs ``--speed`` times real
time for ``--duration-s`` of device time at 100 Hz; the recorder stops at the target and
hands the recording to the analysis, which fits, publishes and simulates. This process
listens: it prints the fitted terms against the emulator's truth, the plot's path and
whether the Allan curve of imu/simulated lies in the fitted model's band; then it stops
every process it started.

    crm100_demo [--duration-s 3600] [--speed 50] [--out demo_out]
"""

from __future__ import annotations

import argparse
import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

#: node executable -> module, the table launch files and setup.py agree on (tested)
EXECUTABLES = {"crm100_emulator": "gyro_allan.emulator", "crm100_driver": "gyro_allan.nodes.crm100_driver",
               "imu_recorder": "gyro_allan.nodes.recorder", "noise_analysis": "gyro_allan.nodes.analysis"}


def config_path() -> Path:
    """config/crm100.yaml from the installed share directory, else from the source tree."""
    try:
        from ament_index_python.packages import get_package_share_directory
        p = Path(get_package_share_directory("gyro_allan")) / "config" / "crm100.yaml"
        if p.exists():
            return p
    except (ImportError, LookupError, ValueError, OSError):  # not installed, or AMENT_PREFIX_PATH unset
        pass
    return Path(__file__).resolve().parents[1] / "config" / "crm100.yaml"


class Graph:
    def __init__(self, out: Path, env: dict[str, str]) -> None:
        self.out = out
        self.env = env
        self.procs: dict[str, subprocess.Popen] = {}
        self.logs: dict[str, Path] = {}

    def start(self, name: str, executable: str, *args: str) -> None:
        log = self.out / "logs" / f"{name}.log"
        log.parent.mkdir(parents=True, exist_ok=True)
        self.logs[name] = log
        fh = open(log, "w")
        self.procs[name] = subprocess.Popen([sys.executable, "-m", EXECUTABLES[executable], *args], env=self.env,
                                            stdout=fh, stderr=subprocess.STDOUT, start_new_session=True)

    def log(self, name: str) -> str:
        return self.logs[name].read_text(errors="replace")

    def stop(self) -> None:
        for p in self.procs.values():
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGINT)
        deadline = time.monotonic() + 10
        for p in self.procs.values():
            try:
                p.wait(max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait(5)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="crm100_demo", description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration-s", type=float, default=3600.0, help="device time to record, s")
    ap.add_argument("--speed", type=float, default=40.0, help="emulator speed, x real time")
    ap.add_argument("--rate-hz", type=float, default=100.0)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--simulated-check-s", type=float, default=20.0, help="seconds of imu/simulated to check")
    ap.add_argument("--out", default="demo_out")
    args = ap.parse_args(argv)
    t_start = time.monotonic()
    out = Path(args.out).resolve()
    if (out / "recording").exists():
        import shutil
        shutil.rmtree(out / "recording")
    out.mkdir(parents=True, exist_ok=True)
    domain = random.randint(1, 100)
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_DOMAIN_ID=str(domain),
               PYTHONUNBUFFERED="1", RCUTILS_CONSOLE_OUTPUT_FORMAT="[{severity}] [{name}]: {message}")
    env.setdefault("ROS_LOG_DIR", str(out / "logs" / "ros"))
    os.environ.update(ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_DOMAIN_ID=str(domain))
    cfg = str(config_path())
    port = str(out / "ttyCRM100")
    g = Graph(out, env)
    print(f"demo graph on ROS_DOMAIN_ID={domain} (loopback only), config {cfg}; logs in {out / 'logs'}")
    try:
        g.start("analysis", "noise_analysis", "--ros-args", "--params-file", cfg,
                "-p", f"output_dir:={out / 'analysis'}", "-p", f"simulation_seed:={args.seed}")
        # faster than real time, the DDS queues must hold as many seconds of *wall* time as at
        # real time: a reliable writer overwrites what its history cannot keep while the
        # recorder commits a flush, and those messages are lost (gaps in the recording)
        depth = int(max(1000, 2 * args.rate_hz * args.speed))
        g.start("recorder", "imu_recorder", "--ros-args", "--params-file", cfg,
                "-p", f"output_dir:={out / 'recording'}", "-p", f"target_duration_s:={args.duration_s - 1.0}",
                "-p", f"subscriber_depth:={4 * depth}")
        g.start("driver", "crm100_driver", "--ros-args", "--params-file", cfg, "-p", f"port:={port}",
                "-p", "timestamp_source:=device_unanchored", "-p", f"rate_hz:={args.rate_hz}", "-p", "range_dps:=75.0",
                "-p", f"publisher_depth:={4 * depth}")
        time.sleep(3.0)   # let discovery settle before the first frame
        g.start("emulator", "crm100_emulator", "--link", port, "--rate-hz", str(args.rate_hz), "--speed",
                str(args.speed), "--duration-s", str(args.duration_s), "--range-dps", "75", "--seed", str(args.seed))
        result = listen(g, args, out)
    finally:
        g.stop()
    print(f"finished in {time.monotonic() - t_start:.0f} s; every process stopped")
    return 0 if result else 1


def listen(g: Graph, args, out: Path) -> bool:
    import rclpy
    from diagnostic_msgs.msg import DiagnosticStatus
    from rclpy.node import Node
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import Imu

    from gyro_allan.core.allan import allan_deviation
    from gyro_allan.core.fit import closed_loop_fraction
    from gyro_allan.crm100 import crm100_truth
    from gyro_allan.report import load_model_json

    rclpy.init()
    node = Node("demo_listener")
    got: dict = {"params": None, "sim": []}
    latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL, reliability=ReliabilityPolicy.RELIABLE)
    node.create_subscription(DiagnosticStatus, "noise/parameters",
                             lambda m: got.__setitem__("params", {kv.key: kv.value for kv in m.values}), latched)
    node.create_subscription(Imu, "imu/simulated", lambda m: got["sim"].append(m.angular_velocity.z), 1000)
    limit = time.monotonic() + args.duration_s / args.speed + 120
    last_report = 0.0
    try:
        while got["params"] is None and time.monotonic() < limit:
            rclpy.spin_once(node, timeout_sec=0.1)
            if time.monotonic() - last_report > 15:
                last_report = time.monotonic()
                q = out / "recording" / "quality.json"
                if q.exists():
                    qq = json.loads(q.read_text())
                    print(f"  recorded {qq['recorded_s']:.0f} / {args.duration_s:g} s of device time, "
                          f"{qq['samples']} samples, {qq['gaps']} gaps", flush=True)
            for name, p in g.procs.items():
                if p.poll() is not None and name != "emulator":
                    print(f"{name} exited early:\n{g.log(name)[-2000:]}")
                    return False
        if got["params"] is None:
            print("no noise parameters within the time limit; analysis log:\n" + g.log("analysis")[-3000:])
            return False
        got["sim"].clear()
        t0 = time.monotonic()
        while time.monotonic() - t0 < args.simulated_check_s:
            rclpy.spin_once(node, timeout_sec=0.05)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    params = got["params"]
    model_path = params["gyro_z.model_json"]
    doc = json.loads(Path(model_path).read_text())
    truth = crm100_truth()
    print(f"\nfitted from {doc['duration_s'] / 3600:.2f} h of emulated CRM100 at {doc['sample_rate_hz']:g} Hz "
          f"(noise/parameters received by a late subscriber):")
    print(f"{'term':<20} {'fit':>10} {'ci68':>22} {'truth':>10}  unit")
    from gyro_allan.core.model import TERM_BY_NAME
    from gyro_allan.report import selection_lines
    for name, t in doc["terms"].items():
        tv = truth.coefficients.get(name)
        tv_s = f"{TERM_BY_NAME[name].to_display(tv):10.4g}" if tv else f"{'(none)':>10}"
        ci = f"[{t['display_ci68'][0]:.4g}, {t['display_ci68'][1]:.4g}]"
        print(f"{name:<20} {t['display_value']:10.4g} {ci:>22} {tv_s}  {t['display_unit']}")
        floor = t.get("bias_stability_floor")
        if floor:
            fci = f"[{floor['display_ci68'][0]:.4g}, {floor['display_ci68'][1]:.4g}]"
            ftv = f"{TERM_BY_NAME[name].to_display(tv) * floor['factor_of_b']:10.4g}" if tv else f"{'(none)':>10}"
            print(f"{'  bias stability':<20} {floor['display_value']:10.4g} {fci:>22} {ftv}  {floor['display_unit']}"
                  f"  (the ADEV floor 0.664 B, at tau {floor['tau_s']:.4g} s: the datasheet's figure)")
    for name, why in doc["omitted"].items():
        print(f"omitted  {why}")
    for line in selection_lines(doc.get("selection", {}), with_statement=False):
        print(line)
    if doc.get("fit_statement"):
        print(f"WARNING    {doc['fit_statement']}")
    print(f"plot: {out / 'analysis' / 'allan.png'}; model: {model_path}")
    sim = np.array(got["sim"])
    model = load_model_json(model_path)
    ok = sim.size > 100
    if ok:
        res = allan_deviation(sim, doc["sample_rate_hz"], "octave")
        frac = closed_loop_fraction(model, res)
        ok = frac >= 0.95
        print(f"imu/simulated: {sim.size} samples in {args.simulated_check_s:g} s "
              f"({sim.size / args.simulated_check_s:.1f} Hz); its Allan curve lies in the fitted model's "
              f"simultaneous 95 % band at {frac:.0%} of {res.tau_s.size} taus: {'PASS' if ok else 'FAIL'}")
    else:
        print(f"imu/simulated: only {sim.size} samples received: FAIL")
    return ok


if __name__ == "__main__":
    sys.exit(main())
