"""The impedance control law in operational space (section 3): eqs. 4-8, 13, 27 and the rotated form 44.

Sign convention (docs/method.md): dX = X_d - X and dX-dot = X_d-dot - X-dot throughout, which is the only
reading under which eqs. 6-8 follow from eq. 3 and the learned diagonal gains come out positive (Fig. 8).
Redundancy (m = 4 > l = 2) is resolved with a dynamically consistent null-space term (instead of the
multi-point impedance control of refs. [12, 13]): tau_0 is projected with N^T = I - J^T Jbar^T,
Jbar = M-hat^-1 J^T M_x, and J M-hat^-1 N^T = 0, so it cannot change the end-point dynamics X-ddot = F_act
when M-hat = M.
"""

from __future__ import annotations

import math

import numpy as np

from .compiled import piece
from .errors import SingularityError
from .loading import LazyModule

kernels = LazyModule("impedance_learning.core.kernels", globals(), "kernels")  # the compiled passes, on first use

MAX_COND = 1e8  # a larger cond(J M^-1 J^T) is a kinematic singularity


@piece
def rotation_matrix(alpha, R):
    """R(alpha) of eqs. 41 and 44 into R (2 x 2)."""
    R[0, 0], R[1, 0] = math.cos(alpha), math.sin(alpha)
    R[0, 1], R[1, 1] = -R[1, 0], R[0, 0]


def rotation(alpha: float) -> np.ndarray:
    """R(alpha) of eqs. 41 and 44 (:func:`rotation_matrix`), a new (2, 2) array."""
    R = np.empty((2, 2))
    rotation_matrix(float(alpha), R)
    return R


@piece
def passive_gain(O, kept, out):
    """The safety check of each step on one rendered gain matrix (M^-1 K, M^-1 B or M^-1, 2 x 2): a
    non-finite matrix O is replaced by ``kept`` (the last one rendered); a matrix whose symmetric part has
    a negative eigenvalue lambda_min (a stiffness or damping that could inject energy, x^T O x < 0 for some
    x) is shifted by -lambda_min I, the smallest change that makes x^T O x >= 0 for every x. The matrix to
    render goes to ``out`` and becomes ``kept``. Returns 0 (as it is), 1 (shifted) or 2 (the fallback)."""
    if not (math.isfinite(O[0, 0]) and math.isfinite(O[0, 1]) and math.isfinite(O[1, 0])
            and math.isfinite(O[1, 1])):
        for i in range(2):
            for j in range(2):
                out[i, j] = kept[i, j]
        return 2
    b = 0.5 * (O[0, 1] + O[1, 0])
    lam_min = 0.5 * (O[0, 0] + O[1, 1]) - math.hypot(0.5 * (O[0, 0] - O[1, 1]), b)  # of the symmetric part
    shift, what = 0.0, 0
    if lam_min < 0.0:
        shift, what = -lam_min, 1
    out[0, 0], out[0, 1], out[1, 0], out[1, 1] = O[0, 0] + shift, O[0, 1], O[1, 0], O[1, 1] + shift
    for i in range(2):
        for j in range(2):
            kept[i, j] = out[i, j]
    return what


@piece
def impedance_force(O_p, O_v, O_f, dX, dXdot, Xd_ddot, force_error, R):
    """F_act = F_t + F_f + X_d-ddot (eqs. 6, 13, 27; rotated as in eq. 44), (F_x, F_y).

    O_p, O_v, O_f: (2, 2) task-frame gain matrices M^-1 K, M^-1 B, M^-1 (network outputs, eqs. 10-12).
    dX, dXdot: X_d - X, X_d-dot - X-dot in the world frame. force_error: F_d - R^T F_c-hat in the task frame
    (eq. 27/45), zeros in free motion (no force loop). R: the task frame's rotation (the identity in the
    world frame, which leaves every product exact).
    F_t = R O_p R^T dX + R O_v R^T dX-dot (eq. 7); F_f = -R O_f (F_d - R^T F_c-hat) (eqs. 8, 27, 44).
    """
    a0, a1 = R[0, 0] * dX[0] + R[1, 0] * dX[1], R[0, 1] * dX[0] + R[1, 1] * dX[1]
    b0, b1 = R[0, 0] * dXdot[0] + R[1, 0] * dXdot[1], R[0, 1] * dXdot[0] + R[1, 1] * dXdot[1]
    t0 = (O_p[0, 0] * a0 + O_p[0, 1] * a1) + (O_v[0, 0] * b0 + O_v[0, 1] * b1)
    t1 = (O_p[1, 0] * a0 + O_p[1, 1] * a1) + (O_v[1, 0] * b0 + O_v[1, 1] * b1)
    e0, e1 = force_error[0], force_error[1]
    g0, g1 = O_f[0, 0] * e0 + O_f[0, 1] * e1, O_f[1, 0] * e0 + O_f[1, 1] * e1
    F0 = (R[0, 0] * t0 + R[0, 1] * t1) - (R[0, 0] * g0 + R[0, 1] * g1) + Xd_ddot[0]
    F1 = (R[1, 0] * t0 + R[1, 1] * t1) - (R[1, 0] * g0 + R[1, 1] * g1) + Xd_ddot[1]
    return F0, F1


def operational_space_torque(M_hat: np.ndarray, h_hat: np.ndarray, J: np.ndarray, Jdot_qdot: np.ndarray,
                             F_act: np.ndarray, F_c: np.ndarray, tau_null: np.ndarray | None = None,
                             M_hat_inv: np.ndarray | None = None) -> np.ndarray:
    """Joint torque of eq. 4 plus a null-space term.

    tau = (M-hat^-1 J^T M_x J)^T h-hat - J^T F_c + J^T M_x (F_act - J-dot theta-dot) + N^T tau_0, with
    M_x = (J M-hat^-1 J^T)^-1 and N^T = I - J^T Jbar^T. With M-hat = M, h-hat = h this yields X-ddot = F_act
    (eq. 5) whatever tau_0 is. Computed by kernels.operational_space_torque (one compiled call; the
    matrices above are formed there element by element).
    """
    M_inv = np.linalg.inv(M_hat) if M_hat_inv is None else M_hat_inv
    use_null = tau_null is not None
    tau, ok = kernels.operational_space_torque(M_inv, J, h_hat, Jdot_qdot, F_act, F_c,
                                               tau_null if use_null else h_hat, use_null, MAX_COND)
    if not ok:
        raise SingularityError("J M^-1 J^T is singular: the arm is at a kinematic singularity")
    return tau


def null_space_projection(M_hat: np.ndarray, J: np.ndarray, tau_0: np.ndarray) -> np.ndarray:
    """N^T tau_0 = (I - J^T Jbar^T) tau_0 with Jbar = M-hat^-1 J^T M_x (dynamically consistent)."""
    Minv = np.linalg.inv(M_hat)
    Jbar_T = np.linalg.solve(J @ Minv @ J.T, J @ Minv)
    return tau_0 - J.T @ (Jbar_T @ tau_0)


def null_space_posture(q: np.ndarray, qdot: np.ndarray, q_rest: np.ndarray, h_hat: np.ndarray,
                       stiffness: float, damping: float) -> np.ndarray:
    """tau_0 for the null space: compensate the rest of h-hat, pull towards q_rest, damp joint motion [N m]."""
    return h_hat - stiffness * (q - q_rest) - damping * qdot
