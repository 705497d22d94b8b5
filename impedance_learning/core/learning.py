"""Learning rules as functions of the current sample: gradients of E_t, E_f with respect to the network
outputs (the back-propagation through the networks is :meth:`MLP.gradient`), the desired-trajectory
modification and the time-varying rates. Sign convention: dX = X_d - X (docs/method.md).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .compiled import piece
from .settings import setting


@dataclass(frozen=True)
class LearningRates:
    """Learning rates of sections 5.1.1, 5.1.2 and 5.2.3 (docs/method.md); scenario section ``rates``."""

    eta_p: float = setting(13_000.0, "PCN learning rate eta_p (eq. 15; section 5.1.1)", low=0.0)
    eta_v: float = setting(15.0, "VCN learning rate eta_v (eq. 16; section 5.1.1)", low=0.0)
    eta_f_max: float = setting(1e-4, "FCN rate eta_f^MAX in contact (eqs. 29, 33; section 5.1.2)", low=0.0)
    eta_d_max: float = setting(0.01, "virtual-trajectory rate eta_d^MAX in contact (eqs. 31, 34; section 5.1.2)",
                               low=0.0)
    eta_e: float = setting(1e-3, "surface EIN rate eta_e (eq. 25; section 5.1.2)", low=0.0)
    p: float = setting(10.0, "p of eqs. 33-34: the rates fall as E_e grows", "1/N^2", low=0.0)
    eta_f_max_crank: float = setting(5e-3, "FCN rate eta_f^MAX on the crank (eq. 33; section 5.2.3)", low=0.0)
    eta_d_max_crank: float = setting(0.01, "virtual-trajectory rate eta_d^MAX on the crank (eq. 34; section "
                                     "5.2.3)", low=0.0)
    eta_e_crank: float = setting(1e-4, "crank EIN rate eta_e (eq. 50; section 5.2.3)", low=0.0)
    eta_kc: float = setting(100.0, "grasp stiffness rate eta_kc (eq. 52; section 5.2.3)", low=0.0)
    eta_bc: float = setting(50.0, "grasp viscosity rate eta_bc (eq. 52's B_c twin; section 5.2.3)", low=0.0)


def tracking_energy(dX: np.ndarray, dXdot: np.ndarray) -> float:
    """E_t = 1/2 dX^T dX + 1/2 dX-dot^T dX-dot (eq. 14) [m^2 + m^2/s^2]."""
    return 0.5 * float(dX @ dX + dXdot @ dXdot)


def tracking_output_gradients(dX: np.ndarray, dXdot: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """dE_t/dO_p and dE_t/dO_v (eqs. 17-20), each (l*l,) row-major.

    dE_t/dX = -dX^T (dX = X_d - X), dX/dF_p ~ dt^2 I (eq. 19), dX-dot/dF_v ~ dt I (eq. 20),
    dF_p,i/dO_p,ij = dX_j (eq. 13): dE_t/dO_p,ij = -dt^2 dX_i dX_j, dE_t/dO_v,ij = -dt dX-dot_i dX-dot_j.
    """
    return -(dt * dt) * np.outer(dX, dX).ravel(), -dt * np.outer(dXdot, dXdot).ravel()


def force_energy(force_error: np.ndarray) -> float:
    """E_f = 1/2 (F_d - R^T F_c-hat)^T (F_d - R^T F_c-hat) (eqs. 28, 45) [N^2]."""
    return 0.5 * float(force_error @ force_error)


@piece
def force_sensitivity(K_c, B_c, M_c, dt, S):
    """S = -(dF_c-hat/dF_f) = K_c dt^2 + B_c dt + M_c (eq. 30 with dX/dF_f ~ dt^2, dX-dot/dF_f ~ dt,
    dX-ddot/dF_f = I and -dF_c-hat/d(X, X-dot, X-ddot) = K_c, B_c, M_c), into S (l, l), task frame."""
    for i in range(2):
        for j in range(2):
            S[i, j] = K_c[i, j] * (dt * dt) + B_c[i, j] * dt + M_c[i, j]


def force_output_gradient(force_error: np.ndarray, S: np.ndarray) -> np.ndarray:
    """dE_f/dO_f (eq. 30), (l*l,) row-major, task frame.

    dE_f/dF_c-hat = -eps^T (eps = F_d - R^T F_c-hat), dF_c-hat/dF_f = -R S R^T, dF_f/dO_f,ij = -R e_i eps_j
    (eq. 27): dE_f/dO_f,ij = -(S eps)_i eps_j.
    """
    return -np.outer(S @ force_error, force_error).ravel()


@piece
def trajectory_modification(force_error, O_p, O_v, K_c, B_c, dt, rate, axes, R):
    """Delta X_d and Delta X_d-dot, world frame, as (Delta X_d x, y, Delta X_d-dot x, y) (eqs. 31-32, the
    path through F_t as in docs/method.md).

    dE_f/dX_d = dE_f/dF_c-hat dF_c-hat/dX dX/dF_t dF_t/dX_d = eps^T K_c O_p R^T dt^2, so
    Delta X_d = -rate R O_p^T K_c eps dt^2; likewise Delta X_d-dot = -rate R O_v^T B_c eps dt. ``axes``, a
    task-frame mask (ones: every axis, as printed; otherwise a deviation, docs/method.md), keeps only those
    components. R: the task frame's rotation (the identity in the world frame).
    """
    e0, e1 = force_error[0], force_error[1]
    k0, k1 = K_c[0, 0] * e0 + K_c[0, 1] * e1, K_c[1, 0] * e0 + K_c[1, 1] * e1
    b0, b1 = B_c[0, 0] * e0 + B_c[0, 1] * e1, B_c[1, 0] * e0 + B_c[1, 1] * e1
    sp, sv = -rate * (dt * dt), -rate * dt
    m0, m1 = sp * (O_p[0, 0] * k0 + O_p[1, 0] * k1), sp * (O_p[0, 1] * k0 + O_p[1, 1] * k1)
    n0, n1 = sv * (O_v[0, 0] * b0 + O_v[1, 0] * b1), sv * (O_v[0, 1] * b0 + O_v[1, 1] * b1)
    m0, m1, n0, n1 = m0 * axes[0], m1 * axes[1], n0 * axes[0], n1 * axes[1]
    return (R[0, 0] * m0 + R[0, 1] * m1, R[1, 0] * m0 + R[1, 1] * m1,
            R[0, 0] * n0 + R[0, 1] * n1, R[1, 0] * n0 + R[1, 1] * n1)


@piece
def scheduled_rate(rate_max, p, E_e):
    """eta(t) = eta^MAX / (1 + p E_e(t)) (eqs. 33, 34)."""
    return rate_max / (1.0 + p * E_e)
