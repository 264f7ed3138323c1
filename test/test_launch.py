"""Launch files and config against the package, without the launch system (read as Python AST)."""

from __future__ import annotations

import ast
import importlib
from pathlib import Path

import pytest
import yaml

REPO = Path(__file__).resolve().parents[1]
LAUNCH = sorted((REPO / "launch").glob("*.launch.py"))
NODE_MODULES = {"crm100_driver": "gyro_allan.nodes.crm100_driver", "imu_recorder": "gyro_allan.nodes.recorder",
                "noise_analysis": "gyro_allan.nodes.analysis"}


def console_scripts() -> dict[str, str]:
    tree = ast.parse((REPO / "setup.py").read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Dict):
            for k, v in zip(node.keys, node.values):
                if isinstance(k, ast.Constant) and k.value == "console_scripts":
                    return dict(s.value.split(" = ") for s in v.elts)
    raise AssertionError("no console_scripts in setup.py")


def declared(executable: str) -> set[str]:
    return set(importlib.import_module(NODE_MODULES[executable]).PARAMETERS)


def calls(path: Path, name: str) -> list[ast.Call]:
    tree = ast.parse(path.read_text())
    return [n for n in ast.walk(tree) if isinstance(n, ast.Call) and getattr(n.func, "id", None) == name]


def kw(call: ast.Call, key: str):
    for k in call.keywords:
        if k.arg == key:
            return k.value
    return None


def test_the_four_launch_files_exist():
    assert {p.name for p in LAUNCH} == {"crm100.launch.py", "analyze_bag.launch.py", "simulate.launch.py",
                                        "demo.launch.py"}


@pytest.mark.parametrize("path", LAUNCH, ids=lambda p: p.name)
def test_every_node_is_an_entry_point_and_sets_only_declared_parameters(path):
    scripts = console_scripts()
    nodes = calls(path, "Node")
    assert nodes, f"{path.name} starts no node"
    for node in nodes:
        assert kw(node, "package").value == "gyro_allan"
        exe = kw(node, "executable").value
        assert exe in scripts, f"{path.name}: {exe} is not a console script"
        module = scripts[exe].split(":")[0]
        assert module == NODE_MODULES[exe]
        params = kw(node, "parameters")
        for item in params.elts:
            if isinstance(item, ast.Dict):
                for k in item.keys:
                    assert k.value in declared(exe), f"{path.name}: {exe} does not declare {k.value}"


@pytest.mark.parametrize("path", LAUNCH, ids=lambda p: p.name)
def test_referenced_config_files_exist_and_processes_are_entry_points(path):
    text = path.read_text()
    for lit in [n.value for n in ast.walk(ast.parse(text)) if isinstance(n, ast.Constant) and isinstance(n.value, str)]:
        if lit.endswith(".yaml"):
            assert (REPO / "config" / lit).exists(), f"{path.name} references missing config/{lit}"
    for proc in calls(path, "ExecuteProcess"):
        consts = [n.value for n in ast.walk(proc) if isinstance(n, ast.Constant) and isinstance(n.value, str)]
        exe = [c for c in consts if c in console_scripts()]
        assert exe, f"{path.name}: ExecuteProcess runs no console script of the package"


def test_launch_arguments_used_are_declared():
    for path in LAUNCH:
        declared_args = {kw(c, "name").value if kw(c, "name") else c.args[0].value
                         for c in calls(path, "DeclareLaunchArgument")}
        used = {c.args[0].value for c in calls(path, "LaunchConfiguration")}
        assert used <= declared_args, f"{path.name}: {used - declared_args} used but not declared"


def test_config_documents_every_parameter_of_every_node_with_a_comment():
    cfg = yaml.safe_load((REPO / "config" / "crm100.yaml").read_text())
    assert set(cfg) == set(NODE_MODULES)
    for exe in NODE_MODULES:
        assert set(cfg[exe]["ros__parameters"]) == declared(exe), exe
    for line in (REPO / "config" / "crm100.yaml").read_text().splitlines():
        if line.startswith("    ") and ":" in line and not line.strip().startswith("#"):
            assert "#" in line, f"parameter without a comment: {line.strip()}"


def test_config_values_have_the_declared_types():
    cfg = yaml.safe_load((REPO / "config" / "crm100.yaml").read_text())
    for exe, module in NODE_MODULES.items():
        defaults = importlib.import_module(module).PARAMETERS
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
