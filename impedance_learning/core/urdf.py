"""The planar arm read from its URDF: what kernels.planar_dynamics takes (ROS-free, no Pinocchio).

A URDF is links (their inertial: mass, centre of mass, inertia) joined by joints (their placement in the
parent link's frame, axis, damping, effort limit). The arm of the paper is one chain from the root link to
the ``tool`` link whose moving joints all turn about z: per moving joint, its placement in the previous
moving joint's frame (the fixed joints between them folded in: x, y and the angle about z), its body's
mass, centre of mass (x, y) and rotational inertia about z through it (the links fixed to it merged), and
the tool point in the last joint's frame. Anything else (a prismatic joint, an axis other than z, a branch,
a placement out of the plane) is refused with a ModelError naming it. The tests hold the result against
Pinocchio's own reading of the same file (test/oracles.py ``PinocchioArm``).
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import ModelError

TOOL_LINK = "tool"
_MOVING = ("revolute", "continuous")


@dataclass
class PlanarArm:
    """The chain as kernels.planar_dynamics takes it. link: (m, 7) per moving joint (placement x, y, angle
    about z, mass, centre of mass x, y, I_zz about it); tool: (2,) in the last joint's frame; friction
    (viscous damping) and effort_limit: (m,); joint_names: the moving joints, base first."""

    joint_names: list[str]
    link: np.ndarray
    tool: np.ndarray
    friction: np.ndarray
    effort_limit: np.ndarray


def _floats(text: str | None, n: int, where: str) -> np.ndarray:
    values = (text or " ".join(["0"] * n)).split()
    try:
        out = np.array([float(v) for v in values], dtype=float)
    except ValueError:
        raise ModelError(f"{where}: not {n} numbers: {text!r}") from None
    if out.shape != (n,):
        raise ModelError(f"{where}: not {n} numbers: {text!r}")
    return out


def _transform(origin: ET.Element | None, where: str) -> np.ndarray:
    """The 4x4 transform of a URDF <origin xyz rpy> (R = Rz(yaw) Ry(pitch) Rx(roll))."""
    xyz = _floats(None if origin is None else origin.get("xyz"), 3, where)
    r, p, y = _floats(None if origin is None else origin.get("rpy"), 3, where)
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    T = np.eye(4)
    T[:3, :3] = [[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                 [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                 [-sp, cp * sr, cp * cr]]
    T[:3, 3] = xyz
    return T


def _in_plane(T: np.ndarray) -> bool:
    """Whether the transform's rotation is about z only."""
    return bool(np.allclose(T[2, :3], [0.0, 0.0, 1.0], atol=1e-12))


def _inertial(link: ET.Element, name: str) -> tuple[float, np.ndarray, float]:
    """A link's mass, centre of mass (in its frame, 3-vector) and rotational inertia about z through it."""
    inertial = link.find("inertial")
    if inertial is None:
        return 0.0, np.zeros(3), 0.0
    mass_el, inertia_el = inertial.find("mass"), inertial.find("inertia")
    mass = float(mass_el.get("value", "0")) if mass_el is not None else 0.0
    T = _transform(inertial.find("origin"), f"link {name} inertial origin")
    if mass and not _in_plane(T):
        raise ModelError(f"link {name}: its inertial frame is not in the plane")
    izz = float(inertia_el.get("izz", "0")) if inertia_el is not None else 0.0
    return mass, T[:3, 3], izz  # (a rotation about z leaves I_zz as it is)


def _chain(root: ET.Element) -> list[ET.Element]:
    """The joints from the root link to the tool link, in order; ModelError if the arm is not that chain."""
    joints = root.findall("joint")
    by_child = {}
    for j in joints:
        child = j.find("child")
        if child is None or j.find("parent") is None:
            raise ModelError(f"joint {j.get('name')} has no parent or child link")
        by_child[child.get("link")] = j
    if TOOL_LINK not in {link.get("name") for link in root.findall("link")}:
        raise ModelError(f"URDF has no frame named '{TOOL_LINK}'")
    path, link = [], TOOL_LINK
    while link in by_child:
        j = by_child[link]
        path.append(j)
        link = j.find("parent").get("link")
        if len(path) > len(joints):
            raise ModelError("the URDF's joints form a loop")
    off = [j.get("name") for j in joints if j not in path]
    if off:
        raise ModelError(f"the arm must be one chain from its base to the tool; not on it: {', '.join(off)}")
    return path[::-1]


def _moving_joint(j: ET.Element) -> tuple[float, float]:
    """A moving joint's damping and effort limit, once it is checked revolute about z."""
    name, kind = j.get("name"), j.get("type")
    axis = _floats(j.find("axis").get("xyz") if j.find("axis") is not None else "1 0 0", 3, f"joint {name} axis")
    if kind not in _MOVING or not np.allclose(axis / np.linalg.norm(axis), [0.0, 0.0, 1.0], atol=1e-12):
        raise ModelError(f"every joint must be revolute about z (a planar arm); not: {name} "
                         f"({kind} about {' '.join(f'{a:g}' for a in axis)})")
    dyn, limit = j.find("dynamics"), j.find("limit")
    damping = float(dyn.get("damping", "0")) if dyn is not None else 0.0
    effort = float(limit.get("effort")) if limit is not None and limit.get("effort") else math.inf
    return damping, effort


def _body(parts: list[tuple[float, np.ndarray, float]]) -> list[float]:
    """One body's mass, centre of mass (x, y) and I_zz about it from its links' (mass, com, I_zz), each in the
    joint's frame (the parallel-axis theorem in the plane)."""
    if len(parts) == 1:  # (as it is: a weighted mean of one would round its centre of mass)
        m, c, i = parts[0]
        return [m, float(c[0]), float(c[1]), i]
    mass = sum(m for m, _, _ in parts)
    if mass <= 0.0:
        return [0.0, 0.0, 0.0, sum(i for _, _, i in parts)]
    com = sum(m * c for m, c, _ in parts) / mass
    izz = sum(i + m * float((c[0] - com[0]) ** 2 + (c[1] - com[1]) ** 2) for m, c, i in parts)
    return [mass, float(com[0]), float(com[1]), izz]


@dataclass(frozen=True)
class Frame:
    """One joint of the chain as a frame transform: ``parent`` -> ``child`` is ``origin`` (4x4), then, for a
    moving joint, the rotation about z by its angle."""

    joint: str
    parent: str
    child: str
    origin: np.ndarray
    moving: bool


def frame_tree(urdf_text: str) -> list[Frame]:
    """The chain's frames from the URDF's text (robot_state_publisher's transforms, for a planar arm);
    ModelError as :func:`read_planar_arm`."""
    try:
        root = ET.fromstring(urdf_text)
    except ET.ParseError as exc:
        raise ModelError(f"cannot load URDF: {exc}") from exc
    out = []
    for j in _chain(root):
        name = j.get("name")
        moving = j.get("type") != "fixed"
        if moving:
            _moving_joint(j)
        out.append(Frame(name, j.find("parent").get("link"), j.find("child").get("link"),
                         _transform(j.find("origin"), f"joint {name} origin"), moving))
    return out


def frame_poses(frames: list[Frame], q: dict[str, float]) -> list[tuple[Frame, np.ndarray, np.ndarray]]:
    """Each frame's (frame, translation (3,), rotation quaternion x, y, z, w) relative to its parent at the
    joint angles ``q`` (by joint name; a moving joint not in ``q`` at 0)."""
    out = []
    for f in frames:
        T = f.origin
        if f.moving:
            a = float(q.get(f.joint, 0.0))
            R = np.eye(4)
            R[:2, :2] = [[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]]
            T = T @ R
        out.append((f, T[:3, 3].copy(), _quaternion(T[:3, :3])))
    return out


def _quaternion(R: np.ndarray) -> np.ndarray:
    """The unit quaternion (x, y, z, w) of a rotation matrix (w >= 0)."""
    w = math.sqrt(max(0.0, 1.0 + R[0, 0] + R[1, 1] + R[2, 2])) / 2.0
    x = math.copysign(math.sqrt(max(0.0, 1.0 + R[0, 0] - R[1, 1] - R[2, 2])) / 2.0, R[2, 1] - R[1, 2])
    y = math.copysign(math.sqrt(max(0.0, 1.0 - R[0, 0] + R[1, 1] - R[2, 2])) / 2.0, R[0, 2] - R[2, 0])
    z = math.copysign(math.sqrt(max(0.0, 1.0 - R[0, 0] - R[1, 1] + R[2, 2])) / 2.0, R[1, 0] - R[0, 1])
    return np.array([x, y, z, w])


def read_planar_arm(path: str | Path) -> PlanarArm:
    """The URDF at ``path`` as a :class:`PlanarArm`; ModelError when it is missing, not a URDF, or not a
    planar chain of revolute joints about z ending at the ``tool`` link."""
    path = Path(path)
    if not path.is_file():
        raise ModelError(f"URDF not found: {path}")
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise ModelError(f"cannot load URDF {path}: {exc}") from exc
    if root.tag != "robot":
        raise ModelError(f"cannot load URDF {path}: its root element is <{root.tag}>, not <robot>")
    links = {link.get("name"): link for link in root.findall("link")}
    names, rows, friction, effort, bodies = [], [], [], [], []
    pending = np.eye(4)  # from the last moving joint's frame (or the world) to the current link
    for j in _chain(root):
        T = pending @ _transform(j.find("origin"), f"joint {j.get('name')} origin")
        if j.get("type") == "fixed":
            pending = T
        else:
            damping, limit = _moving_joint(j)
            if not _in_plane(T):
                raise ModelError(f"joint {j.get('name')} is not placed in the plane")
            names.append(j.get("name"))
            rows.append([T[0, 3], T[1, 3], math.atan2(T[1, 0], T[0, 0])])
            friction.append(damping)
            effort.append(limit)
            bodies.append([])
            pending = np.eye(4)
        child = j.find("child").get("link")
        mass, com, izz = _inertial(links[child], child) if child in links else (0.0, np.zeros(3), 0.0)
        if bodies and mass:
            c = pending @ np.append(com, 1.0)
            if not np.isclose(c[2], 0.0, atol=1e-12):
                raise ModelError(f"link {child}: its centre of mass is out of the joints' plane")
            bodies[-1].append((mass, c[:3], izz))
    if not names:
        raise ModelError("the arm has no moving joint")
    if not _in_plane(pending):
        raise ModelError("the tool frame is not in the plane")
    link = np.array([row + _body(parts) for row, parts in zip(rows, bodies)], dtype=float)
    return PlanarArm(names, link, pending[:2, 3].copy(), np.array(friction, dtype=float),
                     np.array(effort, dtype=float))
