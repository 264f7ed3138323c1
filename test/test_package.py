"""The installed package: ament index, share files, entry points, the ROS 2 wheels."""

from __future__ import annotations

import configparser
import os
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def test_package_xml_is_format3_ament_python_with_run_dependencies():
    root = ET.parse(REPO / "package.xml").getroot()
    assert root.get("format") == "3" and root.findtext("name") == "gyro_allan"
    assert root.find("export/build_type").text == "ament_python"
    deps = {e.text for e in root.findall("exec_depend")}
    assert {"rclpy", "sensor_msgs", "diagnostic_msgs", "rcl_interfaces", "python3-numpy",
            "python3-scipy", "python3-serial"} <= deps


def test_setup_cfg_puts_scripts_in_lib_gyro_allan():
    cfg = configparser.ConfigParser()
    cfg.read(REPO / "setup.cfg")
    assert cfg["install"]["install_scripts"] == "$base/lib/gyro_allan"
    assert cfg["develop"]["script_dir"] == "$base/lib/gyro_allan"


def test_colcon_build_puts_every_launched_executable_in_lib_gyro_allan_and_it_runs(tmp_path):
    import shutil
    colcon = shutil.which("colcon")
    assert colcon, "colcon is in requirements-dev.txt: run through scripts/test"
    src = tmp_path / "ws" / "src" / "gyro_allan"
    files = subprocess.run(["git", "ls-files"], cwd=REPO, capture_output=True, text=True, check=True).stdout.split()
    for f in files:
        (src / f).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(REPO / f, src / f)
    out = subprocess.run([colcon, "build", "--base-paths", "src"], cwd=tmp_path / "ws", capture_output=True,
                         text=True, timeout=300)
    assert out.returncode == 0, out.stdout + out.stderr
    install = tmp_path / "ws" / "install" / "gyro_allan"
    lib = install / "lib" / "gyro_allan"
    for exe in ("crm100_driver", "crm100_emulator", "imu_recorder", "noise_analysis", "crm100_demo"):
        assert os.access(lib / exe, os.X_OK), f"colcon build left no {lib / exe}"
    site = next(install.glob("lib/python3*/site-packages"))
    env = dict(os.environ, PYTHONPATH=f"{site}{os.pathsep}{os.environ.get('PYTHONPATH', '')}")
    run = subprocess.run([str(lib / "noise_analysis"), "--ros-args", "-p", f"bag_path:={tmp_path / 'nope'}"],
                         env=env, capture_output=True, text=True, timeout=60, cwd=tmp_path)
    assert run.returncode == 2 and run.stdout.startswith("error: bag_path"), run.stdout + run.stderr


def test_ament_index_finds_the_installed_share_directory():
    if "AMENT_PREFIX_PATH" not in os.environ:
        pytest.skip("AMENT_PREFIX_PATH is not set: run through scripts/test")
    from ament_index_python.packages import get_package_share_directory
    share = Path(get_package_share_directory("gyro_allan"))
    assert (share / "package.xml").read_text() == (REPO / "package.xml").read_text()


def test_ros2_wheels_import_and_a_node_starts_on_loopback():
    assert os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    code = ("import rclpy; rclpy.init(); n = rclpy.create_node('gyro_allan_probe'); "
            "print(n.get_fully_qualified_name()); n.destroy_node(); rclpy.try_shutdown()")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "/gyro_allan_probe"


def test_core_imports_no_rclpy():
    code = ("import sys, gyro_allan.core.allan, gyro_allan.core.fit, gyro_allan.core.simulate, "
            "gyro_allan.cli, gyro_allan.io.series; print('rclpy' in sys.modules, 'matplotlib' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.stdout.split() == ["False", "False"], out.stderr
