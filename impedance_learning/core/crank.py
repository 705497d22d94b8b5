"""The crank task (section 5.2): centre and radius estimation (eqs. 36-43), the task coordinate system
(eq. 41), and the crank environment model with EIN and K_c, B_c adaptation (eqs. 46-53).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .compiled import piece
from .environment_model import identification_energy
from .impedance_law import rotation_matrix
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

    v0: float = setting(0.15, "v_0: both samples faster than this (below the push's terminal speed r^2 |F| / "
                        "B_phi of every crank of crank_varied, 0.159 m/s at the slowest; docs/method.md)", "m/s",
                        low=0.0)
    v1: float = setting(0.15, "v_1: |X-dot(t_b) - X-dot(t_a)| larger than this", "m/s", low=0.0)
    gamma: float = setting(0.7, "gamma of eqs. 42-43", low=0.0, high=1.0)
    min_angle: float = setting(0.8, "minimum turn of X-dot between t_a and t_b (added: nearly parallel normals "
                               "meet ill-conditioned)", "rad", low=0.0)
    given: bool = setting(False, "a probe, not the paper (the ablation 'crank geometry given'): once estimated, "
                          "the centre and radius are replaced by the true crank's for the crank trials")
    refine: bool = setting(True, "an extension, not the paper (deviation 10): after each crank trial the centre "
                           "and radius are re-fitted to the handle's path seen through the grasp (refit_geometry)")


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


def fit_circle(P: np.ndarray) -> tuple[np.ndarray, float]:
    """The least-squares circle through the points P (n, 2), n >= 3 (Kasa's fit: |P|^2 = 2 c.P + (r^2 - |c|^2),
    linear in c and r^2 - |c|^2). Not in the paper (the extension ``estimation.refine``)."""
    P = np.asarray(P, dtype=float)
    if P.shape[0] < 3:
        raise InputError(f"a circle needs at least 3 points, got {P.shape[0]}")
    A = np.column_stack((2.0 * P, np.ones(P.shape[0])))
    (c0, c1, k), *_ = np.linalg.lstsq(A, (P * P).sum(axis=1), rcond=None)
    r2 = k + c0 * c0 + c1 * c1
    if not np.isfinite(r2) or r2 <= 0.0:
        raise InputError("the points do not lie on a circle")
    return np.array([c0, c1]), float(np.sqrt(r2))


def handle_path(X: np.ndarray, F_c: np.ndarray, R: np.ndarray, K_r: float) -> np.ndarray:
    """The handle's positions seen through the grasp, eq. 48 inverted along the radial axis: X_c = X + R (0,
    F_r / K_r), F_r = (R^T F_c)_r the radial force (the tangential deflection, unobservable with K_t = 0, is
    taken as 0; it moves the fitted radius in second order only). X, F_c (n, 2), R (n, 4) row-major."""
    Rm = np.asarray(R, dtype=float).reshape(-1, 2, 2)
    F_r = np.einsum("ni,ni->n", Rm[:, :, 1], F_c)  # (R^T F_c)_1
    return np.asarray(X, dtype=float) + Rm[:, :, 1] * (F_r / K_r)[:, None]


def refit_geometry(X: np.ndarray, F_c: np.ndarray, R: np.ndarray, K_r: float) -> tuple[np.ndarray, float]:
    """The extension ``estimation.refine`` (not the paper): X-hat_oc and r-hat re-fitted after a crank trial,
    the circle (:func:`fit_circle`) through the handle's path (:func:`handle_path`) over the trial's steps in
    contact. It removes the radius error that eqs. 42-43 leave (0.23 mm on ``crank`` seed 1), which drives
    the drift of the crank's force error (freezes in docs/method.md, "Crank: no drift")."""
    return fit_circle(handle_path(X, F_c, R, K_r))


@dataclass(frozen=True)
class CrankModelConfig:
    """The crank model the controller is given (section 5.2.3): eq. 46 with I-hat_c and B-hat_phi, and the
    initial grasp K_c, B_c of eq. 48 (their diagonals in the task frame: tangential, radial); scenario section
    ``crank_model``."""

    inertia: float = setting(0.066, "I-hat_c of eq. 46 (the printed 'I-dot_c = 0.066 Nm')", "kg m^2", above=0.0)
    damping: float = setting(0.0, "B-hat_phi of eq. 46", "N m s/rad", low=0.0)
    K_c: tuple[float, float] = setting((0.0, 10_000.0), "initial grasp stiffness K_c (eq. 48), the diagonal of "
                                       "the task frame (tangential, radial)", "N/m", low=0.0)
    B_c: tuple[float, float] = setting((0.0, 20.0), "initial grasp viscosity B_c (eq. 48), the diagonal of the "
                                       "task frame (tangential, radial)", "N s/m", low=0.0)
    diagonal: bool = setting(True, "K_c, B_c kept diagonal in the task frame (a deviation, docs/method.md); "
                             "false: full 2 x 2 matrices as printed (eq. 48)")
    adapt_all: bool = setting(False, "eqs. 52-53 adapt every entry of K_c, B_c, as printed; false: only those "
                              "the given model couples (non-zero initially: the radial ones), a deviation")
    bound: float = setting(4.0, "each entry of K_c, B_c stays within this times the initial largest entry (a "
                           "diagonal one in [0, bound x it], an off-diagonal one within +-bound x it; not printed)",
                           above=0.0)
    one_step: bool = setting(True, "eq. 46 as a one-step predictor from the handle measured through the "
                             "end-effector (a deviation, docs/method.md); false: integrated over each trial, "
                             "as printed")

    def grasp(self) -> "GraspModel":
        """A fresh grasp model at these initial values (eqs. 52-53 adapt it)."""
        return GraspModel(np.diag(self.K_c), np.diag(self.B_c), self.adapt_all, self.diagonal, self.bound)


@piece
def task_rotation_angle(center, X):
    """alpha(t) of eq. 41 in [0, 2 pi): the task y axis R(alpha) e_y points from X to the centre."""
    alpha = math.atan2(-(center[0] - X[0]), center[1] - X[1]) % (2.0 * math.pi)
    return 0.0 if alpha >= 2.0 * math.pi else alpha  # -0.0 % 2 pi rounds up to 2 pi


@piece
def task_rotation(center, X, R):
    """R(alpha) of eq. 41 into R (2 x 2), alpha = :func:`task_rotation_angle`."""
    rotation_matrix(task_rotation_angle(center, X), R)


@piece
def measured_handle(center, X, Xdot):
    """The handle's angle about X-hat_oc and its rate, as measured through the end-effector (X, X-dot)."""
    d0, d1 = X[0] - center[0], X[1] - center[1]
    return math.atan2(d1, d0), (d0 * Xdot[1] - d1 * Xdot[0]) / (d0 * d0 + d1 * d1)


@piece
def handle_torque(radius, phi, F_c):
    """r-hat F_t of eq. 46: the torque on a handle at angle phi of the force it feels, -F_c."""
    return radius * (-math.sin(phi) * -F_c[0] + math.cos(phi) * -F_c[1])


@piece
def predict_handle(center, radius, inertia, damping, dt, F_c, X, Xdot):
    """X_cm and X_cm-dot one step ahead by eq. 46, I-hat_c phi-ddot + B-hat_phi phi-dot = r-hat F_t, from
    the handle angle and rate measured through the end-effector (:func:`measured_handle`; the handle feels
    -F_c): the one-step predictor (``CrankModelConfig.one_step``, a deviation; :func:`integrate_handle`
    integrates eq. 46 as printed). Returns (X_cm x, y, X_cm-dot x, y)."""
    phi_m, phidot_m = measured_handle(center, X, Xdot)
    phidot = phidot_m + dt * (handle_torque(radius, phi_m, F_c) - damping * phidot_m) / inertia
    phi = phi_m + dt * phidot
    cs, sn = math.cos(phi), math.sin(phi)
    rp = radius * phidot
    return center[0] + radius * cs, center[1] + radius * sn, rp * -sn, rp * cs


@piece
def integrate_handle(center, radius, inertia, damping, dt, F_c, X, Xdot, handle, start):
    """X_cm and X_cm-dot by eq. 46 integrated over the motion, I-hat_c phi-hat-ddot + B-hat_phi phi-hat-dot
    = r-hat F_t (the handle feels -F_c; F_t its component along the model handle's tangent), semi-implicit
    Euler at dt. ``handle`` = (phi-hat, phi-hat-dot), updated in place: where ``start`` (the motion's first
    step) it is set to the handle angle and rate measured through the end-effector, afterwards it is driven
    by the force alone. Returns (X_cm x, y, X_cm-dot x, y) at phi-hat."""
    if start:
        handle[0], handle[1] = measured_handle(center, X, Xdot)
    else:
        handle[1] = handle[1] + dt * (handle_torque(radius, handle[0], F_c) - damping * handle[1]) / inertia
        handle[0] = handle[0] + dt * handle[1]
    cs, sn = math.cos(handle[0]), math.sin(handle[0])
    rp = radius * handle[1]
    return center[0] + radius * cs, center[1] + radius * sn, rp * -sn, rp * cs


@piece
def grasp_deflection(X_cm, X_cm_dot, X_cn, X, Xdot, R):
    """Eq. 47's task-frame grasp deflection dX = R^T (X_cm + X_cn - X) and its rate dX-dot = R^T (X_cm-dot -
    X-dot) (X_cn is a slowly learned offset, its rate is not differentiated). Returns (dX t, r, dX-dot t, r)."""
    e0, e1 = (X_cm[0] + X_cn[0]) - X[0], (X_cm[1] + X_cn[1]) - X[1]
    v0, v1 = X_cm_dot[0] - Xdot[0], X_cm_dot[1] - Xdot[1]
    return (R[0, 0] * e0 + R[1, 0] * e1, R[0, 1] * e0 + R[1, 1] * e1,
            R[0, 0] * v0 + R[1, 0] * v1, R[0, 1] * v0 + R[1, 1] * v1)


@piece
def grasp_spring(K_c, B_c, dX0, dX1, dV0, dV1, R):
    """Eq. 48 from the task-frame grasp deflection (dX, dX-dot) of eq. 47: F_c-hat = R (K_c dX + B_c dX-dot);
    K_c, B_c (2 x 2, task frame). Returns (F_x, F_y)."""
    f0 = (K_c[0, 0] * dX0 + K_c[0, 1] * dX1) + (B_c[0, 0] * dV0 + B_c[0, 1] * dV1)
    f1 = (K_c[1, 0] * dX0 + K_c[1, 1] * dX1) + (B_c[1, 0] * dV0 + B_c[1, 1] * dV1)
    return R[0, 0] * f0 + R[0, 1] * f1, R[1, 0] * f0 + R[1, 1] * f1


@piece
def grasp_force(K_c, B_c, X_cm, X_cm_dot, X_cn, X, Xdot, R):
    """Eq. 48 with the grasp deflection of eq. 47 (:func:`grasp_deflection`, :func:`grasp_spring`)."""
    dX0, dX1, dV0, dV1 = grasp_deflection(X_cm, X_cm_dot, X_cn, X, Xdot, R)
    return grasp_spring(K_c, B_c, dX0, dX1, dV0, dV1, R)


@piece
def grasp_derivatives(K_c, B_c, J, R, with_ein, K_out, B_out, M_out):
    """-dF_c-hat/dX, -dF_c-hat/dX-dot, -dF_c-hat/dX-ddot of the crank's F_c-hat (eqs. 46-48, :func:`grasp_force`)
    in the task frame, for eqs. 30 and 32, into K_out, B_out, M_out: K_c (I - J_X), B_c - K_c J_X-dot,
    -K_c J_X-ddot with J_. = R^T J[:, .] R the derivatives of the EIN's X_cn (J: 2 x 8, inputs F_c, X -
    X-hat_oc, X-dot, X-ddot) where ``with_ein``; K_c, B_c, 0 otherwise."""
    for i in range(2):
        for j in range(2):
            K_out[i, j], B_out[i, j], M_out[i, j] = K_c[i, j], B_c[i, j], 0.0
    if not with_ein:
        return
    for blk in range(3):
        a = 2 + 2 * blk  # R^T J[:, a:a + 2] R
        T00 = R[0, 0] * J[0, a] + R[1, 0] * J[1, a]
        T01 = R[0, 0] * J[0, a + 1] + R[1, 0] * J[1, a + 1]
        T10 = R[0, 1] * J[0, a] + R[1, 1] * J[1, a]
        T11 = R[0, 1] * J[0, a + 1] + R[1, 1] * J[1, a + 1]
        J00, J01 = T00 * R[0, 0] + T01 * R[1, 0], T00 * R[0, 1] + T01 * R[1, 1]
        J10, J11 = T10 * R[0, 0] + T11 * R[1, 0], T10 * R[0, 1] + T11 * R[1, 1]
        for i in range(2):
            k0, k1 = K_c[i, 0], K_c[i, 1]
            if blk == 0:  # K_c (I - J_X)
                K_out[i, 0] = k0 * (1.0 - J00) + k1 * (0.0 - J10)
                K_out[i, 1] = k0 * (0.0 - J01) + k1 * (1.0 - J11)
            elif blk == 1:  # B_c - K_c J_X-dot
                B_out[i, 0] = B_c[i, 0] - (k0 * J00 + k1 * J10)
                B_out[i, 1] = B_c[i, 1] - (k0 * J01 + k1 * J11)
            else:  # -K_c J_X-ddot
                M_out[i, 0] = -(k0 * J00 + k1 * J10)
                M_out[i, 1] = -(k0 * J01 + k1 * J11)


# The grasp of eq. 48 as the compiled step reads it: K_c and B_c, task frame (tangential, radial).
GRASP = np.dtype([("K_c", np.float64, (2, 2)), ("B_c", np.float64, (2, 2))], align=True)


class GraspModel:
    """K_c, B_c of eq. 48 (2 x 2, task frame: tangential, radial), adapted by eqs. 52-53 as matrices
    (``diagonal``: their diagonals only, a deviation), every entry (``adapt_all``, as printed) or only those
    the given model couples (non-zero initially); each entry within its bound (not printed, ``bound`` = 4): a
    diagonal entry in [0, bound x the initial maximum], an off-diagonal one within +-bound x it. They live in
    ``matrices`` (a GRASP array of one), which the compiled step reads; ``params``, the flat vector streamed to the
    controller, is K_c then B_c row-major (8 numbers), a layout that only this class knows."""

    def __init__(self, K_c: np.ndarray, B_c: np.ndarray, adapt_all: bool = True, diagonal: bool = False,
                 bound: float = 4.0):
        self.adapt_all, self.diagonal = bool(adapt_all), bool(diagonal)
        self.matrices = np.zeros(1, GRASP)
        self._flat = self.matrices.view(np.float64)  # (K_c then B_c, row-major: written in place)
        K0, B0 = np.asarray(K_c, dtype=float), np.asarray(B_c, dtype=float)
        self.K_c[:], self.B_c[:] = K0, B0
        self.coupled_K = (np.diag(K0) > 0.0).astype(float)  # the axes the given grasp is stiff along, task frame
        shape = np.eye(2) if diagonal else np.ones((2, 2))
        self._adapt_K = shape * (1.0 if adapt_all else (K0 != 0.0))
        self._adapt_B = shape * (1.0 if adapt_all else (B0 != 0.0))
        self.K_max = float(bound) * float(np.max(np.abs(K0)))  # [N/m]
        self.B_max = float(bound) * float(np.max(np.abs(B0)))  # [N s/m]
        diag = np.eye(2, dtype=bool)
        self._K_lo, self._B_lo = np.where(diag, 0.0, -self.K_max), np.where(diag, 0.0, -self.B_max)

    @property
    def K_c(self) -> np.ndarray:
        """K_c (2 x 2, task frame), a view of :attr:`matrices`."""
        return self.matrices[0]["K_c"]

    @property
    def B_c(self) -> np.ndarray:
        """B_c (2 x 2, task frame), a view of :attr:`matrices`."""
        return self.matrices[0]["B_c"]

    @property
    def params(self) -> np.ndarray:
        """K_c then B_c, row-major (8 numbers), a new array."""
        return self._flat.copy()

    def set_params(self, flat: np.ndarray) -> None:
        self._flat[:] = flat

    def copy(self) -> "GraspModel":
        """Another grasp model with these K_c, B_c, adapting the same entries within the same bounds."""
        new = GraspModel(self.K_c.copy(), self.B_c.copy(), self.adapt_all, self.diagonal)
        for name in ("coupled_K", "_adapt_K", "_adapt_B", "_K_lo", "_B_lo"):
            setattr(new, name, getattr(self, name).copy())
        new.K_max, new.B_max = self.K_max, self.B_max
        return new

    def force(self, X_cm: np.ndarray, X_cm_dot: np.ndarray, X_cn: np.ndarray, X: np.ndarray, Xdot: np.ndarray,
              R: np.ndarray) -> np.ndarray:
        """F_c-hat of eq. 48 (:func:`grasp_force`) [N]."""
        return np.array(grasp_force(self.K_c, self.B_c, X_cm, X_cm_dot, np.asarray(X_cn, dtype=float), X, Xdot, R))

    def adapt(self, err_task: np.ndarray, dX: np.ndarray, dXdot: np.ndarray, rate_k: float, rate_b: float) -> None:
        """Projected gradient steps of eqs. 52-53: dE_e/dK_c = (R^T (F-hat - F_c)) dX^T, dE_e/dB_c =
        (R^T (F-hat - F_c)) dX-dot^T (task frame), on the adapted entries, each clipped to its bound."""
        e = err_task[:, None]
        K, B = self.K_c, self.B_c
        np.clip(K - rate_k * self._adapt_K * e * dX[None, :], self._K_lo, self.K_max, out=K)
        np.clip(B - rate_b * self._adapt_B * e * dXdot[None, :], self._B_lo, self.B_max, out=B)


def crank_offsets(X_cm: np.ndarray, X_cm_dot: np.ndarray, X_cn: np.ndarray, X: np.ndarray, Xdot: np.ndarray,
                  R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`grasp_deflection` as two arrays (dX, dX-dot), task frame (for the adaptation of eqs. 52-53)."""
    d = grasp_deflection(X_cm, X_cm_dot, np.asarray(X_cn, dtype=float), X, Xdot, R)
    return np.array(d[:2]), np.array(d[2:])


def crank_learn_step(ein: MLP, grasp: GraspModel, x_in: np.ndarray, cache: tuple, F_c: np.ndarray,
                     rate_ein: float, rate_k: float, rate_b: float) -> tuple[float, np.ndarray]:
    """EIN step (eqs. 50-51) and K_c, B_c steps (eqs. 52-53) at the learner's current weights, from the
    sample's EIN inputs and ``cache`` = (X_cm, X_cm-dot, X, X-dot, R). Returns E_e (eq. 49) and F_c-hat
    (eq. 48), both before the step."""
    X_cm, X_cm_dot, X, Xdot, R = cache
    dX, dXdot = crank_offsets(X_cm, X_cm_dot, ein.output_at(x_in), X, Xdot, R)
    F_hat = np.array(grasp_spring(grasp.K_c, grasp.B_c, dX[0], dX[1], dXdot[0], dXdot[1], R))  # (the deflection once)
    err_task = R.T @ (F_hat - F_c)
    ein.descend_at(x_in, R @ (grasp.K_c.T @ err_task), rate_ein)  # dE_e/dX_cn = (F-hat - F_c)^T R K_c R^T
    grasp.adapt(err_task, dX, dXdot, rate_k, rate_b)
    return identification_energy(F_hat, F_c), F_hat


class CrankEnvironmentModel:
    """F_c-hat of the crank task (controller side): the crank model (eq. 46) plus the EIN correction of the
    handle position (eq. 47) and the grasp model K_c, B_c (eq. 48), computed in the controller's compiled
    step (step_kernel). The EIN and the grasp are trained elsewhere (:func:`crank_learn_step`) from the
    sample's inputs and cache.

    Eq. 46 is integrated over each motion from the handle measured at its start (:func:`integrate_handle`,
    as printed), or, with ``one_step`` (a deviation), used as a one-step predictor from the handle angle and
    rate measured through the end-effector each step (:func:`predict_handle`).
    """

    def __init__(self, center: np.ndarray, radius: float, inertia: float, damping: float, grasp: GraspModel,
                 ein: MLP, dt: float, one_step: bool = False):
        self.center = np.asarray(center, dtype=float)
        self.radius = float(radius)
        self.inertia = float(inertia)
        self.damping = float(damping)
        self.grasp = grasp
        self.ein = ein
        self.dt = float(dt)
        self.one_step = bool(one_step)

    def handle_angle(self, X: np.ndarray) -> float:
        d = np.asarray(X) - self.center
        return float(np.arctan2(d[1], d[0]))

    def force_with(self, ein: MLP, x_in: np.ndarray, cache: tuple) -> np.ndarray:
        """F_c-hat of eq. 48 with another EIN's X_cn (``ein``), from a step's EIN inputs and cache."""
        X_cm, X_cm_dot, X, Xdot, R = cache
        return self.grasp.force(X_cm, X_cm_dot, ein.forward(x_in), X, Xdot, R)
