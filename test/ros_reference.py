"""Reference builders of the cell's messages as rosidl objects, and their parsers: what the tests hold the
wire format (impedance_learning/ros/wire.py, streams.py) against. Not part of the package."""

from __future__ import annotations

import math

import numpy as np
from geometry_msgs.msg import PoseStamped, WrenchStamped
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from impedance_learning.core.errors import InputError
from impedance_learning.ros.conversions import time_msg, time_ns
from impedance_learning.ros.streams import SAMPLE_SIZE, _bundle, _sample_dims, _samples_parse, sample_row
from impedance_learning.ros.wire import _IMPEDANCE_DIMS, WORLD_FRAME, _ordered, _planar, multiarray_wire


def joint_state_from_msg(msg: JointState, names: list[str]) -> tuple[int, np.ndarray, np.ndarray, np.ndarray]:
    """(stamp ns, q, q-dot, effort) ordered as ``names``; raises InputError on a malformed message."""
    q = _ordered(msg.name, msg.position, names, "position")
    qdot = _ordered(msg.name, msg.velocity, names, "velocity")
    effort = _ordered(msg.name, msg.effort, names, "effort") if len(msg.effort) else np.zeros(len(names))
    return time_ns(msg.header.stamp), q, qdot, effort


def joint_command_msg(ns: int, names: list[str], tau: np.ndarray) -> JointState:
    """A torque command: sensor_msgs/JointState with ``effort`` only, stamped as the state it answers."""
    msg = JointState()
    msg.header.stamp = time_msg(ns)
    msg.name = list(names)
    msg.effort = [float(v) for v in tau]
    return msg


def joint_command_from_msg(msg: JointState, names: list[str]) -> tuple[int, np.ndarray]:
    """(stamp ns, tau ordered as ``names``); raises InputError on a malformed command."""
    if len(msg.effort) == 0:
        raise InputError("command has no effort")
    return time_ns(msg.header.stamp), _ordered(msg.name, msg.effort, names, "effort")


def wrench_from_msg(msg: WrenchStamped) -> tuple[int, np.ndarray]:
    return time_ns(msg.header.stamp), _planar(msg.wrench.force.x, msg.wrench.force.y, "wrench")


def pose_msg(ns: int, X: np.ndarray, yaw: float = 0.0, frame: str = WORLD_FRAME) -> PoseStamped:
    """geometry_msgs/PoseStamped at (x, y, 0) with a rotation of ``yaw`` about z."""
    msg = PoseStamped()
    msg.header.stamp = time_msg(ns)
    msg.header.frame_id = frame
    msg.pose.position.x = float(X[0])
    msg.pose.position.y = float(X[1])
    msg.pose.orientation.z = math.sin(0.5 * yaw)
    msg.pose.orientation.w = math.cos(0.5 * yaw)
    return msg


def pose_from_msg(msg: PoseStamped) -> tuple[int, np.ndarray]:
    return time_ns(msg.header.stamp), _planar(msg.pose.position.x, msg.pose.position.y, "pose")


def impedance_msg(O_p: np.ndarray, O_v: np.ndarray, O_f: np.ndarray) -> Float64MultiArray:
    """std_msgs/Float64MultiArray of 12 values: M^-1 K, M^-1 B, M^-1, each 2 x 2 row-major.

    The layout names the three matrices in the first dimension's label ("M^-1 K,M^-1 B,M^-1").
    """
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label=lb, size=n, stride=st) for lb, n, st in _IMPEDANCE_DIMS]
    msg.data = [float(v) for v in np.concatenate((O_p.ravel(), O_v.ravel(), O_f.ravel()))]
    return msg


def impedance_from_msg(msg: Float64MultiArray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    data = np.asarray(msg.data, dtype=float)
    if data.shape != (12,) or not np.isfinite(data).all():
        raise InputError(f"impedance needs 12 finite values, got {data.shape[0]}")
    return data[0:4].reshape(2, 2), data[4:8].reshape(2, 2), data[8:12].reshape(2, 2)


def multiarray_msg(dims: list[tuple[str, int, int]], data: np.ndarray) -> Float64MultiArray:
    """std_msgs/Float64MultiArray with layout ``dims`` [(label, size, stride)] and ``data`` (flattened)."""
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label=lb, size=int(n), stride=int(st)) for lb, n, st in dims]
    msg.data = np.asarray(data, dtype=float).ravel().tolist()
    return msg


def multiarray_from_msg(msg: Float64MultiArray) -> tuple[list[tuple[str, int, int]], np.ndarray]:
    """(layout dims, data) of a std_msgs/Float64MultiArray, as :func:`multiarray_from_wire` gives them."""
    return [(d.label, int(d.size), int(d.stride)) for d in msg.layout.dim], np.asarray(msg.data, dtype=float)


def sample_rows(samples: list, learn_flags: list[bool]) -> np.ndarray:
    return np.array([sample_row(s, learn) for s, learn in zip(samples, learn_flags)]).reshape(-1, SAMPLE_SIZE)


def samples_msg(first_step: int, samples: list, learn_flags: list[bool]) -> Float64MultiArray:
    rows = sample_rows(samples, learn_flags)
    return multiarray_msg(_sample_dims(first_step, len(rows)), rows)


def samples_wire(first_step: int, samples: list, learn_flags: list[bool]) -> bytes:
    rows = sample_rows(samples, learn_flags)
    return multiarray_wire(_sample_dims(first_step, len(rows)), rows)


def samples_from_msg(msg: Float64MultiArray) -> tuple[int, list]:
    return _samples_parse(*multiarray_from_msg(msg))


def weights_bundle_msg(version: int, nets: dict) -> Float64MultiArray:
    return multiarray_msg(*_bundle(version, nets))
