"""ros/conversions.py: rosidl messages of the cell's values."""

import numpy as np

from impedance_learning.ros import conversions


def test_time_roundtrip_is_exact():
    """Integer nanoseconds survive Time conversion exactly, across the second boundary."""
    for ns in (0, 1_000_000, 999_999_999, 1_000_000_000, 123_456_789_012):
        assert conversions.time_ns(conversions.time_msg(ns)) == ns


def test_planar_messages_are_in_the_world_frame_at_z_zero():
    """Wrench and point messages carry (x, y) exactly, z and torques zero, frame 'world'."""
    w = conversions.wrench_msg(7, np.array([1.5, -2.0]))
    assert (w.wrench.force.x, w.wrench.force.y, w.wrench.force.z, w.wrench.torque.z) == (1.5, -2.0, 0.0, 0.0)
    p = conversions.point_msg(7, np.array([0.1, -0.2]))
    assert (p.point.x, p.point.y, p.point.z) == (0.1, -0.2, 0.0)
    assert w.header.frame_id == p.header.frame_id == "world"
