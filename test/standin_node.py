"""A stand-in fifth node for test_orchestrator.py: it joins the graph as /standin, logs the parameters the
orchestrator gave it, spins until SIGINT or SIGTERM and exits 0."""

from __future__ import annotations

import signal
import sys

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node


def main() -> int:
    rclpy.init(signal_handler_options=rclpy.signals.SignalHandlerOptions.ALL)
    node = Node("standin", automatically_declare_parameters_from_overrides=True)
    given = {name: p.value for name, p in node.get_parameters_by_prefix("").items()}
    node.get_logger().info(f"given {sorted(given.items())}")
    signal.signal(signal.SIGTERM, lambda *_: rclpy.try_shutdown())
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    node.get_logger().info("stopped")
    rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
