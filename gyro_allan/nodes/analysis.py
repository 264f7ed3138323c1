"""ROS 2 analysis node: fit a recording, publish the noise model, push it to EKFs, simulate it.

Inputs: the recorder's recording/done, or ``bag_path`` (offline, no driver or recorder),
or a ``model_path`` model.json or analysis directory (simulation only), or ~/analyze
(std_srvs/Trigger) on demand. ``axes`` (the CLI's syntax: gyro, accel, all, x,z, accel:z)
says which axes are fitted; the fit runs on a worker thread (gyro_allan.analysis) and writes
per axis ``<quantity>_<axis>/model.json`` and, for all axes, ``imu.yaml`` (Kalibr) and
``allan.png`` into ``output_dir``. With ``exit_after_analysis`` the node exits after one
analysis (0 when published, 2 on bad input, 1 on a failure): the offline scenes end.

Publishes
- noise/parameters (diagnostic_msgs/DiagnosticStatus, transient local, so a late EKF gets
  it): common KeyValues, then ``<quantity>_<axis>.<field>`` per axis, units in the key
  (README, "Analysis"); WARN with each statement in its message and a ``warning_<i>``
  value when a fit does not describe its curve, an axis failed, or the recording needed a
  warning (held samples, a rate change, motion); a failed analysis is level ERROR, naming
  the previous model still in force;
- imu/data: imu/data_raw with the fitted per-sample variance on the covariance diagonal of
  every analysed axis (from the first fit on; nothing before, so the node adds no load
  while the recording runs);
- imu/simulated (sensor_msgs/Imu) at the sensor rate from every analysed axis' kept terms
  (noise only: no gravity, no constant bias), seeded by ``simulation_seed``, node clock.
Pushes the kept terms to every node in ``ekf_targets`` by rcl_interfaces SetParameters,
mapped by ``ekf_parameter_map`` entries "[gyro_x.]term:parameter_name:unit" (no axis: the
worst analysed axis); a failed push is retried every ``push_retry_period_s`` up to
``push_max_attempts`` and reported, never fatal.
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

from gyro_allan.axes import AXES, parse_axes
from gyro_allan.core.model import NoiseModel
from gyro_allan.errors import GyroAllanError
from gyro_allan.nodes import LATCHED, declare_parameters, run_node

PARAMETERS = {
    "bag_path": "",
    "recording_dir": "",
    "model_path": "",
    "output_dir": "gyro_allan_analysis",
    "imu_topic": "imu/data_raw",
    "axes": "z",
    "exit_after_analysis": False,
    "keep_motion": False,
    "imu_frame_id": "",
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
#: value of a term in the unit a target asks for, from the SI value (parameter map units)
UNIT_FROM_SI = {
    "rad/s/sqrt(Hz)": lambda v: v, "rad/sqrt(s)": lambda v: v, "deg/sqrt(h)": lambda v: math.degrees(v) * 60.0,
    "rad/s": lambda v: v, "deg/h": lambda v: math.degrees(v) * 3600.0, "rad/s^2/sqrt(Hz)": lambda v: v,
    "rad": lambda v: v, "rad/s^2": lambda v: v, "rad2/s2": lambda v: v,
    "m/s": lambda v: v, "m/s^2/sqrt(Hz)": lambda v: v, "m/s^2": lambda v: v, "m/s^3/sqrt(Hz)": lambda v: v,
    "m/s^3": lambda v: v, "m2/s4": lambda v: v, "s": lambda v: v, "Hz": lambda v: v,
}

#: map terms that are a fitted term's nonlinear parameter: (term, model.json field)
PARAMETER_TERMS = {"markov_1_correlation_time": ("markov_1", "correlation_time_s"),
                   "markov_2_correlation_time": ("markov_2", "correlation_time_s"),
                   "sinusoid_frequency": ("sinusoid", "frequency_hz")}
#: map terms from model.json's EKF summary (report.ekf_summary): its field
EKF_TERMS = {"white_noise_density": "white_noise_density", "bias_gm_sd": "bias_gm_sd",
             "bias_gm_correlation_time": "bias_gm_correlation_time_s"}
#: a parameter pushed without an axis comes from the axis with the largest of this amplitude
PAIRED_AMPLITUDE = {**{t: name for t, (name, _) in PARAMETER_TERMS.items()},
                    "bias_gm_correlation_time": "bias_gm_sd"}
#: the unit of a time or a frequency, whatever the quantity
_PARAMETER_UNITS = {**{t: ("Hz",) if field == "frequency_hz" else ("s",) for t, (_, field) in PARAMETER_TERMS.items()},
                    "bias_gm_correlation_time": ("s",)}
#: the units each term may be pushed in, per quantity (accelerometer terms by their own names)
UNITS_BY_TERM = {
    "gyro": {"quantization": ("rad",), "angle_random_walk": ("rad/s/sqrt(Hz)", "rad/sqrt(s)", "deg/sqrt(h)"),
             "bias_instability": ("rad/s", "deg/h"), "rate_random_walk": ("rad/s^2/sqrt(Hz)",),
             "rate_ramp": ("rad/s^2",), "imu_variance": ("rad2/s2",),
             "markov_1": ("rad/s", "deg/h"), "markov_2": ("rad/s", "deg/h"), "sinusoid": ("rad/s", "deg/h"),
             "bias_gm_sd": ("rad/s", "deg/h"), "white_noise_density": ("rad/s/sqrt(Hz)", "rad/sqrt(s)", "deg/sqrt(h)"),
             **_PARAMETER_UNITS},
    "accel": {"velocity_quantization": ("m/s",), "velocity_random_walk": ("m/s^2/sqrt(Hz)",),
              "bias_instability": ("m/s^2",), "acceleration_random_walk": ("m/s^3/sqrt(Hz)",),
              "acceleration_ramp": ("m/s^3",), "imu_variance": ("m2/s4",),
              "markov_1": ("m/s^2",), "markov_2": ("m/s^2",), "sinusoid": ("m/s^2",),
              "bias_gm_sd": ("m/s^2",), "white_noise_density": ("m/s^2/sqrt(Hz)",), **_PARAMETER_UNITS},
}
#: sensor_msgs/Imu covariance field of each quantity
COVARIANCE_FIELD = {"gyro": "angular_velocity_covariance", "accel": "linear_acceleration_covariance"}
VECTOR_FIELD = {"gyro": "angular_velocity", "accel": "linear_acceleration"}
#: stream of each axis' simulation: the same seed gives the same samples whatever else is analysed
SIM_STREAM = {f"{q}_{a}": i for i, (q, a) in enumerate(parse_axes("all"))}


def axis_key(quantity: str, axis: str) -> str:
    return f"{quantity}_{axis}"


def variance_key(doc: dict) -> str:
    """model.json's per-sample variance field: (rad/s)^2 for a gyro, (m/s^2)^2 for an accelerometer."""
    return ("imu_linear_acceleration_variance_m2_s4" if doc.get("quantity") == "accel"
            else "imu_angular_velocity_variance_rad2_s2")


def per_sample_variance(doc: dict) -> float:
    return float(doc[variance_key(doc)])


def term_quantity(term: str) -> str:
    """The quantity an unprefixed map term names: accel for the accelerometer's own names."""
    return "accel" if term in UNITS_BY_TERM["accel"] and term not in UNITS_BY_TERM["gyro"] else "gyro"


def parameter_fields(doc: dict) -> dict[str, str]:
    """The noise/parameters KeyValues of one axis from its model.json document (unprefixed)."""
    from gyro_allan.report import NOTE_KEYS

    f = {"model_json": doc.get("path", ""), "sample_rate_hz": f"{doc['sample_rate_hz']:.9g}",
         "duration_s": f"{doc['duration_s']:.6g}", "axis": doc["axis"], "quantity": doc.get("quantity", "gyro"),
         "method": doc["method"], variance_key(doc): f"{per_sample_variance(doc):.9g}"}

    def unit_key(unit: str) -> str:
        return unit.replace("/", "_per_").replace("^", "").replace("(", "").replace(")", "")

    for name, t in doc["terms"].items():
        unit = unit_key(t["unit"])
        f[f"{name}_{unit}"] = f"{t['value']:.9g}"
        f[f"{name}_ci68_low_{unit}"] = f"{t['ci68'][0]:.9g}"
        f[f"{name}_ci68_high_{unit}"] = f"{t['ci68'][1]:.9g}"
        f[f"{name}_display"] = f"{t['display_value']:.6g} {t['display_unit']}"
        floor = t.get("bias_stability_floor")
        if floor:
            f[f"bias_stability_floor_{unit}"] = f"{floor['value']:.9g}"
            f["bias_stability_floor_display"] = (f"{floor['display_value']:.6g} {floor['display_unit']} "
                                                 f"(0.664 B, the Allan-deviation floor)")
            f["bias_stability_floor_tau_s"] = f"{floor['tau_s']:.6g}"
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
    for note in NOTE_KEYS:
        if doc.get(note):
            f[note] = doc[note]
    return f


def all_parameter_fields(docs: dict[str, dict], common: dict[str, str]) -> dict[str, str]:
    """noise/parameters of every axis: the common keys, then ``<quantity>_<axis>.<field>`` per axis."""
    f = dict(common)
    for key, doc in docs.items():
        f.update({f"{key}.{k}": v for k, v in parameter_fields(doc).items()})
    return f


def parse_parameter_map(entries: list[str], keys: list[str]) -> list[tuple[str | None, str, str, str]]:
    """ekf_parameter_map entries "[<quantity>_<axis>.]term:parameter:unit" -> (axis key or None, term,
    parameter, unit); a term without an axis means the worst (largest) analysed gyro axis, or the
    worst accelerometer axis for an accelerometer term's name."""
    out = []
    for entry in entries:
        parts = entry.split(":", 2)
        ok = len(parts) == 3
        key, _, term = parts[0].rpartition(".") if ok else ("", "", "")
        quantity = key.split("_")[0] if key else term_quantity(term)
        if ok and key and key not in keys:
            raise GyroAllanError(f"ekf_parameter_map entry {entry!r} names axis {key!r}, which is not analysed "
                                 f"— analysed: {', '.join(keys)} (parameter axes)")
        if not ok or parts[2] not in UNITS_BY_TERM.get(quantity, {}).get(term, ()):
            allowed = "; ".join(f"{t}: {', '.join(u)}" for q in UNITS_BY_TERM for t, u in UNITS_BY_TERM[q].items())
            raise GyroAllanError(f"ekf_parameter_map entry {entry!r} must be [gyro_x.]term:parameter:unit — "
                                 f"{allowed}")
        out.append((key or None, term, parts[1], parts[2]))
    return out


class NoiseAnalysis(Node):
    """Thin adapter: parameters and topics to gyro_allan.analysis and the simulator."""

    def __init__(self) -> None:
        super().__init__("noise_analysis")
        self.exit_code: int | None = None
        self.p = declare_parameters(self, PARAMETERS)
        self.axes = parse_axes(self.p["axes"])
        self.keys = [axis_key(q, a) for q, a in self.axes]
        self.pmap = parse_parameter_map(self.p["ekf_parameter_map"], self.keys)
        for name in ("bag_path", "recording_dir", "model_path"):
            path = self.p[name]
            if path and not Path(path).exists():
                raise GyroAllanError(f"{name} {path} does not exist — give an existing "
                                     + {"bag_path": "bag (ROS 1 .bag, rosbag2 directory, .mcap or .db3)",
                                        "recording_dir": "imu_recorder output directory",
                                        "model_path": "model.json, or an analysis output directory"}[name])
        self.docs: dict[str, dict] = {}
        self.models: dict[str, NoiseModel] = {}
        self._fields: dict[str, str] = {}     # the last published model's noise/parameters
        self._busy = threading.Lock()
        self._sims: dict | None = None
        self._sim_lock = threading.Lock()
        self._pending_pushes: dict[str, int] = {}
        self._finished = False
        self.pub_params = self.create_publisher(DiagnosticStatus, "noise/parameters", LATCHED)
        self.pub_imu = self.create_publisher(Imu, "imu/data", 100)
        self.pub_sim = self.create_publisher(Imu, "imu/simulated", 100)
        self._imu_sub = None
        self.create_subscription(String, "recording/done", self._on_recording, LATCHED)
        self.create_service(Trigger, "~/analyze", self._srv_analyze)
        self.create_timer(float(self.p["push_retry_period_s"]), self._push_all)
        if self.p["exit_after_analysis"]:
            self.create_timer(0.2, self._exit_when_done)
        if self.p["model_path"]:
            self._load_models(self.p["model_path"])
        elif self.p["bag_path"] or self.p["recording_dir"]:
            self._start_analysis()

    def _finish(self, code: int) -> None:
        """An analysis ended (0: published; else failed): an offline scene exits with the code."""
        self._finished = True
        if code and self.p["exit_after_analysis"]:
            self.exit_code = code

    def _exit_when_done(self) -> None:
        if self._finished and not self._pending_pushes and self.exit_code is None:
            self.exit_code = 0

    # --- analysis ---------------------------------------------------------------------
    def _start_analysis(self, recording_dir: str | None = None) -> bool:
        if not self._busy.acquire(blocking=False):
            return False
        threading.Thread(target=self._analyze, args=(recording_dir,), daemon=True).start()
        return True

    def _analyze(self, recording_dir: str | None) -> None:
        from gyro_allan import analysis
        code = 0
        src = recording_dir or self.p["recording_dir"] or self.p["bag_path"]
        try:
            out = Path(self.p["output_dir"])
            if recording_dir or self.p["recording_dir"]:
                from gyro_allan.recording import read_recording
                series = read_recording(src, self.p["imu_topic"], frame_id=self.p["imu_frame_id"] or None)[0]
            else:
                # a bag, or a recorder directory given as one, read as the CLI reads them
                series = analysis.read_source(src, self.p["imu_topic"], keep_motion=bool(self.p["keep_motion"]),
                                              frame_id=self.p["imu_frame_id"] or None)
            label = Path(src).name
            summary = analysis.analyze_series(series, self.axes, out, label=label)
            for key, why in summary["errors"].items():
                self.get_logger().error(f"{key}: the fit failed ({why})")
            for key, why in summary["not_measured"].items():
                self.get_logger().info(f"{key}: not measured — {why}")
            if not summary["axes"]:
                raise GyroAllanError("no axis could be fitted: " + "; ".join(summary["errors"].values()))
            docs = {}
            for key, doc in summary["axes"].items():
                doc["path"] = str((out / key / "model.json").resolve())
                docs[key] = doc
                self.get_logger().info(f"fitted {label} {key}: " + report_line(doc))
            common = {"source": str(Path(src).resolve()), "output_dir": str(out.resolve()),
                      "imu_yaml": str((out / "imu.yaml").resolve()),
                      "plot": str((out / "allan.png").resolve()),
                      "motion_samples_excluded": str(summary["used"]["motion_samples_excluded"]),
                      "analysed_duration_s": f"{summary['used']['duration_s']:.6g}",
                      "analysed_segments": str(summary["used"]["segments"]),
                      "analysed_samples": str(summary["used"]["samples"]),
                      **{f"{k}.not_measured": why for k, why in summary["not_measured"].items()}}
            self._set_models(docs, common, summary["errors"], summary.get("warnings", []))
            self.get_logger().info(f"wrote {out / 'imu.yaml'}, {out / 'allan.png'} and one model.json per axis "
                                   f"({', '.join(docs)}); {analysis.used_line(summary['used'])}")
        except GyroAllanError as exc:
            self._report_failure(src, str(exc))
            code = 2
        except Exception as exc:  # noqa: BLE001 - a node must report, not die
            self._report_failure(src, f"{type(exc).__name__}: {exc}")
            code = 1
        finally:
            self._busy.release()
            self._finish(code)

    def _report_failure(self, source: str | None, why: str) -> None:
        """A failed analysis on noise/parameters (latched): ERROR with the reason. The previous
        model, if any, stays in force (imu/data, imu/simulated, the EKF push) and its values
        stay in the message, under a message that says whose they are; never silently."""
        before = self._fields.get("source") or self._fields.get("model_path")
        text = (f"analysis of {source or 'the recording'} failed: {why}; "
                + (f"the values are still the previous model's ({before})" if self.docs else "no model is published"))
        self.get_logger().error(text)
        msg = DiagnosticStatus(name="gyro_allan: noise model", hardware_id=self.p["simulated_frame_id"],
                               level=DiagnosticStatus.ERROR, message=text)
        fields = {**self._fields, "analysis_failed": why, "failed_source": str(source or "")}
        msg.values = [KeyValue(key=k, value=v) for k, v in fields.items()]
        self.pub_params.publish(msg)

    def _load_models(self, path: str) -> None:
        """model_path: one model.json (that axis), or an analysis output directory (every axis in it)."""
        p = Path(path)
        files = {p.parent.name if p.parent.name in SIM_STREAM else None: p} if p.is_file() else {
            d.name: d / "model.json" for d in sorted(p.iterdir()) if d.name in SIM_STREAM and (d / "model.json").exists()}
        if not files:
            raise GyroAllanError(f"model_path {path} holds no <quantity>_<axis>/model.json — give a model.json "
                                 f"or the output directory of gyro-allan analyze BAG / the analysis node")
        docs = {}
        for key, f in files.items():
            try:
                doc = json.loads(f.read_text())
                doc["path"] = str(f.resolve())
                key = key or axis_key(doc.get("quantity", "gyro"), doc["axis"])
            except (OSError, json.JSONDecodeError, KeyError) as exc:
                raise GyroAllanError(f"cannot use model {f} ({exc}) — give a model.json from gyro-allan analyze") from None
            docs[key] = doc
        self.keys = list(docs)
        self.axes = [tuple(k.split("_")) for k in self.keys]
        self._set_models(docs, {"model_path": str(p.resolve())}, {})
        self._finish(0)

    def _set_models(self, docs: dict[str, dict], common: dict[str, str], errors: dict[str, str],
                    warnings: list[str] | None = None) -> None:
        """Load and publish the models: noise/parameters is WARN, with each statement in its
        message, when a fit does not describe its curve, an axis failed, or the recording
        needed a warning (held samples, a stretch at another rate, motion, gravity's scale:
        analysis.analyze_series' warnings, once only logged, so an EKF watching the status
        took part of a recording, or a rate the driver doubled, for the answer)."""
        from gyro_allan.report import load_model_json
        self.models = {k: load_model_json(d["path"]) for k, d in docs.items()}
        self.docs = docs
        #: (Imu covariance field, diagonal index, per-sample variance) of every analysed axis
        self._cov = [(COVARIANCE_FIELD[k.split("_")[0]], 4 * AXES[k.split("_")[1]], per_sample_variance(d))
                     for k, d in docs.items()]
        statements = [f"{k}: {d['fit_statement']}" for k, d in docs.items() if d.get("fit_statement")]
        statements += [f"{k}: the fit failed ({why})" for k, why in errors.items()]
        statements += list(warnings or [])
        msg = DiagnosticStatus(name="gyro_allan: noise model", hardware_id=self.p["simulated_frame_id"],
                               level=DiagnosticStatus.WARN if statements else DiagnosticStatus.OK,
                               message="; ".join(statements) or
                               f"{sum(len(d['terms']) for d in docs.values())} terms kept on {len(docs)} axes")
        for line in statements:
            self.get_logger().warning(line)
        fields = all_parameter_fields(docs, {"axes": ",".join(docs), **common})
        fields.update({f"{k}.error": why for k, why in errors.items()})
        fields.update({f"warning_{i}": w for i, w in enumerate(warnings or [], 1)})
        msg.values = [KeyValue(key=k, value=v) for k, v in fields.items()]
        self._fields = fields
        self.pub_params.publish(msg)
        if self.p["republish_covariance"] and self._imu_sub is None:
            # subscribed only once there is a covariance to add (no load while recording)
            self._imu_sub = self.create_subscription(Imu, self.p["imu_topic"], self._on_imu,
                                                     QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
        self._pending_pushes = {t: 0 for t in self.p["ekf_targets"] if t}
        self._push_all()
        if self.p["publish_simulated"]:
            self._start_simulation()      # again on every new model: never the last one's noise

    # --- EKF push ---------------------------------------------------------------------
    def _push_value(self, key: str | None, term: str, unit: str) -> float | None:
        """The SI value of a map entry, or None when the term was omitted (it is not pushed)."""
        if key is None:
            quantity = term_quantity(term)
            keys = [k for k in self.docs if k.startswith(quantity)]
            amplitude = PAIRED_AMPLITUDE.get(term)
            if amplitude is not None:
                # a correlation time or frequency has no worst value of its own: it comes from
                # the axis whose amplitude is pushed, so the pair (sd, T_c) is one axis' fit
                unit_si = UNITS_BY_TERM[quantity][amplitude][0]
                ranked = [(a, k) for k in keys if (a := self._push_value(k, amplitude, unit_si)) is not None]
                return self._push_value(max(ranked)[1], term, unit) if ranked else None
            values = [v for k in keys if (v := self._push_value(k, term, unit)) is not None]
            return max(values) if values else None    # the worst axis, as Kalibr's imu.yaml
        doc = self.docs.get(key)
        if doc is None:
            return None
        if term == "imu_variance":
            return per_sample_variance(doc)
        if term in EKF_TERMS:
            v = doc.get("ekf", {}).get(EKF_TERMS[term])
            return None if v is None else UNIT_FROM_SI[unit](v)
        if term in PARAMETER_TERMS:
            name, field = PARAMETER_TERMS[term]
            t = doc["terms"].get(name)
            return UNIT_FROM_SI[unit](t[field]) if t else None
        t = doc["terms"].get(term)
        return UNIT_FROM_SI[unit](t["value"]) if t else None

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
        skipped = []
        for key, term, pname, unit in self.pmap:
            value = self._push_value(key, term, unit)
            if value is None:
                skipped.append(f"{pname} ({(key + '.') if key else ''}{term})")    # an omitted term is not pushed
                continue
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
                if skipped:
                    # never a silent gap: the target keeps its own value of these
                    self.get_logger().warning(
                        f"did not push {', '.join(skipped)} to {target}: the term is not in the model (left out, "
                        f"see omitted_* on noise/parameters); {target} keeps its own value")
            self.destroy_client(client)
        future.add_done_callback(done)

    # --- republish and simulate -----------------------------------------------------------
    def _on_imu(self, msg: Imu) -> None:
        for field, index, variance in self._cov:
            getattr(msg, field)[index] = variance
        self.pub_imu.publish(msg)

    def _start_simulation(self) -> None:
        """Simulators of the current models (replacing an earlier model's), one timer."""
        from gyro_allan.core.simulate import Simulator
        rate = float(self.p["simulated_rate_hz"]) or float(next(iter(self.docs.values()))["sample_rate_hz"])
        seed = int(self.p["simulation_seed"])
        sims = {k: Simulator(m, rate, np.random.default_rng([seed, SIM_STREAM[k]])) for k, m in self.models.items()}
        template = Imu()
        template.header.frame_id = self.p["simulated_frame_id"]
        template.orientation_covariance[0] = -1.0
        for quantity in ("gyro", "accel"):
            if not any(k.startswith(quantity) for k in sims):
                getattr(template, COVARIANCE_FIELD[quantity])[0] = -1.0   # not simulated
        for key, doc in self.docs.items():
            quantity, axis = key.split("_")
            getattr(template, COVARIANCE_FIELD[quantity])[4 * AXES[axis]] = per_sample_variance(doc)
        with self._sim_lock:       # the timer's batch sees the old state or the new, whole
            first = self._sims is None
            self._sim_rate, self._sims, self._sim_template = rate, sims, template
            self._sim_k, self._sim_t0 = 0, self.get_clock().now().nanoseconds
        if first:
            self.create_timer(0.02, self._publish_simulated)
        self.get_logger().info(f"publishing imu/simulated at {rate:g} Hz on {', '.join(self._sims)} "
                               f"(noise only: no gravity, no constant bias; seed {seed})")

    def _publish_simulated(self) -> None:
        with self._sim_lock:
            self._publish_simulated_batch()

    def _publish_simulated_batch(self) -> None:
        now = self.get_clock().now().nanoseconds
        due = int((now - self._sim_t0) * 1e-9 * self._sim_rate)
        n = due - self._sim_k
        if n <= 0:
            return
        m = self._sim_template
        # (vector of the message, axis, samples) per simulated axis, resolved once per batch
        columns = [(getattr(m, VECTOR_FIELD[k.split("_")[0]]), k.split("_")[1], sim.generate(n).tolist())
                   for k, sim in self._sims.items()]
        for j in range(n):
            t = self._sim_t0 + int((self._sim_k + j) / self._sim_rate * 1e9)
            m.header.stamp.sec, m.header.stamp.nanosec = t // 1_000_000_000, t % 1_000_000_000
            for vector, axis, y in columns:
                setattr(vector, axis, y[j])
            self.pub_sim.publish(m)    # serialised at once: one message object is refilled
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


def report_line(doc: dict) -> str:
    """The kept terms of one axis with their intervals, the floor beside B, and what was omitted."""
    parts = []
    for n, t in doc["terms"].items():
        parts.append(f"{n} {t['display_value']:.4g} {t['display_unit']} "
                     f"[{t['display_ci68'][0]:.4g}, {t['display_ci68'][1]:.4g}]")
        floor = t.get("bias_stability_floor")
        if floor:
            parts[-1] += (f" (bias stability, the ADEV floor 0.664 B: {floor['display_value']:.4g} "
                          f"{floor['display_unit']} at tau {floor['tau_s']:.3g} s)")
    return ", ".join(parts) + f"; omitted: {', '.join(doc['omitted']) or 'none'}"


def main(args: list[str] | None = None) -> None:
    run_node(NoiseAnalysis, args, threads=2)


if __name__ == "__main__":
    main()
