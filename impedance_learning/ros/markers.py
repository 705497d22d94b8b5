"""/cell/markers: the cell drawn for Foxglove's 3D panel (visualization_msgs/MarkerArray), and the CDR
template that lets the simulator publish it every 100 steps without building rosidl objects."""

from __future__ import annotations

import struct

import numpy as np

from .conversions import time_msg
from .wire import WORLD_FRAME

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
