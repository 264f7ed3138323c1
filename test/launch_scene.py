"""A launch file resolved and run as ros2 launch would, where launch and launch_ros cannot be installed.

Stand-in ``launch`` / ``launch_ros`` modules record the actions a launch file returns and
evaluate its substitutions with their documented meaning (LaunchConfiguration: the argument
or its default; PathJoinSubstitution: os.path.join; PythonExpression: eval with math;
FindPackageShare/FindPackagePrefix: the ament index). Each Node becomes the command line
launch_ros 0.28 runs: ``<prefix>/lib/<package>/<executable> --ros-args -r __node:=<name>
--params-file <file>...``, a dict of parameters written to a temporary params file with
every string value YAML-parsed, as launch_ros does (``"60"`` becomes the integer 60).
launch_ros refuses a node whose executable is not in ``<prefix>/lib/<package>``; so does
this. OnProcessExit(target) -> Shutdown is honoured: the target's exit ends the scene.

This is a test aid only: it checks our launch files against the installed prefix and runs
them for real (real processes, real executables); it does not replace the launch system.
"""

from __future__ import annotations

import contextlib
import importlib.util
import math
import os
import signal
import subprocess
import sys
import time
import types
from dataclasses import dataclass, field
from pathlib import Path

import yaml


class _Action:
    def __init__(self, *args, **kwargs) -> None:
        self.args, self.kwargs = args, kwargs


class LaunchDescription(_Action):
    pass


class DeclareLaunchArgument(_Action):
    pass


class ExecuteProcess(_Action):
    pass


class RegisterEventHandler(_Action):
    pass


class Shutdown(_Action):
    pass


class OnProcessExit(_Action):
    pass


class IfCondition(_Action):
    pass


class Node(_Action):
    pass


class LaunchConfiguration(_Action):
    pass


class PathJoinSubstitution(_Action):
    pass


class PythonExpression(_Action):
    pass


class FindPackageShare(_Action):
    pass


class FindPackagePrefix(_Action):
    pass


MODULES = {
    "launch": {"LaunchDescription": LaunchDescription},
    "launch.actions": {"DeclareLaunchArgument": DeclareLaunchArgument, "ExecuteProcess": ExecuteProcess,
                       "RegisterEventHandler": RegisterEventHandler, "Shutdown": Shutdown},
    "launch.event_handlers": {"OnProcessExit": OnProcessExit},
    "launch.conditions": {"IfCondition": IfCondition},
    "launch.substitutions": {"LaunchConfiguration": LaunchConfiguration,
                             "PathJoinSubstitution": PathJoinSubstitution, "PythonExpression": PythonExpression},
    "launch_ros": {},
    "launch_ros.actions": {"Node": Node},
    "launch_ros.substitutions": {"FindPackageShare": FindPackageShare, "FindPackagePrefix": FindPackagePrefix},
}


@contextlib.contextmanager
def _stand_ins():
    saved = {name: sys.modules.get(name) for name in MODULES}
    for name, attrs in MODULES.items():
        mod = types.ModuleType(name)
        mod.__dict__.update(attrs)
        sys.modules[name] = mod
    try:
        yield
    finally:
        for name, mod in saved.items():
            if mod is None:
                sys.modules.pop(name, None)
            else:
                sys.modules[name] = mod


def describe(path: Path) -> LaunchDescription:
    """generate_launch_description() of a launch file, with the stand-in modules."""
    with _stand_ins():
        spec = importlib.util.spec_from_file_location(f"launch_file_{path.stem.replace('.', '_')}", path)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        return module.generate_launch_description()


@dataclass
class Process:
    name: str
    cmd: list[str]
    params: dict = field(default_factory=dict)     # the resolved dict parameters of a Node
    proc: subprocess.Popen | None = None
    log: Path | None = None

    def text(self) -> str:
        return self.log.read_text(errors="replace") if self.log else ""


class Scene:
    """The processes of a launch file for given launch arguments, and running them."""

    def __init__(self, path: Path, arguments: dict[str, str], workdir: Path) -> None:
        self.path, self.workdir = path, workdir
        desc = describe(path)
        actions = list(desc.args[0])
        declared = [a for a in actions if isinstance(a, DeclareLaunchArgument)]
        self.declared = {a.args[0]: a.kwargs.get("default_value") for a in declared}
        unknown = set(arguments) - set(self.declared)
        if unknown:
            raise AssertionError(f"{path.name}: {sorted(unknown)} are not launch arguments")
        self.arguments: dict[str, str] = {}
        for name, default in self.declared.items():
            if name in arguments:
                self.arguments[name] = arguments[name]
            elif default is None:
                raise AssertionError(f"{path.name}: launch argument {name} is required")
            else:
                self.arguments[name] = self.resolve(default)
        self.processes: list[Process] = []
        self._by_action: dict[int, Process] = {}
        self.shutdown_on_exit: list[Process] = []
        for a in actions:
            if isinstance(a, (Node, ExecuteProcess)):
                cond = a.kwargs.get("condition")
                if cond is not None and self.resolve(cond.args[0]).lower() not in ("true", "1"):
                    continue
                p = self._node(a) if isinstance(a, Node) else Process(
                    Path(self.resolve(a.kwargs["cmd"][0])).name, [self.resolve(c) for c in a.kwargs["cmd"]])
                self.processes.append(p)
                self._by_action[id(a)] = p
        for a in actions:
            if isinstance(a, RegisterEventHandler):
                handler = a.args[0]
                assert isinstance(handler, OnProcessExit)
                if any(isinstance(x, Shutdown) for x in handler.kwargs["on_exit"]):
                    target = self._by_action.get(id(handler.kwargs["target_action"]))
                    if target is not None:
                        self.shutdown_on_exit.append(target)

    # --- substitutions ------------------------------------------------------------------
    def resolve(self, value) -> str:
        if isinstance(value, str):
            return value
        if isinstance(value, (list, tuple)):
            return "".join(self.resolve(v) for v in value)
        if isinstance(value, LaunchConfiguration):
            return self.arguments[value.args[0]]
        if isinstance(value, PathJoinSubstitution):
            return os.path.join(*[self.resolve(v) for v in value.args[0]])
        if isinstance(value, PythonExpression):
            return str(eval(self.resolve(value.args[0]), {"math": math}))   # noqa: S307 - as launch does
        if isinstance(value, FindPackageShare):
            from ament_index_python.packages import get_package_share_directory
            return get_package_share_directory(value.args[0])
        if isinstance(value, FindPackagePrefix):
            from ament_index_python.packages import get_package_prefix
            return get_package_prefix(value.args[0])
        raise AssertionError(f"{self.path.name}: cannot evaluate {value!r}")

    def _node(self, a: Node) -> Process:
        from ament_index_python.packages import get_package_prefix
        package, executable, name = a.kwargs["package"], a.kwargs["executable"], a.kwargs.get("name", "")
        exe = Path(get_package_prefix(package)) / "lib" / package / executable
        if not (exe.is_file() and os.access(exe, os.X_OK)):
            raise AssertionError(f"{self.path.name}: launch_ros would fail: {exe} is not an executable "
                                 f"(libexec directory of package {package!r})")
        cmd = [str(exe), "--ros-args"] + (["-r", f"__node:={name}"] if name else [])
        params: dict = {}
        for item in a.kwargs.get("parameters", []):
            if isinstance(item, dict):
                for key, value in item.items():
                    v = value if isinstance(value, (bool, int, float)) else yaml.safe_load(self.resolve(value))
                    params[key] = v
            else:
                cmd += ["--params-file", self.resolve(item)]
        if params:
            f = self.workdir / f"launch_params_{name or executable}.yaml"
            f.write_text(yaml.safe_dump({"/**": {"ros__parameters": params}}))
            cmd += ["--params-file", str(f)]
        return Process(name or executable, cmd, params)

    def node(self, name: str) -> Process:
        return next(p for p in self.processes if p.name == name)

    # --- running ------------------------------------------------------------------------
    def _start(self, p: Process, env: dict[str, str]) -> None:
        p.log = self.workdir / f"{p.name}.log"
        p.proc = subprocess.Popen(p.cmd, env=env, cwd=self.workdir, stdout=open(p.log, "w"),
                                  stderr=subprocess.STDOUT, start_new_session=True)

    def start(self, env: dict[str, str]) -> None:
        """Start every process and return (stop() ends them)."""
        for p in self.processes:
            self._start(p, env)

    def run(self, env: dict[str, str], timeout_s: float, delays_s: dict[str, float] | None = None) -> dict[str, int]:
        """Start every process (in order, after its delay), wait until all exit or a Shutdown;
        returns the exit codes. Processes still running after timeout_s are stopped and the
        scene fails."""
        delays_s = delays_s or {}
        t0 = time.monotonic()
        pending = list(self.processes)
        shutdown = False
        try:
            while True:
                for p in list(pending):
                    if time.monotonic() - t0 >= delays_s.get(p.name, 0.0):
                        self._start(p, env)
                        pending.remove(p)
                started = [p for p in self.processes if p.proc is not None]
                if not pending and all(p.proc.poll() is not None for p in started):
                    break
                if any(p.proc is not None and p.proc.poll() is not None for p in self.shutdown_on_exit):
                    shutdown = True
                    break
                if time.monotonic() - t0 > timeout_s:
                    raise AssertionError(f"{self.path.name}: still running after {timeout_s} s:\n"
                                         + "\n".join(f"--- {p.name}\n{p.text()[-1500:]}" for p in started))
                time.sleep(0.1)
        finally:
            self.stop()
        self.ended_by_shutdown = shutdown
        return {p.name: p.proc.returncode for p in self.processes if p.proc is not None}

    def stop(self) -> None:
        """SIGINT, then SIGTERM after 5 s, as ros2 launch does on Ctrl-C / Shutdown."""
        live = [p for p in self.processes if p.proc is not None and p.proc.poll() is None]
        for p in live:
            os.killpg(p.proc.pid, signal.SIGINT)
        for p in live:
            try:
                p.proc.wait(5)
            except subprocess.TimeoutExpired:
                os.killpg(p.proc.pid, signal.SIGTERM)
                try:
                    p.proc.wait(5)
                except subprocess.TimeoutExpired:
                    os.killpg(p.proc.pid, signal.SIGKILL)
                    p.proc.wait(5)
