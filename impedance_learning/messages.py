"""The only module that converts between ROS 2 messages and the core's numpy types.

Every ``*_from_msg`` function validates what it reads (names, lengths, finiteness) and raises
:class:`InputError` with a message a node can log; nodes count and drop such messages.
Time is carried as integer nanoseconds of sim time, so stamps are exact multiples of the step.
"""

from __future__ import annotations

import math

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import PoseStamped, WrenchStamped
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from impedance_learning.core.errors import InputError

WORLD_FRAME = "world"
IMPEDANCE_LABELS = ("M^-1 K", "M^-1 B", "M^-1")


def time_msg(ns: int) -> Time:
    """builtin_interfaces/Time from integer nanoseconds."""
    return Time(sec=int(ns // 1_000_000_000), nanosec=int(ns % 1_000_000_000))


def time_ns(stamp: Time) -> int:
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


def _ordered(msg_names: list[str], values, names: list[str], field: str) -> np.ndarray:
    if len(values) != len(msg_names):
        raise InputError(f"{field} has {len(values)} entries for {len(msg_names)} joint names")
    if list(msg_names) == list(names):
        out = np.asarray(values, dtype=float)
    else:
        index = {n: i for i, n in enumerate(msg_names)}
        unknown = [n for n in msg_names if n not in names]
        if unknown:
            raise InputError(f"unknown joint names {unknown}")
        missing = [n for n in names if n not in index]
        if missing:
            raise InputError(f"missing joints {missing}")
        out = np.array([values[index[n]] for n in names], dtype=float)
    if not np.all(np.isfinite(out)):
        raise InputError(f"{field} is not finite")
    return out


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


def wrench_msg(ns: int, F: np.ndarray, frame: str = WORLD_FRAME) -> WrenchStamped:
    """geometry_msgs/WrenchStamped with the planar force (x, y) [N]; z and torques are zero."""
    msg = WrenchStamped()
    msg.header.stamp = time_msg(ns)
    msg.header.frame_id = frame
    msg.wrench.force.x = float(F[0])
    msg.wrench.force.y = float(F[1])
    return msg


def wrench_from_msg(msg: WrenchStamped) -> tuple[int, np.ndarray]:
    F = np.array([msg.wrench.force.x, msg.wrench.force.y], dtype=float)
    if not np.all(np.isfinite(F)):
        raise InputError("wrench is not finite")
    return time_ns(msg.header.stamp), F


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
    X = np.array([msg.pose.position.x, msg.pose.position.y], dtype=float)
    if not np.all(np.isfinite(X)):
        raise InputError("pose is not finite")
    return time_ns(msg.header.stamp), X


def impedance_msg(O_p: np.ndarray, O_v: np.ndarray, O_f: np.ndarray) -> Float64MultiArray:
    """std_msgs/Float64MultiArray of 12 values: M^-1 K, M^-1 B, M^-1, each 2 x 2 row-major.

    The layout names the three matrices in the first dimension's label ("M^-1 K,M^-1 B,M^-1").
    """
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label=",".join(IMPEDANCE_LABELS), size=3, stride=12),
                      MultiArrayDimension(label="row", size=2, stride=4),
                      MultiArrayDimension(label="col", size=2, stride=2)]
    msg.data = [float(v) for v in np.concatenate((O_p.ravel(), O_v.ravel(), O_f.ravel()))]
    return msg


def impedance_from_msg(msg: Float64MultiArray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    data = np.asarray(msg.data, dtype=float)
    if data.shape != (12,) or not np.all(np.isfinite(data)):
        raise InputError(f"impedance needs 12 finite values, got {data.shape[0]}")
    return data[0:4].reshape(2, 2), data[4:8].reshape(2, 2), data[8:12].reshape(2, 2)


def weights_msg(network: str, version: int, params: np.ndarray) -> Float64MultiArray:
    """A weight update: the flat parameter vector of ``network`` with its version in the layout.

    layout.dim[0].label = "<network>@<version>", size = stride = number of parameters.
    """
    msg = Float64MultiArray()
    n = int(params.size)
    msg.layout.dim = [MultiArrayDimension(label=f"{network}@{int(version)}", size=n, stride=n)]
    msg.data = params.astype(float).tolist()
    return msg


def weights_from_msg(msg: Float64MultiArray) -> tuple[str, int, np.ndarray]:
    if len(msg.layout.dim) != 1 or "@" not in msg.layout.dim[0].label:
        raise InputError("weights message needs one layout dimension labelled '<network>@<version>'")
    network, _, version = msg.layout.dim[0].label.rpartition("@")
    try:
        v = int(version)
    except ValueError as exc:
        raise InputError(f"bad weights version {version!r}") from exc
    data = np.asarray(msg.data, dtype=float)
    if data.size != msg.layout.dim[0].size or not np.all(np.isfinite(data)):
        raise InputError("weights are not finite or do not match the layout size")
    return network, v, data


# -- controller samples for the learners ---------------------------------------------------------------
SAMPLE_SIZE = 56
_MODES = ("track", "contact", "push", "brake", "crank")


def samples_msg(batch: int, samples: list, learn_flags: list[bool]) -> Float64MultiArray:
    """A batch of controller samples: one row of SAMPLE_SIZE floats per step (layout "batch@<b>" x "field").

    Row: step, mode, learn, force_active, in_contact, E_e, dX(2), dX-dot(2), PCN/VCN inputs(8), FCN inputs(10),
    force error(2), S(4), EIN inputs(8), F_c(2), environment part(12: F_cm, or X_cm, X_cm-dot, X, X-dot, R).
    """
    from impedance_learning.core.controller import Mode

    rows = np.zeros((len(samples), SAMPLE_SIZE))
    codes = {m: i for i, m in enumerate((Mode.TRACK, Mode.CONTACT, Mode.PUSH, Mode.BRAKE, Mode.CRANK))}
    for row, s, learn in zip(rows, samples, learn_flags):
        row[0:6] = (s.step, codes[s.mode], float(learn), float(s.force_active), float(s.in_contact), s.E_e)
        row[6:8], row[8:10], row[10:18] = s.dX, s.dXdot, s.pv_inputs
        if s.f_inputs is not None:
            row[18:28], row[28:30], row[30:34] = s.f_inputs, s.force_error, np.ravel(s.S)
        if s.env_inputs is not None:
            row[34:42] = s.env_inputs
        row[42:44] = s.F_c
        part = s.env_part
        if isinstance(part, tuple):  # crank: (X_cm, X_cm-dot, X, X-dot, R)
            row[44:56] = np.concatenate([np.ravel(p) for p in part])
        elif part is not None:
            row[44:46] = part
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label=f"batch@{int(batch)}", size=len(samples), stride=rows.size),
                      MultiArrayDimension(label="field", size=SAMPLE_SIZE, stride=SAMPLE_SIZE)]
    msg.data = rows.ravel().tolist()
    return msg


def samples_from_msg(msg: Float64MultiArray) -> tuple[int, list]:
    """(batch index, [(Sample, learn)]) from :func:`samples_msg`; raises InputError if malformed."""
    from impedance_learning.core.controller import Mode, Sample

    if len(msg.layout.dim) != 2 or not msg.layout.dim[0].label.startswith("batch@"):
        raise InputError("samples message needs layout 'batch@<b>' x 'field'")
    n = int(msg.layout.dim[0].size)
    data = np.asarray(msg.data, dtype=float)
    if data.size != n * SAMPLE_SIZE or not np.all(np.isfinite(data)):
        raise InputError("samples are not finite or do not match the layout")
    batch = int(msg.layout.dim[0].label.split("@", 1)[1])
    modes = (Mode.TRACK, Mode.CONTACT, Mode.PUSH, Mode.BRAKE, Mode.CRANK)
    out = []
    z2 = np.zeros(2)
    for row in data.reshape(n, SAMPLE_SIZE):
        mode = modes[int(row[1])]
        force_active, in_contact = bool(row[3]), bool(row[4])
        if mode is Mode.CRANK:
            part = (row[44:46].copy(), row[46:48].copy(), row[48:50].copy(), row[50:52].copy(),
                    row[52:56].reshape(2, 2).copy())
        else:
            part = row[44:46].copy()
        s = Sample(mode, int(row[0]), row[6:8].copy(), row[8:10].copy(), row[10:18].copy(),
                   row[18:28].copy() if force_active else None, row[28:30].copy() if force_active else None,
                   row[30:34].reshape(2, 2).copy() if force_active else None,
                   row[34:42].copy() if in_contact else None, z2, row[42:44].copy(), z2, z2, z2, z2, None,
                   np.zeros((2, 2)), np.zeros((2, 2)), np.zeros((2, 2)), in_contact, force_active, part, float(row[5]))
        out.append((s, bool(row[2])))
    return batch, out


def weights_bundle_msg(version: int, nets: dict) -> Float64MultiArray:
    """One learner's weights after ``version`` batches: a layout dimension "<name>@<version>" per network,
    its size the number of parameters (0: unchanged since the previous version)."""
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label=f"{name}@{int(version)}", size=0 if p is None else int(p.size),
                                          stride=0 if p is None else int(p.size)) for name, p in nets.items()]
    msg.data = np.concatenate([p for p in nets.values() if p is not None] or [np.zeros(0)]).tolist()
    return msg


def weights_bundle_from_msg(msg: Float64MultiArray) -> tuple[int, dict]:
    """(version, {name: params or None if unchanged})."""
    data = np.asarray(msg.data, dtype=float)
    if not np.all(np.isfinite(data)):
        raise InputError("weights are not finite")
    out, offset, version = {}, 0, None
    for dim in msg.layout.dim:
        name, _, v = dim.label.rpartition("@")
        if not name or not v.isdigit() or (version is not None and int(v) != version):
            raise InputError(f"bad weights label {dim.label!r}")
        version = int(v)
        n = int(dim.size)
        out[name] = data[offset:offset + n].copy() if n else None
        offset += n
    if version is None or offset != data.size:
        raise InputError("weights layout does not match the data")
    return version, out
