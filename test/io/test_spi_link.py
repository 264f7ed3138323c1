"""The spidev transport against the firmware's simulated CRM100 at the message layer."""

from __future__ import annotations

import pytest

from crm100_sim import SimSpiDev, load
from gyro_allan.crm100 import command_message
from gyro_allan.errors import GyroAllanError
from gyro_allan.io.bridge import FLAG_BAD_CRM_CHECKSUM, FLAG_SPI_ERROR, BridgeParser
from gyro_allan.io.spi_link import SpiLink


@pytest.fixture
def sim(firmware_host):
    SimSpiDev.lib = load(firmware_host / "libcrm100_sim.so")
    SimSpiDev.corrupt_every = SimSpiDev.fail_every = 0
    SimSpiDev.log_path = None
    made: list[SimSpiDev] = []

    def factory() -> SimSpiDev:
        made.append(SimSpiDev())
        return made[-1]

    return factory, made


def link(factory, rate_hz=1000.0, range_command=0x28, logs=None, **kw) -> SpiLink:
    return SpiLink("/dev/spidev0.0", 1_000_000, 0, range_command, rate_hz,
                   lambda lvl, msg: logs.append((lvl, msg)) if logs is not None else None,
                   retry_period_s=0.01, spi_factory=factory, **kw)


def frames(lk: SpiLink, parser: BridgeParser, n: int, max_reads: int = 100_000) -> list:
    out = []
    for _ in range(max_reads):
        out += parser.feed(lk.read())
        if len(out) >= n:
            break
    return out


def test_frames_carry_the_sensors_answers_under_the_range_they_were_taken_in(sim):
    factory, made = sim
    lk = link(factory, range_command=0x38)
    p = BridgeParser()
    got = frames(lk, p, 500)
    dev = made[0]
    assert dev.max_speed_hz == 1_000_000 and dev.mode == 0 and dev.bits_per_word == 8
    assert all(tx == command_message(0x38) for _, tx, _, _, _ in dev.log)
    # the first answer was taken under the power-on range: it is not framed
    assert dev.log[0][4] == 0x20 and len(dev.log) == len(got) + 1
    for f, (_, _, rx, lsb, rng) in zip(got, dev.log[1:]):
        assert rng == 0x38 and f.range_command == 0x38 and f.rate_lsb == lsb and f.usable
        assert f.status == rx[0] and f.temperature_raw == int.from_bytes(rx[3:5], "big")
    # 0.35 deg/s at 96 LSB per deg/s, +-2 deg/s uniform noise
    mean_dps = sum(f.rate_lsb for f in got) / len(got) / 96
    assert mean_dps == pytest.approx(0.35, abs=0.15)
    assert [f.counter for f in got] == list(range(len(got)))
    steps = [(b.timestamp_us - a.timestamp_us) & 0xFFFFFFFF for a, b in zip(got, got[1:])]
    assert sorted(steps)[len(steps) // 2] == pytest.approx(1000, abs=50)
    assert p.stats.counter_gaps == 0 and p.stats.crm_checksum_errors == 0


def test_bad_checksums_and_spi_errors_are_flagged_and_counted(sim):
    factory, made = sim
    SimSpiDev.corrupt_every, SimSpiDev.fail_every = 7, 11
    lk = link(factory, rate_hz=1000.0)
    p = BridgeParser()
    got = frames(lk, p, 300)
    bad = [f for f in got if f.flags & FLAG_BAD_CRM_CHECKSUM]
    spi = [f for f in got if f.flags & FLAG_SPI_ERROR]
    assert len(bad) >= 25 and len(spi) >= 20
    assert not any(f.usable for f in bad + spi) and all(f.usable for f in got if not f.flags)
    assert p.stats.crm_checksum_errors == len(bad) and p.stats.spi_errors == len(spi)
    assert lk.last_error == "[Errno 5] Input/output error"


def test_a_dead_bus_is_reopened_and_a_missing_device_retried(sim):
    factory, made = sim
    SimSpiDev.fail_every = 1                                   # every message fails
    logs: list = []
    lk = link(factory, rate_hz=1000.0, logs=logs)
    p = BridgeParser()
    for _ in range(400):
        p.feed(lk.read())
    assert len(made) >= 2 and lk.reconnects >= 1
    assert any("failed CRM100 messages in a row" in m for _, m in logs)
    SimSpiDev.fail_every = 0
    SimSpiDev.bus_cs = (1, 0)                                  # the device is gone
    try:
        lk.close()
        for _ in range(20):
            lk.read()
        assert not lk.is_open and sum("cannot open /dev/spidev0.0" in m for _, m in logs) == 1
    finally:
        SimSpiDev.bus_cs = (0, 0)
    got = frames(lk, p, 10)
    assert lk.is_open and len(got) == 10


def test_late_ticks_are_not_made_up(sim):
    import time
    factory, made = sim
    lk = link(factory, rate_hz=1000.0)
    p = BridgeParser()
    frames(lk, p, 5)
    time.sleep(0.05)                                          # the process stalls for 50 periods
    got = frames(lk, p, 5)
    assert lk.late_ticks >= 40
    step = (got[1].timestamp_us - got[0].timestamp_us) & 0xFFFFFFFF
    assert step < 5000


@pytest.mark.parametrize("kw, msg", [({"device": "/dev/ttyUSB0"}, "not a spidev path"),
                                     ({"mode": 4}, "is not an SPI mode"),
                                     ({"range_command": 0x12}, "not one of")])
def test_bad_parameters_are_refused_in_one_line(sim, kw, msg):
    factory, _ = sim
    args = {"device": "/dev/spidev0.0", "speed_hz": 1_000_000, "mode": 0, "range_command": 0x28}
    args.update(kw)
    with pytest.raises((GyroAllanError, ValueError), match=msg):
        SpiLink(args["device"], args["speed_hz"], args["mode"], args["range_command"], 1000.0,
                lambda *_: None, spi_factory=factory)
