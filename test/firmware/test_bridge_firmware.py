"""The bridge firmware: its host test's frames against the Python reference, byte for byte;
the cross build; the protocol constants the C and Python sides share."""

from __future__ import annotations

import csv
import os
import re
import shutil
import subprocess
from pathlib import Path

import pytest

from gyro_allan import crm100
from gyro_allan.io import bridge
from gyro_allan.io.bridge import BridgeParser, encode_frame
from gyro_allan.nodes.crm100_driver import PARAMETERS

FIRMWARE = Path(__file__).resolve().parents[2] / "firmware" / "crm100_bridge"


@pytest.fixture(scope="module")
def host_test(firmware_host) -> dict:
    """What `make host-test` (run by the firmware_host fixture, failing on any C check) left."""
    out = (firmware_host / "host-test.out").read_text()
    assert re.search(r"host-test: \d+ frames, .*: ok$", out, re.M), out
    rows = list(csv.DictReader(open(firmware_host / "expected.csv")))
    return {"out": out, "frames": (firmware_host / "frames.bin").read_bytes(), "rows": rows}


def test_every_host_test_frame_is_the_python_reference_frame_byte_for_byte(host_test):
    data, rows = host_test["frames"], host_test["rows"]
    assert len(data) == 20 * len(rows) and len(rows) > 65536
    for i, r in enumerate(rows):
        ref = encode_frame(int(r["counter"]), int(r["timestamp_us"]), bytes.fromhex(r["response_hex"]),
                           int(r["flags"]), int(r["range_command"]))
        assert data[20 * i:20 * i + 20] == ref, f"frame {i} ({r})"


def test_the_parser_decodes_every_field_of_every_frame(host_test):
    data, rows = host_test["frames"], host_test["rows"]
    p = BridgeParser()
    frames = []
    for k in range(0, len(data), 997):                       # arbitrary chunks, as a UART delivers them
        frames += p.feed(data[k:k + 997])
    assert len(frames) == len(rows) and p.stats.junk_bytes == 0 and p.stats.bad_checksums == 0
    for f, r in zip(frames, rows):
        resp = bytes.fromhex(r["response_hex"])
        assert (f.counter, f.timestamp_us, f.flags, f.range_command) == (
            int(r["counter"]), int(r["timestamp_us"]), int(r["flags"]), int(r["range_command"]))
        assert (f.status, f.temperature_raw) == (resp[0], int.from_bytes(resp[3:5], "big"))
        assert f.rate_lsb == int.from_bytes(resp[1:3], "big", signed=True)
        assert f.crm_checksum_ok == crm100.response_ok(resp)
    # what the host test put on the wire: every flag, status, range, and both wraps
    flags = [int(r["flags"]) for r in rows]
    for flag in (bridge.FLAG_SPI_ERROR, bridge.FLAG_BAD_CRM_CHECKSUM, bridge.FLAG_OVERRUN, bridge.FLAG_IN_RESET):
        assert any(x & flag for x in flags), f"no frame with flag 0x{flag:02x}"
    assert {f.range_command for f in frames} == {0x00, 0x20, 0x28, 0x30, 0x38}
    assert {f.status for f in frames} >= {0x00, 0x01, 0x42, 0xFF}
    counters = [f.counter for f in frames]
    stamps = [f.timestamp_us for f in frames]
    assert any(b < a for a, b in zip(counters, counters[1:])), "the counter never wrapped"
    assert any(b < a for a, b in zip(stamps, stamps[1:])), "the timestamp never wrapped"
    # frames dropped at the UART are counter gaps the parser counts; none is a duplicate
    dropped = int(re.search(r"(\d+) dropped", host_test["out"]).group(1))
    assert dropped > 0 and p.stats.missed_frames == dropped and p.stats.duplicate_counters == 0
    assert p.stats.overrun_flags == p.stats.counter_gaps
    # a usable frame is exactly one with no fault flag and a good checksum
    assert sum(f.usable for f in frames) == sum(1 for r, f in zip(rows, frames)
                                               if int(r["flags"]) & 0x0B == 0 and f.crm_checksum_ok)


def _defines() -> dict[str, int]:
    text = (FIRMWARE / "core" / "crm100_protocol.h").read_text()
    out: dict[str, int] = {}
    for name, value in re.findall(r"^#define (\w+) (\w+)u?\s*(?:/\*.*)?$", text, re.M):
        value = value.rstrip("u")
        out[name] = out[value] if value in out else int(value, 0)
    return out


def test_the_c_and_python_protocol_constants_agree():
    d = _defines()
    assert d["CRM100_MSG_LEN"] == crm100.MESSAGE_LEN
    for rng, (cmd, scale) in crm100.RANGES.items():
        assert d[f"CRM100_RANGE_{int(rng)}_DPS"] == cmd and d[f"CRM100_LSB_PER_DPS_{int(rng)}"] == scale
    assert d["CRM100_DEFAULT_RANGE"] == crm100.RANGES[PARAMETERS["range_dps"]][0]
    assert d["CRM100_TEMP_OFFSET_RAW"] == crm100.TEMPERATURE_OFFSET_RAW
    assert d["CRM100_STATUS_OK"] == crm100.STATUS_OK
    assert d["CRM100_RESET_HOLD_US"] == round(crm100.RESET_HOLD_S * 1e6)
    assert d["CRM100_STARTUP_US"] == round(crm100.STARTUP_S * 1e6)
    assert d["CRM100_FAILS_BEFORE_RESET"] == crm100.FAILS_BEFORE_RESET
    assert bytes([d["BRIDGE_SYNC0"], d["BRIDGE_SYNC1"]]) == bridge.SYNC
    assert (d["BRIDGE_VERSION"], d["BRIDGE_TYPE_CRM100"]) == (bridge.VERSION, bridge.TYPE_CRM100)
    assert (d["BRIDGE_BODY_LEN_V1"], d["BRIDGE_FRAME_LEN_V1"]) == (bridge.BODY_LEN_V1, bridge.FRAME_LEN_V1)
    assert (d["BRIDGE_FLAG_SPI_ERROR"], d["BRIDGE_FLAG_BAD_CRM_CHECKSUM"], d["BRIDGE_FLAG_OVERRUN"],
            d["BRIDGE_FLAG_IN_RESET"]) == (bridge.FLAG_SPI_ERROR, bridge.FLAG_BAD_CRM_CHECKSUM, bridge.FLAG_OVERRUN,
                                           bridge.FLAG_IN_RESET)
    assert d["BRIDGE_DEFAULT_BAUD"] == PARAMETERS["baud"]
    # the command the C host test checks (0x28 -> checksum 0xD7) is the Python one
    assert crm100.command_message(0x28) == bytes([0x28, 0, 0, 0, 0, 0xD7])


def _cross_toolchain() -> None:
    if shutil.which("arm-none-eabi-gcc") is None:
        if os.environ.get("GYRO_ALLAN_REQUIRE_CROSS"):
            pytest.fail("arm-none-eabi-gcc is missing — apt-get install gcc-arm-none-eabi libnewlib-arm-none-eabi")
        pytest.skip("arm-none-eabi-gcc is absent (apt-get install gcc-arm-none-eabi libnewlib-arm-none-eabi; "
                    ".ci/run installs it and requires this test)")


def test_the_cross_build_is_warning_free_and_reports_its_size_and_cpu(tmp_path):
    _cross_toolchain()
    run = subprocess.run(["make", "-C", str(FIRMWARE), f"BUILD={tmp_path}", "cross"], capture_output=True, text=True)
    assert run.returncode == 0, run.stdout + run.stderr
    assert "-Wall -Wextra -Werror" in run.stdout
    m = re.search(r"flash: (\d+) bytes .* RAM: (\d+) bytes", run.stdout)
    assert m, run.stdout
    flash, ram = int(m.group(1)), int(m.group(2))
    assert 1000 < flash < 16 * 1024 and 1024 < ram < 4 * 1024
    cpu = re.search(r"= ([\d.]+) us of 1000 us \(([\d.]+) % of the CPU at 1000 Hz\)", run.stdout)
    assert cpu and 0 < float(cpu.group(2)) < 50, run.stdout
    elf = tmp_path / "arm" / "crm100_bridge.elf"
    assert (tmp_path / "arm" / "crm100_bridge.bin").stat().st_size == flash
    # the vector table: stack top at the end of SRAM, handlers in flash with the Thumb bit
    nm = subprocess.run(["arm-none-eabi-nm", str(elf)], capture_output=True, text=True, check=True).stdout
    sym = {name: int(addr, 16) for addr, _, name in (line.split() for line in nm.splitlines() if len(line.split()) == 3)}
    table = (tmp_path / "arm" / "crm100_bridge.bin").read_bytes()[:4 * 55]
    words = [int.from_bytes(table[4 * k:4 * k + 4], "little") for k in range(55)]
    assert words[0] == 0x20020000
    assert words[1] == sym["Reset_Handler"] | 1 and words[15] == sym["SysTick_Handler"] | 1
    assert words[16 + 38] == sym["USART2_IRQHandler"] | 1
