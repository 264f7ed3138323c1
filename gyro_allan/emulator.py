"""A CRM100 behind its serial bridge, on a pseudo-terminal: no hardware needed (no rclpy).

Opens a pty, points a stable symlink at it (as udev does for /dev/serial/by-id) and
streams bridge frames (io.bridge) whose rate comes from a noise model through the
simulator (default: the seed's CRM100, N = 0.2209 deg/sqrt(h), B = 24.4691 deg/h), plus a
constant bias and the 16-bit quantisation of the chosen range. Device timestamps advance
at the nominal rate whatever the pacing, so a faster-than-real-time recording is exact.

The bridge streams only while a reader has configured the port: opening it with pyserial
sets its speed (the emulator starts the pty at 50 baud to notice). If the reader's speed
differs from the device's, the bytes arrive scrambled, as on a real UART.

Faults: garbage bytes between frames, bit flips, dropped frames, unplug/replug cycles
(the symlink vanishes and comes back on a new pty), motion bursts (a rate step added to
the signal, for the recorder's static check).

    crm100_emulator --link /tmp/crm100 --speed 0 --duration-s 3600

prints one JSON line per event on stdout (ready, disconnect, reconnect, done).
"""

from __future__ import annotations

import argparse
import errno
import json
import math
import os
import select
import sys
import termios
import time
import tty
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from gyro_allan.core.model import NoiseModel
from gyro_allan.core.simulate import Simulator
from gyro_allan.crm100 import RANGES, crm100_truth, crm_response, scale_lsb_per_dps, temperature_raw
from gyro_allan.errors import GyroAllanError, InputError
from gyro_allan.io.bridge import FLAG_OVERRUN, encode_frame, encode_frames
from gyro_allan.stop_signals import ignore_from_now, on_stop

_IDLE_SPEED = termios.B50
_BAUD_CONST = {b: getattr(termios, f"B{b}") for b in (9600, 19200, 38400, 57600, 115200, 230400, 460800,
                                                       921600, 1000000, 2000000) if hasattr(termios, f"B{b}")}


@dataclass
class Faults:
    """What goes wrong, and how often."""

    garbage_bytes: int = 0               # total junk, injected between frames in bursts
    garbage_burst: int = 256
    bit_flip_probability: float = 0.0    # per frame: one random bit flipped
    drop_probability: float = 0.0        # per frame: never sent
    disconnects: int = 0                 # unplug/replug cycles
    disconnect_every_s: float = 2.0      # wall time between unplugs
    disconnect_for_s: float = 0.5        # wall time unplugged
    #: (start_s, duration_s, rate_dps) in device time
    motion: list[tuple[float, float, float]] = field(default_factory=list)


@dataclass
class EmulatorConfig:
    link: str
    rate_hz: float = 100.0
    #: x real time; 0 = as fast as the reader takes it. At exactly 1 the bridge behaves as
    #: hardware does (a reader too slow loses frames, flagged as overrun); at any other
    #: speed it waits for the reader, so a fast recording is complete
    speed: float = 1.0
    duration_s: float | None = None      # device time; None = until stopped
    bias_dps: float = 0.35
    range_dps: float = 300.0
    temperature_degc: float = 25.0
    device_baud: int = 460800
    seed: int = 0
    start_delay_s: float = 0.0
    record: str | None = None            # .npz of what was sent: counter, timestamp_us, rate_rad_s
    model: NoiseModel = field(default_factory=crm100_truth)
    faults: Faults = field(default_factory=Faults)


def _emit(event: str, **kw) -> None:
    print(json.dumps({"event": event, "wall_s": time.time(), **kw}), flush=True)


class Crm100Emulator:
    """Streams bridge frames into a pty until the duration is reached or stop() is called."""

    def __init__(self, cfg: EmulatorConfig) -> None:
        if cfg.rate_hz <= 0 or not math.isfinite(cfg.rate_hz):
            raise InputError(f"--rate-hz {cfg.rate_hz} must be positive — e.g. --rate-hz 100")
        if float(cfg.range_dps) not in RANGES:
            raise InputError(f"--range-dps {cfg.range_dps} is not a CRM100 range — use one of {sorted(RANGES)}")
        self.cfg = cfg
        self.rng = np.random.default_rng(cfg.seed)
        sim_rng, self._fault_rng = self.rng.spawn(2)
        hi = cfg.duration_s if cfg.duration_s else 1e5
        self.sim = Simulator(cfg.model, cfg.rate_hz, sim_rng, tau_range_s=(1.0 / cfg.rate_hz, max(hi, 10.0 / cfg.rate_hz)))
        self.scale = scale_lsb_per_dps(cfg.range_dps)
        self.range_command = RANGES[float(cfg.range_dps)][0]
        self.temp_raw = temperature_raw(cfg.temperature_degc)
        self.k = 0
        self.stats = {"frames_sent": 0, "frames_dropped": 0, "frames_unattached": 0, "garbage_bytes": 0,
                      "bit_flips": 0, "disconnects": 0, "scrambled_bytes": 0, "overruns": 0}
        self._stop = False
        self._master = self._slave = -1
        self._garbage_left = cfg.faults.garbage_bytes
        # spread the garbage over the first half of the run (or 10 s when unbounded)
        frames_half = 0.5 * cfg.rate_hz * (cfg.duration_s or 20.0)
        bursts = cfg.faults.garbage_bytes / max(1, cfg.faults.garbage_burst)
        self._garbage_p = min(1.0, bursts / max(1.0, frames_half))
        self._overrun = False
        self._rec: list[np.ndarray] = []

    # --- pty ------------------------------------------------------------------------
    def _plug(self) -> None:
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)
        attrs = termios.tcgetattr(self._slave)
        attrs[4] = attrs[5] = _IDLE_SPEED
        termios.tcsetattr(self._slave, termios.TCSANOW, attrs)
        os.set_blocking(self._master, False)
        name = os.ttyname(self._slave)
        link = Path(self.cfg.link)
        tmp = link.with_name(link.name + ".tmp")
        if tmp.is_symlink() or tmp.exists():
            tmp.unlink()
        tmp.symlink_to(name)
        os.replace(tmp, link)
        self.pty_name = name

    def _unplug(self) -> None:
        link = Path(self.cfg.link)
        if link.is_symlink():
            link.unlink()
        for fd in (self._master, self._slave):
            if fd >= 0:
                os.close(fd)
        self._master = self._slave = -1

    def _reader_speed(self) -> int | None:
        """The speed a reader configured, or None while none has."""
        speed = termios.tcgetattr(self._slave)[4]
        return None if speed == _IDLE_SPEED else speed

    # --- signal -------------------------------------------------------------------
    def _rates_lsb(self, n: int) -> np.ndarray:
        rate = self.sim.generate(n) + math.radians(self.cfg.bias_dps)
        t = (self.k + np.arange(n)) / self.cfg.rate_hz
        for start, dur, dps in self.cfg.faults.motion:
            rate = rate + np.where((t >= start) & (t < start + dur), math.radians(dps), 0.0)
        return np.clip(np.round(np.degrees(rate) * self.scale), -32768, 32767).astype(np.int64)

    def _frames(self, lsb: np.ndarray) -> bytes:
        f = self.cfg.faults
        us_per = 1e6 / self.cfg.rate_hz
        if not (f.drop_probability or f.bit_flip_probability or self._garbage_left > 0 or self._overrun):
            k = self.k + np.arange(lsb.size)
            self.stats["frames_sent"] += lsb.size
            return encode_frames(k, np.round(k * us_per).astype(np.int64), lsb, self.temp_raw,
                                 range_command=self.range_command)
        out = bytearray()
        for j, v in enumerate(lsb):
            k = self.k + j
            if f.drop_probability and self._fault_rng.random() < f.drop_probability:
                self.stats["frames_dropped"] += 1
                continue
            flags = FLAG_OVERRUN if self._overrun else 0
            self._overrun = False
            frame = bytearray(encode_frame(k, int(round(k * us_per)), crm_response(0, int(v), self.temp_raw),
                                           flags, self.range_command))
            if f.bit_flip_probability and self._fault_rng.random() < f.bit_flip_probability:
                bit = int(self._fault_rng.integers(0, len(frame) * 8))
                frame[bit // 8] ^= 1 << (bit % 8)
                self.stats["bit_flips"] += 1
            else:
                self.stats["frames_sent"] += 1
            out += frame
            if self._garbage_left > 0 and self._fault_rng.random() < self._garbage_p:
                n = min(self._garbage_left, f.garbage_burst)
                out += self._fault_rng.integers(0, 256, n, dtype=np.uint8).tobytes()
                self._garbage_left -= n
                self.stats["garbage_bytes"] += n
        return bytes(out)

    def _write(self, data: bytes, blocking: bool) -> bool:
        """Write all of data (blocking) or as much as fits (False if any was lost)."""
        view = memoryview(data)
        while view:
            try:
                n = os.write(self._master, view)
                view = view[n:]
            except BlockingIOError:
                if not blocking:
                    return False
                select.select([], [self._master], [], 0.05)
                if self._stop:
                    return False
            except OSError as exc:
                if exc.errno in (errno.EIO, errno.EBADF):
                    return False
                raise
        return True

    # --- main loop ----------------------------------------------------------------
    def stop(self, *_: object) -> None:
        self._stop = True

    def run(self) -> dict:
        cfg = self.cfg
        self._plug()
        _emit("ready", link=cfg.link, pty=self.pty_name, rate_hz=cfg.rate_hz, speed=cfg.speed)
        if cfg.start_delay_s:
            time.sleep(cfg.start_delay_s)
        # 10 ms of wall time per write (the simulator's cost is per call, not per sample)
        block = max(1, int(round(cfg.rate_hz * 0.01 * (cfg.speed if cfg.speed > 0 else 100.0))))
        t_wall0 = time.monotonic()
        t_dev0 = 0.0
        n_total = int(round(cfg.duration_s * cfg.rate_hz)) if cfg.duration_s else None
        next_unplug = time.monotonic() + cfg.faults.disconnect_every_s if cfg.faults.disconnects else math.inf
        try:
            while not self._stop and (n_total is None or self.k < n_total):
                now = time.monotonic()
                if now >= next_unplug:
                    self._unplug()
                    self.stats["disconnects"] += 1
                    _emit("disconnect", n=self.stats["disconnects"])
                    time.sleep(cfg.faults.disconnect_for_s)
                    self._plug()
                    _emit("reconnect", n=self.stats["disconnects"], pty=self.pty_name)
                    next_unplug = (time.monotonic() + cfg.faults.disconnect_every_s
                                   if self.stats["disconnects"] < cfg.faults.disconnects else math.inf)
                speed = self._reader_speed()
                if speed is None and cfg.speed != 1.0:
                    # faster than real time: wait for a reader, so the recording is complete
                    time.sleep(0.005)
                    t_wall0, t_dev0 = time.monotonic(), self.k / cfg.rate_hz
                    continue
                n = block if n_total is None else min(block, n_total - self.k)
                if cfg.speed > 0:
                    due = t_wall0 + (self.k / cfg.rate_hz - t_dev0) / cfg.speed
                    if due > now:
                        time.sleep(due - now)
                lsb = self._rates_lsb(n)
                if cfg.record:
                    self._rec.append(np.column_stack([self.k + np.arange(n), lsb]))
                if speed is None:
                    self.stats["frames_unattached"] += n
                    self.k += n
                    continue
                sent_before = self.stats["frames_sent"]
                data = self._frames(lsb)
                if speed != _BAUD_CONST.get(cfg.device_baud):
                    # the reader's UART samples at the wrong speed: framing garbage
                    data = self._fault_rng.integers(0, 256, len(data), dtype=np.uint8).tobytes()
                    self.stats["scrambled_bytes"] += len(data)
                    self.stats["frames_sent"] = sent_before
                if not self._write(data, blocking=cfg.speed != 1.0):
                    self.stats["overruns"] += 1
                    self._overrun = True
                self.k += n
        finally:
            # let the reader drain what is still in the pty before it goes away
            # (written bytes reach the slave queue through the tty flip buffer a little
            # later, so the queue must read empty several times in a row)
            if self._master >= 0:
                deadline = time.monotonic() + 3.0
                empty = 0
                while time.monotonic() < deadline and empty < 5:
                    time.sleep(0.05)
                    empty = empty + 1 if self._pending() == 0 else 0
            self._unplug()
        summary = {"device_time_s": self.k / cfg.rate_hz, "samples": self.k, **self.stats}
        if cfg.record:
            rec = np.concatenate(self._rec) if self._rec else np.zeros((0, 2), np.int64)
            np.savez(cfg.record, counter=rec[:, 0], rate_lsb=rec[:, 1],
                     rate_rad_s=np.radians(rec[:, 1] / self.scale), rate_hz=cfg.rate_hz,
                     scale_lsb_per_dps=self.scale)
            summary["record"] = cfg.record
        _emit("done", **summary)
        return summary

    def _pending(self) -> int:
        import fcntl
        buf = bytearray(4)
        try:
            fcntl.ioctl(self._slave, termios.TIOCINQ, buf)
        except OSError:
            return 0
        return int.from_bytes(buf, sys.byteorder)


def _motion(spec: str) -> tuple[float, float, float]:
    try:
        start, dur, dps = (float(v) for v in spec.split(":"))
    except ValueError:
        raise InputError(f"--motion {spec!r} is not a motion burst — write START_S:DURATION_S:RATE_DPS, e.g. 20:3:5") from None
    return start, dur, dps


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="crm100_emulator", description=__doc__.split("\n\n")[0])
    p.add_argument("--link", required=True, help="symlink to create for the pty (the driver's port)")
    p.add_argument("--rate-hz", type=float, default=100.0)
    p.add_argument("--speed", type=float, default=1.0, help="x real time; 0 = as fast as the reader reads")
    p.add_argument("--duration-s", type=float, help="device time to stream (default: until SIGTERM)")
    p.add_argument("--bias-dps", type=float, default=0.35)
    p.add_argument("--range-dps", type=float, default=300.0)
    p.add_argument("--device-baud", type=int, default=460800)
    p.add_argument("--model", help="model.json to draw the noise from (default: the seed's CRM100)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--start-delay-s", type=float, default=0.0)
    p.add_argument("--record", help="write what was sent to this .npz")
    p.add_argument("--garbage-bytes", type=int, default=0)
    p.add_argument("--bit-flip-probability", type=float, default=0.0)
    p.add_argument("--drop-probability", type=float, default=0.0)
    p.add_argument("--disconnects", type=int, default=0)
    p.add_argument("--disconnect-every-s", type=float, default=2.0)
    p.add_argument("--disconnect-for-s", type=float, default=0.5)
    p.add_argument("--motion", action="append", default=[], type=str, help="START_S:DURATION_S:RATE_DPS (repeatable)")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        model = crm100_truth()
        if args.model:
            from gyro_allan.report import load_model_json
            model = load_model_json(args.model)
        faults = Faults(args.garbage_bytes, 256, args.bit_flip_probability, args.drop_probability,
                        args.disconnects, args.disconnect_every_s, args.disconnect_for_s,
                        [_motion(m) for m in args.motion])
        cfg = EmulatorConfig(args.link, args.rate_hz, args.speed, args.duration_s, args.bias_dps,
                             args.range_dps, 25.0, args.device_baud, args.seed, args.start_delay_s,
                             args.record, model, faults)
        emu = Crm100Emulator(cfg)
    except GyroAllanError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    on_stop(lambda _signum: emu.stop())
    emu.run()
    ignore_from_now()
    return 0


if __name__ == "__main__":
    sys.exit(main())
