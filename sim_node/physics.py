"""Forward dynamics of the arm and its environment at a fixed step (ROS-free).

Integrator: semi-implicit (symplectic) Euler, theta-dot += dt * theta-ddot; theta += dt * theta-dot, at
dt = 1 ms by default. theta-ddot solves eq. 1, M theta-ddot + h = tau + J^T F_c, where the environment
force may depend on the end-point acceleration (F_c = f0 + A X-ddot, the inertia term of eq. 22/35):
substituting X-ddot = J theta-ddot + J-dot theta-dot gives (M - J^T A J) theta-ddot = tau - h + J^T (f0 +
A J-dot theta-dot), solved exactly each step. Commanded torques are clipped to the URDF effort limits.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

import numpy as np

from impedance_learning.core.arm_model import ArmModel

from .environments import Crank, CrankConfig, SurfaceConfig, surface_force


class EnvironmentKind(str, Enum):
    FREE = "free"
    SURFACE = "surface"
    CRANK = "crank"


@dataclass(frozen=True)
class SimState:
    """What the simulator exposes after a step: joint state, applied torque, end-point pose and F_c."""

    t: float  # [s]
    q: np.ndarray  # (m,) [rad]
    qdot: np.ndarray  # (m,) [rad/s]
    tau: np.ndarray  # (m,) applied (clipped) torque [N m]
    F_c: np.ndarray  # (2,) force of the environment on the end-effector during the last step [N]


class ArmSimulator:
    """The true arm plus one environment, stepped with :data:`dt`."""

    def __init__(self, arm: ArmModel, q0: np.ndarray, dt: float = 1e-3,
                 surface: SurfaceConfig | None = None, crank: CrankConfig | None = None):
        self.arm = arm
        self.dt = float(dt)
        self.q = np.array(q0, dtype=float)
        self.qdot = np.zeros(arm.n_joints)
        self.t = 0.0
        self.steps = 0
        self.surface_cfg = surface or SurfaceConfig()
        self.crank_cfg = crank or CrankConfig()
        self.crank: Crank | None = None
        self.kind = EnvironmentKind.FREE
        self.saturations = 0
        self._tau = np.zeros(arm.n_joints)
        self._F_c = np.zeros(2)

    def set_environment(self, kind: EnvironmentKind | str) -> None:
        """Select free space, the surface, or the crank (the crank is grasped where its handle is)."""
        self.kind = EnvironmentKind(kind)
        self.crank = Crank(self.crank_cfg) if self.kind is EnvironmentKind.CRANK else None
        self._F_c = self._force_now()[0]

    def _force_now(self, kin=None) -> tuple[np.ndarray, np.ndarray, object]:
        kin = kin or self.arm.kinematics(self.q, self.qdot)
        if self.kind is EnvironmentKind.SURFACE:
            f0, A = surface_force(self.surface_cfg, kin.X, kin.Xdot)
        elif self.kind is EnvironmentKind.CRANK:
            f0, A = self.crank.force(kin.X, kin.Xdot), np.zeros((2, 2))
        else:
            f0, A = np.zeros(2), np.zeros((2, 2))
        return f0, A, kin

    def state(self) -> SimState:
        return SimState(self.t, self.q.copy(), self.qdot.copy(), self._tau, self._F_c)

    def end_point(self) -> tuple[np.ndarray, np.ndarray]:
        """True end-point position X [m] and velocity X-dot [m/s] now (computed on demand)."""
        kin = self.arm.kinematics(self.q, self.qdot)
        return kin.X, kin.Xdot

    def step(self, tau: np.ndarray) -> SimState:
        """Apply tau (clipped to the effort limits) for one step dt and return the new state."""
        tau = np.asarray(tau, dtype=float)
        limit = self.arm.effort_limit
        clipped = np.clip(tau, -limit, limit)
        if (clipped != tau).any():
            self.saturations += 1
        dyn = self.arm.dynamics(self.q, self.qdot)
        f0, A, kin = self._force_now(dyn.kin)
        J = kin.J
        rhs = clipped - dyn.h + J.T @ (f0 + A @ kin.Jdot_qdot)
        qddot = dyn.Minv @ rhs
        m_c = -A[1, 1]
        if m_c:  # (M + m_c j j^T)^-1 by Sherman-Morrison; j = J_y (A is m_c in y only, see environments.py)
            u = dyn.Minv @ J[1]
            qddot -= u * (m_c * float(J[1] @ qddot) / (1.0 + m_c * float(J[1] @ u)))
        Xddot = J @ qddot + kin.Jdot_qdot
        F_c = f0 + A @ Xddot
        if self.crank is not None:
            self.crank.step(F_c, self.dt)
        self.qdot += self.dt * qddot
        self.q += self.dt * self.qdot
        self.t = (self.steps + 1) * self.dt
        self.steps += 1
        self._tau = clipped
        self._F_c = F_c
        return SimState(self.t, self.q.copy(), self.qdot.copy(), clipped, F_c)
