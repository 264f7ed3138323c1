"""Launch files and config against the installed package (the prefix the README's set-up makes).

Each launch file is resolved as launch_ros would (test/launch_scene.py): every Node must exist
as <prefix>/lib/gyro_allan/<executable>, and the scenes are run as real processes.
"""

from __future__ import annotations

import ast
import importlib
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from launch_scene import Node, Scene, describe

REPO = Path(__file__).resolve().parents[1]
LAUNCH = sorted((REPO / "launch").glob("*.launch.py"))
NODE_MODULES = {"crm100_driver": "gyro_allan.nodes.crm100_driver", "imu_recorder": "gyro_allan.nodes.recorder",
                "noise_analysis": "gyro_allan.nodes.analysis"}
#: launch arguments without a default, for resolving each file
REQUIRED = {"analyze_bag.launch.py": {"bag_path": "/nonexistent.mcap"},
            "simulate.launch.py": {"model_path": "/nonexistent/model.json"},
            "imu.launch.py": {"imu_topic": "/my_imu/data"}}

needs_prefix = pytest.mark.skipif("AMENT_PREFIX_PATH" not in os.environ,
                                  reason="AMENT_PREFIX_PATH is not set: run through scripts/test")


def console_scripts() -> dict[str, str]:
    tree = ast.parse((REPO / "setup.py").read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Dict):
            for k, v in zip(node.keys, node.values):
                if isinstance(k, ast.Constant) and k.value == "console_scripts":
                    return dict(s.value.split(" = ") for s in v.elts)
    raise AssertionError("no console_scripts in setup.py")


def prefix() -> Path:
    from ament_index_python.packages import get_package_prefix
    return Path(get_package_prefix("gyro_allan"))


def declared(executable: str) -> dict:
    return importlib.import_module(NODE_MODULES[executable]).PARAMETERS


def env_for(tmp_path: Path) -> dict[str, str]:
    return dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_DOMAIN_ID=str(random.randint(101, 200)),
                ROS_LOG_DIR=str(tmp_path / "ros_log"), PYTHONUNBUFFERED="1",
                RCUTILS_CONSOLE_OUTPUT_FORMAT="[{severity}] [{name}]: {message}")


def test_the_five_launch_files_exist():
    assert {p.name for p in LAUNCH} == {"crm100.launch.py", "analyze_bag.launch.py", "simulate.launch.py",
                                        "demo.launch.py", "imu.launch.py"}


@needs_prefix
def test_every_executable_is_in_lib_gyro_allan_of_the_installed_prefix_and_runs_the_console_scripts_module():
    lib = prefix() / "lib" / "gyro_allan"
    for name, target in console_scripts().items():
        if name == "gyro-allan":
            continue
        exe = lib / name
        assert exe.is_file() and os.access(exe, os.X_OK), f"{exe} missing: launch_ros cannot start {name}"
        assert f"-m {target.split(':')[0]} " in exe.read_text() + " ", f"{exe} runs another module than {target}"


@needs_prefix
@pytest.mark.parametrize("path", LAUNCH, ids=lambda p: p.name)
def test_every_launch_file_resolves_against_the_installed_prefix(path, tmp_path):
    scene = Scene(path, REQUIRED.get(path.name, {}), tmp_path)   # raises when an executable is missing
    assert scene.processes, f"{path.name} starts nothing"
    for p in scene.processes:
        exe = Path(p.cmd[0])
        assert exe.parent == prefix() / "lib" / "gyro_allan" and os.access(exe, os.X_OK), p.cmd
        if exe.name in NODE_MODULES:
            assert set(p.params) <= set(declared(exe.name)), f"{path.name}: {exe.name} does not declare " \
                                                                f"{set(p.params) - set(declared(exe.name))}"
            for f in [p.cmd[i + 1] for i, a in enumerate(p.cmd) if a == "--params-file"]:
                assert Path(f).is_file(), f"{path.name}: parameter file {f} does not exist"


def test_launch_arguments_used_are_declared():
    for path in LAUNCH:
        desc = describe(path)
        names = {a.args[0] for a in desc.args[0] if type(a).__name__ == "DeclareLaunchArgument"}
        used = {n.args[0].value for n in ast.walk(ast.parse(path.read_text()))
                if isinstance(n, ast.Call) and getattr(n.func, "id", None) == "LaunchConfiguration"}
        assert used <= names, f"{path.name}: {used - names} used but not declared"
        assert any(isinstance(a, Node) for a in desc.args[0])


def test_config_documents_every_parameter_of_every_node_with_a_comment():
    cfg = yaml.safe_load((REPO / "config" / "crm100.yaml").read_text())
    assert set(cfg) == set(NODE_MODULES)
    for exe in NODE_MODULES:
        assert set(cfg[exe]["ros__parameters"]) == set(declared(exe)), exe
    for line in (REPO / "config" / "crm100.yaml").read_text().splitlines():
        if line.startswith("    ") and ":" in line and not line.strip().startswith("#"):
            assert "#" in line, f"parameter without a comment: {line.strip()}"


def test_config_values_have_the_declared_types():
    cfg = yaml.safe_load((REPO / "config" / "crm100.yaml").read_text())
    for exe in NODE_MODULES:
        defaults = declared(exe)
        for name, value in cfg[exe]["ros__parameters"].items():
            assert type(value) is type(defaults[name]), f"{exe}.{name}: {value!r} vs default {defaults[name]!r}"


def test_demo_graph_runs_the_same_executables():
    from gyro_allan.graph import EXECUTABLES
    scripts = console_scripts()
    for exe, module in EXECUTABLES.items():
        assert scripts[exe].split(":")[0] == module
    demo = (REPO / "launch" / "demo.launch.py").read_text()
    for exe in EXECUTABLES:
        assert f'"{exe}"' in demo


@needs_prefix
@pytest.mark.parametrize("executable", sorted(NODE_MODULES))
def test_every_float_parameter_takes_an_integer_and_a_wrong_type_is_one_line(executable, tmp_path):
    floats = {n: v for n, v in declared(executable).items() if isinstance(v, float)}
    assert floats
    args = [f"{n}:={int(v) + 1}" for n, v in floats.items()]
    args += {"crm100_driver": [f"port:={tmp_path / 'no_port'}"], "noise_analysis": [],
             "imu_recorder": [f"output_dir:={tmp_path / 'rec'}", "auto_start:=false"]}[executable]
    exe = prefix() / "lib" / "gyro_allan" / executable
    cmd = [str(exe), "--ros-args"] + [x for a in args for x in ("-p", a)]
    env = env_for(tmp_path)
    with open(tmp_path / "log", "w") as log:
        proc = subprocess.Popen(cmd, env=env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
        time.sleep(4.0)
        alive = proc.poll() is None
        os.killpg(proc.pid, signal.SIGINT)
        code = proc.wait(15)
    text = (tmp_path / "log").read_text()
    assert alive, f"{executable} died with integer floats {args}:\n{text}"
    assert code == 0 and "Traceback" not in text and "error:" not in text, text
    name, default = next(iter(floats.items()))
    bad = subprocess.run([str(exe), "--ros-args", "-p", f"{name}:=fast"], env=env, capture_output=True,
                         text=True, timeout=30)
    lines = [ln for ln in (bad.stdout + bad.stderr).splitlines() if ln.strip()]
    assert bad.returncode == 2 and "Traceback" not in bad.stdout + bad.stderr
    assert [ln for ln in lines if ln.startswith("error:")] == [lines[-1]] and name in lines[-1]


def six_axis_bag(path: Path, n: int = 30_000, rate_hz: float = 100.0, seed: int = 0) -> None:
    from gyro_allan.core.model import NoiseModel
    from gyro_allan.core.simulate import simulate
    from gyro_allan.io.bag import write_imu_bag

    rng = np.random.default_rng(seed)
    g = np.column_stack([simulate(NoiseModel({"angle_random_walk": 1e-3 * (k + 1)}), n / rate_hz, rate_hz, rng)
                         for k in range(3)])
    a = np.column_stack([simulate(NoiseModel({"angle_random_walk": 2e-3 * (k + 1)}), n / rate_hz, rate_hz, rng)
                         for k in range(3)])
    a[:, 2] += 9.80665
    st = 1_700_000_000_000_000_000 + np.arange(n, dtype=np.int64) * int(1e9 / rate_hz)
    write_imu_bag(path, "/imu/data_raw", st, g, a)


@needs_prefix
def test_analyze_bag_scene_ends_after_the_fit_and_a_missing_bag_exits_2(tmp_path):
    six_axis_bag(tmp_path / "static")
    scene = Scene(REPO / "launch" / "analyze_bag.launch.py",
                  {"bag_path": str(tmp_path / "static"), "output_dir": str(tmp_path / "out")}, tmp_path)
    codes = scene.run(env_for(tmp_path), timeout_s=120)
    log = scene.node("noise_analysis").text()
    assert codes == {"noise_analysis": 0}, log
    kalibr = yaml.safe_load((tmp_path / "out" / "imu.yaml").read_text())
    for key in ("gyroscope_noise_density", "gyroscope_random_walk", "accelerometer_noise_density",
                "accelerometer_random_walk"):
        assert kalibr[key] > 0
    assert abs(kalibr["gyroscope_noise_density"] / 3e-3 - 1) < 0.05    # the worst axis: z
    for key in ("gyro_x", "gyro_y", "gyro_z", "accel_x", "accel_y", "accel_z"):
        assert (tmp_path / "out" / key / "model.json").is_file()

    missing = Scene(REPO / "launch" / "analyze_bag.launch.py", {"bag_path": str(tmp_path / "nope.mcap")}, tmp_path)
    codes = missing.run(env_for(tmp_path), timeout_s=60)
    text = missing.node("noise_analysis").text()
    assert codes == {"noise_analysis": 2}, text
    assert [ln for ln in text.splitlines() if ln.startswith("error:")] == [
        next(ln for ln in text.splitlines() if "nope.mcap" in ln)]
    assert "Traceback" not in text


@needs_prefix
def test_simulate_scene_exits_2_on_a_missing_model(tmp_path):
    scene = Scene(REPO / "launch" / "simulate.launch.py",
                  {"model_path": str(tmp_path / "model.json"), "simulated_rate_hz": "100"}, tmp_path)
    codes = scene.run(env_for(tmp_path), timeout_s=60)
    text = scene.node("noise_analysis").text()
    assert codes == {"noise_analysis": 2} and "model_path" in text and "Traceback" not in text, text


@needs_prefix
def test_demo_scene_gives_duration_to_the_recorder_and_ends_by_itself_after_the_fit(tmp_path):
    scene = Scene(REPO / "launch" / "demo.launch.py",
                  {"duration_s": "120", "speed": "10", "port": str(tmp_path / "tty")}, tmp_path)
    assert scene.node("imu_recorder").params["target_duration_s"] == 110.0
    codes = scene.run(env_for(tmp_path), timeout_s=150)
    logs = {p.name: p.text() for p in scene.processes}
    assert scene.ended_by_shutdown and codes["noise_analysis"] == 0, logs
    assert "target 110 s" in logs["imu_recorder"] and "target reached" in logs["imu_recorder"], logs["imu_recorder"]
    quality = yaml.safe_load((tmp_path / "demo_out" / "recording" / "quality.json").read_text())
    # nothing lost on the way, and the target is data: 110 s at 100 Hz are 11 000 samples
    assert quality["gaps"] == 0 and quality["samples"] == 11000 and abs(quality["recorded_s"] - 110.0) < 1e-6, quality
    assert scene.node("crm100_driver").params["publisher_depth"] == 8000
    model = yaml.safe_load((tmp_path / "demo_out" / "analysis" / "gyro_z" / "model.json").read_text())
    assert 100 < model["duration_s"] <= 110.02    # the target exactly: later messages are not recorded
    for name, text in logs.items():
        assert "Traceback" not in text and "context is invalid" not in text, f"{name}:\n{text}"
    assert all(code in (0, None) or name == "crm100_emulator" for name, code in codes.items()), codes


if __name__ == "__main__":
    sys.exit(pytest.main([__file__, "-q"]))
