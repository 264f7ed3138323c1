"""ROS 2 driver for the CRM100: imu/data_raw, imu/temperature, /diagnostics.

A thin adapter: a transport reads bytes (``transport: serial``, io.serial_link: the
bridge firmware's frames; ``transport: spidev``, io.spi_link: the sensor on the host's own
SPI bus, framed alike), io.bridge parses frames, io.clock stamps them; this node converts
to messages and publishes. A frame flagged SPI error, bad CRM checksum or sensor in reset
carries no usable rate: it is counted in the diagnostics and not published, so its
sample is a gap in the stamps, never a wrong value. Never exits on a missing or lost
port: it closes, retries every second, logs once per outage and resumes by itself.

Messages (REP 145): angular_velocity in rad/s on the sensitive ``axis``; the two other
axes are not measured, read 0 and carry ``insensitive_axis_variance_rad2_s2`` on their
diagonal so estimators ignore them; orientation_covariance[0] = -1 and
linear_acceleration_covariance[0] = -1 (not provided). The sensitive-axis variance is
``noise_stddev_rad_s``^2, or the per-sample variance of a ``noise_model_path`` model.json
at ``rate_hz``, or 0 (unknown) when neither is given.

``rate_hz`` is checked against the rate the bridge samples at, its counter over its own
clock (io.bridge.device_rate_hz, over at least 2 s of device time, lost frames included):
off by more than RATE_TOLERANCE, /diagnostics turns WARN and one line says which rate to
set (the variance from a model and the stamps' step across reconnects depend on it).
"""

from __future__ import annotations

import math
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Imu, Temperature

from gyro_allan.crm100 import RANGE_BY_COMMAND, RANGES, scale_lsb_per_dps, temperature_degc
from gyro_allan.errors import GyroAllanError
from gyro_allan.nodes import declare_parameters, run_node
from gyro_allan.io.bridge import BridgeParser, Frame, device_rate_hz
from gyro_allan.io.clock import DeviceClock, DeviceTimeline
from gyro_allan.io.serial_link import SerialLink
from gyro_allan.io.spi_link import SpiLink

AXES = ("x", "y", "z")
#: every parameter this node declares, with its default (config/crm100.yaml documents them)
PARAMETERS = {
    "transport": "serial",
    "port": "/dev/ttyUSB0",
    "baud": 460800,
    "spi_device": "/dev/spidev0.0",
    "spi_speed_hz": 1000000,
    "spi_mode": 0,
    "frame_id": "imu_link",
    "axis": "z",
    "range_dps": 300.0,
    "scale_lsb_per_dps": 0.0,
    "timestamp_source": "device",
    "rate_hz": 100.0,
    "noise_stddev_rad_s": 0.0,
    "noise_model_path": "",
    "insensitive_axis_variance_rad2_s2": 1.0e6,
    "reconnect_period_s": 1.0,
    "stale_timeout_s": 1.0,
    "publisher_depth": 1000,
}


#: rate_hz and the bridge's measured sample rate may differ this much (a crystal's ppm and
#: a window's one sample are far below it; a wrong setting, 2x or 1.25x, far above)
RATE_TOLERANCE = 0.02


class Crm100Driver(Node):
    """Reads bridge frames on a thread and publishes them; diagnostics on a 1 Hz timer."""

    def __init__(self) -> None:
        super().__init__("crm100_driver")
        self._running = False
        p = declare_parameters(self, PARAMETERS)
        if p["axis"] not in AXES:
            raise GyroAllanError(f"axis {p['axis']!r} is not an axis — give x, y or z")
        if not (math.isfinite(float(p["rate_hz"])) and float(p["rate_hz"]) > 0):
            raise GyroAllanError(f"rate_hz {p['rate_hz']} must be a positive number of Hz — e.g. 100.0")
        if p["timestamp_source"] not in ("device", "host", "device_unanchored"):
            raise GyroAllanError(f"timestamp_source {p['timestamp_source']!r} is unknown — give device, host or "
                                 f"device_unanchored")
        self.p = p
        self.axis = AXES.index(p["axis"])
        self.variance = self._sensitive_variance()
        qos = QoSProfile(depth=int(p["publisher_depth"]), reliability=ReliabilityPolicy.RELIABLE)
        self.pub_imu = self.create_publisher(Imu, "imu/data_raw", qos)
        self._template = Imu()
        self._template.header.frame_id = p["frame_id"]
        self._template.orientation_covariance[0] = -1.0
        self._template.linear_acceleration_covariance[0] = -1.0
        big = float(p["insensitive_axis_variance_rad2_s2"])
        for k in range(3):
            self._template.angular_velocity_covariance[4 * k] = self.variance if k == self.axis else big
        self.pub_temp = self.create_publisher(Temperature, "imu/temperature", 10)
        self.pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.parser = BridgeParser()
        self.clock_anchor = DeviceClock()
        self.timeline = DeviceTimeline()
        self.link = self._transport()
        self._warned_range: int | None = None
        self._last_frame_wall = 0.0
        self._frames_at_last_diag = 0
        self._junk_at_last_diag = 0
        #: the bridge's sample rate over the last >= 2 s of its clock, and the sums it started from
        self.device_rate_hz: float | None = None
        self._rate_mark = (0, 0)
        self._rate_warned = False
        self._last_diag_wall = time.monotonic()
        self._no_frame_since = time.monotonic()
        self._baud_warned = False
        self._running = True
        self._was_open = False
        self._step_ns = int(round(1e9 / float(p["rate_hz"])))
        self._thread = threading.Thread(target=self._read_loop, name="crm100_reader", daemon=True)
        self._thread.start()
        self.create_timer(1.0, self._publish_diagnostics)

    # --- parameters ---------------------------------------------------------------
    def _transport(self) -> SerialLink | SpiLink:
        p = self.p
        if p["transport"] == "serial":
            return SerialLink(p["port"], int(p["baud"]), self._log, float(p["reconnect_period_s"]))
        if p["transport"] == "spidev":
            if float(p["range_dps"]) not in RANGES:
                raise GyroAllanError(f"range_dps {p['range_dps']:g} is not a CRM100 range — give 75, 150, 300 or 900")
            return SpiLink(p["spi_device"], int(p["spi_speed_hz"]), int(p["spi_mode"]),
                           RANGES[float(p["range_dps"])][0], float(p["rate_hz"]), self._log,
                           float(p["reconnect_period_s"]))
        raise GyroAllanError(f"transport {p['transport']!r} is unknown — give serial or spidev")

    def _sensitive_variance(self) -> float:
        path = self.p["noise_model_path"]
        if path:
            from gyro_allan.report import load_model_json
            model = load_model_json(path)
            return model.imu_rate_variance(float(self.p["rate_hz"]))
        sd = float(self.p["noise_stddev_rad_s"])
        return sd * sd

    def _log(self, level: str, text: str) -> None:
        # one call site per severity: rclpy refuses a severity change at a call site
        logger = self.get_logger()
        if level == "error":
            logger.error(text)
        elif level == "warn":
            logger.warning(text)
        else:
            logger.info(text)

    # --- data path ----------------------------------------------------------------
    def _read_loop(self) -> None:
        while self._running:
            try:
                self._read_once()
            except Exception as exc:  # noqa: BLE001 - the reader must outlive any bad frame
                self._log("error", f"reader error ({type(exc).__name__}: {exc}) — continuing")
                time.sleep(0.1)

    def _read_once(self) -> None:
        """One read from the port: parse, stamp and publish what it completes."""
        data = self.link.read()
        if self.link.is_open and not self._was_open:
            # a (re)opened port: the bridge may have restarted, its counter and clock too
            self.parser.reset_sequence()
            self.clock_anchor.reset()
            self.timeline.reconnect()
            self._no_frame_since = time.monotonic()
        self._was_open = self.link.is_open
        if not data:
            return
        host_s = self.get_clock().now().nanoseconds * 1e-9
        frames = self.parser.feed(data)
        for i, f in enumerate(frames):
            if f.usable:
                self._publish(f, host_s - (len(frames) - 1 - i) / float(self.p["rate_hz"]))
        now = time.monotonic()
        if frames:
            self._last_frame_wall = now
            self._no_frame_since = now
            self._baud_warned = False
        elif now - self._no_frame_since > 2.0 and not self._baud_warned and self.parser.stats.junk_bytes > 200:
            self._baud_warned = True
            self._log("warn", f"receiving bytes on {self.link.port} but no valid bridge frame for 2 s "
                              f"({self.parser.stats.junk_bytes} junk bytes) — check baud (configured "
                              f"{self.p['baud']}) and that the bridge speaks frame version 1")

    def _scale(self, f: Frame) -> float:
        if self.p["scale_lsb_per_dps"] > 0:
            return float(self.p["scale_lsb_per_dps"])
        rng = RANGE_BY_COMMAND.get(f.range_command)
        if rng is None:
            rng = float(self.p["range_dps"])
            if self._warned_range != f.range_command:
                self._warned_range = f.range_command
                self._log("warn", f"bridge reports range byte 0x{f.range_command:02x}, not a CRM100 range command; "
                                  f"scaling by parameter range_dps {rng:g} — check the bridge firmware")
        elif rng != float(self.p["range_dps"]) and self._warned_range != f.range_command:
            self._warned_range = f.range_command
            self._log("warn", f"bridge reports range +-{rng:g} deg/s, parameter range_dps is "
                              f"{self.p['range_dps']:g}; using the bridge's")
        return scale_lsb_per_dps(rng)

    def _publish(self, f: Frame, host_s: float) -> None:
        t_ns: int | None = None
        if self.p["timestamp_source"] == "device":
            t_ns = self.clock_anchor.stamp_ns(f.timestamp_us, host_s)
        elif self.p["timestamp_source"] == "device_unanchored":
            # the device clock from the first frame's host time on, kept across reconnects
            # (io.clock.DeviceTimeline); integer nanoseconds: float seconds since 1970 resolve ~0.2 us
            t_ns = self.timeline.stamp_ns(f.timestamp_us, int(host_s * 1e9), self._step_ns)
        else:
            t = host_s
        if t_ns is None:
            t_ns = int(round(t * 1e9))
        msg = self._template
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(t_ns, 1_000_000_000)
        setattr(msg.angular_velocity, AXES[self.axis], math.radians(f.rate_lsb / self._scale(f)))
        # one message object, refilled per frame: publish() serialises it at once, and building
        # an Imu with its three covariance arrays costs more than the rest of the frame
        self.pub_imu.publish(msg)
        if f.counter % max(1, int(self.p["rate_hz"])) == 0:   # temperature at about 1 Hz
            t_msg = Temperature()
            t_msg.header.stamp.sec, t_msg.header.stamp.nanosec = msg.header.stamp.sec, msg.header.stamp.nanosec
            t_msg.header.frame_id = msg.header.frame_id
            t_msg.temperature = temperature_degc(f.temperature_raw)
            self.pub_temp.publish(t_msg)

    # --- diagnostics --------------------------------------------------------------
    def _rate_mismatch(self) -> bool:
        """Update device_rate_hz from the parser's sums; True (and one warning line per
        episode) while it is more than RATE_TOLERANCE away from rate_hz."""
        st = self.parser.stats
        steps, us = st.rate_steps - self._rate_mark[0], st.rate_us - self._rate_mark[1]
        measured = device_rate_hz(steps, us)
        if measured is not None:
            self.device_rate_hz = measured
            self._rate_mark = (st.rate_steps, st.rate_us)
        rate_hz = float(self.p["rate_hz"])
        off = self.device_rate_hz is not None and abs(self.device_rate_hz / rate_hz - 1.0) > RATE_TOLERANCE
        if off and not self._rate_warned:
            self._log("warn", f"the bridge on {self.link.port} samples at {self.device_rate_hz:.4g} Hz (its counter "
                              f"over its clock), parameter rate_hz is {rate_hz:g} — set rate_hz:={self.device_rate_hz:.4g} "
                              f"(the model variance and the stamps' step across reconnects use it)")
        self._rate_warned = off
        return off

    def _publish_diagnostics(self) -> None:
        st = self.parser.stats
        now = time.monotonic()
        dt = max(1e-6, now - self._last_diag_wall)
        rate = (st.frames - self._frames_at_last_diag) / dt
        self._frames_at_last_diag, self._last_diag_wall = st.frames, now
        status = DiagnosticStatus()
        status.name = "gyro_allan: crm100_driver"
        status.hardware_id = self.link.port
        if not self.link.is_open:
            status.level, status.message = DiagnosticStatus.ERROR, f"port closed: {self.link.last_error or 'not opened yet'}"
        elif now - self._last_frame_wall > float(self.p["stale_timeout_s"]):
            status.level, status.message = DiagnosticStatus.STALE, "no valid frame"
        elif self._rate_mismatch():
            status.level, status.message = DiagnosticStatus.WARN, \
                f"the bridge samples at {self.device_rate_hz:.4g} Hz, parameter rate_hz is {self.p['rate_hz']:g}"
        elif st.crm_status_faults or st.crm_checksum_errors or st.spi_errors:
            status.level, status.message = DiagnosticStatus.WARN, "sensor status, checksum or SPI faults"
        else:
            status.level, status.message = DiagnosticStatus.OK, "streaming"
        values = {"frame_rate_hz": f"{rate:.2f}",
                  "device_rate_hz": "unknown" if self.device_rate_hz is None else f"{self.device_rate_hz:.3f}",
                  "frames": st.frames, "bad_checksums": st.bad_checksums,
                  "junk_bytes": st.junk_bytes, "counter_gaps": st.counter_gaps, "missed_frames": st.missed_frames,
                  "duplicate_counters": st.duplicate_counters, "crm_status_faults": st.crm_status_faults,
                  "crm_checksum_errors": st.crm_checksum_errors, "unknown_frames": st.unknown_frames,
                  "spi_errors": st.spi_errors, "in_reset_frames": st.in_reset_frames,
                  "overrun_flags": st.overrun_flags, "unusable_frames_not_published": st.unusable_frames,
                  "reconnects": self.link.reconnects,
                  "last_status_byte": "none" if st.last_status is None else f"0x{st.last_status:02x}",
                  "port_open": str(self.link.is_open).lower()}
        if isinstance(self.link, SpiLink):
            values["late_ticks"] = self.link.late_ticks     # sample ticks this process was too late for
        status.values = [KeyValue(key=k, value=str(v)) for k, v in values.items()]
        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        arr.status = [status]
        self.pub_diag.publish(arr)

    def destroy_node(self) -> None:
        # run_node keeps the context valid until here: stop the reader before anything is torn down
        self._running = False
        if hasattr(self, "_thread"):
            self._thread.join(timeout=2.0)
            self.link.close()
        super().destroy_node()


def main(args: list[str] | None = None) -> None:
    run_node(Crm100Driver, args)


if __name__ == "__main__":
    main()
