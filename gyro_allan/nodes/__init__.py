"""ROS 2 nodes: thin adapters from parameters and topics to the core (the only modules importing rclpy)."""

from __future__ import annotations

from collections.abc import Callable

import rclpy
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions

from gyro_allan.errors import GyroAllanError
from gyro_allan.stop_signals import ignore_from_now, on_stop

#: latched: a subscriber that joins later still receives the last message
LATCHED = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL, reliability=ReliabilityPolicy.RELIABLE)


def declare_parameters(node: Node, table: dict[str, object]) -> dict[str, object]:
    """Declare every parameter of ``table`` (name -> default) and return the values.

    The default's type is the parameter's type, except that a float parameter also takes an
    integer (``target_duration_s:=60``, as people type and launch files pass it): it is
    declared with dynamic typing and the integer is converted. Any other type mismatch is a
    GyroAllanError naming the parameter (one line, exit 2), not a traceback.
    """
    values = {}
    for name, default in table.items():
        is_float = isinstance(default, float)
        try:
            if is_float:
                node.declare_parameter(name, default, ParameterDescriptor(dynamic_typing=True))
            else:
                node.declare_parameter(name, default)
        except ParameterException as exc:
            raise GyroAllanError(f"parameter {name}: {exc} — give a {type(default).__name__} "
                                 f"like {default!r}") from None
        value = node.get_parameter(name).value
        if is_float:
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise GyroAllanError(f"parameter {name}:={value!r} is not a number — give one in the unit "
                                     f"config/crm100.yaml states, like {default!r}")
            value = float(value)
        values[name] = value
    return values


def run_node(factory: Callable[[], Node], args: list[str] | None = None, threads: int = 1) -> None:
    """init, spin until Ctrl-C / SIGTERM or the node sets ``exit_code``, clean shutdown.

    rclpy's own signal handler is off: it would invalidate the context at the signal, while
    a node's reader thread still publishes ("publisher's context is invalid"). Here SIGINT and
    SIGTERM only ask the spin loop to stop (a second signal, as a terminal and ros2 launch
    both send one, changes nothing, even once the process is on its way out: stop_signals);
    the node is destroyed (its threads joined) with the context still valid, and only then is
    the context shut down. A bad parameter
    (GyroAllanError) is one line and exit 2; a node that sets ``exit_code`` (an offline scene
    that finished) exits with it.
    """
    stop = []
    on_stop(stop.append)
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    node = None
    code = 0
    try:
        node = factory()
        # one thread: rclpy's EventsExecutor (C++): the recorder at an emulator's 4 kHz took ~16 % of a
        # core with it against ~90 % (and lost messages) with the Python SingleThreadedExecutor (README)
        executor = MultiThreadedExecutor(num_threads=threads) if threads > 1 else EventsExecutor()
        executor.add_node(node)
        while not stop and rclpy.ok() and getattr(node, "exit_code", None) is None:
            executor.spin_once(timeout_sec=0.1)
        code = getattr(node, "exit_code", None) or 0
    except ExternalShutdownException:
        pass
    except GyroAllanError as exc:
        print(f"error: {exc}", flush=True)
        code = 2
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
        ignore_from_now()
    if code:
        raise SystemExit(code)
