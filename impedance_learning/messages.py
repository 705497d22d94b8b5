"""The only module that converts between ROS 2 messages and the core's numpy types.

Every ``*_from_msg`` function validates what it reads (names, lengths, finiteness) and raises
:class:`InputError` with a message a node can log; nodes count and drop such messages.
Time is carried as integer nanoseconds of sim time, so stamps are exact multiples of the step.
"""

from __future__ import annotations

import math

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import PointStamped, PoseStamped, WrenchStamped
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from impedance_learning.core.errors import InputError

WORLD_FRAME = "world"
IMPEDANCE_LABELS = ("M^-1 K", "M^-1 B", "M^-1")
_IMPEDANCE_DIMS = [(",".join(IMPEDANCE_LABELS), 3, 12), ("row", 2, 4), ("col", 2, 2)]  # (label, size, stride)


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
    if not np.isfinite(out).all():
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


def _planar(x: float, y: float, what: str) -> np.ndarray:
    """(x, y) as an array; InputError naming ``what`` if either is not finite."""
    if not (math.isfinite(x) and math.isfinite(y)):
        raise InputError(f"{what} is not finite")
    return np.array((x, y), dtype=float)


def wrench_from_msg(msg: WrenchStamped) -> tuple[int, np.ndarray]:
    return time_ns(msg.header.stamp), _planar(msg.wrench.force.x, msg.wrench.force.y, "wrench")


def point_msg(ns: int, X: np.ndarray, frame: str = WORLD_FRAME) -> PointStamped:
    """geometry_msgs/PointStamped at (x, y, 0)."""
    msg = PointStamped()
    msg.header.stamp = time_msg(ns)
    msg.header.frame_id = frame
    msg.point.x = float(X[0])
    msg.point.y = float(X[1])
    return msg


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
    if data.size != msg.layout.dim[0].size or not np.isfinite(data).all():
        raise InputError("weights are not finite or do not match the layout size")
    return network, v, data


# -- controller samples for the learners ---------------------------------------------------------------
SAMPLE_SIZE = 56
_MODES = ("track", "contact", "push", "brake", "crank")


def _sample_rows(samples: list, learn_flags: list[bool]) -> np.ndarray:
    """One row of SAMPLE_SIZE floats per sample (:func:`sample_row`)."""
    rows = np.zeros((len(samples), SAMPLE_SIZE))
    for row, s, learn in zip(rows, samples, learn_flags):
        _fill_sample_row(row, s, learn)
    return rows


_MODE_CODES: dict = {}


def sample_row(s, learn: bool) -> np.ndarray:
    """The row of SAMPLE_SIZE floats of one sample, as :func:`samples_msg` carries it: the controller builds
    each step's row once, for both the learner's and env_id's batches (:func:`sample_rows_wire`).

    Row: step, mode, learn, force_active, in_contact, E_e, dX(2), dX-dot(2), PCN/VCN inputs(8), FCN inputs(10),
    force error(2), S(4), EIN inputs(8), F_c(2), then 12 values: on the crank X_cm(2), X_cm-dot(2), X(2),
    X-dot(2), R(4); otherwise F_cm(2), 0(2), X(2), X-dot(2), 0(4). X, X-dot are at the same place in every mode
    (the crank estimator reads them).
    """
    row = np.zeros(SAMPLE_SIZE)
    _fill_sample_row(row, s, learn)
    return row


def _fill_sample_row(row: np.ndarray, s, learn: bool) -> None:
    if not _MODE_CODES:
        from impedance_learning.core.controller import Mode

        _MODE_CODES.update({m: i for i, m in enumerate((Mode.TRACK, Mode.CONTACT, Mode.PUSH, Mode.BRAKE,
                                                         Mode.CRANK))})
    row[0:6] = (s.step, _MODE_CODES[s.mode], float(learn), float(s.force_active), float(s.in_contact), s.E_e)
    row[6:8], row[8:10], row[10:18] = s.dX, s.dXdot, s.pv_inputs
    if s.f_inputs is not None:
        row[18:28], row[28:30], row[30:34] = s.f_inputs, s.force_error, np.ravel(s.S)
    if s.env_inputs is not None:
        row[34:42] = s.env_inputs
    row[42:44] = s.F_c
    part = s.env_part
    if isinstance(part, tuple):  # crank: (X_cm, X_cm-dot, X, X-dot, R)
        row[44:56] = np.concatenate([np.ravel(p) for p in part])
    else:
        if part is not None:
            row[44:46] = part
        row[48:50], row[50:52] = s.X, s.Xdot


def _sample_dims(first_step: int, n: int) -> list[tuple[str, int, int]]:
    return [(f"steps@{int(first_step)}", n, n * SAMPLE_SIZE), ("field", SAMPLE_SIZE, SAMPLE_SIZE)]


def samples_msg(first_step: int, samples: list, learn_flags: list[bool]) -> Float64MultiArray:
    """The controller's samples of consecutive steps from ``first_step`` on: one row of SAMPLE_SIZE floats per
    step (layout "steps@<first step>" x "field"); the row is described in :func:`_sample_rows`."""
    rows = _sample_rows(samples, learn_flags)
    return multiarray_msg(_sample_dims(first_step, len(rows)), rows)


def samples_wire(first_step: int, samples: list, learn_flags: list[bool]) -> bytes:
    """:func:`samples_msg` as CDR bytes."""
    rows = _sample_rows(samples, learn_flags)
    return multiarray_wire(_sample_dims(first_step, len(rows)), rows)


def sample_rows_wire(first_step: int, rows: list[np.ndarray]) -> bytes:
    """:func:`samples_wire` from rows made by :func:`sample_row`."""
    return multiarray_wire(_sample_dims(first_step, len(rows)), np.array(rows).reshape(len(rows), SAMPLE_SIZE))


def samples_from_msg(msg: Float64MultiArray) -> tuple[int, list]:
    """(first step, [(Sample, learn)]) from :func:`samples_msg`; raises InputError if malformed."""
    return _samples_parse(*multiarray_from_msg(msg))


def samples_from_wire(data: bytes) -> tuple[int, list]:
    """As :func:`samples_from_msg`, from CDR bytes."""
    return _samples_parse(*multiarray_from_wire(data))


def _samples_parse(dims, data: np.ndarray) -> tuple[int, list]:
    from impedance_learning.core.controller import Mode, Sample

    if len(dims) != 2 or not dims[0][0].startswith("steps@"):
        raise InputError("samples message needs layout 'steps@<first step>' x 'field'")
    n = int(dims[0][1])
    if data.size != n * SAMPLE_SIZE or not np.isfinite(data).all():
        raise InputError("samples are not finite or do not match the layout")
    try:
        batch = int(dims[0][0].split("@", 1)[1])
    except ValueError as exc:
        raise InputError(f"bad samples label {dims[0][0]!r}") from exc
    modes = (Mode.TRACK, Mode.CONTACT, Mode.PUSH, Mode.BRAKE, Mode.CRANK)
    out = []
    z2 = np.zeros(2)
    for row in data.reshape(n, SAMPLE_SIZE):
        if not 0 <= int(row[1]) < len(modes):
            raise InputError(f"bad mode code {row[1]}")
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
                   row[34:42].copy() if in_contact else None, z2, row[42:44].copy(), row[48:50].copy(),
                   row[50:52].copy(), z2, z2, None,
                   np.zeros((2, 2)), np.zeros((2, 2)), np.zeros((2, 2)), in_contact, force_active, part, float(row[5]))
        out.append((s, bool(row[2])))
    return batch, out


def _bundle(version: int, nets: dict) -> tuple[list, np.ndarray]:
    dims = [(f"{name}@{int(version)}", 0 if p is None else int(p.size), 0 if p is None else int(p.size))
            for name, p in nets.items()]
    return dims, np.concatenate([p for p in nets.values() if p is not None] or [np.zeros(0)])


def weights_bundle_msg(version: int, nets: dict) -> Float64MultiArray:
    """One learner's weights after ``version`` batches: a layout dimension "<name>@<version>" per network,
    its size the number of parameters (0: unchanged since the previous version)."""
    return multiarray_msg(*_bundle(version, nets))


def weights_bundle_wire(version: int, nets: dict) -> bytes:
    """:func:`weights_bundle_msg` as CDR bytes."""
    return multiarray_wire(*_bundle(version, nets))


def weights_bundle_from_msg(msg: Float64MultiArray) -> tuple[int, dict]:
    """(version, {name: params or None if unchanged})."""
    return _bundle_parse(*multiarray_from_msg(msg))


def weights_bundle_from_wire(data: bytes) -> tuple[int, dict]:
    """As :func:`weights_bundle_from_msg`, from CDR bytes."""
    return _bundle_parse(*multiarray_from_wire(data))


def _bundle_parse(dims, data: np.ndarray) -> tuple[int, dict]:
    if not np.isfinite(data).all():
        raise InputError("weights are not finite")
    out, offset, version = {}, 0, None
    for label, n, _ in dims:
        name, _, v = label.rpartition("@")
        if not name or not v.isdigit() or (version is not None and int(v) != version):
            raise InputError(f"bad weights label {label!r}")
        version = int(v)
        out[name] = data[offset:offset + n].copy() if n else None
        offset += n
    if version is None or offset != data.size:
        raise InputError("weights layout does not match the data")
    return version, out


# -- the wire format of the per-step topics ------------------------------------------------------------
# /joint_states, /ft_sensor/wrench, /clock and /joint_commands cross every step. Building and parsing
# them as rosidl Python objects costs 10-35 us each here (docs/method.md, "Speed"), so the step loop
# publishes and subscribes them serialized: the functions below write and read the ROS 2 CDR encoding
# (XCDR1, little endian, as rmw_fastrtps writes it) directly. test_messages.py checks that the bytes
# equal rclpy.serialization.serialize_message of the same message, and that parsing rclpy's bytes gives
# the same values; a message published by any other node (ros2 topic pub, a bag) parses the same way.
import struct

_CDR_LE = b"\x00\x01\x00\x00"  # encapsulation: CDR, little endian
_STAMP = struct.Struct("<iI")
_U32 = struct.Struct("<I")


def _pad(offset: int, align: int) -> int:
    return (-offset) % align


def _cdr_string(s: str, offset: int) -> bytes:
    data = s.encode() + b"\x00"
    return b"\x00" * _pad(offset, 4) + _U32.pack(len(data)) + data


class _Reader:
    """Sequential reader of a CDR payload; every overrun or bad value raises InputError."""

    __slots__ = ("buf", "pos")

    def __init__(self, buf: bytes):
        if len(buf) < 4 or buf[1:2] != b"\x01":
            raise InputError("not a little-endian CDR message")
        self.buf = memoryview(buf)[4:]
        self.pos = 0

    def align(self, n: int) -> None:
        self.pos += _pad(self.pos, n)

    def u32(self) -> int:
        self.align(4)
        if self.pos + 4 > len(self.buf):
            raise InputError("message truncated")
        (v,) = _U32.unpack_from(self.buf, self.pos)
        self.pos += 4
        return v

    def stamp(self) -> int:
        self.align(4)
        if self.pos + 8 > len(self.buf):
            raise InputError("message truncated")
        sec, nanosec = _STAMP.unpack_from(self.buf, self.pos)
        self.pos += 8
        return sec * 1_000_000_000 + nanosec

    def string(self) -> str:
        n = self.u32()
        if n == 0 or self.pos + n > len(self.buf):
            raise InputError("bad string in message")
        s = bytes(self.buf[self.pos:self.pos + n - 1])
        self.pos += n
        try:
            return s.decode()
        except UnicodeDecodeError as exc:
            raise InputError("string is not UTF-8") from exc

    def doubles(self, n: int | None = None) -> np.ndarray:
        if n is None:
            n = self.u32()
        if n == 0:  # no padding before the elements of an empty sequence
            return np.zeros(0)
        self.align(8)
        end = self.pos + 8 * n
        if end > len(self.buf):
            raise InputError("message truncated")
        out = np.frombuffer(self.buf, dtype="<f8", count=n, offset=self.pos).astype(float)
        self.pos = end
        return out


class JointStateWire:
    """sensor_msgs/JointState for a fixed list of joint names, as CDR bytes (both directions)."""

    def __init__(self, names: list[str]):
        self.names = list(names)
        head = b""  # after the stamp: frame_id "" and the names; offsets relative to the payload start
        offset = 8
        head += _cdr_string("", offset)
        offset = 8 + len(head)
        head += b"\x00" * _pad(offset, 4) + _U32.pack(len(self.names))
        for n in self.names:
            offset = 8 + len(head)
            head += _cdr_string(n, offset)
        self._head = head
        self._after_names = 8 + len(head)
        n = len(self.names)
        # the two layouts the cell writes: a state (n, n, n values) and a command (effort only)
        self._state = self._layout((n, n, n))
        self._command = self._layout((0, 0, n))

    def _layout(self, counts) -> struct.Struct:
        fmt, offset = "<", self._after_names
        for c in counts:
            pad = _pad(offset, 4)
            fmt += "x" * pad + "I"
            offset += pad + 4
            if c:
                pad = _pad(offset, 8)
                fmt += "x" * pad + f"{c}d"
                offset += pad + 8 * c
        return struct.Struct(fmt)

    def decode_fixed(self, data: bytes, command: bool):
        """Fast path: (stamp ns, position, velocity, effort) if ``data`` has exactly this object's names in
        order, an empty frame_id and the layout of a state (or a command); else None."""
        layout = self._command if command else self._state
        start = 4 + self._after_names
        if (len(data) < start + layout.size or data[1:2] != b"\x01"
                or data[12:start] != self._head):
            return None
        v = layout.unpack_from(data, start)
        n = len(self.names)
        sec, nanosec = _STAMP.unpack_from(data, 4)
        if command:
            if v[0] or v[1] or v[2] != n:
                return None
            return sec * 1_000_000_000 + nanosec, (), (), v[3:]
        if v[0] != n or v[n + 1] != n or v[2 * n + 2] != n:
            return None
        return sec * 1_000_000_000 + nanosec, v[1:n + 1], v[n + 2:2 * n + 2], v[2 * n + 3:]

    def _sequence(self, values, offset: int) -> bytes:
        n = len(values)
        out = b"\x00" * _pad(offset, 4) + _U32.pack(n)
        offset += len(out)
        if n == 0:
            return out
        return out + b"\x00" * _pad(offset, 8) + struct.pack(f"<{n}d", *values)

    def encode(self, ns: int, position=(), velocity=(), effort=()) -> bytes:
        """CDR bytes of a JointState stamped ``ns`` with this object's names and the given arrays."""
        body = _CDR_LE + _STAMP.pack(int(ns // 1_000_000_000), int(ns % 1_000_000_000)) + self._head
        n = len(self.names)
        if len(position) == len(velocity) == len(effort) == n:
            return body + self._state.pack(n, *map(float, position), n, *map(float, velocity), n, *map(float, effort))
        if len(position) == len(velocity) == 0 and len(effort) == n:
            return body + self._command.pack(0, 0, n, *map(float, effort))
        for values in (position, velocity, effort):
            body += self._sequence([float(v) for v in values], len(body) - 4)
        return body

    def decode(self, data: bytes, field: str = "effort"):
        """(stamp ns, names, position, velocity, effort) of CDR bytes; InputError if malformed."""
        r = _Reader(data)
        ns = r.stamp()
        r.string()  # frame_id
        count = r.u32()
        if count > 1024:
            raise InputError(f"{count} joint names")
        names = [r.string() for _ in range(count)]
        return ns, names, r.doubles(), r.doubles(), r.doubles()


def _finite(values, field: str) -> np.ndarray:
    if not all(map(math.isfinite, values)):
        raise InputError(f"{field} is not finite")
    return np.array(values, dtype=float)


def joint_state_from_wire(wire: JointStateWire, data: bytes) -> tuple[int, np.ndarray, np.ndarray, np.ndarray]:
    """As :func:`joint_state_from_msg`, from CDR bytes."""
    fixed = wire.decode_fixed(data, command=False)
    if fixed is not None:
        ns, position, velocity, effort = fixed
        return ns, _finite(position, "position"), _finite(velocity, "velocity"), _finite(effort, "effort")
    ns, names, position, velocity, effort = wire.decode(data)
    q = _ordered(names, position, wire.names, "position")
    qdot = _ordered(names, velocity, wire.names, "velocity")
    tau = _ordered(names, effort, wire.names, "effort") if len(effort) else np.zeros(len(wire.names))
    return ns, q, qdot, tau


def joint_command_from_wire(wire: JointStateWire, data: bytes) -> tuple[int, np.ndarray]:
    """As :func:`joint_command_from_msg`, from CDR bytes."""
    fixed = wire.decode_fixed(data, command=True)
    if fixed is not None:
        return fixed[0], _finite(fixed[3], "effort")
    ns, names, _, _, effort = wire.decode(data)
    if len(effort) == 0:
        raise InputError("command has no effort")
    return ns, _ordered(names, effort, wire.names, "effort")


_WORLD_HEAD = _cdr_string(WORLD_FRAME, 8)
_WORLD_PAD = b"\x00" * _pad(_STAMP.size + len(_WORLD_HEAD), 8)  # to the doubles after a "world" header
_FORCE = struct.Struct("<2d")


def _world_header(ns: int) -> bytes:
    """CDR encapsulation and std_msgs/Header (stamp ``ns``, frame ``world``), padded for the doubles after it."""
    return _CDR_LE + _STAMP.pack(int(ns // 1_000_000_000), int(ns % 1_000_000_000)) + _WORLD_HEAD + _WORLD_PAD


def wrench_wire(ns: int, F: np.ndarray) -> bytes:
    """CDR bytes of :func:`wrench_msg` (frame ``world``)."""
    return _world_header(ns) + struct.pack("<6d", float(F[0]), float(F[1]), 0.0, 0.0, 0.0, 0.0)


def pose_wire(ns: int, X: np.ndarray, yaw: float = 0.0) -> bytes:
    """CDR bytes of :func:`pose_msg` (frame ``world``)."""
    return _world_header(ns) + struct.pack("<7d", float(X[0]), float(X[1]), 0.0, 0.0, 0.0, math.sin(0.5 * yaw),
                                           math.cos(0.5 * yaw))


def impedance_wire(O_p: np.ndarray, O_v: np.ndarray, O_f: np.ndarray) -> bytes:
    """CDR bytes of :func:`impedance_msg`."""
    return multiarray_wire(_IMPEDANCE_DIMS, np.concatenate((O_p.ravel(), O_v.ravel(), O_f.ravel())))


def wrench_from_wire(data: bytes) -> tuple[int, np.ndarray]:
    """As :func:`wrench_from_msg`, from CDR bytes (any frame_id)."""
    if len(data) >= 76 and data[12:22] == _WORLD_HEAD and data[1:2] == b"\x01":  # frame "world": fixed offsets
        sec, nanosec = _STAMP.unpack_from(data, 4)
        return sec * 1_000_000_000 + nanosec, _planar(*_FORCE.unpack_from(data, 28), "wrench")
    r = _Reader(data)
    ns = r.stamp()
    r.string()
    fx, fy = r.doubles(6)[:2]
    return ns, _planar(fx, fy, "wrench")


def clock_wire(ns: int) -> bytes:
    """CDR bytes of :func:`clock_msg`."""
    return _CDR_LE + _STAMP.pack(int(ns // 1_000_000_000), int(ns % 1_000_000_000))


_ENVIRONMENT_MARKERS: dict = {}  # cell_markers' environment marker per environment (a few entries)


def cell_markers(ns: int, joints: np.ndarray, environment: str, surface: tuple[float, float] | None = None,
                 crank: tuple[np.ndarray, float, np.ndarray] | None = None, X_d: np.ndarray | None = None,
                 X_v: np.ndarray | None = None, frame: str = WORLD_FRAME):
    """visualization_msgs/MarkerArray of the cell (namespace "cell", frame ``frame``, z = 0):

    0 the links (line strip through ``joints``: joint origins, then the tool point), 1 the joints (spheres),
    2 the environment (the surface y = y_s as a line, green where the linear model holds, x < x_switch,
    orange beyond; or the crank's circle), 3 the end-effector, 4 X_d, 5 the virtual X_d, 6 the crank's
    handle. Markers of what is absent (environment, X_d, X_v, handle) are sent as DELETE.
    ``surface`` = (y_surface, x_switch); ``crank`` = (centre, radius, handle position).
    """
    from geometry_msgs.msg import Point
    from std_msgs.msg import ColorRGBA
    from visualization_msgs.msg import Marker, MarkerArray

    def marker(mid: int, kind: int, rgba: tuple, scale: float) -> Marker:
        m = Marker()
        m.header.stamp = time_msg(ns)
        m.header.frame_id = frame
        m.ns, m.id, m.type, m.action = "cell", mid, kind, Marker.ADD
        m.pose.orientation.w = 1.0
        m.scale.x = m.scale.y = m.scale.z = scale
        m.color = ColorRGBA(r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3])
        return m

    def delete(mid: int) -> Marker:
        m = Marker()
        m.header.stamp = time_msg(ns)
        m.header.frame_id = frame
        m.ns, m.id, m.action = "cell", mid, Marker.DELETE
        return m

    def point(xy) -> Point:
        return Point(x=float(xy[0]), y=float(xy[1]), z=0.0)

    def environment_marker() -> Marker:
        """Marker 2; its points depend on the environment only, so it is built once per environment."""
        key = (environment, surface, None if crank is None else (tuple(crank[0]), float(crank[1])), frame)
        env = _ENVIRONMENT_MARKERS.get(key)
        if env is None:
            if environment == "surface" and surface is not None:
                y_s, x_switch = surface
                env = marker(2, Marker.LINE_LIST, (1.0, 1.0, 1.0, 1.0), 0.006)
                green, orange = ColorRGBA(r=0.2, g=0.7, b=0.2, a=1.0), ColorRGBA(r=1.0, g=0.55, b=0.0, a=1.0)
                env.points = [point((-0.5, y_s)), point((x_switch, y_s)), point((x_switch, y_s)), point((0.5, y_s))]
                env.colors = [green, green, orange, orange]
            elif environment == "crank" and crank is not None:
                centre, radius, _ = crank
                env = marker(2, Marker.LINE_STRIP, (0.8, 0.5, 0.2, 1.0), 0.006)
                angles = np.linspace(0.0, 2.0 * np.pi, 65)
                env.points = [point(centre + radius * np.array([np.cos(a), np.sin(a)])) for a in angles]
            else:
                env = delete(2)
            _ENVIRONMENT_MARKERS[key] = env
        env.header.stamp = time_msg(ns)
        return env

    out = MarkerArray()
    links = marker(0, Marker.LINE_STRIP, (0.6, 0.6, 0.65, 1.0), 0.02)
    links.points = [point(p) for p in joints]
    joint_marks = marker(1, Marker.SPHERE_LIST, (0.1, 0.2, 0.6, 1.0), 0.035)
    joint_marks.points = [point(p) for p in joints[:-1]]
    out.markers += [links, joint_marks, environment_marker()]
    ee = marker(3, Marker.SPHERE, (0.85, 0.1, 0.1, 1.0), 0.03)
    ee.pose.position = point(joints[-1])
    out.markers.append(ee)
    for mid, X, rgba in ((4, X_d, (0.1, 0.7, 0.1, 0.8)), (5, X_v, (0.8, 0.1, 0.8, 0.8))):
        if X is None:
            out.markers.append(delete(mid))
        else:
            m = marker(mid, Marker.SPHERE, rgba, 0.02)
            m.pose.position = point(X)
            out.markers.append(m)
    if environment == "crank" and crank is not None:
        handle = marker(6, Marker.SPHERE, (0.8, 0.5, 0.2, 1.0), 0.025)
        handle.pose.position = point(crank[2])
        out.markers.append(handle)
    else:
        out.markers.append(delete(6))
    return out


def simulator_markers(ns: int, sim, X_d: np.ndarray | None, X_v: np.ndarray | None):
    """:func:`cell_markers` of a simulator (sim_node.physics.ArmSimulator) in its current state."""
    joints, kind, surface, crank = _simulator_marker_inputs(sim)
    return cell_markers(ns, joints, kind, surface, crank, X_d, X_v)


def _simulator_marker_inputs(sim):
    """(joint positions, environment, surface, crank) of a simulator, as :func:`cell_markers` takes them."""
    crank = None if sim.crank is None else (sim.crank.center, sim.crank.cfg.radius, sim.crank.handle()[0])
    return (sim.arm.joint_positions(sim.q), sim.kind.value, (sim.surface_cfg.y_surface, sim.surface_cfg.x_switch),
            crank)


class MarkerWire:
    """/cell/markers of a simulator as CDR bytes that decode to :func:`simulator_markers`' message, without
    building and serialising rosidl objects each time (360 us + 270 us measured, every 100 steps in the
    simulator's loop: in real time that step missed its deadline).

    For each layout (environment, surface, crank centre and radius, number of joints, which of X_d, X_v
    are present) the message is built once with sentinel values in place of the stamp and of every
    position that varies (joint positions, X_d, X_v, the crank's handle) and serialised; where each
    sentinel's bytes landed is where that value goes in later messages. The layout is checked once, on its
    first message: the filled template must decode to what the serialised rosidl message decodes to (the
    colours are float32); a layout that does not keeps serialising. The bytes themselves are not compared:
    the padding bytes of rclpy's CDR are not initialised, so two serialisations of one message can differ
    in them.
    """

    _SEC, _NANOSEC = 0x6B3D2F19, 0x3A2C1E0F  # a stamp no run reaches (1.8e9 s)

    def __init__(self):
        self._layouts: dict = {}  # key -> (template bytes, stamp offsets, offsets of each value) or None

    @staticmethod
    def _sentinel(k: int) -> float:
        """The k-th sentinel position: finite, huge (~1e300), a bit pattern no real position has."""
        return struct.unpack("<d", struct.pack("<Q", 0x7E5A3C1D00000000 | (k << 12) | 0x2B7))[0]

    def simulator(self, ns: int, sim, X_d: np.ndarray | None, X_v: np.ndarray | None) -> bytes:
        """The CDR bytes of ``simulator_markers(ns, sim, X_d, X_v)``."""
        from rclpy.serialization import deserialize_message, serialize_message
        from visualization_msgs.msg import MarkerArray

        joints, kind, surface, crank = _simulator_marker_inputs(sim)
        key = (kind, surface, None if crank is None else (tuple(crank[0]), float(crank[1])), len(joints),
               X_d is None, X_v is None)
        values = [float(v) for v in np.asarray(joints, dtype=float).ravel()]
        for X in (X_d, X_v, None if crank is None else crank[2]):
            if X is not None:
                values += [float(X[0]), float(X[1])]
        if key not in self._layouts:
            data = serialize_message(cell_markers(ns, joints, kind, surface, crank, X_d, X_v))
            layout = self._layout(joints, kind, surface, crank, X_d, X_v)
            ok = layout is not None and (deserialize_message(self._fill(layout, ns, values), MarkerArray)
                                         == deserialize_message(data, MarkerArray))
            self._layouts[key] = layout if ok else None
            return data
        layout = self._layouts[key]
        if layout is None:
            return serialize_message(cell_markers(ns, joints, kind, surface, crank, X_d, X_v))
        return self._fill(layout, ns, values)

    def _layout(self, joints, kind, surface, crank, X_d, X_v):
        """(template, stamp offsets, value offsets) of a layout, or None if a sentinel is not found."""
        from rclpy.serialization import serialize_message

        k = iter(range(1000))
        s_joints = np.array([[self._sentinel(next(k)), self._sentinel(next(k))] for _ in range(len(joints))])
        s_xy = [None if X is None else np.array([self._sentinel(next(k)), self._sentinel(next(k))])
                for X in (X_d, X_v, None if crank is None else crank[2])]
        s_crank = None if crank is None else (crank[0], crank[1], s_xy[2])
        ns = self._SEC * 1_000_000_000 + self._NANOSEC
        template = serialize_message(cell_markers(ns, s_joints, kind, surface, s_crank, s_xy[0], s_xy[1]))
        sentinels = [float(v) for v in s_joints.ravel()] + [float(v) for xy in s_xy if xy is not None for v in xy]

        def find(pattern: bytes) -> list[int]:
            found, at = [], template.find(pattern)
            while at >= 0:
                found.append(at)
                at = template.find(pattern, at + 1)
            return found

        stamps = find(struct.pack("<iI", self._SEC, self._NANOSEC))
        offsets = [find(struct.pack("<d", v)) for v in sentinels]
        if not stamps or not all(offsets):
            return None
        return template, stamps, offsets

    @staticmethod
    def _fill(layout, ns: int, values: list[float]) -> bytes:
        template, stamps, offsets = layout
        buf = bytearray(template)
        sec, nanosec = divmod(int(ns), 1_000_000_000)
        for at in stamps:
            struct.pack_into("<iI", buf, at, sec, nanosec)
        for where, v in zip(offsets, values):
            for at in where:
                struct.pack_into("<d", buf, at, v)
        return bytes(buf)


def pose_xy_from_wire(data: bytes) -> np.ndarray | None:
    """(x, y) of PoseStamped CDR bytes; None if not finite or malformed (the simulator's X_d markers)."""
    try:
        r = _Reader(data)
        r.stamp()
        r.string()
        x, y = r.doubles(7)[:2]
    except InputError:
        return None
    X = np.array([x, y])
    return X if np.isfinite(X).all() else None


def clock_from_wire(data: bytes) -> int:
    """Sim time [ns] of rosgraph_msgs/Clock CDR bytes; raises InputError if they are too short."""
    if len(data) < 12:
        raise InputError(f"/clock message of {len(data)} bytes, want 12")
    sec, nanosec = _STAMP.unpack_from(data, 4)
    return sec * 1_000_000_000 + nanosec


def message_class(type_name: str):
    """The rosidl Python class of ``pkg/msg/Type`` (what rosidl_runtime_py's get_message returns)."""
    import importlib

    parts = type_name.split("/")
    if len(parts) != 3 or parts[1] != "msg":
        raise InputError(f"not a message type: {type_name!r}")
    try:
        return getattr(importlib.import_module(f"{parts[0]}.msg"), parts[2])
    except (ImportError, AttributeError) as exc:
        raise InputError(f"message type {type_name} is not installed") from exc


def multiarray_msg(dims: list[tuple[str, int, int]], data: np.ndarray) -> Float64MultiArray:
    """std_msgs/Float64MultiArray with layout ``dims`` [(label, size, stride)] and ``data`` (flattened)."""
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label=lb, size=int(n), stride=int(st)) for lb, n, st in dims]
    msg.data = np.asarray(data, dtype=float).ravel().tolist()
    return msg


def multiarray_from_msg(msg: Float64MultiArray) -> tuple[list[tuple[str, int, int]], np.ndarray]:
    """(layout dims, data) of a std_msgs/Float64MultiArray, as :func:`multiarray_from_wire` gives them."""
    return [(d.label, int(d.size), int(d.stride)) for d in msg.layout.dim], np.asarray(msg.data, dtype=float)


def multiarray_wire(dims: list[tuple[str, int, int]], data: np.ndarray) -> bytes:
    """CDR bytes of a std_msgs/Float64MultiArray with layout ``dims`` [(label, size, stride)], data_offset 0."""
    body = bytearray(_CDR_LE)
    body += _U32.pack(len(dims))
    for label, size, stride in dims:
        body += _cdr_string(label, len(body) - 4)
        body += b"\x00" * _pad(len(body) - 4, 4) + struct.pack("<II", int(size), int(stride))
    body += b"\x00" * _pad(len(body) - 4, 4) + _U32.pack(0)  # data_offset
    flat = np.ascontiguousarray(data, dtype="<f8").ravel()
    body += _U32.pack(flat.size)
    if flat.size:
        body += b"\x00" * _pad(len(body) - 4, 8)
        body += flat.tobytes()
    return bytes(body)


def multiarray_from_wire(data: bytes) -> tuple[list[tuple[str, int, int]], np.ndarray]:
    """(layout dims, data) of a std_msgs/Float64MultiArray in CDR bytes; InputError if malformed."""
    r = _Reader(data)
    count = r.u32()
    if count > 64:
        raise InputError(f"{count} layout dimensions")
    dims = []
    for _ in range(count):
        label = r.string()
        dims.append((label, r.u32(), r.u32()))
    r.u32()  # data_offset
    return dims, r.doubles()

