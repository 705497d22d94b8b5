"""Learning rules as functions of the current sample: gradients of E_t, E_f with respect to the network
outputs (the back-propagation through the networks is :meth:`MLP.gradient`), the desired-trajectory
modification and the time-varying rates. Sign convention: dX = X_d - X (docs/method.md).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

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


def force_sensitivity(K_c: np.ndarray, B_c: np.ndarray, M_c: np.ndarray, dt: float) -> np.ndarray:
    """S = -(dF_c-hat/dF_f) = K_c dt^2 + B_c dt + M_c (eq. 30 with dX/dF_f ~ dt^2, dX-dot/dF_f ~ dt,
    dX-ddot/dF_f = I and the derivatives of the linear model of eq. 22), (l, l), task frame."""
    return K_c * (dt * dt) + B_c * dt + M_c


def force_output_gradient(force_error: np.ndarray, S: np.ndarray) -> np.ndarray:
    """dE_f/dO_f (eq. 30), (l*l,) row-major, task frame.

    dE_f/dF_c-hat = -eps^T (eps = F_d - R^T F_c-hat), dF_c-hat/dF_f = -R S R^T, dF_f/dO_f,ij = -R e_i eps_j
    (eq. 27): dE_f/dO_f,ij = -(S eps)_i eps_j.
    """
    return -np.outer(S @ force_error, force_error).ravel()


def trajectory_modification(force_error: np.ndarray, O_p: np.ndarray, O_v: np.ndarray, K_c: np.ndarray,
                            B_c: np.ndarray, dt: float, rate: float, R: np.ndarray | None = None,
                            axes: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Delta X_d and Delta X_d-dot, world frame (eqs. 31-32, the path through F_t as in docs/method.md).

    dE_f/dX_d = dE_f/dF_c-hat dF_c-hat/dX dX/dF_t dF_t/dX_d = eps^T K_c O_p R^T dt^2, so
    Delta X_d = -rate R O_p^T K_c eps dt^2; likewise Delta X_d-dot = -rate R O_v^T B_c eps dt. ``axes``, a
    task-frame mask (a deviation, docs/method.md), keeps only those components.
    """
    dXd = -rate * (dt * dt) * (O_p.T @ (K_c @ force_error))
    dXd_dot = -rate * dt * (O_v.T @ (B_c @ force_error))
    if axes is not None:
        dXd, dXd_dot = dXd * axes, dXd_dot * axes
    if R is not None:
        dXd, dXd_dot = R @ dXd, R @ dXd_dot
    return dXd, dXd_dot


def scheduled_rate(rate_max: float, p: float, E_e: float) -> float:
    """eta(t) = eta^MAX / (1 + p E_e(t)) (eqs. 33, 34)."""
    return rate_max / (1.0 + p * E_e)
