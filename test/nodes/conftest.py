"""Real processes on loopback DDS: spawn nodes and the emulator, listen from this process."""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest


class Proc:
    """A child process whose output goes to a log file; JSON lines on stdout are events."""

    def __init__(self, args: list[str], env: dict[str, str], log: Path) -> None:
        self.log = log
        self._fh = open(log, "w")
        self.p = subprocess.Popen(args, env=env, stdout=self._fh, stderr=subprocess.STDOUT,
                                  start_new_session=True)

    def text(self) -> str:
        if not self._fh.closed:
            self._fh.flush()
        return self.log.read_text(errors="replace")

    def events(self, name: str | None = None) -> list[dict]:
        out = []
        for line in self.text().splitlines():
            if line.startswith("{"):
                try:
                    ev = json.loads(line)
                except json.JSONDecodeError:
                    continue
                if name is None or ev.get("event") == name:
                    out.append(ev)
        return out

    def wait_event(self, name: str, timeout: float) -> dict:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            ev = self.events(name)
            if ev:
                return ev[-1]
            if self.p.poll() is not None and not self.events(name):
                break
            time.sleep(0.05)
        raise AssertionError(f"no {name!r} event from {self.log.name} in {timeout} s:\n{self.text()[-3000:]}")

    def alive(self) -> bool:
        return self.p.poll() is None

    def interrupt_until_exit(self, every_s: float = 0.002, timeout: float = 20.0) -> int:
        """SIGINT to the process group every ``every_s`` until it exits (a terminal's Ctrl-C, launch's SIGINTs)."""
        deadline = time.monotonic() + timeout
        while self.p.poll() is None and time.monotonic() < deadline:
            try:
                os.killpg(self.p.pid, signal.SIGINT)
            except ProcessLookupError:
                break
            time.sleep(every_s)
        return self.stop()

    def stop(self, timeout: float = 10.0) -> int:
        if self.p.poll() is None:
            try:
                os.killpg(self.p.pid, signal.SIGINT)
            except ProcessLookupError:
                pass
            try:
                self.p.wait(timeout)
            except subprocess.TimeoutExpired:
                os.killpg(self.p.pid, signal.SIGKILL)
                self.p.wait(5)
        self._fh.close()
        return self.p.returncode


@pytest.fixture
def ros_domain() -> int:
    return random.randint(101, 200)


@pytest.fixture
def ros_env(ros_domain, tmp_path) -> dict[str, str]:
    env = dict(os.environ)
    env.update(ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_DOMAIN_ID=str(ros_domain),
               RMW_IMPLEMENTATION=env.get("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp"),
               ROS_LOG_DIR=str(tmp_path / "ros_log"), PYTHONUNBUFFERED="1",
               RCUTILS_CONSOLE_OUTPUT_FORMAT="[{severity}] [{name}]: {message}")
    return env


@pytest.fixture
def spawn(ros_env, tmp_path) -> Iterator[Callable[..., Proc]]:
    procs: list[Proc] = []

    def _spawn(name: str, *args: str, env_extra: dict[str, str] | None = None) -> Proc:
        env = dict(ros_env, **(env_extra or {}))
        cmd = [sys.executable, *args] if args[0] == "-c" else [sys.executable, "-m", *args]
        proc = Proc(cmd, env, tmp_path / f"{name}.log")
        procs.append(proc)
        return proc

    yield _spawn
    for proc in procs:
        proc.stop()


@pytest.fixture
def listener(ros_domain):
    """An rclpy node in this process (a different process from every node under test)."""
    import rclpy
    from rclpy.node import Node

    ctx = rclpy.context.Context()
    rclpy.init(context=ctx, domain_id=ros_domain)
    node = Node("test_listener", context=ctx)
    from rclpy.executors import SingleThreadedExecutor
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)

    def spin_for(seconds: float, until: Callable[[], bool] | None = None) -> None:
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.02)
            if until is not None and until():
                return

    node.spin_for = spin_for
    yield node
    ex.shutdown()
    node.destroy_node()
    rclpy.try_shutdown(context=ctx)
