"""``/diagnostics`` of every node of the cell: one DiagnosticStatus per node, on a wall-clock timer.

Each node hands a function returning its counters (values) and, if something is wrong, a message; the
status level is WARN while any counter named in ``warn_on`` is non-zero since the start, ERROR if the
node says so. Values are strings, as diagnostic_msgs/KeyValue has them; rates are per wall second over
the last period (``<counter>_per_s`` for each counter named in ``rates``).

``matched_endpoints``: for the step loop's publishers and subscriptions (``endpoints``), how many
readers, resp. writers, this process has matched with each (rmw's counts, not the graph's). Discovery
completes on each side of a pair on its own: a writer that knows its reader sends to it while the
reader, not yet knowing the writer, drops what arrives and waits for it to be resent. The orchestrator
starts sim time only once these counts cover every endpoint of the cell (cell/orchestrator.py).
"""

from __future__ import annotations

import time
from typing import Callable

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.clock import Clock, ClockType

HARDWARE_ID = "impedance_learning"


class ThrottledLog:
    """A node's log lines of one kind (``key``) at most once per ``period_s`` [wall], decided here before
    rclpy is called. rclpy's own ``throttle_duration_sec`` first looks up the caller's frame and source
    file (inspect, os.stat) on every call, suppressed or not: 380 us per call here, which made each
    dropped message of a flood cost a node's loop eight times what decoding it does (docs/performance.md,
    "Taking weights"). ``suppressed`` counts the lines not logged."""

    def __init__(self, logger, period_s: float = 1.0):
        self.logger, self.period_s = logger, period_s
        self._last: dict[str, float] = {}
        self.suppressed = 0

    def __call__(self, level: str, key: str, message: str) -> bool:
        """Log ``message`` at ``level`` (warning, error, ...) unless a line of ``key`` went out less than
        ``period_s`` ago; True if it was logged."""
        now = time.monotonic()
        if now - self._last.get(key, -self.period_s) < self.period_s:
            self.suppressed += 1
            return False
        self._last[key] = now
        getattr(self.logger, level)(message)
        return True


class Diagnostics:
    def __init__(self, node, name: str, period_s: float, values: Callable[[], dict],
                 warn_on: tuple[str, ...] = (), rates: tuple[str, ...] = (), lock=None, endpoints=((), ())):
        self.node, self.name, self.values = node, name, values
        self.endpoints = endpoints  # (publishers, subscriptions) whose matches are reported
        self.warn_on, self.rates, self.lock = warn_on, rates, lock
        self.error: str = ""  # set by the node: the status becomes ERROR with this message
        self.last_reason: str = ""  # set by the node: the latest rejected input, shown with WARN
        self.log = ThrottledLog(node.get_logger())  # the node's repeated lines, each kind once a second
        self._previous: tuple[float, dict] | None = None
        self.pub = node.create_publisher(DiagnosticArray, "/diagnostics", 10)
        # wall clock: a use_sim_time node's diagnostics keep coming when sim time stops
        self.timer = node.create_timer(period_s, self.publish, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def status(self) -> DiagnosticStatus:
        if self.lock is not None:
            with self.lock:
                values = dict(self.values())
        else:
            values = dict(self.values())
        if self.endpoints[0] or self.endpoints[1]:
            values["matched_endpoints"] = matched_endpoints(*self.endpoints)
        now = time.monotonic()
        if self._previous is not None:
            t0, v0 = self._previous
            for key in self.rates:
                values[f"{key}_per_s"] = round((values[key] - v0[key]) / max(now - t0, 1e-9), 1)
        self._previous = (now, values)
        status = DiagnosticStatus(name=self.name, hardware_id=HARDWARE_ID)
        if self.error:
            status.level, status.message = DiagnosticStatus.ERROR, self.error
        elif any(values.get(k) for k in self.warn_on):
            counts = ", ".join(f"{k}={values[k]}" for k in self.warn_on if values.get(k))
            status.level = DiagnosticStatus.WARN
            status.message = counts + (f"; last: {self.last_reason}" if self.last_reason else "")
        else:
            status.level, status.message = DiagnosticStatus.OK, "ok"
        status.values = [KeyValue(key=k, value=str(v)) for k, v in values.items()]
        return status

    def publish(self) -> None:
        msg = DiagnosticArray(status=[self.status()])
        msg.header.stamp = self.node.get_clock().now().to_msg()
        self.pub.publish(msg)


def matched_endpoints(publishers, subscriptions) -> str:
    """``p:<topic>=<matched readers>`` for each publisher and ``s:<topic>=<matched writers>`` for each
    subscription, space-separated (the value ``matched_endpoints``; orchestrator.parse_matched reads it)."""
    parts = [f"p:{pub.topic_name}={pub.get_subscription_count()}" for pub in publishers]
    parts += [f"s:{sub.topic_name}={sub.get_publisher_count()}" for sub in subscriptions]
    return " ".join(parts)
