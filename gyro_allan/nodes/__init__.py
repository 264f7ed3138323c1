"""ROS 2 nodes: thin adapters from parameters and topics to the core (the only modules importing rclpy)."""

from __future__ import annotations

from collections.abc import Callable

import rclpy
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from gyro_allan.errors import GyroAllanError

#: latched: a subscriber that joins later still receives the last message
LATCHED = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL, reliability=ReliabilityPolicy.RELIABLE)


def run_node(factory: Callable[[], Node], args: list[str] | None = None, threads: int = 1) -> None:
    """init, spin, clean shutdown; a bad parameter (GyroAllanError) is one line and exit 2."""
    rclpy.init(args=args)
    node = None
    code = 0
    try:
        node = factory()
        executor = MultiThreadedExecutor(num_threads=threads) if threads > 1 else SingleThreadedExecutor()
        executor.add_node(node)
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except GyroAllanError as exc:
        print(f"error: {exc}", flush=True)
        code = 2
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    if code:
        raise SystemExit(code)
