"""Rigid-body model of the planar arm loaded from URDF: its dynamics by one compiled function.

The URDF is read by core/urdf.py; the kinematics of the tool point, M(theta) and
h(theta, theta-dot) of eq. 1 are :func:`kernels.planar_dynamics`, the one implementation of the arm's
dynamics in the package, which the simulator (the truth) and the controller (its model M-hat, h-hat,
composed into the compiled step) both call. Pinocchio's own algorithms are the tests' oracle
(``test/oracles.py``: ``PinocchioArm``). The simulator and the controller each build their own
:class:`ArmModel`, so a deliberate model error in the controller (:class:`ModelErrorConfig`) can never
leak into the simulated truth. Only the x-y components of the tool frame are used: the task space is l = 2.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np

from .errors import ModelError
from .loading import LazyModule
from .settings import setting
from .urdf import TOOL_LINK, read_planar_arm

kernels = LazyModule("impedance_learning.core.kernels", globals(), "kernels")  # (numba at the first dynamics call)

TOOL_FRAME = TOOL_LINK


@dataclass(frozen=True)
class ModelErrorConfig:
    """How the controller's model M-hat, h-hat differs from the truth (eq. 4); scenario section
    ``model_error``. Without one an :class:`ArmModel` is exact."""

    mass_scale: float = setting(1.2, "factor on every link mass and rotational inertia of the controller's "
                                "model (1.0: exact)", above=0.0)
    friction_known: bool = setting(False, "whether h-hat holds the URDF's joint viscous friction")


class Kinematics(NamedTuple):
    """End-point quantities at one state. X, Xdot: (2,) [m], [m/s]; J: (2, m); Jdot_qdot: (2,) [m/s^2]."""

    X: np.ndarray
    Xdot: np.ndarray
    J: np.ndarray
    Jdot_qdot: np.ndarray


class Dynamics(NamedTuple):
    """Everything eq. 1 and eq. 4 need at one state: kinematics, M(theta) (m, m), h(theta, theta-dot) (m,)."""

    kin: Kinematics
    M: np.ndarray
    Minv: np.ndarray
    h: np.ndarray


class ArmModel:
    """Planar m-joint arm: kinematics of the tool point, M(theta), h(theta, theta-dot) of eq. 1, all from
    one call of kernels.planar_dynamics per state."""

    def __init__(self, urdf_path: str | Path, error: ModelErrorConfig | None = None):
        """ModelError when the URDF is missing, cannot be read, has no ``tool`` link, or is not a planar
        chain of revolute joints about z (core/urdf.py)."""
        arm = read_planar_arm(urdf_path)
        self.joint_names = arm.joint_names
        self.link, self.tool = arm.link, arm.tool
        if error is not None and error.mass_scale != 1.0:
            self.link[:, 3] *= error.mass_scale  # each body's mass
            self.link[:, 6] *= error.mass_scale  # and its rotational inertia about its centre of mass
        self.friction = arm.friction
        if error is not None and not error.friction_known:
            self.friction = np.zeros(self.n_joints)
        self.effort_limit = arm.effort_limit
        nv = self.n_joints
        self._pts, self._scratch, self._col = np.zeros((nv, 6)), np.zeros(2 * nv), np.zeros(nv)
        self._zero = np.zeros(nv)

    @property
    def kernel_args(self) -> tuple:
        """What kernels.planar_dynamics needs besides the state and its outputs (step_kernel.impedance_step
        too): link, tool, friction and its work buffers (read now: a friction or link set later counts)."""
        return self.link, self.tool, self.friction, self._pts, self._scratch, self._col

    @property
    def n_joints(self) -> int:
        return self.link.shape[0]

    def dynamics(self, q: np.ndarray, qdot: np.ndarray) -> Dynamics:
        """Kinematics, M, M^-1 and h at one state (kernels.planar_dynamics): the per-step call of the
        simulator and the controller. ModelError for a state of the wrong length."""
        nv = self.n_joints
        qa, qda = np.ascontiguousarray(q, dtype=float), np.ascontiguousarray(qdot, dtype=float)  # (read only)
        if qa.shape != (nv,) or qda.shape != (nv,):
            raise ModelError(f"expected {nv} joint positions and velocities, got {qa.shape} and {qda.shape}")
        X, Xdot, Jdq, h = np.empty(2), np.empty(2), np.empty(2), np.empty(nv)
        J, M, Minv = np.empty((2, nv)), np.empty((nv, nv)), np.empty((nv, nv))
        link, tool, friction, pts, scratch, col = self.kernel_args
        kernels.planar_dynamics(qa, qda, link, tool, friction, X, Xdot, Jdq, h, pts, J, scratch, M, Minv, col)
        return Dynamics(Kinematics(X, Xdot, J, Jdq), M, Minv, h)

    def kinematics(self, q: np.ndarray, qdot: np.ndarray) -> Kinematics:
        """X, X-dot = J theta-dot, J and J-dot theta-dot of the tool point (used by eq. 4)."""
        return self.dynamics(q, qdot).kin

    def tool_state(self, q: np.ndarray, qdot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """X [m] and X-dot [m/s] of the tool point."""
        kin = self.dynamics(q, qdot).kin
        return kin.X, kin.Xdot

    def tool_jacobian(self, q: np.ndarray) -> np.ndarray:
        """J(theta) of the tool point, (2, m)."""
        return self.dynamics(q, self._zero).kin.J

    def forward_dynamics(self, q: np.ndarray, qdot: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """theta-ddot of eq. 1 for a joint torque tau (external forces folded into tau): M^-1 (tau - h)
        [rad/s^2]."""
        d = self.dynamics(q, qdot)
        return d.Minv @ (np.asarray(tau, dtype=float) - d.h)

    def joint_positions(self, q: np.ndarray) -> np.ndarray:
        """(x, y) of every joint origin, base first, then the tool point: an (n + 1) x 2 array [m] (for
        drawing the arm)."""
        X = self.dynamics(q, self._zero).kin.X
        return np.vstack([self._pts[:, :2], X[None, :]])

    def position(self, q: np.ndarray) -> np.ndarray:
        """Tool point X(theta), (2,) [m]."""
        return self.dynamics(q, self._zero).kin.X

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """M(theta) of eq. 1, (m, m) [kg m^2] (symmetric by construction)."""
        return self.dynamics(q, self._zero).M

    def nonlinear_terms(self, q: np.ndarray, qdot: np.ndarray) -> np.ndarray:
        """h(theta, theta-dot) of eq. 1: Coriolis/centrifugal (+ gravity, zero here) + viscous friction, (m,) [N m]."""
        return self.dynamics(q, qdot).h

    def kinetic_energy(self, q: np.ndarray, qdot: np.ndarray) -> float:
        """1/2 theta-dot^T M theta-dot [J] (the plane is horizontal, so this is the whole energy)."""
        return float(0.5 * qdot @ self.mass_matrix(q) @ qdot)

    def inverse_kinematics(self, X: np.ndarray, q_guess: np.ndarray, iters: int = 200) -> np.ndarray:
        """Joint angles placing the tool at X, by damped least squares from q_guess (stays near q_guess)."""
        q = np.array(q_guess, dtype=float)
        target = np.asarray(X, dtype=float)
        for _ in range(iters):
            kin = self.dynamics(q, self._zero).kin
            err = target - kin.X
            if np.linalg.norm(err) < 1e-12:
                return q
            J = kin.J
            q = q + J.T @ np.linalg.solve(J @ J.T + 1e-6 * np.eye(2), err)
        if np.linalg.norm(target - self.position(q)) > 1e-9:
            raise ModelError(f"inverse kinematics did not converge to X={X}")
        return q


def check_planar_arm(arm: ArmModel, n_joints: int = 4) -> None:
    """ModelError unless the URDF is the paper's arm: ``n_joints`` joints (ArmModel has checked that they
    are revolute about z, a planar chain)."""
    if arm.n_joints != n_joints:
        raise ModelError(f"the arm must have {n_joints} joints, this URDF has {arm.n_joints} "
                         f"({', '.join(arm.joint_names)})")
