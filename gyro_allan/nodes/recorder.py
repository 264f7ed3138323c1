"""ROS 2 recorder of hours of static IMU data: rosbag2 segments, crash-safe, with a static check.

Subscribes to imu/data_raw as serialised messages (no deserialisation per message),
writes them every ``flush_period_s`` of wall time into a rosbag2 segment under ``output_dir``
and commits (recording.SegmentWriter), so memory stays bounded and a SIGKILL loses at most
one flush period: a second of a real-time sensor's data, S seconds of a source replayed S
times faster (an emulator at 40x: 40 s). Commits are fsynced: flushing by data instead
(tried: a commit per flush_period_s of data) fell behind at 40x with a 0.25 s period, 160
commits a second, and left 2531 gaps in test_live_stop's recording. A restart opens a new
segment. Gaps, disorder, duplicates and motion
(recording.StaticCheck) are counted, written to quality.json and reported, never
silently dropped: the analysis excludes the motion intervals listed there.

A restart resumes the recording: quality.json (counts, motion intervals, the static
check's learned noise) is loaded, what the disk holds beyond it is counted, and the
target counts the data of every run (recording.Quality).

A live Allan curve per recorded axis (gyro_allan.progress, core.live) is refitted every
``live_fit_period_s`` of sensor time on a worker thread and published on recording/progress
(std_msgs/String JSON, transient local: per axis and term the value, 68 % interval,
half-width and, for each ``stop_when`` target, the planned remaining time), in
/diagnostics and drawn to live_allan.png. With ``stop_when`` (e.g. ['bias_instability:3%'])
the recording ends as soon as every target is reached on every axis and the fit passes
its goodness-of-fit gate; ``target_duration_s`` is the cap.

Services ~/start and ~/stop (std_srvs/Trigger). When the recording ends the segment is
closed and recording/done (std_msgs/String, transient local) carries {"output_dir",
"segments", "recorded_s", "duration_s", "reason" ("targets reached", "cap" or "stopped"),
"targets_reached_at_s" (the data the deciding refit saw; null unless the targets stopped
it), "quality"} as JSON for the analysis node.
"""

from __future__ import annotations

import json
import sqlite3
import time
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Imu
from std_msgs.msg import String
from std_srvs.srv import Trigger

from gyro_allan.axes import AXES, parse_axes
from gyro_allan.errors import GyroAllanError
from gyro_allan.io.timing import nominal_step
from gyro_allan.nodes import LATCHED, declare_parameters, run_node
from gyro_allan.progress import LiveAxes, evaluate, parse_stop_when, plot
from gyro_allan.recording import (Quality, SegmentWriter, StaticCheck, decode_raw, restore_checks, segments,
                                  unaccounted, write_quality)

PARAMETERS = {
    "output_dir": "gyro_allan_recording",
    "target_duration_s": 3600.0,
    "topic": "imu/data_raw",
    "axes": "z",
    "flush_period_s": 1.0,
    "auto_start": True,
    "motion_threshold_sigma": 10.0,
    "subscriber_depth": 5000,
    "stop_when": [""],
    "live_fit_period_s": 60.0,
    "live_plot": True,
}



class ImuRecorder(Node):
    """Buffers one flush period of serialised messages, then writes, commits and checks them."""

    def __init__(self) -> None:
        super().__init__("imu_recorder")
        self.recording = False
        self.p = declare_parameters(self, PARAMETERS)
        self.out = Path(self.p["output_dir"])
        # motion shows on the gyros: every analysed gyro axis is checked (all three when only
        # accelerometer axes are analysed)
        gyro_axes = [AXES[a] for q, a in parse_axes(self.p["axes"]) if q == "gyro"] or [0, 1, 2]
        self.checks = {k: StaticCheck(k_sigma=float(self.p["motion_threshold_sigma"])) for k in gyro_axes}
        if not float(self.p["flush_period_s"]) > 0:
            raise GyroAllanError(f"flush_period_s {self.p['flush_period_s']} must be > 0 — e.g. 1.0")
        if not float(self.p["live_fit_period_s"]) > 0:
            raise GyroAllanError(f"live_fit_period_s {self.p['live_fit_period_s']} must be > 0 — e.g. 60.0")
        self.targets = parse_stop_when(list(self.p["stop_when"]))
        self.live = LiveAxes(parse_axes(self.p["axes"]), self.targets, float(self.p["live_fit_period_s"]))
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="live_fit")
        # live_allan.png on a thread of its own: the next fit never waits for a plot
        self._plot_pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="live_plot")
        self._fit: Future | None = None
        self._plot_job: Future | None = None
        self.progress: dict | None = None
        #: data (s) of the refit that found every target reached; the recording holds a little
        #: more: what arrived while that fit ran (at 40x a second of fitting is 40 s of data)
        self._reached_at_s: float | None = None
        self._resumed = len(segments(self.out)) if self.out.is_dir() else 0
        self.quality = self._resume()
        self.writer: SegmentWriter | None = None
        self.recording = False
        self.finished = False
        self.failed = ""
        self._buf: list[bytes] = []
        self._t_start = time.monotonic()
        self._recorded_at_start = self.quality.recorded_s
        qos = QoSProfile(depth=int(self.p["subscriber_depth"]), reliability=ReliabilityPolicy.RELIABLE)
        self.create_subscription(Imu, self.p["topic"], self._on_imu, qos, raw=True)
        self.pub_done = self.create_publisher(String, "recording/done", LATCHED)
        self.pub_progress = self.create_publisher(String, "recording/progress", LATCHED)
        self.pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.create_service(Trigger, "~/start", self._srv_start)
        self.create_service(Trigger, "~/stop", self._srv_stop)
        self.create_timer(float(self.p["flush_period_s"]), self._flush)
        self.create_timer(1.0, self._diagnostics)
        self.create_timer(0.5, self._poll_fit)
        if self._resumed:
            q = self.quality
            self.get_logger().info(f"{self._resumed} earlier segment(s) in {self.out}; they stay part of "
                                   f"the recording and a new segment starts: resuming at {q.recorded_s:.1f} s of "
                                   f"data ({q.samples} samples, {q.gaps} gaps, {len(q.intervals())} motion "
                                   f"intervals, run {q.runs + 1}); the target counts the whole recording")
        if self._resumed and self.quality.recorded_s >= float(self.p["target_duration_s"]):
            self.get_logger().info(f"the recording in {self.out} already holds its target")
            self._stop(done=True, reason="cap")
        elif self.p["auto_start"]:
            self._start()

    def _resume(self) -> Quality:
        """What earlier runs recorded: quality.json plus what the disk holds beyond it."""
        if not self._resumed:
            return Quality()
        q = Quality.load(self.out)
        restore_checks(q, self.checks)
        # one pass over the disk: what quality.json counted rebuilds the live curves; what it
        # did not (committed by a killed run) is counted first, then fed too
        extra = 0
        for _, raws in unaccounted(self.out, None):
            st, gyro, accel = decode_raw(raws)
            counted = np.zeros(st.size, bool) if q.last_ns is None else st <= q.last_ns
            if counted.any():
                self.live.feed(st[counted], gyro[counted], accel[counted], q.in_motion(st[counted]),
                               q.nominal_step_ns)
            rest = ~counted
            if rest.any():
                self._log_motion(q.update(st[rest], gyro[rest], self.checks))
                self.live.feed(st[rest], gyro[rest], accel[rest], q.in_motion(st[rest]), q.nominal_step_ns)
                extra += int(rest.sum())
        if extra:
            self.get_logger().info(f"{extra} committed message(s) of the last run were not yet in quality.json: "
                                   f"counted now")
        write_quality(self.out, q, {"segments": [str(s) for s in segments(self.out)]})
        return q

    # --- control ------------------------------------------------------------------
    def _start(self) -> str:
        if self.recording:
            return "already recording"
        if self.finished:
            return "the target duration is reached; restart the node for a new recording"
        try:
            self.writer = SegmentWriter(self.out, "/" + self.p["topic"].lstrip("/"))
        except GyroAllanError as exc:
            self.failed = str(exc)
            self.get_logger().error(str(exc))
            return str(exc)
        self.recording = True
        self.quality.runs += 1
        self.get_logger().info(f"recording {self.p['topic']} into {self.writer.path} "
                               f"(target {self.p['target_duration_s']:g} s)")
        return f"recording into {self.writer.path}"

    def _stop(self, done: bool, reason: str = "stopped") -> None:
        self._flush()
        if self.finished:
            return       # that flush reached the target and finished the recording itself
        self.recording = False
        if self.writer is not None:
            try:
                self.writer.close()
            except (OSError, sqlite3.Error) as exc:
                self.get_logger().error(f"closing {self.writer.path} failed ({exc}); its data up to the last "
                                        f"commit is kept")
            self.writer = None
        if done:
            self.finished = True
            self._final_progress()
            msg = String()
            msg.data = json.dumps({"output_dir": str(self.out.resolve()),
                                   "segments": [str(s) for s in segments(self.out)],
                                   "recorded_s": self.quality.recorded_s, "duration_s": self.quality.recorded_s,
                                   "reason": reason, "targets_reached_at_s": self._reached_at_s,
                                   "quality": self.quality.to_dict()})
            self.pub_done.publish(msg)
            what = "target reached" if reason == "cap" else reason
            self.get_logger().info(f"{what}: {self.quality.recorded_s:.1f} s in {len(segments(self.out))} "
                                   f"segment(s); published recording/done (reason {reason!r})")

    def _srv_start(self, _req, resp):
        text = self._start()
        resp.success, resp.message = self.recording, text
        return resp

    def _srv_stop(self, _req, resp):
        was = self.recording
        self._stop(done=True, reason="stopped")
        resp.success, resp.message = was, f"stopped after {self.quality.recorded_s:.1f} s"
        return resp

    # --- data ---------------------------------------------------------------------
    def _on_imu(self, raw: bytes) -> None:
        if self.recording:
            self._buf.append(raw)

    def _flush(self) -> None:
        if not self._buf or self.writer is None:
            return
        raws, self._buf = self._buf, []
        stamps, gyro, accel = decode_raw(raws)
        # the target is data of sensor time over every run: samples beyond it are not recorded
        # (a flush covers flush_period_s of wall time, i.e. many seconds of an emulator's time)
        q = self.quality
        step = q.nominal_step_ns or (nominal_step(stamps) if stamps.size > 10 else 0.0)
        reached = False
        if step > 0:
            room = int(round(float(self.p["target_duration_s"]) * 1e9 / step)) - q.samples
            if room < stamps.size:
                reached = True
                k = max(0, room)
                self.get_logger().info(f"target {self.p['target_duration_s']:g} s reached within this flush: "
                                       f"{len(raws) - k} later message(s) not recorded")
                raws, stamps, gyro, accel = raws[:k], stamps[:k], gyro[:k], accel[:k]
        if not raws:
            self._stop(done=True, reason="cap")
            return
        try:
            self.writer.write(stamps, raws)
            self.writer.commit()
        except (OSError, sqlite3.Error) as exc:
            self.failed = f"cannot write {self.writer.path} ({exc}) — free disk space or change output_dir; " \
                          f"everything up to the previous second is kept"
            self.get_logger().error(self.failed)
            self.recording = False
            return
        self._log_motion(q.update(stamps, gyro, self.checks))
        write_quality(self.out, q, {"segments": [str(s) for s in segments(self.out)]})
        self.live.feed(stamps, gyro, accel, q.in_motion(stamps), q.nominal_step_ns)
        if reached:
            self._stop(done=True, reason="cap")
            return
        self._poll_fit()

    # --- live curve ---------------------------------------------------------------
    def _evaluate(self, snap: dict, recorded_s: float, not_measured: list[str] | None = None
                  ) -> tuple[dict, dict, dict]:
        """On the worker thread: fit the snapshot and plan the targets."""
        doc, fits = evaluate(snap, self.targets, recorded_s, float(self.p["target_duration_s"]))
        doc["not_measured"] = list(not_measured or [])
        doc["curves"] = {k: {"tau_s": r.tau_s.tolist(), "adev": r.adev.tolist()} for k, r in snap.items()}
        return doc, snap, fits

    def _plot(self, snap: dict, fits: dict, recorded_s: float) -> None:
        plot(self.out / "live_allan.png", snap, fits, f"live Allan deviation after {recorded_s:.0f} s")

    def _poll_fit(self) -> None:
        """Take a finished refit (publish it, stop on reached targets); start the next one when due.

        The plot is drawn on its own thread after the fit, so a reached target is acted on as
        soon as the fit returns (at 40x, a second of plotting is 40 s more of recording)."""
        if self._fit is not None and self._fit.done():
            fut, self._fit = self._fit, None
            try:
                doc, snap, fits = fut.result()
            except Exception as exc:  # noqa: BLE001 - a failed live fit must not stop the recording
                self.get_logger().warning(f"live fit failed ({type(exc).__name__}: {exc}); recording goes on")
            else:
                self._take_progress(doc)
                busy = self._plot_job is not None and not self._plot_job.done()
                if self.p["live_plot"] and not self.finished and not busy:    # a plot still drawing: skip one
                    self._plot_job = self._plot_pool.submit(self._plot, snap, fits, doc["recorded_s"])
        if self._fit is None and self.recording and self.live.due():
            self._fit = self._pool.submit(self._evaluate, self.live.snapshot(), self.quality.recorded_s,
                                          self.live.not_measured)

    def _take_progress(self, doc: dict) -> None:
        self.progress = doc
        msg = String()
        msg.data = json.dumps(doc)
        self.pub_progress.publish(msg)
        parts = []
        for key, ax in doc["axes"].items():
            for name, t in ax.get("terms", {}).items():
                if "target_relative" in t and t.get("half_width_relative") is not None:
                    rem = t.get("remaining_s")
                    parts.append(f"{key} {name} +-{100 * t['half_width_relative']:.2f} % (target "
                                 f"{100 * t['target_relative']:g} %, "
                                 f"{'reached' if t['reached'] else ('~' + format(rem, '.0f') + ' s to go') if rem is not None else 'not reachable within the cap'})")
        if parts:
            self.get_logger().info(f"live fit at {doc['recorded_s']:.0f} s: " + "; ".join(parts))
        if self.targets and doc["targets_reached"] and self.recording and not doc.get("final"):
            self.get_logger().info(f"every stop_when target is reached at {doc['recorded_s']:.1f} s")
            self._reached_at_s = doc["recorded_s"]
            self._stop(done=True, reason="targets reached")

    def _final_progress(self) -> None:
        """The live curves at the end, fitted now (the last refit may be older)."""
        for job in (self._fit, self._plot_job):     # one plot at a time: matplotlib is not thread-safe
            if job is not None:
                try:
                    job.result()
                except Exception:  # noqa: BLE001 - reported where it is taken; the final fit follows
                    pass
        self._fit = self._plot_job = None
        snap = self.live.snapshot()
        if not snap:
            return
        try:
            doc, snap, fits = self._evaluate(snap, self.quality.recorded_s, self.live.not_measured)
            if self.p["live_plot"]:
                self._plot(snap, fits, doc["recorded_s"])
        except Exception as exc:  # noqa: BLE001 - the recording is complete either way
            self.get_logger().warning(f"final live fit failed ({type(exc).__name__}: {exc})")
            return
        doc["final"] = True
        self._take_progress(doc)

    def _log_motion(self, onsets: list[tuple[int, int, float]]) -> None:
        for stamp, k, rate in onsets:
            self.get_logger().warning(f"motion at stamp {stamp * 1e-9:.3f} s: gyro {'xyz'[k]} rate {rate:.4g} rad/s "
                                      f"is beyond {self.p['motion_threshold_sigma']:g} sigma of the static "
                                      f"reference; the interval is excluded from the analysis")

    def _diagnostics(self) -> None:
        q = self.quality
        target = float(self.p["target_duration_s"])
        elapsed = time.monotonic() - self._t_start
        speed = (q.recorded_s - self._recorded_at_start) / elapsed if elapsed > 0 else 0.0
        eta = (target - q.recorded_s) / speed if speed > 0 and q.recorded_s < target else 0.0
        st = DiagnosticStatus(name="gyro_allan: imu_recorder", hardware_id=str(self.out))
        if self.failed:
            st.level, st.message = DiagnosticStatus.ERROR, self.failed
        elif q.intervals() or q.gaps:
            st.level, st.message = DiagnosticStatus.WARN, "recording with findings (see values)"
        else:
            st.level, st.message = DiagnosticStatus.OK, "recording" if self.recording else "idle"
        live = {}
        if self.progress:
            live["live.targets_reached"] = str(self.progress["targets_reached"]).lower()
            rem = self.progress.get("remaining_s")
            live["live.remaining_s"] = "unknown" if rem is None else f"{rem:.0f}"
            for key, ax in self.progress["axes"].items():
                for name, t in ax.get("terms", {}).items():
                    if t.get("half_width_relative") is not None:
                        live[f"live.{key}.{name}.half_width_pct"] = f"{100 * t['half_width_relative']:.3g}"
        values = {"recorded_s": f"{q.recorded_s:.1f}", "target_s": f"{target:g}", "eta_s": f"{eta:.0f}",
                  "samples": q.samples, "gaps": q.gaps, "gap_s": f"{q.gap_s:.3f}", "out_of_order": q.out_of_order,
                  "duplicates": q.duplicates, "motion_intervals": len(q.intervals()), "runs": q.runs,
                  "segments": len(segments(self.out)) if self.out.is_dir() else 0, "recording": str(self.recording),
                  **live}
        st.values = [KeyValue(key=k, value=str(v)) for k, v in values.items()]
        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        arr.status = [st]
        self.pub_diag.publish(arr)
        if self.recording and int(elapsed) % 10 == 0:
            self.get_logger().info(f"recorded {q.recorded_s:.0f}/{target:g} s, {q.samples} samples, "
                                   f"ETA {eta:.0f} s, gaps {q.gaps}, motion intervals {len(q.intervals())}")

    def destroy_node(self) -> None:
        if self.recording:
            self._stop(done=False)
        if hasattr(self, "_pool"):
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._plot_pool.shutdown(wait=True, cancel_futures=True)
        super().destroy_node()


def main(args: list[str] | None = None) -> None:
    run_node(ImuRecorder, args)


if __name__ == "__main__":
    main()
