"""``/diagnostics`` of every node of the cell: one DiagnosticStatus per node, on a wall-clock timer.

Each node hands a function returning its counters (values) and, if something is wrong, a message; the
status level is WARN while any counter named in ``warn_on`` is non-zero since the start, ERROR if the
node says so. Values are strings, as diagnostic_msgs/KeyValue has them; rates are per wall second over
the last period (``<counter>_per_s`` for each counter named in ``rates``).
"""

from __future__ import annotations

import time
from typing import Callable

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.clock import Clock, ClockType

HARDWARE_ID = "impedance_learning"


class Diagnostics:
    def __init__(self, node, name: str, period_s: float, values: Callable[[], dict],
                 warn_on: tuple[str, ...] = (), rates: tuple[str, ...] = (), lock=None):
        self.node, self.name, self.values = node, name, values
        self.warn_on, self.rates, self.lock = warn_on, rates, lock
        self.error: str = ""  # set by the node: the status becomes ERROR with this message
        self.last_reason: str = ""  # set by the node: the latest rejected input, shown with WARN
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
