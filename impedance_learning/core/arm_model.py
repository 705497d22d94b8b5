"""Rigid-body model of the planar arm loaded from URDF with Pinocchio.

The simulator and the controller each build their own :class:`ArmModel` (own ``pin.Model`` and
``pin.Data``), so a deliberate model error in the controller (:class:`ModelErrorConfig`) can never leak
into the simulated truth. Only the x-y components of the tool frame are used: the task space is l = 2.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np
import pinocchio as pin

from .errors import ModelError
from .loading import LazyModule
from .settings import setting

kernels = LazyModule("impedance_learning.core.kernels", globals(), "kernels")  # numba only where compiled=True

TOOL_FRAME = "tool"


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
    """Planar m-joint arm: kinematics of the tool point, M(theta), h(theta, theta-dot) of eq. 1."""

    def __init__(self, urdf_path: str | Path, error: ModelErrorConfig | None = None, compiled: bool = False):
        """``compiled``: :meth:`dynamics` by one compiled call (kernels.planar_dynamics, the same quantities
        to rounding) instead of Pinocchio's; needs a planar chain of revolute joints about z (the paper's arm)."""
        urdf_path = Path(urdf_path)
        if not urdf_path.is_file():
            raise ModelError(f"URDF not found: {urdf_path}")
        try:
            self.model = pin.buildModelFromUrdf(str(urdf_path))
        except Exception as exc:  # pinocchio raises plain RuntimeError/ValueError
            raise ModelError(f"cannot load URDF {urdf_path}: {exc}") from exc
        if self.model.nq != self.model.nv:
            raise ModelError("only revolute/prismatic joints are supported (nq must equal nv)")
        if not self.model.existFrame(TOOL_FRAME):
            raise ModelError(f"URDF has no frame named '{TOOL_FRAME}'")
        if error is not None and error.mass_scale != 1.0:
            for i in range(1, self.model.njoints):
                inertia = self.model.inertias[i]
                self.model.inertias[i] = pin.Inertia(
                    inertia.mass * error.mass_scale, inertia.lever, inertia.inertia * error.mass_scale
                )
        self.friction = np.array(self.model.damping, dtype=float)
        if error is not None and not error.friction_known:
            self.friction = np.zeros(self.model.nv)
        self.data = self.model.createData()
        self.tool = self.model.getFrameId(TOOL_FRAME)
        self.joint_names = [self.model.names[i] for i in range(1, self.model.njoints)]
        self.effort_limit = np.array(self.model.effortLimit, dtype=float)
        self._zero = np.zeros(self.model.nv)
        self.compiled = bool(compiled)
        if self.compiled:
            self._planar = self._planar_parameters()
            nv = self.model.nv
            self._pts, self._scratch, self._col = np.zeros((nv, 6)), np.zeros(2 * nv), np.zeros(nv)
            # what kernels.planar_dynamics needs besides the state and its outputs (step_kernel.impedance_step too)
            self.kernel_args = (*self._planar, self.friction, self._pts, self._scratch, self._col)

    def _planar_parameters(self) -> tuple[np.ndarray, np.ndarray]:
        """The chain as kernels.planar_dynamics takes it: per joint (placement x, y, angle about z, mass,
        centre of mass x, y, I_zz about it), and the tool point in the last joint's frame. ModelError
        unless every joint is revolute about z, placed by a rotation about z, each joint the child of the
        one before, the tool on the last, and gravity has no x-y component."""
        model = self.model
        kinds = [model.joints[i].shortname() for i in range(1, model.njoints)]
        if any(k != "JointModelRZ" for k in kinds) or any(model.parents[i] != i - 1 for i in range(1, model.njoints)):
            raise ModelError("compiled dynamics need a chain of revolute joints about z (a planar arm)")
        frame = model.frames[self.tool]
        if frame.parentJoint != model.njoints - 1 or np.any(model.gravity.linear[:2]):
            raise ModelError("compiled dynamics need the tool on the last joint and no gravity in the plane")
        rows = []
        for i in range(1, model.njoints):
            placement, inertia = model.jointPlacements[i], model.inertias[i]
            R = placement.rotation
            if not np.allclose(R[2], [0.0, 0.0, 1.0], atol=1e-12) or not np.allclose(inertia.lever[2], 0.0):
                raise ModelError(f"compiled dynamics: joint {model.names[i]} is not placed in the plane")
            rows.append([*placement.translation[:2], math.atan2(R[1, 0], R[0, 0]), inertia.mass,
                         *inertia.lever[:2], inertia.inertia[2, 2]])
        R = frame.placement.rotation
        if not np.allclose(R[2], [0.0, 0.0, 1.0], atol=1e-12):
            raise ModelError("compiled dynamics: the tool frame is not in the plane")
        return np.array(rows, dtype=float), np.array(frame.placement.translation[:2], dtype=float)

    @property
    def n_joints(self) -> int:
        return self.model.nv

    def kinematics(self, q: np.ndarray, qdot: np.ndarray) -> Kinematics:
        """X, X-dot = J theta-dot, J and J-dot theta-dot of the tool point (used by eq. 4)."""
        model, data = self.model, self.data
        pin.forwardKinematics(model, data, q, qdot, self._zero)
        pin.updateFramePlacement(model, data, self.tool)
        X = data.oMf[self.tool].translation[:2].copy()
        J = pin.computeFrameJacobian(model, data, q, self.tool, pin.LOCAL_WORLD_ALIGNED)[:2]
        acc = pin.getFrameClassicalAcceleration(model, data, self.tool, pin.LOCAL_WORLD_ALIGNED)
        Jdot_qdot = acc.linear[:2].copy()
        return Kinematics(X=X, Xdot=J @ qdot, J=J, Jdot_qdot=Jdot_qdot)

    def dynamics(self, q: np.ndarray, qdot: np.ndarray) -> Dynamics:
        """Kinematics, M and h in one pass (pin.computeAllTerms, or kernels.planar_dynamics where compiled):
        the per-step call of the controller (and of the simulator in contact with the surface)."""
        if self.compiled:
            return self._compiled_dynamics(q, qdot)
        model, data = self.model, self.data
        pin.computeAllTerms(model, data, q, qdot)
        J = pin.getFrameJacobian(model, data, self.tool, pin.LOCAL_WORLD_ALIGNED)[:2]
        acc = pin.getFrameClassicalAcceleration(model, data, self.tool, pin.LOCAL_WORLD_ALIGNED).linear[:2]
        X = pin.updateFramePlacement(model, data, self.tool).translation[:2]
        M = data.M.copy()
        Minv = pin.computeMinverse(model, data, q).copy()
        return Dynamics(Kinematics(X, J @ qdot, J, acc), M, Minv, data.nle + self.friction * qdot)

    def _compiled_dynamics(self, q: np.ndarray, qdot: np.ndarray) -> Dynamics:
        nv = self.model.nv
        qa, qda = np.ascontiguousarray(q, dtype=float), np.ascontiguousarray(qdot, dtype=float)  # (read only)
        if qa.shape != (nv,) or qda.shape != (nv,):
            raise ModelError(f"expected {nv} joint positions and velocities, got {qa.shape} and {qda.shape}")
        X, Xdot, Jdq, h = np.empty(2), np.empty(2), np.empty(2), np.empty(nv)
        J, M, Minv = np.empty((2, nv)), np.empty((nv, nv)), np.empty((nv, nv))
        link, tool, friction, pts, scratch, col = self.kernel_args
        kernels.planar_dynamics(qa, qda, link, tool, friction, X, Xdot, Jdq, h, pts, J, scratch, M, Minv, col)
        return Dynamics(Kinematics(X, Xdot, J, Jdq), M, Minv, h)

    def tool_state(self, q: np.ndarray, qdot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """X [m] and X-dot [m/s] of the tool point only (cheaper than :meth:`kinematics`)."""
        model, data = self.model, self.data
        pin.forwardKinematics(model, data, q, qdot)
        X = pin.updateFramePlacement(model, data, self.tool).translation[:2]
        V = pin.getFrameVelocity(model, data, self.tool, pin.LOCAL_WORLD_ALIGNED).linear[:2]
        return X, V

    def tool_jacobian(self, q: np.ndarray) -> np.ndarray:
        """J(theta) of the tool point, (2, m)."""
        return pin.computeFrameJacobian(self.model, self.data, q, self.tool, pin.LOCAL_WORLD_ALIGNED)[:2]

    def forward_dynamics(self, q: np.ndarray, qdot: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """theta-ddot of eq. 1 for a joint torque tau (external forces folded into tau), by ABA [rad/s^2]."""
        return pin.aba(self.model, self.data, q, qdot, tau - self.friction * qdot)

    def joint_positions(self, q: np.ndarray) -> np.ndarray:
        """(x, y) of every joint origin, base first, then the tool point: an (n + 1) x 2 array [m] (for
        drawing the arm; forward kinematics only)."""
        pin.forwardKinematics(self.model, self.data, q)
        pin.updateFramePlacement(self.model, self.data, self.tool)
        points = [self.data.oMi[i].translation[:2] for i in range(1, self.model.njoints)]
        points.append(self.data.oMf[self.tool].translation[:2])
        return np.array(points, dtype=float)

    def position(self, q: np.ndarray) -> np.ndarray:
        """Tool point X(theta), (2,) [m]."""
        pin.framesForwardKinematics(self.model, self.data, q)
        return self.data.oMf[self.tool].translation[:2].copy()

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """M(theta) of eq. 1, (m, m) [kg m^2], symmetrised."""
        M = pin.crba(self.model, self.data, q)
        return np.triu(M) + np.triu(M, 1).T

    def nonlinear_terms(self, q: np.ndarray, qdot: np.ndarray) -> np.ndarray:
        """h(theta, theta-dot) of eq. 1: Coriolis/centrifugal (+ gravity, zero here) + viscous friction, (m,) [N m]."""
        return pin.nonLinearEffects(self.model, self.data, q, qdot) + self.friction * qdot

    def kinetic_energy(self, q: np.ndarray, qdot: np.ndarray) -> float:
        """1/2 theta-dot^T M theta-dot [J] (the plane is horizontal, so this is the whole energy)."""
        return float(0.5 * qdot @ self.mass_matrix(q) @ qdot)

    def inverse_kinematics(self, X: np.ndarray, q_guess: np.ndarray, iters: int = 200) -> np.ndarray:
        """Joint angles placing the tool at X, by damped least squares from q_guess (stays near q_guess)."""
        q = np.array(q_guess, dtype=float)
        for _ in range(iters):
            err = np.asarray(X, dtype=float) - self.position(q)
            if np.linalg.norm(err) < 1e-12:
                return q
            J = pin.computeFrameJacobian(self.model, self.data, q, self.tool, pin.LOCAL_WORLD_ALIGNED)[:2]
            q = q + J.T @ np.linalg.solve(J @ J.T + 1e-6 * np.eye(2), err)
        if np.linalg.norm(np.asarray(X) - self.position(q)) > 1e-9:
            raise ModelError(f"inverse kinematics did not converge to X={X}")
        return q


def check_planar_arm(arm: ArmModel, n_joints: int = 4) -> None:
    """ModelError unless the URDF is the paper's arm: ``n_joints`` revolute joints, all about z (planar)."""
    kinds = [arm.model.joints[i].shortname() for i in range(1, arm.model.njoints)]
    if len(kinds) != n_joints:
        raise ModelError(f"the arm must have {n_joints} joints, this URDF has {len(kinds)} ({', '.join(kinds)})")
    bad = [f"{arm.joint_names[i]} ({k})" for i, k in enumerate(kinds) if k != "JointModelRZ"]
    if bad:
        raise ModelError(f"every joint must be revolute about z (a planar arm); not: {', '.join(bad)}")
