"""The crank task (section 5.2): centre and radius estimation (eqs. 36-43), the task coordinate system
(eq. 41), and the crank environment model with EIN and K_c, B_c adaptation (eqs. 46-53).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .environment_model import ein_inputs, identification_energy
from .errors import InputError
from .settings import setting

if TYPE_CHECKING:
    from .networks import MLP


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


@dataclass(frozen=True)
class EstimatorConfig:
    """The thresholds of the centre and radius estimation (section 5.2.1, eqs. 36-43); scenario section
    ``estimation``. The paper gives no v0, v1 or gamma."""

    v0: float = setting(0.45, "v_0: both samples faster than this", "m/s", low=0.0)
    v1: float = setting(0.15, "v_1: |X-dot(t_b) - X-dot(t_a)| larger than this", "m/s", low=0.0)
    gamma: float = setting(0.7, "gamma of eqs. 42-43", low=0.0, high=1.0)
    min_angle: float = setting(0.8, "minimum turn of X-dot between t_a and t_b (added: nearly parallel normals "
                               "meet ill-conditioned)", "rad", low=0.0)


class CrankCenterEstimator:
    """On-line estimation of X_oc and r (section 5.2.1) with the iterative filter of eqs. 42-43.

    Each estimation i takes a pair of samples t_a < t_b with |X-dot| > v0 at both and
    |X-dot(t_b) - X-dot(t_a)| > v1; the next pair starts after t_b.
    """

    def __init__(self, cfg: EstimatorConfig):
        self.cfg = cfg
        self.center: np.ndarray | None = None  # X-hat_oc(i)
        self.radius: float | None = None  # r-hat(i)
        self.estimates = 0
        self.history: list = []
        self._a: tuple | None = None
        self._cos_min = float(np.cos(cfg.min_angle))

    def observe(self, X: np.ndarray, Xdot: np.ndarray) -> bool:
        """Feed one sample; returns True when a new estimate (trial i) was completed."""
        cfg = self.cfg
        speed = float(np.hypot(Xdot[0], Xdot[1]))
        if speed <= cfg.v0:
            return False
        if self._a is None:
            self._a = (np.array(X, dtype=float), np.array(Xdot, dtype=float))
            return False
        X_a, V_a = self._a
        if float(np.hypot(*(Xdot - V_a))) <= cfg.v1:
            return False
        cos_turn = float(Xdot @ V_a) / (speed * float(np.hypot(V_a[0], V_a[1])))
        if cos_turn > self._cos_min:  # nearly parallel normals: the intersection is ill-conditioned
            return False
        c, r = intersect_normals(X_a, V_a, np.asarray(X, dtype=float), np.asarray(Xdot, dtype=float))
        self._a = None
        if self.center is None:
            self.center, self.radius = c, r
        else:  # eqs. 42, 43
            self.center = cfg.gamma * c + (1.0 - cfg.gamma) * self.center
            self.radius = cfg.gamma * r + (1.0 - cfg.gamma) * self.radius
        self.estimates += 1
        self.history.append((self.center.copy(), float(self.radius), c, float(r)))
        return True


@dataclass(frozen=True)
class CrankModelConfig:
    """The crank model the controller is given (section 5.2.3): eq. 46 with I-hat_c and B-hat_phi, and the
    initial grasp K_c, B_c of eq. 48, diagonal in the task frame (tangential, radial); scenario section
    ``crank_model``."""

    inertia: float = setting(0.066, "I-hat_c of eq. 46 (the printed 'I-dot_c = 0.066 Nm')", "kg m^2", above=0.0)
    damping: float = setting(0.0, "B-hat_phi of eq. 46", "N m s/rad", low=0.0)
    K_c: tuple[float, float] = setting((0.0, 10_000.0), "initial grasp stiffness K_c (eq. 48), task frame",
                                       "N/m", low=0.0)
    B_c: tuple[float, float] = setting((0.0, 20.0), "initial grasp viscosity B_c (eq. 48), task frame", "N s/m",
                                       low=0.0)

    adapt_all: bool = setting(False, "eqs. 52-53 adapt every entry of K_c, B_c; false: only those the given "
                              "model couples (non-zero initially: the radial ones), a deviation (docs/method.md)")

    def grasp(self) -> "GraspModel":
        """A fresh grasp model at these initial values (eqs. 52-53 adapt it)."""
        return GraspModel(np.diag(self.K_c), np.diag(self.B_c), self.adapt_all)


def task_rotation_angle(center: np.ndarray, X: np.ndarray) -> float:
    """alpha(t) of eq. 41 in [0, 2 pi): the task y axis R(alpha) e_y points from X to the centre."""
    u = np.asarray(center) - np.asarray(X)
    alpha = float(np.arctan2(-u[0], u[1]) % (2.0 * np.pi))
    return 0.0 if alpha >= 2.0 * np.pi else alpha  # -0.0 % 2 pi rounds up to 2 pi


class GraspModel:
    """K_c, B_c of eq. 48: diagonal in the task frame (tangential, radial), adapted by eqs. 52-53 where the
    given model couples (the entries that are non-zero initially), within [0, 4 x initial maximum].
    ``params`` = (K_t, K_r, B_t, B_r) is the flat vector streamed to the controller."""

    def __init__(self, K_c: np.ndarray, B_c: np.ndarray, adapt_all: bool = False):
        self.adapt_all = adapt_all
        self.params = np.concatenate((np.diag(K_c), np.diag(B_c))).astype(float)
        self.K_diag, self.B_diag = self.params[:2], self.params[2:]
        self.coupled_K = (self.K_diag > 0.0).astype(float)  # the axes the given grasp is stiff along, task frame
        self._adapt_K = np.ones(2, bool) if adapt_all else self.K_diag > 0.0
        self._adapt_B = np.ones(2, bool) if adapt_all else self.B_diag > 0.0
        self.K_max = 4.0 * float(np.max(self.K_diag))  # [N/m]
        self.B_max = 4.0 * float(np.max(self.B_diag))  # [N s/m]

    def set_params(self, flat: np.ndarray) -> None:
        self.params[:] = flat

    def copy(self) -> "GraspModel":
        """Another grasp model with these K_c, B_c, adapting the same entries within the same bounds."""
        new = GraspModel(np.diag(self.K_diag), np.diag(self.B_diag), self.adapt_all)
        new.coupled_K, new._adapt_K, new._adapt_B = self.coupled_K.copy(), self._adapt_K.copy(), self._adapt_B.copy()
        new.K_max, new.B_max = self.K_max, self.B_max
        return new

    def force(self, dX: np.ndarray, dXdot: np.ndarray, R: np.ndarray) -> np.ndarray:
        """eq. 48: R (K dX + B dX-dot), dX = R^T (X-hat_c - X) [N]."""
        return R @ (self.K_diag * dX + self.B_diag * dXdot)

    def adapt(self, err_task: np.ndarray, dX: np.ndarray, dXdot: np.ndarray, rate_k: float, rate_b: float) -> None:
        """Projected gradient steps of eqs. 52-53: dE_e/dK_ii = (R^T (F-hat - F_c))_i dX_i."""
        np.clip(self.K_diag - rate_k * self._adapt_K * err_task * dX, 0.0, self.K_max, out=self.K_diag)
        np.clip(self.B_diag - rate_b * self._adapt_B * err_task * dXdot, 0.0, self.B_max, out=self.B_diag)


def crank_offsets(X_cm: np.ndarray, X_cm_dot: np.ndarray, X_cn: np.ndarray, X: np.ndarray, Xdot: np.ndarray,
                  R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Task-frame grasp deflection dX = R^T (X_cm + X_cn - X) (eq. 47) and its rate R^T (X_cm-dot - X-dot);
    X_cn is a slowly learned offset, its rate is not differentiated."""
    return R.T @ (X_cm + X_cn - X), R.T @ (X_cm_dot - Xdot)


def crank_learn_step(ein: MLP, grasp: GraspModel, x_in: np.ndarray, cache: tuple, F_c: np.ndarray,
                     rate_ein: float, rate_k: float, rate_b: float) -> tuple[float, np.ndarray]:
    """EIN step (eqs. 50-51) and K_c, B_c steps (eqs. 52-53) at the learner's current weights, from the
    sample's EIN inputs and ``cache`` = (X_cm, X_cm-dot, X, X-dot, R). Returns E_e (eq. 49) and F_c-hat
    (eq. 48), both before the step."""
    X_cm, X_cm_dot, X, Xdot, R = cache
    dX, dXdot = crank_offsets(X_cm, X_cm_dot, ein.output_at(x_in), X, Xdot, R)
    F_hat = grasp.force(dX, dXdot, R)
    err_task = R.T @ (F_hat - F_c)
    ein.descend_at(x_in, R @ (grasp.K_diag * err_task), rate_ein)  # dE_e/dX_cn = (F-hat - F_c)^T R K R^T
    grasp.adapt(err_task, dX, dXdot, rate_k, rate_b)
    return identification_energy(F_hat, F_c), F_hat


class CrankEnvironmentModel:
    """F_c-hat of the crank task (controller side): the crank model (eq. 46) plus the EIN correction of the
    handle position (eq. 47) and the grasp model K_c, B_c (eq. 48). The EIN and the grasp are trained
    elsewhere (:func:`crank_learn_step`) from the sample's inputs and cache.

    The crank model is used as a one-step predictor: each step it starts from the handle angle and rate
    measured through the end-effector (angle of X about X-hat_oc) and advances eq. 46,
    I-hat_c phi-ddot + B-hat_phi phi-dot = r-hat F_t, by dt (docs/method.md explains why an open-loop
    integration of eq. 46 with wrong I-hat_c, B-hat_phi would drift by radians within one revolution).
    """

    def __init__(self, center: np.ndarray, radius: float, inertia: float, damping: float, grasp: GraspModel,
                 ein: MLP, dt: float):
        self.center = np.asarray(center, dtype=float)
        self.radius = float(radius)
        self.inertia = float(inertia)
        self.damping = float(damping)
        self.grasp = grasp
        self.ein = ein
        self.dt = float(dt)

    def handle_angle(self, X: np.ndarray) -> float:
        d = np.asarray(X) - self.center
        return float(np.arctan2(d[1], d[0]))

    def predict_handle(self, F_c: np.ndarray, X: np.ndarray, Xdot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """X_cm and X_cm-dot one step ahead by eq. 46 from the measured handle angle and rate."""
        d = np.asarray(X) - self.center
        phi_m = float(np.arctan2(d[1], d[0]))
        phidot_m = float(d[0] * Xdot[1] - d[1] * Xdot[0]) / float(d @ d)
        c, s = np.cos(phi_m), np.sin(phi_m)
        torque = self.radius * float(np.array([-s, c]) @ (-F_c))  # the handle feels -F_c
        phidot = phidot_m + self.dt * (torque - self.damping * phidot_m) / self.inertia
        phi = phi_m + self.dt * phidot
        c, s = np.cos(phi), np.sin(phi)
        return self.center + self.radius * np.array([c, s]), self.radius * phidot * np.array([-s, c])

    def force_with(self, ein: MLP, x_in: np.ndarray, cache: tuple) -> np.ndarray:
        """F_c-hat of eq. 48 with another EIN's X_cn (``ein``), from a step's EIN inputs and cache."""
        X_cm, X_cm_dot, X, Xdot, R = cache
        dX, dXdot = crank_offsets(X_cm, X_cm_dot, ein.forward(x_in), X, Xdot, R)
        return self.grasp.force(dX, dXdot, R)

    def estimate(self, F_c: np.ndarray, X: np.ndarray, Xdot: np.ndarray, Xddot: np.ndarray,
                 R: np.ndarray) -> tuple[np.ndarray, np.ndarray, tuple]:
        """(F_c-hat, EIN inputs, cache for learning) for the current sample (eqs. 46-48)."""
        X_cm, X_cm_dot = self.predict_handle(F_c, X, Xdot)
        x_in = ein_inputs(F_c, X, Xdot, Xddot, self.center)
        dX, dXdot = crank_offsets(X_cm, X_cm_dot, self.ein.forward(x_in), X, Xdot, R)
        return self.grasp.force(dX, dXdot, R), x_in, (X_cm, X_cm_dot, X, Xdot, R)
