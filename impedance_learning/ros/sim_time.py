"""Sim time without a second /clock reader: a use_sim_time node whose ROS clock is set from data it gets
anyway.

Each reader of a topic published every step costs the publisher: on this 2-core machine, two /clock
readers on the learners' CPU cost the lockstep graph 18-22 % of its real-time factor (docs/method.md,
"Speed of the node graph"). So the recorder, which records /clock, sets its node clock from the /clock
messages it records instead of keeping rclpy's own /clock subscription too; and the learner and env_id,
with ``sim_time_from_samples`` (set by ``impedance_cell run``), take sim time from the steps of the samples
they get. The clock is set through rclpy's TimeSource, exactly as its /clock callback sets it.
"""

from __future__ import annotations

from impedance_learning.ros import conversions


def uses_sim_time(node) -> bool:
    return bool(node._time_source.ros_time_is_active)


def drop_clock_subscription(node) -> bool:
    """Remove rclpy's /clock subscription of ``node`` (its TimeSource's); the ROS clock stays on sim time,
    set by :func:`set_sim_time`. Returns whether there was one. Switching use_sim_time off and on again
    brings rclpy's subscription back."""
    ts = node._time_source
    if ts._clock_sub is None:
        return False
    node.destroy_subscription(ts._clock_sub)
    ts._clock_sub = None
    return True


def set_sim_time(node, ns: int) -> None:
    """Set ``node``'s sim time to ``ns`` as a /clock message would (no effect without use_sim_time)."""
    ts = node._time_source
    if ts.ros_time_is_active:
        ts.clock_callback(conversions.clock_msg(ns))
