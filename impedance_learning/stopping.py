"""How a node process stops: a SIGINT or SIGTERM ends the spin, the node stops publishing, and its reliable
publishers wait (at most :data:`ACK_TIMEOUT_S`) until every matched reader has acknowledged what they sent.
Only then is the node destroyed and the context shut down (params.run_node).

Why not rclpy's own signal handlers: they shut the context down inside the signal, and rcl refuses to wait
for acknowledgments on a publisher whose context is shut down ("publisher's context is invalid"). A
reliable writer resends a sample lost in transport only when the reader asks for it, after the writer's
next heartbeat (100 ms here, config/fastdds_profiles.xml); a writer destroyed before that takes the sample
with it, and the reader then also drops the later samples it holds back for it. CI saw a bag lose the
simulator's last 59 states this way; pausing the recorder for 0.3 s and stopping the cell as it resumed
lost the last 155-241 ms (test_faults.py has that case).

So every node process holds SIGINT and SIGTERM blocked (entry.py blocks them first thing, run_node again)
and :class:`StopSignals` takes them in a thread of its own with ``sigwait``: the first one requests the
stop and wakes the executor, a second one cuts the wait for acknowledgments short. Python-level handlers
do the same for a signal delivered to a thread that had them unblocked (a thread started before they were
blocked, under ``python -m``).
"""

from __future__ import annotations

import signal
import threading
import time
from collections.abc import Callable, Iterable

from impedance_learning.entry import HELD_SIGNALS

ACK_TIMEOUT_S = 1.0  # on a stop, the longest a node waits for its readers' acknowledgments
_ACK_SLICE_S = 0.05  # a second signal cuts the wait short within this long


class StopSignals:
    """SIGINT and SIGTERM, taken as stop requests: ``requested`` after the first, ``hurried`` after the
    second. ``wake`` (thread-safe: the spinning executor's ``wake``) runs after each."""

    def __init__(self, wake: Callable[[], None] = lambda: None):
        self.wake = wake
        self.received: list[int] = []
        self._lock = threading.Lock()

    @property
    def requested(self) -> bool:
        return bool(self.received)

    @property
    def hurried(self) -> bool:
        return len(self.received) > 1

    def start(self) -> None:
        """Block the signals in the calling thread (threads started later inherit that), install the
        Python-level fallback handlers, and start the thread that waits for them."""
        signal.pthread_sigmask(signal.SIG_BLOCK, HELD_SIGNALS)
        for sig in HELD_SIGNALS:
            signal.signal(sig, lambda signum, _frame: self.take(signum))
        threading.Thread(target=self._watch, name="stop-signals", daemon=True).start()

    def take(self, signum: int) -> None:
        with self._lock:
            self.received.append(signum)
        try:
            self.wake()
        except Exception:  # noqa: BLE001 - the executor is already gone: nothing left to wake
            pass

    def _watch(self) -> None:
        while True:
            self.take(signal.sigwait(HELD_SIGNALS))


def wait_for_acknowledgments(publishers: Iterable, timeout_s: float = ACK_TIMEOUT_S,
                             cut_short: Callable[[], bool] = lambda: False) -> list[str]:
    """Wait until every reliable publisher's matched readers have acknowledged all it sent, at most
    ``timeout_s`` in all; returns the topics still unacknowledged (a reader killed without leaving is
    counted until its lease expires). A publisher of a shut-down context has nothing left to wait for."""
    from rclpy.duration import Duration
    from rclpy.exceptions import InvalidHandle
    from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
    from rclpy.qos import ReliabilityPolicy

    deadline = time.monotonic() + timeout_s
    late = []
    for pub in publishers:
        if pub.qos_profile.reliability != ReliabilityPolicy.RELIABLE:
            continue
        while True:
            left = max(0.0, min(_ACK_SLICE_S, deadline - time.monotonic()))
            try:
                if pub.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9))):
                    break
            except (_rclpy.RCLError, InvalidHandle):
                break
            if time.monotonic() >= deadline or cut_short():
                late.append(pub.topic_name)
                break
    return late


def finish(node, stop: StopSignals | None = None, timeout_s: float = ACK_TIMEOUT_S) -> list[str]:
    """Before ``node.destroy_node()``: the node's step loops stop (nothing publishes any more: the executor
    has stopped spinning), then its publishers wait for their readers' acknowledgments, cut short by a
    second signal. Returns and logs the topics left unacknowledged."""
    from impedance_learning.fastpath import loops_of

    for loop in loops_of(node):
        loop.stop()
    if not node.context.ok():  # an external shutdown: rcl can no longer wait
        return []
    started = time.monotonic()
    late = wait_for_acknowledgments(node.publishers, timeout_s, lambda: stop is not None and stop.hurried)
    if late:
        node.get_logger().warning(f"stopping: not acknowledged after {time.monotonic() - started:.2f} s on "
                                  f"{', '.join(late)} (a reader that died without leaving, or a second signal)")
    return late
