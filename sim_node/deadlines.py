"""The real-time simulator's deadline rule (ROS-free), shared with the latency probe (cell/latency.py).

A step that starts more than one period after its deadline is a deadline miss, and the schedule then
restarts one period after that start: sim time slips rather than catching up in a burst the controller
could not answer.
"""

from __future__ import annotations


def next_deadline(deadline_ns: int, woke_ns: int, period_ns: int) -> int:
    """The deadline after one that was met at ``woke_ns``: one period on, or one period after the wake-up
    when that came more than a period late (a miss)."""
    if woke_ns - deadline_ns > period_ns:
        return woke_ns + period_ns
    return deadline_ns + period_ns
