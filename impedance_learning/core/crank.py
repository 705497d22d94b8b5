"""The crank task (section 5.2): centre and radius estimation (eqs. 36-43), the task coordinate system
(eq. 41), and the crank environment model with EIN and K_c, B_c adaptation (eqs. 46-53).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .errors import InputError
from .networks import MLP
from .environment_model import ein_inputs, identification_energy


def intersect_normals(X_a: np.ndarray, V_a: np.ndarray, X_b: np.ndarray, V_b: np.ndarray) -> tuple[np.ndarray, float]:
    """Centre and radius from two end-point samples moving along a circle (eqs. 36-40).

    N(t) is the unit vector perpendicular to X-dot(t) (eqs. 36, 37), turned towards the centre; the lines
    X_a + p N_a and X_b + q N_b meet at X-hat_oc (eqs. 38, 40); r-hat = (p + q) / 2 (eq. 39). X-hat_oc is
    the mean of the two expressions of eq. 40 (they agree exactly for exact data).
    """
    N_a = np.array([-V_a[1], V_a[0]]) / np.hypot(V_a[0], V_a[1])
    N_b = np.array([-V_b[1], V_b[0]]) / np.hypot(V_b[0], V_b[1])
    A = np.column_stack((N_a, -N_b))
    if abs(np.linalg.det(A)) < 1e-9:
        raise InputError("velocity directions are parallel: the normals do not intersect")
    p, q = np.linalg.solve(A, X_b - X_a)
    if p + q < 0.0:  # clockwise motion: the centre lies on the other side
        p, q = -p, -q
        N_a, N_b = -N_a, -N_b
    centre = 0.5 * ((X_a + p * N_a) + (X_b + q * N_b))
    return centre, 0.5 * (p + q)


@dataclass
class CrankCenterEstimator:
    """On-line estimation of X_oc and r (section 5.2.1) with the iterative filter of eqs. 42-43.

    Each estimation i takes a pair of samples t_a < t_b with |X-dot| > v0 at both and
    |X-dot(t_b) - X-dot(t_a)| > v1; the next pair starts after t_b.
    """

    v0: float = 0.1  # [m/s]
    v1: float = 0.15  # [m/s]
    gamma: float = 0.7  # [-], 0 < gamma < 1
    min_angle: float = 0.5  # [rad] minimum turn of X-dot between t_a and t_b (added: docs/method.md)
    center: np.ndarray | None = None  # X-hat_oc(i)
    radius: float | None = None  # r-hat(i)
    estimates: int = 0
    history: list = field(default_factory=list)
    _a: tuple | None = None

    def observe(self, X: np.ndarray, Xdot: np.ndarray) -> bool:
        """Feed one sample; returns True when a new estimate (trial i) was completed."""
        speed = float(np.hypot(Xdot[0], Xdot[1]))
        if speed <= self.v0:
            return False
        if self._a is None:
            self._a = (np.array(X, dtype=float), np.array(Xdot, dtype=float))
            return False
        X_a, V_a = self._a
        if float(np.hypot(*(Xdot - V_a))) <= self.v1:
            return False
        cos_turn = float(Xdot @ V_a) / (speed * float(np.hypot(V_a[0], V_a[1])))
        if cos_turn > np.cos(self.min_angle):  # nearly parallel normals: the intersection is ill-conditioned
            return False
        c, r = intersect_normals(X_a, V_a, np.asarray(X, dtype=float), np.asarray(Xdot, dtype=float))
        self._a = None
        if self.center is None:
            self.center, self.radius = c, r
        else:  # eqs. 42, 43
            self.center = self.gamma * c + (1.0 - self.gamma) * self.center
            self.radius = self.gamma * r + (1.0 - self.gamma) * self.radius
        self.estimates += 1
        self.history.append((self.center.copy(), float(self.radius), c, float(r)))
        return True


def task_rotation_angle(center: np.ndarray, X: np.ndarray) -> float:
    """alpha(t) of eq. 41 in [0, 2 pi): the task y axis R(alpha) e_y points from X to the centre."""
    u = np.asarray(center) - np.asarray(X)
    alpha = float(np.arctan2(-u[0], u[1]) % (2.0 * np.pi))
    return 0.0 if alpha >= 2.0 * np.pi else alpha  # -0.0 % 2 pi rounds up to 2 pi


class CrankEnvironmentModel:
    """F_c-hat of the crank task: the crank model (eq. 46) plus the EIN correction of the handle position
    (eq. 47) and the grasp model K_c, B_c (eq. 48), with the EIN (eqs. 49-51) and K_c, B_c (eqs. 52-53)
    learned on-line. K_c and B_c are diagonal in the task frame (tangential, radial).

    The crank model is used as a one-step predictor: each step it starts from the handle angle and rate
    measured through the end-effector (angle of X about X-hat_oc) and advances eq. 46,
    I-hat_c phi-ddot + B-hat_phi phi-dot = r-hat F_t, by dt (docs/method.md explains why an open-loop
    integration of eq. 46 with wrong I-hat_c, B-hat_phi would drift by radians within one revolution).
    """

    def __init__(self, center: np.ndarray, radius: float, inertia: float, damping: float,
                 K_c: np.ndarray, B_c: np.ndarray, ein: MLP, dt: float):
        self.center = np.asarray(center, dtype=float)
        self.radius = float(radius)
        self.inertia = float(inertia)
        self.damping = float(damping)
        self.K_diag = np.diag(K_c).astype(float).copy()
        self.B_diag = np.diag(B_c).astype(float).copy()
        self.ein = ein
        self.dt = float(dt)
        # only the entries the given model couples (non-zero initially) are adapted (docs/method.md)
        self._adapt_K = self.K_diag > 0.0
        self._adapt_B = self.B_diag > 0.0
        self.K_max = 4.0 * float(np.max(self.K_diag))  # [N/m]
        self.B_max = 4.0 * float(np.max(self.B_diag))  # [N s/m]
        self._cache: tuple | None = None

    def handle_angle(self, X: np.ndarray) -> float:
        d = np.asarray(X) - self.center
        return float(np.arctan2(d[1], d[0]))

    def estimate(self, F_c: np.ndarray, X: np.ndarray, Xdot: np.ndarray, Xddot: np.ndarray,
                 R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(F_c-hat, EIN inputs) for the current sample (eqs. 46-48)."""
        phi_m = self.handle_angle(X)
        d = np.asarray(X) - self.center
        rho2 = float(d @ d)
        phidot_m = float(d[0] * Xdot[1] - d[1] * Xdot[0]) / rho2
        c, s = np.cos(phi_m), np.sin(phi_m)
        tangent = np.array([-s, c])
        torque = self.radius * float(tangent @ (-F_c))  # the handle feels -F_c
        phiddot = (torque - self.damping * phidot_m) / self.inertia
        phidot = phidot_m + self.dt * phiddot
        phi = phi_m + self.dt * phidot
        X_cm = self.center + self.radius * np.array([np.cos(phi), np.sin(phi)])
        X_cm_dot = self.radius * phidot * np.array([-np.sin(phi), np.cos(phi)])
        x_in = ein_inputs(F_c, X, Xdot, Xddot, self.center)
        X_cn = self.ein.forward(x_in)
        X_c = X_cm + X_cn  # eq. 47; X_cn is a slowly learned offset, its rate is not differentiated
        dX = R.T @ (X_c - X)
        dXdot = R.T @ (X_cm_dot - Xdot)
        F_hat = R @ (self.K_diag * dX + self.B_diag * dXdot)  # eq. 48, spring between handle and end-point
        self._cache = (dX, dXdot, R)
        return F_hat, x_in

    def learn(self, x_in: np.ndarray, F_hat: np.ndarray, F_c: np.ndarray, rate_ein: float, rate_k: float,
              rate_b: float) -> float:
        """EIN step (eqs. 50-51), then K_c, B_c steps (eqs. 52-53) for the last :meth:`estimate`. Returns E_e."""
        E_e = identification_energy(F_hat, F_c)
        dX, dXdot, R = self._cache
        err_task = R.T @ (F_hat - F_c)
        # dE_e/dX_cn = (F_hat - F_c)^T R K R^T
        self.ein.descend_at(x_in, R @ (self.K_diag * err_task), rate_ein)
        # projected gradient steps: K_c, B_c stay in [0, K_max], [0, B_max]
        self.K_diag = np.clip(self.K_diag - rate_k * self._adapt_K * err_task * dX, 0.0, self.K_max)
        self.B_diag = np.clip(self.B_diag - rate_b * self._adapt_B * err_task * dXdot, 0.0, self.B_max)
        return E_e
