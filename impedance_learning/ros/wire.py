"""The wire format of the step loop's topics: ROS 2 CDR bytes written and read directly.

/joint_states, /ft_sensor/wrench, /clock and /joint_commands cross every step, the samples and weights
every batch. Building and parsing them as rosidl Python objects costs 10-35 us each here
(docs/performance.md), so the step loop publishes and subscribes them serialized: the functions below
write and read the ROS 2 CDR encoding (XCDR1, little endian, as rmw_fastrtps writes it). The tests check
that the bytes equal ``rclpy.serialization.serialize_message`` of the same message, and that parsing
rclpy's bytes gives the same values; a message published by any other node (``ros2 topic pub``, a bag)
parses the same way. Every ``*_from_wire`` validates what it reads (names, lengths, finiteness) and
raises :class:`InputError` with a message a node can log; nodes count and drop such messages. Time is
carried as integer nanoseconds of sim time.
"""

from __future__ import annotations

import math
import struct

import numpy as np

from impedance_learning.core.errors import InputError

WORLD_FRAME = "world"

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


def _planar(x: float, y: float, what: str) -> np.ndarray:
    """(x, y) as an array; InputError naming ``what`` if either is not finite."""
    if not (math.isfinite(x) and math.isfinite(y)):
        raise InputError(f"{what} is not finite")
    return np.array((x, y), dtype=float)


def _finite(values, field: str) -> np.ndarray:
    if not all(map(math.isfinite, values)):
        raise InputError(f"{field} is not finite")
    return np.array(values, dtype=float)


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


def joint_state_from_wire(wire: JointStateWire, data: bytes) -> tuple[int, np.ndarray, np.ndarray, np.ndarray]:
    """(stamp ns, q, q-dot, effort) of /joint_states CDR bytes, ordered as ``wire.names``; InputError if
    malformed (unknown, missing or repeated joints, wrong lengths, non-finite values)."""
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
    """(stamp ns, tau ordered as ``wire.names``) of a /joint_commands message; InputError if malformed."""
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
    """CDR bytes of a geometry_msgs/WrenchStamped with the planar force F (x, y) [N], frame ``world``."""
    return _world_header(ns) + struct.pack("<6d", float(F[0]), float(F[1]), 0.0, 0.0, 0.0, 0.0)


def yaw_quaternion(yaw: float) -> tuple[float, float]:
    """(z, w) of the unit quaternion of a rotation by ``yaw`` about z."""
    return math.sin(0.5 * yaw), math.cos(0.5 * yaw)


def pose_wire(ns: int, X: np.ndarray, yaw: float = 0.0) -> bytes:
    """CDR bytes of a geometry_msgs/PoseStamped at (x, y, 0), rotated by ``yaw`` about z, frame ``world``."""
    return pose_values_wire(ns, (float(X[0]), float(X[1]), *yaw_quaternion(yaw)))


def pose_values_wire(ns: int, values) -> bytes:
    """:func:`pose_wire` from its values (x, y, quaternion z, w), as bag/blocks.py takes an encoder."""
    x, y, qz, qw = values
    return _world_header(ns) + struct.pack("<7d", float(x), float(y), 0.0, 0.0, 0.0, float(qz), float(qw))


def wrench_from_wire(data: bytes) -> tuple[int, np.ndarray]:
    """(stamp ns, planar force) of WrenchStamped CDR bytes (any frame_id); InputError if malformed."""
    if len(data) >= 76 and data[12:22] == _WORLD_HEAD and data[1:2] == b"\x01":  # frame "world": fixed offsets
        sec, nanosec = _STAMP.unpack_from(data, 4)
        return sec * 1_000_000_000 + nanosec, _planar(*_FORCE.unpack_from(data, 28), "wrench")
    r = _Reader(data)
    ns = r.stamp()
    r.string()
    fx, fy = r.doubles(6)[:2]
    return ns, _planar(fx, fy, "wrench")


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


def clock_wire(ns: int) -> bytes:
    """CDR bytes of a rosgraph_msgs/Clock at ``ns``."""
    return _CDR_LE + _STAMP.pack(int(ns // 1_000_000_000), int(ns % 1_000_000_000))


def clock_from_wire(data: bytes) -> int:
    """Sim time [ns] of rosgraph_msgs/Clock CDR bytes; raises InputError if they are too short."""
    if len(data) < 12:
        raise InputError(f"/clock message of {len(data)} bytes, want 12")
    sec, nanosec = _STAMP.unpack_from(data, 4)
    return sec * 1_000_000_000 + nanosec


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

IMPEDANCE_LABELS = ("M^-1 K", "M^-1 B", "M^-1")

_IMPEDANCE_DIMS = [(",".join(IMPEDANCE_LABELS), 3, 12), ("row", 2, 4), ("col", 2, 2)]  # (label, size, stride)


def impedance_wire(O_p: np.ndarray, O_v: np.ndarray, O_f: np.ndarray) -> bytes:
    """CDR bytes of /controller/impedance: 12 values M^-1 K, M^-1 B, M^-1 (2 x 2 row-major), the three
    matrices named in the first dimension's label."""
    return impedance_values_wire(np.concatenate((O_p.ravel(), O_v.ravel(), O_f.ravel())))


def impedance_values_wire(values) -> bytes:
    """:func:`impedance_wire` from its 12 values in order."""
    return multiarray_wire(_IMPEDANCE_DIMS, np.asarray(values, dtype=float))
