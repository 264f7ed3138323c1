"""The firmware's host build streamed through a real pty into crm100_driver, and the
driver's spidev transport over the firmware's simulated CRM100; each node in its own
process, the listener in this one."""

from __future__ import annotations

import csv
import math
import os
import subprocess
import tty
from pathlib import Path

import numpy as np

from gyro_allan.crm100 import command_message, crm_response, response_ok
from gyro_allan.io.bridge import encode_frame
from test_crm100_driver import collect, start_driver

SCALE = {0x38: 96.0, 0x30: 48.0, 0x28: 24.0, 0x20: 8.0}


def test_the_host_firmware_through_a_pty_is_published_sample_for_sample(spawn, listener, tmp_path, firmware_host):
    master, slave = os.openpty()
    tty.setraw(slave)
    port = tmp_path / "ttyBRIDGE"
    port.symlink_to(os.ttyname(slave))
    got = collect(listener)
    drv = start_driver(spawn, listener, port, "-p", "rate_hz:=1000.0", "-p", "range_dps:=300.0")
    truth = tmp_path / "truth.csv"
    # 5 s at 1 kHz in real time: power-on reset and start-up, an answer with a bad checksum
    # every 250, the range switched to +-75 deg/s at sample 2500
    stream = subprocess.run([str(firmware_host / "bridge_stream"), "--rate-hz", "1000", "--seconds", "5",
                             "--realtime", "--truth", str(truth), "--corrupt-every", "250",
                             "--range-at", "2500:0x38"], stdout=master, stderr=subprocess.PIPE, timeout=60)
    assert stream.returncode == 0, stream.stderr
    rows = list(csv.DictReader(open(truth)))
    usable = [r for r in rows if int(r["flags"]) == 0]
    listener.spin_for(10.0, until=lambda: len(got["imu"]) >= len(usable))
    listener.spin_for(1.5)
    want = np.array([math.radians(int(r["rate_lsb"]) / SCALE[int(r["range_command"])]) for r in usable])
    rates = np.array([m.angular_velocity.z for m in got["imu"]])
    # 100 ms of reset hold without messages, then one frame per tick; 300 ms of start-up
    corrupted = [r for r in rows if int(r["flags"]) == 2]
    assert len(rows) == 5000 - 99 and len(corrupted) == 18 and len(usable) == len(rows) - 300 - 18
    assert rates.size == want.size, f"{rates.size} published, {want.size} usable: {got['diag'][-1]}"
    np.testing.assert_allclose(rates, want, rtol=0, atol=1e-12)
    # the stamps are the bridge's microseconds: 1 ms steps, a gap where a frame was unusable
    stamps = np.array([m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for m in got["imu"]])
    steps = np.diff(stamps)
    assert np.all(steps > 0)
    assert abs(np.median(steps) - 1e-3) < 1e-6 and np.sum(steps > 1.5e-3) == 18
    last = got["diag"][-1]
    assert int(last["in_reset_frames"]) == 300 and int(last["crm_checksum_errors"]) == 19
    assert int(last["unusable_frames_not_published"]) == 318 and int(last["counter_gaps"]) == 0
    # a bridge that sends a range byte no CRM100 range has: scaled by range_dps, and said once
    n = len(got["imu"])
    os.write(master, b"".join(encode_frame(k, 10_000_000 + 1000 * k, crm_response(0, 240, 600), 0, 0x00)
                              for k in range(5)))
    listener.spin_for(5.0, until=lambda: len(got["imu"]) >= n + 5)
    assert [m.angular_velocity.z for m in got["imu"][n:]] == [math.radians(10.0)] * 5
    assert drv.text().count("bridge reports range byte 0x00, not a CRM100 range command") == 1
    assert drv.alive()
    os.close(master)
    os.close(slave)


def test_the_spidev_transport_publishes_the_simulated_sensor(spawn, listener, tmp_path, firmware_host):
    log = tmp_path / "spi.csv"
    here = Path(__file__).resolve().parents[1]
    script = (f"import sys; sys.path.insert(0, {str(here)!r}); import crm100_sim; "
              f"crm100_sim.install({str(firmware_host / 'libcrm100_sim.so')!r}, {str(log)!r}); "
              "from gyro_allan.nodes.crm100_driver import main; main(sys.argv[1:])")
    got = collect(listener)
    drv = spawn("driver_spi", "-c", script, "--ros-args", "-p", "transport:=spidev", "-p",
                "spi_device:=/dev/spidev0.0", "-p", "rate_hz:=1000.0", "-p", "range_dps:=150.0",
                env_extra={"SIM_CORRUPT_EVERY": "100"})
    listener.spin_for(15.0, until=lambda: len(got["imu"]) > 3000)
    drv.stop()
    listener.spin_for(1.0)
    assert len(got["imu"]) > 3000, drv.text()
    entries = [line.split(",") for line in log.read_text().splitlines()]
    # every logged message but the first (taken under the power-on range) and the corrupted ones
    assert all(e[1] == command_message(0x30).hex() for e in entries)
    want = [math.radians(int(e[3]) / 48.0) for e in entries[1:] if response_ok(bytes.fromhex(e[2]))]
    assert len(entries) - 1 - len(want) >= len(entries) // 100 - 1
    rates = [m.angular_velocity.z for m in got["imu"]]
    # the listener may have matched a few messages late: the published run is a contiguous run of want
    k = next(i for i in range(len(want)) if np.allclose(want[i:i + 50], rates[:50], rtol=0, atol=1e-12))
    np.testing.assert_allclose(rates, want[k:k + len(rates)], rtol=0, atol=1e-12)
    assert any("opened /dev/spidev0.0 at 1000000 Hz, SPI mode 0" in line for line in drv.text().splitlines())
    last = got["diag"][-1]
    assert int(last["crm_checksum_errors"]) >= 25 and "late_ticks" in last
    stamps = np.array([m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for m in got["imu"]])
    assert abs(np.median(np.diff(stamps)) - 1e-3) < 5e-5
