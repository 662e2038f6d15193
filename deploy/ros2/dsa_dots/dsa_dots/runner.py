"""Run one or more of the package's nodes in one process: rclpy init, one executor, clean exit."""

from __future__ import annotations

import json
import signal
import sys
import threading
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from rclpy.node import Node


def run_nodes(argv: list[str] | None, makers: dict[str, Callable]) -> int:
    """Create each node (name -> maker(node)), spin them until one is done or a signal; exit code.

    A maker that raises ValueError (a bad parameter, an unknown behaviour) is a one-line error
    and exit 2; one that raises a PluginError (a plugin that does not import) is one too, exit 1.
    """
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    from dsa.agent import graph_arrays
    from dsa.protocol.errors import PluginError

    # The firmware's kernels compiled (or loaded from numba's cache) before the node spins:
    # in its first step they would take seconds, past the step budget (agent/jit.py).
    graph_arrays.warm(batched=False)  # one robot: Firmware.step's kernels only
    args = list(sys.argv if argv is None else argv)
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop = threading.Event()
    old = {s: signal.signal(s, lambda *_: stop.set()) for s in (signal.SIGINT, signal.SIGTERM)}
    made: list[tuple[Node, Any]] = []  # (node, what its maker built on it)
    code = 0
    executor = SingleThreadedExecutor()
    try:
        for name, maker in makers.items():
            node = rclpy.create_node(name)
            try:
                obj = maker(node)
            except (ValueError, PluginError) as exc:
                node.get_logger().error(str(exc))
                node.destroy_node()
                return 1 if isinstance(exc, PluginError) else 2
            made.append((node, obj))
            executor.add_node(node)
        while not stop.is_set():
            executor.spin_once(timeout_sec=0.05)
            done = [obj.done for _, obj in made if getattr(obj, "done", None) is not None]
            if done:
                code = max(done)
                break
    finally:
        for node, obj in made:
            if hasattr(obj, "stop_robot"):
                obj.stop_robot()
            if hasattr(obj, "stats") and obj.stats():
                node.get_logger().info("stats " + json.dumps(obj.stats(), sort_keys=True))
        executor.shutdown(timeout_sec=1.0)
        for node, _ in made:
            node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
        for s, h in old.items():
            signal.signal(s, h)
    return code
