"""rosidl message objects of the cell's numpy values, for what is published rarely (the crank estimates,
F_c-hat, sim time set from data): the step loop's topics travel as CDR bytes (wire.py)."""

from __future__ import annotations

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import PointStamped, WrenchStamped
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from .wire import WORLD_FRAME


def time_msg(ns: int) -> Time:
    """builtin_interfaces/Time from integer nanoseconds."""
    return Time(sec=int(ns // 1_000_000_000), nanosec=int(ns % 1_000_000_000))


def time_ns(stamp: Time) -> int:
    """Integer nanoseconds of a builtin_interfaces/Time."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def clock_msg(ns: int) -> Clock:
    return Clock(clock=time_msg(ns))


def joint_state_msg(ns: int, names: list[str], q: np.ndarray, qdot: np.ndarray, tau: np.ndarray) -> JointState:
    """sensor_msgs/JointState with position, velocity and effort (applied torque), stamped with sim time."""
    msg = JointState()
    msg.header.stamp = time_msg(ns)
    msg.name = list(names)
    msg.position = [float(v) for v in q]
    msg.velocity = [float(v) for v in qdot]
    msg.effort = [float(v) for v in tau]
    return msg


def wrench_msg(ns: int, F: np.ndarray, frame: str = WORLD_FRAME) -> WrenchStamped:
    """geometry_msgs/WrenchStamped with the planar force (x, y) [N]; z and torques are zero."""
    msg = WrenchStamped()
    msg.header.stamp = time_msg(ns)
    msg.header.frame_id = frame
    msg.wrench.force.x = float(F[0])
    msg.wrench.force.y = float(F[1])
    return msg


def point_msg(ns: int, X: np.ndarray, frame: str = WORLD_FRAME) -> PointStamped:
    """geometry_msgs/PointStamped at (x, y, 0)."""
    msg = PointStamped()
    msg.header.stamp = time_msg(ns)
    msg.header.frame_id = frame
    msg.point.x = float(X[0])
    msg.point.y = float(X[1])
    return msg
