"""Forward dynamics of the arm and its environment at a fixed step (ROS-free).

Integrator: semi-implicit (symplectic) Euler, theta-dot += dt * theta-ddot; theta += dt * theta-dot, at
dt = 1 ms by default. theta-ddot solves eq. 1, M theta-ddot + h = tau + J^T F_c, from the arm's dynamics
at the state (ArmModel.dynamics, one compiled call per state: X, X-dot, J, J-dot theta-dot, M, M^-1, h):
theta-ddot = M^-1 (tau - h + J^T F_c) when F_c does not depend on the acceleration. In contact with the
surface the force depends on the end-point acceleration (F_c = f0 + A X-ddot, the inertia term of eqs.
22/35): substituting X-ddot = J theta-ddot + J-dot theta-dot gives (M - J^T A J) theta-ddot = tau - h +
J^T (f0 + A J-dot theta-dot), solved exactly. Commanded torques are clipped to the URDF effort limits.
"""

from __future__ import annotations

import dataclasses
from enum import Enum
from typing import NamedTuple

import numpy as np

from impedance_learning.core.arm_model import ArmModel, Dynamics
from impedance_learning.core.errors import SimulationError, all_finite

from .environments import Crank, CrankConfig, SurfaceConfig, surface_force


_ZERO2 = np.zeros(2)
_ZERO2.flags.writeable = False


class EnvironmentKind(str, Enum):
    FREE = "free"
    SURFACE = "surface"
    CRANK = "crank"


class SimState(NamedTuple):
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
        self._surface = surface or SurfaceConfig()  # as configured
        self.surface_cfg = self._surface  # as it is now (set_environment may move it)
        self.surface_offset = 0.0
        self.crank_cfg = crank or CrankConfig()
        self.crank: Crank | None = None
        self.kind = EnvironmentKind.FREE
        self.saturations = 0
        self._effort_limit = arm.effort_limit.tolist()
        self._tau = np.zeros(arm.n_joints)
        self._F_c = np.zeros(2)
        self._dyn_key = b""  # the state (q, q-dot bytes) that _dyn belongs to
        self._dyn: Dynamics | None = None

    def set_environment(self, kind: EnvironmentKind | str, surface_offset: float | None = None) -> None:
        """Select free space, the surface, or the crank (the crank is grasped where its handle is);
        ``surface_offset`` [m] moves the surface from the configured height (None: where it is)."""
        self.kind = EnvironmentKind(kind)
        if surface_offset is not None:
            self.surface_offset = float(surface_offset)
            self.surface_cfg = dataclasses.replace(self._surface, y_surface=self._surface.y_surface + self.surface_offset)
        self.crank = Crank(self.crank_cfg) if self.kind is EnvironmentKind.CRANK else None
        self._F_c = self._force_now()

    def _force_now(self) -> np.ndarray:
        """The environment's force at the current state, acceleration term left out [N]."""
        if self.kind is EnvironmentKind.FREE:
            return np.zeros(2)
        X, Xdot = self.end_point()
        if self.kind is EnvironmentKind.SURFACE:
            return surface_force(self.surface_cfg, X, Xdot)[0]
        return self.crank.force(X, Xdot)

    def state(self) -> SimState:
        return SimState(self.t, self.q.copy(), self.qdot.copy(), self._tau, self._F_c)

    def end_point(self) -> tuple[np.ndarray, np.ndarray]:
        """True end-point position X [m] and velocity X-dot [m/s] now (the node's safety check, the
        environment force of :meth:`step` and /ee_pose share them). Read-only arrays."""
        kin = self.dynamics().kin
        return kin.X, kin.Xdot

    def dynamics(self) -> Dynamics:
        """The arm's dynamics at the current state (ArmModel.dynamics), computed once per state: any change
        of q or q-dot, also one made in place, computes them anew. Its arrays are read-only (shared)."""
        key = self.q.tobytes() + self.qdot.tobytes()
        if key != self._dyn_key:
            d = self.arm.dynamics(self.q, self.qdot)
            for a in (*d.kin, d.M, d.Minv, d.h):
                a.flags.writeable = False
            self._dyn, self._dyn_key = d, key
        return self._dyn

    def step(self, tau: np.ndarray) -> SimState:
        """Apply tau (clipped to the effort limits) for one step dt and return the new state. Raises
        SimulationError, leaving the state as it was, if the new state would not be finite."""
        limit = self.arm.effort_limit
        clipped = np.array(tau, dtype=float)
        # (Python floats rather than numpy reductions: in the node each reduction costs ~10 us, docs/method.md)
        if any(abs(t) > lim for t, lim in zip(clipped.tolist(), self._effort_limit)):
            clipped = np.minimum(np.maximum(clipped, -limit), limit)
            self.saturations += 1
        dyn = self.dynamics()
        F_c = _ZERO2
        if self.kind is EnvironmentKind.FREE:
            qddot = dyn.Minv @ (clipped - dyn.h)
        else:
            X, Xdot = dyn.kin.X, dyn.kin.Xdot
            if self.kind is EnvironmentKind.SURFACE:
                f0, A = surface_force(self.surface_cfg, X, Xdot)
            else:
                f0, A = self.crank.force(X, Xdot), None
            J = dyn.kin.J
            # (A is m_c in y only, environments.py; Python floats rather than numpy reductions)
            if A is None or not A[1, 1]:  # force independent of the acceleration
                qddot = dyn.Minv @ (clipped - dyn.h + J.T @ f0) if (f0[0] or f0[1]) else dyn.Minv @ (clipped - dyn.h)
                F_c = f0
            else:  # (M + m_c j j^T) theta-ddot = tau - h + J^T (f0 - m_c e_y (J-dot theta-dot)_y)
                qddot = dyn.Minv @ (clipped - dyn.h + J.T @ (f0 + A @ dyn.kin.Jdot_qdot))
                m_c = -A[1, 1]  # A is m_c in y only (environments.py): Sherman-Morrison with j = J_y
                u = dyn.Minv @ J[1]
                qddot -= u * (m_c * float(J[1] @ qddot) / (1.0 + m_c * float(J[1] @ u)))
                F_c = f0 + A @ (J @ qddot + dyn.kin.Jdot_qdot)
        qdot_new = self.qdot + self.dt * qddot
        q_new = self.q + self.dt * qdot_new
        if not all_finite(q_new, qdot_new, F_c):  # a NaN or inf anywhere (or a sum past 1e308)
            raise SimulationError(f"step {self.steps}: the state would become non-finite (the loop diverged)")
        if self.crank is not None:
            self.crank.step(F_c, self.dt)
        self.qdot[:] = qdot_new
        self.q[:] = q_new
        self.steps += 1
        self.t = self.steps * self.dt
        self._tau = clipped
        self._F_c = F_c
        return SimState(self.t, self.q.copy(), self.qdot.copy(), clipped, F_c)
