"""The firmware's simulated CRM100 (firmware/crm100_bridge/host/sim_crm100.c) from Python.

`SimSpiDev` has the face of `spidev.SpiDev` (open, xfer2, close, max_speed_hz, mode,
bits_per_word) and answers every message through the C model, so the driver's spidev
transport and the C host test are checked against one sensor model. Test code only.
"""

from __future__ import annotations

import ctypes
import os
import time
from pathlib import Path


class SimState(ctypes.Structure):
    """sim_crm100_t, field for field (its size is checked against sim_crm100_sizeof)."""

    _fields_ = [("lcg", ctypes.c_uint32), ("bias_mdps", ctypes.c_int32), ("noise_mdps", ctypes.c_int32),
                ("temperature_raw", ctypes.c_uint16), ("range", ctypes.c_uint8), ("status", ctypes.c_uint8),
                ("reset_held", ctypes.c_int), ("released_at_us", ctypes.c_uint32), ("corrupt_next", ctypes.c_int),
                ("silent", ctypes.c_int), ("messages", ctypes.c_uint32), ("bad_commands", ctypes.c_uint32),
                ("last_rate_lsb", ctypes.c_int16), ("last_rate_mdps", ctypes.c_int32)]


def load(lib_path: str | Path) -> ctypes.CDLL:
    lib = ctypes.CDLL(str(lib_path))
    lib.sim_crm100_sizeof.restype = ctypes.c_uint32
    lib.sim_crm100_lsb_per_dps.restype = ctypes.c_uint32
    lib.sim_crm100_lsb_per_dps.argtypes = [ctypes.c_uint8]
    lib.sim_crm100_init.argtypes = [ctypes.POINTER(SimState), ctypes.c_uint32, ctypes.c_int32, ctypes.c_int32]
    lib.sim_crm100_reset_line.argtypes = [ctypes.POINTER(SimState), ctypes.c_int, ctypes.c_uint32]
    lib.sim_crm100_message.argtypes = [ctypes.POINTER(SimState), ctypes.c_char_p, ctypes.c_char_p, ctypes.c_uint32]
    assert lib.sim_crm100_sizeof() == ctypes.sizeof(SimState), "SimState does not match sim_crm100_t"
    return lib


def now_us() -> int:
    return (time.monotonic_ns() // 1000) & 0xFFFFFFFF


class SimSpiDev:
    """A CRM100 on /dev/spidev<bus>.<cs>, simulated; every message is logged in `.log`."""

    lib: ctypes.CDLL | None = None
    bus_cs = (0, 0)
    corrupt_every = 0          # every n-th answer gets a wrong checksum (0: none)
    fail_every = 0             # every n-th xfer2 raises OSError (0: none)
    log_path: str | None = None

    def __init__(self) -> None:
        assert self.lib is not None, "SimSpiDev.lib is not loaded"
        self.state = SimState()
        self.lib.sim_crm100_init(ctypes.byref(self.state), 99, 350, 2000)
        t = now_us()
        # powered long ago: reset released a second before the host opens the bus
        self.lib.sim_crm100_reset_line(ctypes.byref(self.state), 1, (t - 1_000_000) & 0xFFFFFFFF)
        self.lib.sim_crm100_reset_line(ctypes.byref(self.state), 0, (t - 1_000_000) & 0xFFFFFFFF)
        self.max_speed_hz = 0
        self.mode = 0
        self.bits_per_word = 8
        self.opened = False
        self.calls = 0
        self.log: list[tuple[int, bytes, bytes, int, int]] = []   # (us, tx, rx, rate_lsb, range in effect)
        self._fh = open(self.log_path, "a", buffering=1) if self.log_path else None

    def open(self, bus: int, cs: int) -> None:
        if (bus, cs) != self.bus_cs:
            raise FileNotFoundError(2, "No such file or directory", f"/dev/spidev{bus}.{cs}")
        self.opened = True

    def xfer2(self, data: list[int]) -> list[int]:
        assert self.opened and len(data) == 6
        self.calls += 1
        if self.fail_every and self.calls % self.fail_every == 0:
            raise OSError(5, "Input/output error")
        self.state.corrupt_next = int(bool(self.corrupt_every) and self.calls % self.corrupt_every == 0)
        rx = ctypes.create_string_buffer(6)
        t = now_us()
        rng = self.state.range
        self.lib.sim_crm100_message(ctypes.byref(self.state), bytes(data), rx, t)
        entry = (t, bytes(data), rx.raw, int(self.state.last_rate_lsb), int(rng))
        self.log.append(entry)
        if self._fh:
            self._fh.write(f"{t},{entry[1].hex()},{entry[2].hex()},{entry[3]},{entry[4]}\n")
        return list(rx.raw)

    def close(self) -> None:
        self.opened = False


def install(lib_path: str, log_path: str | None = None) -> None:
    """Put SimSpiDev in place of spidev.SpiDev for this process (a node under test)."""
    import spidev

    SimSpiDev.lib = load(lib_path)
    SimSpiDev.log_path = log_path
    SimSpiDev.corrupt_every = int(os.environ.get("SIM_CORRUPT_EVERY", "0"))
    spidev.SpiDev = SimSpiDev
