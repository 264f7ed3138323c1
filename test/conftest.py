"""Shared fixtures: the real recordings in ../shared/data, and a loopback-only ROS env."""

from __future__ import annotations

import os
import random
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
DATA_DIR = REPO.parent / "shared" / "data"

# every test process keeps DDS on loopback with its own domain
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
os.environ.setdefault("ROS_DOMAIN_ID", str(random.randint(1, 100)))


def shared_file(name: str) -> Path:
    """A file of ../shared/data, or a visible skip where it is absent."""
    path = DATA_DIR / name
    if not path.exists():
        pytest.skip(f"{path} is absent (the shared recordings are not beside this clone)")
    return path


@pytest.fixture
def adis_path() -> Path:
    """ADIS16405, 100 Hz, 2.78 h, gyro in deg/s."""
    return shared_file("adis16405_imu1.npz")


FIRMWARE = REPO / "firmware" / "crm100_bridge"


@pytest.fixture(scope="session")
def firmware_host(tmp_path_factory) -> Path:
    """`make host-test` of the bridge firmware: its binaries, libcrm100_sim.so and the test's frames."""
    import subprocess

    build = tmp_path_factory.mktemp("firmware")
    run = subprocess.run(["make", "-C", str(FIRMWARE), f"BUILD={build}", "host-test"], capture_output=True, text=True)
    assert run.returncode == 0, run.stdout + run.stderr
    (build / "host" / "host-test.out").write_text(run.stdout)
    return build / "host"
