"""ROS 2 analysis node: fit a recording, publish the noise model, push it to EKFs, simulate it.

Inputs: the recorder's recording/done, or ``bag_path`` (offline, no driver or recorder),
or a ``model_path`` model.json (simulation only), or ~/analyze (std_srvs/Trigger) on demand.
The fit runs on a worker thread (gyro_allan.analysis); outputs go to ``output_dir``.

Publishes
- noise/parameters (diagnostic_msgs/DiagnosticStatus, transient local, so a late EKF gets
  it): one KeyValue per field, units in the key (README, "Noise parameters topic");
- imu/data: imu/data_raw with angular_velocity_covariance of the sensitive axis set to
  the fitted per-sample variance (from the first fit on; nothing before, so the node adds
  no load while the recording runs);
- imu/simulated (sensor_msgs/Imu) at the sensor rate from the fitted model's kept terms,
  seeded by ``simulation_seed``, stamped on the node clock.
Pushes the kept terms to every node in ``ekf_targets`` by rcl_interfaces SetParameters,
mapped by ``ekf_parameter_map`` entries "term:parameter_name:unit"; a failed push is
retried every ``push_retry_period_s`` up to ``push_max_attempts`` and reported, never fatal.
"""

from __future__ import annotations

import json
import math
import threading
from pathlib import Path

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Imu
from std_msgs.msg import String
from std_srvs.srv import Trigger

from gyro_allan.core.model import NoiseModel
from gyro_allan.errors import GyroAllanError
from gyro_allan.nodes import LATCHED, run_node

PARAMETERS = {
    "bag_path": "",
    "recording_dir": "",
    "model_path": "",
    "output_dir": "gyro_allan_analysis",
    "imu_topic": "imu/data_raw",
    "axis": "z",
    "republish_covariance": True,
    "publish_simulated": True,
    "simulated_rate_hz": 0.0,
    "simulation_seed": 0,
    "simulated_frame_id": "imu_link",
    "ekf_targets": [""],
    "ekf_parameter_map": ["angle_random_walk:gyro_noise_density:rad/s/sqrt(Hz)"],
    "push_retry_period_s": 2.0,
    "push_max_attempts": 10,
}
AXES = ("x", "y", "z")
#: value of a term in the unit a target asks for, from the SI value (parameter map units)
UNIT_FROM_SI = {
    "rad/s/sqrt(Hz)": lambda v, fs: v, "rad/sqrt(s)": lambda v, fs: v,
    "deg/sqrt(h)": lambda v, fs: math.degrees(v) * 60.0,
    "rad/s": lambda v, fs: v, "deg/h": lambda v, fs: math.degrees(v) * 3600.0,
    "rad/s^2/sqrt(Hz)": lambda v, fs: v, "rad": lambda v, fs: v, "rad/s^2": lambda v, fs: v,
    "rad2/s2": lambda v, fs: v,
}

#: the units each term may be pushed in
UNITS_BY_TERM = {"quantization": ("rad",), "angle_random_walk": ("rad/s/sqrt(Hz)", "rad/sqrt(s)", "deg/sqrt(h)"),
                 "bias_instability": ("rad/s", "deg/h"), "rate_random_walk": ("rad/s^2/sqrt(Hz)",),
                 "rate_ramp": ("rad/s^2",), "imu_variance": ("rad2/s2",),
                 "markov_1": ("rad/s", "deg/h"), "markov_2": ("rad/s", "deg/h"), "sinusoid": ("rad/s", "deg/h")}


def parameter_fields(doc: dict) -> dict[str, str]:
    """The noise/parameters KeyValues from a model.json document."""
    f = {"model_json": doc.get("path", ""), "sample_rate_hz": f"{doc['sample_rate_hz']:.9g}",
         "duration_s": f"{doc['duration_s']:.6g}", "axis": doc["axis"], "method": doc["method"],
         "imu_angular_velocity_variance_rad2_s2": f"{doc['imu_angular_velocity_variance_rad2_s2']:.9g}"}
    for name, t in doc["terms"].items():
        unit = t["unit"].replace("/", "_per_").replace("^", "").replace("(", "").replace(")", "")
        f[f"{name}_{unit}"] = f"{t['value']:.9g}"
        f[f"{name}_ci68_low_{unit}"] = f"{t['ci68'][0]:.9g}"
        f[f"{name}_ci68_high_{unit}"] = f"{t['ci68'][1]:.9g}"
        f[f"{name}_display"] = f"{t['display_value']:.6g} {t['display_unit']}"
        for param in ("correlation_time_s", "frequency_hz"):
            if param in t:
                f[f"{name}_{param}"] = f"{t[param]:.9g}"
    for name, why in doc["omitted"].items():
        f[f"omitted_{name}"] = why
    sel = doc.get("selection", {})
    if sel:
        f["selection_chosen"] = sel["chosen"]
        f["selection_runner_up"] = sel["runner_up"] or ""
        f["selection_a_subset_fits"] = str(sel["a_subset_fits"]).lower()
    f["fit_adequate"] = str(doc.get("fit_adequate", True)).lower()
    for key, value in doc.get("ekf", {}).items():
        f[f"ekf_{key}"] = f"{value:.9g}" if isinstance(value, float) else str(value)
    if doc.get("fit_statement"):
        f["fit_statement"] = doc["fit_statement"]
    return f


class NoiseAnalysis(Node):
    """Thin adapter: parameters and topics to gyro_allan.analysis and the simulator."""

    def __init__(self) -> None:
        super().__init__("noise_analysis")
        for name, default in PARAMETERS.items():
            self.declare_parameter(name, default)
        self.p = {n: self.get_parameter(n).value for n in PARAMETERS}
        if self.p["axis"] not in AXES:
            raise GyroAllanError(f"axis {self.p['axis']!r} must be x, y or z")
        self.axis = AXES.index(self.p["axis"])
        for entry in self.p["ekf_parameter_map"]:
            parts = entry.split(":", 2)
            if len(parts) != 3 or parts[2] not in UNITS_BY_TERM.get(parts[0], ()):
                allowed = "; ".join(f"{t}: {', '.join(u)}" for t, u in UNITS_BY_TERM.items())
                raise GyroAllanError(f"ekf_parameter_map entry {entry!r} must be term:parameter:unit — {allowed}")
        self.doc: dict | None = None
        self.model: NoiseModel | None = None
        self.variance: float | None = None
        self._busy = threading.Lock()
        self._sim = None
        self._pending_pushes: dict[str, int] = {}
        self.pub_params = self.create_publisher(DiagnosticStatus, "noise/parameters", LATCHED)
        self.pub_imu = self.create_publisher(Imu, "imu/data", 100)
        self.pub_sim = self.create_publisher(Imu, "imu/simulated", 100)
        self._imu_sub = None
        self.create_subscription(String, "recording/done", self._on_recording, LATCHED)
        self.create_service(Trigger, "~/analyze", self._srv_analyze)
        self.create_timer(float(self.p["push_retry_period_s"]), self._push_all)
        if self.p["model_path"]:
            self._load_model(self.p["model_path"])
        elif self.p["bag_path"] or self.p["recording_dir"]:
            self._start_analysis()

    # --- analysis ---------------------------------------------------------------------
    def _start_analysis(self, recording_dir: str | None = None) -> bool:
        if not self._busy.acquire(blocking=False):
            return False
        threading.Thread(target=self._analyze, args=(recording_dir,), daemon=True).start()
        return True

    def _analyze(self, recording_dir: str | None) -> None:
        from gyro_allan import analysis
        try:
            out = Path(self.p["output_dir"])
            src = recording_dir or self.p["recording_dir"]
            if src:
                series, excluded = analysis.load_recording(src, self.p["imu_topic"])
                label = Path(src).name
            else:
                from gyro_allan.io.bag import read_imu
                series = read_imu(self.p["bag_path"], "/" + self.p["imu_topic"].lstrip("/"))
                excluded, label = {}, Path(self.p["bag_path"]).name
            summary = analysis.analyze_series(series, [("gyro", self.p["axis"])], out, label=label)
            key = f"gyro_{self.p['axis']}"
            if key not in summary["axes"]:
                raise GyroAllanError(summary["errors"].get(key, "the fit failed"))
            doc = summary["axes"][key]
            doc["path"] = str((out / key / "model.json").resolve())
            doc["excluded"] = excluded.get("motion_samples_excluded", 0)
            self._set_model(doc)
            self.get_logger().info(
                f"fitted {label}: " + ", ".join(f"{n} {t['display_value']:.4g} {t['display_unit']} "
                                                 f"[{t['display_ci68'][0]:.4g}, {t['display_ci68'][1]:.4g}]"
                                                 for n, t in doc["terms"].items())
                + f"; omitted: {', '.join(doc['omitted']) or 'none'}; wrote {doc['path']} and "
                  f"{out / 'allan.png'}; motion samples excluded: {doc['excluded']}")
        except GyroAllanError as exc:
            self.get_logger().error(f"analysis failed: {exc}")
        except Exception as exc:  # noqa: BLE001 - a node must report, not die
            self.get_logger().error(f"analysis failed ({type(exc).__name__}: {exc})")
        finally:
            self._busy.release()

    def _load_model(self, path: str) -> None:
        try:
            doc = json.loads(Path(path).read_text())
            doc["path"] = str(Path(path).resolve())
            self._set_model(doc)
        except (OSError, json.JSONDecodeError, KeyError, GyroAllanError) as exc:
            self.get_logger().error(f"cannot use model {path} ({exc}) — give a model.json from gyro-allan analyze")

    def _set_model(self, doc: dict) -> None:
        from gyro_allan.report import load_model_json
        self.model = load_model_json(doc["path"])
        self.doc = doc
        self.variance = float(doc["imu_angular_velocity_variance_rad2_s2"])
        statement = doc.get("fit_statement")
        msg = DiagnosticStatus(name="gyro_allan: noise model", hardware_id=self.p["simulated_frame_id"],
                               level=DiagnosticStatus.WARN if statement else DiagnosticStatus.OK,
                               message=statement or f"{len(doc['terms'])} terms kept")
        if statement:
            self.get_logger().warning(statement)
        msg.values = [KeyValue(key=k, value=v) for k, v in parameter_fields(doc).items()]
        self.pub_params.publish(msg)
        if self.p["republish_covariance"] and self._imu_sub is None:
            # subscribed only once there is a covariance to add (no load while recording)
            self._imu_sub = self.create_subscription(Imu, self.p["imu_topic"], self._on_imu,
                                                     QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
        self._pending_pushes = {t: 0 for t in self.p["ekf_targets"] if t}
        self._push_all()
        if self.p["publish_simulated"] and self._sim is None:
            self._start_simulation()

    # --- EKF push ---------------------------------------------------------------------
    def _push_all(self) -> None:
        for target in list(self._pending_pushes):
            self._push(target)

    def _push(self, target: str) -> None:
        attempts = self._pending_pushes[target] + 1
        self._pending_pushes[target] = attempts
        if attempts > int(self.p["push_max_attempts"]):
            self.get_logger().error(f"gave up pushing noise parameters to {target} after "
                                    f"{attempts - 1} attempts — is the node running?")
            del self._pending_pushes[target]
            return
        name = "/" + target.lstrip("/") + "/set_parameters"
        client = self.create_client(SetParameters, name)
        if not client.service_is_ready():
            self.get_logger().warning(f"{name} not available (attempt {attempts}); retrying in "
                                      f"{self.p['push_retry_period_s']:g} s")
            self.destroy_client(client)
            return
        req = SetParameters.Request()
        fs = float(self.doc["sample_rate_hz"])
        for entry in self.p["ekf_parameter_map"]:
            term, pname, unit = entry.split(":", 2)
            if term == "imu_variance":
                value = self.variance
            elif term in self.model.coefficients:
                value = UNIT_FROM_SI[unit](self.model.coefficients[term], fs)
            else:
                continue   # an omitted term is not pushed
            req.parameters.append(Parameter(name=pname, value=ParameterValue(
                type=ParameterType.PARAMETER_DOUBLE, double_value=float(value))))
        future = client.call_async(req)

        def done(fut, target=target, client=client):
            res = fut.result()
            bad = [r.reason for r in res.results if not r.successful] if res else ["no response"]
            if bad:
                self.get_logger().warning(f"{target} refused parameters: {'; '.join(bad)}")
            else:
                self.get_logger().info(f"pushed {len(req.parameters)} noise parameters to {target}")
                self._pending_pushes.pop(target, None)
            self.destroy_client(client)
        future.add_done_callback(done)

    # --- republish and simulate -----------------------------------------------------------
    def _on_imu(self, msg: Imu) -> None:
        cov = list(msg.angular_velocity_covariance)
        cov[4 * self.axis] = self.variance
        msg.angular_velocity_covariance = cov
        self.pub_imu.publish(msg)

    def _start_simulation(self) -> None:
        from gyro_allan.core.simulate import Simulator
        rate = float(self.p["simulated_rate_hz"]) or float(self.doc["sample_rate_hz"])
        self._sim_rate = rate
        self._sim = Simulator(self.model, rate, np.random.default_rng(int(self.p["simulation_seed"])))
        self._sim_k = 0
        self._sim_t0 = self.get_clock().now().nanoseconds
        self.create_timer(0.02, self._publish_simulated)
        self.get_logger().info(f"publishing imu/simulated at {rate:g} Hz from {', '.join(self.model.names)} "
                               f"(seed {self.p['simulation_seed']})")

    def _publish_simulated(self) -> None:
        now = self.get_clock().now().nanoseconds
        due = int((now - self._sim_t0) * 1e-9 * self._sim_rate)
        n = due - self._sim_k
        if n <= 0:
            return
        y = self._sim.generate(n)
        for j in range(n):
            m = Imu()
            t = self._sim_t0 + int((self._sim_k + j) / self._sim_rate * 1e9)
            m.header.stamp.sec, m.header.stamp.nanosec = t // 1_000_000_000, t % 1_000_000_000
            m.header.frame_id = self.p["simulated_frame_id"]
            m.orientation_covariance[0] = -1.0
            m.linear_acceleration_covariance[0] = -1.0
            setattr(m.angular_velocity, AXES[self.axis], float(y[j]))
            m.angular_velocity_covariance[4 * self.axis] = self.variance
            self.pub_sim.publish(m)
        self._sim_k = due

    # --- triggers ---------------------------------------------------------------------
    def _on_recording(self, msg: String) -> None:
        try:
            info = json.loads(msg.data)
        except json.JSONDecodeError:
            self.get_logger().error("recording/done is not JSON — ignoring it")
            return
        self.get_logger().info(f"recording finished: {info.get('recorded_s', 0):.1f} s in {info.get('output_dir')}")
        self._start_analysis(info["output_dir"])

    def _srv_analyze(self, _req, resp):
        if not (self.p["bag_path"] or self.p["recording_dir"]):
            resp.success, resp.message = False, "set bag_path or recording_dir first"
        else:
            resp.success = self._start_analysis()
            resp.message = "analysis started" if resp.success else "an analysis is already running"
        return resp


def main(args: list[str] | None = None) -> None:
    run_node(NoiseAnalysis, args, threads=2)


if __name__ == "__main__":
    main()
