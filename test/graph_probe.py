"""A separate-context rclpy probe for launch-free integration tests (after launch_testing_ros's
WaitForTopics): its own Context, an executor spun in a thread, Events with timeouts. What a callback
raises is not swallowed: the next :meth:`Probe.wait_for` (or :meth:`Probe.close`) raises it, so a "nothing
arrived" check cannot pass because the callback that would have counted it failed."""

from __future__ import annotations

import threading
import time

import rclpy
from rclpy.executors import ExternalShutdownException, ShutdownException, SingleThreadedExecutor


class CallbackError(AssertionError):
    """A callback of the probe raised; the original exception is its cause."""


class Probe:
    def __init__(self, name: str = "probe", domain: int | None = None):
        """A node ``name`` in a context of its own, in ROS domain ``domain`` (default: ROS_DOMAIN_ID)."""
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.errors: list[BaseException] = []  # what callbacks raised, in order
        self._closing = False
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self):
        while not self._closing and self.context.ok():
            try:
                self.executor.spin_once(timeout_sec=0.05)
            except (ExternalShutdownException, ShutdownException):
                return
            except Exception as exc:  # noqa: BLE001 - a callback's: kept for the test thread to raise
                if self._closing or not self.context.ok():
                    return
                self.errors.append(exc)

    def raise_errors(self) -> None:
        """Raise what the first failed callback raised (CallbackError, the original as its cause)."""
        if self.errors:
            first = self.errors[0]
            raise CallbackError(f"a probe callback raised {type(first).__name__}: {first} "
                                f"({len(self.errors)} callback errors in all)") from first

    def wait_for(self, predicate, timeout: float = 10.0, period: float = 0.02) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            self.raise_errors()
            if predicate():
                return True
            time.sleep(period)
        self.raise_errors()
        return predicate()

    def close(self):
        # the spin thread must have left rclpy before the node goes: a node destroyed under its wait is
        # finalised by that thread, holding the GIL, which deadlocked with a Fast DDS listener once
        if self._closing:  # closed already
            return
        self._closing = True
        self.executor.shutdown(timeout_sec=5.0)
        self._thread.join(timeout=10.0)
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)
        self.raise_errors()
