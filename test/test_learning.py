"""Tests of impedance_learning.core.learning: each rule against finite differences of its energy under the
paper's approximations (eqs. 19-20, 30, 32)."""

import numpy as np
import pytest

from impedance_learning.core.impedance_law import rotation
from impedance_learning.core import learning
from impedance_learning.core.learning import (force_energy, force_output_gradient, scheduled_rate, tracking_energy,
                                              tracking_output_gradients)

import oracles

DT = 1e-3
RNG = np.random.default_rng(3)


def force_sensitivity(K, B, M, dt):
    """learning.force_sensitivity as a new array."""
    S = np.empty((2, 2))
    learning.force_sensitivity(np.asarray(K, float), np.asarray(B, float), np.asarray(M, float), dt, S)
    return S


def trajectory_modification(force_error, O_p, O_v, K, B, dt, rate, R=None, axes=None):
    """learning.trajectory_modification as (Delta X_d, Delta X_d-dot); None: the world frame, every axis."""
    m0, m1, n0, n1 = learning.trajectory_modification(
        np.asarray(force_error, float), np.asarray(O_p, float), np.asarray(O_v, float), np.asarray(K, float),
        np.asarray(B, float), dt, rate, np.ones(2) if axes is None else np.asarray(axes, float),
        np.eye(2) if R is None else R)
    return np.array([m0, m1]), np.array([n0, n1])


def fd(f, x, eps=1e-7):
    g = np.zeros_like(x)
    for i in range(x.size):
        e = np.zeros_like(x)
        e.flat[i] = eps
        g.flat[i] = (f(x + e) - f(x - e)) / (2 * eps)
    return g


def test_tracking_gradient_matches_linearised_plant():
    """dE_t/dO_p equals d/dO_p of E_t(X + dt^2 F_p(O_p)) at the current sample (eqs. 17, 19; 1e-6 rel)."""
    dX, dXdot = RNG.normal(size=2) * 0.01, RNG.normal(size=2) * 0.05
    g_p, g_v = tracking_output_gradients(dX, dXdot, DT)
    O0 = RNG.normal(size=4)

    def Ep(O):  # X moves by dt^2 * F_p: dX shrinks by dt^2 O dX (linearised about O0)
        return tracking_energy(dX - DT * DT * (O - O0).reshape(2, 2) @ dX, dXdot)

    def Ev(O):
        return tracking_energy(dX, dXdot - DT * (O - O0).reshape(2, 2) @ dXdot)

    # E is quadratic in O, so central differences are exact for any step: use a large one (round-off)
    assert np.allclose(g_p, fd(Ep, O0, eps=10.0), rtol=1e-6, atol=0)
    assert np.allclose(g_v, fd(Ev, O0, eps=1.0), rtol=1e-6, atol=0)


def test_tracking_gradient_grows_diagonal_gains():
    """Descending dE_t/dO makes the diagonal gains grow (Fig. 8)."""
    g_p, g_v = tracking_output_gradients(np.array([0.01, -0.02]), np.array([0.1, 0.05]), DT)
    assert -g_p[0] > 0 and -g_p[3] > 0 and -g_v[0] > 0 and -g_v[3] > 0


@pytest.mark.parametrize("coupled", [False, True])
def test_force_sensitivity_is_the_given_models_response_to_the_force_control_input(coupled):
    """S = -dF_c-hat/dF_f (eq. 30): F_f moves X by dt^2 dF_f, X-dot by dt dF_f and X-ddot by dF_f (the
    paper's approximations), and F_c-hat = F_cm of eq. 22 (linear_model_force about X_o^e) responds; S
    against central finite differences of that response (1e-9 relative), for the paper's diagonal
    K_c, B_c, M_c and for full matrices (the model in contact: no clamping active)."""
    from impedance_learning.core.environment_model import LinearEnvironment, linear_model_force

    if coupled:
        K = np.array([[300.0, 50.0], [-40.0, 1e4]])
        B, M = np.array([[2.0, 0.5], [0.3, 20.0]]), np.array([[0.05, 0.01], [0.0, 0.1]])
    else:
        K, B, M = np.diag([0.0, 1e4]), np.diag([0.0, 20.0]), np.diag([0.0, 0.1])
    env = LinearEnvironment(K, B, M)
    X_e, X = np.array([0.0, -0.09]), np.array([-0.002, -0.0905])  # into the model along both axes
    Xdot, Xddot = np.array([0.1, -0.02]), np.array([0.3, 0.1])

    def F_hat(dF_f):  # the model's estimate after the control input changed by dF_f
        return linear_model_force(env, X_e - (X + DT * DT * dF_f), -(Xdot + DT * dF_f), -(Xddot + dF_f))

    eps = 1e-3
    numeric = np.column_stack([(F_hat(eps * e) - F_hat(-eps * e)) / (2 * eps) for e in np.eye(2)])
    S = force_sensitivity(K, B, M, DT)
    assert np.allclose(S, -numeric, rtol=1e-9, atol=1e-12), (S, -numeric)


@pytest.mark.parametrize("alpha", [0.0, 1.1])
def test_force_gradient_matches_linearised_environment(alpha):
    """dE_f/dO_f equals d/dO_f of E_f with F_c-hat moved by -R S R^T dF_f (eq. 30; 1e-6 rel), any rotation."""
    R = rotation(alpha)
    K, B, M = np.diag([0.0, 1e4]), np.diag([0.0, 20.0]), np.diag([0.0, 0.1])
    S = force_sensitivity(K, B, M, DT)
    eps0 = RNG.normal(size=2) * 5
    O0 = RNG.normal(size=4)
    grad = force_output_gradient(eps0, S)

    def E(O):
        dF_f = -R @ ((O - O0).reshape(2, 2) @ eps0)  # change of F_f (eq. 27) for the fixed error
        F_hat_change = -(R @ S @ R.T) @ dF_f  # dF_c-hat = dF_c-hat/dX dt^2 + ... (eq. 30)
        return force_energy(eps0 - R.T @ F_hat_change)

    assert np.allclose(grad, fd(E, O0), rtol=1e-6, atol=1e-12)


def test_trajectory_modification_matches_gradient():
    """Delta X_d = -eta dE_f/dX_d with E_f through F_t (eq. 32; 1e-6 rel)."""
    R = rotation(0.4)
    K, B = np.diag([300.0, 1e4]), np.diag([1.0, 20.0])
    O_p, O_v = RNG.normal(size=(2, 2)) * 50, RNG.normal(size=(2, 2)) * 50
    eps0 = np.array([0.5, -3.0])
    dXd, _ = trajectory_modification(eps0, O_p, O_v, K, B, DT, 1.0, R)

    def E(Xd):  # F_t changes by R O_p R^T dXd, X by dt^2 of that, F_c-hat by -R K R^T dX
        dF_t = R @ O_p @ R.T @ Xd
        return force_energy(eps0 - R.T @ (-(R @ K @ R.T) @ (DT * DT * dF_t)))

    assert np.allclose(dXd, -fd(E, np.zeros(2)), rtol=1e-6, atol=1e-14)


def test_too_large_force_moves_virtual_trajectory_away_from_surface():
    """F_c-hat above F_d (eps_y < 0) lifts X_d (+y, away from the floor), as in Fig. 12."""
    dXd, _ = trajectory_modification(np.array([0.0, -10.0]), 50 * np.eye(2), 50 * np.eye(2),
                                     np.diag([0.0, 1e4]), np.diag([0.0, 20.0]), DT, 1e-3)
    assert dXd[1] > 0 and dXd[0] == 0


def test_the_compiled_pieces_equal_the_oracles():
    """force_sensitivity and trajectory_modification (compiled) against test/oracles.py's numpy readings,
    on 100 random models, gains, errors, rotations and axis masks (1e-12 of the scale)."""
    rng = np.random.default_rng(12)
    for k in range(100):
        K, B, M, O_p, O_v = (rng.normal(size=(2, 2)) * s for s in (1e4, 20.0, 0.1, 50.0, 50.0))
        assert np.allclose(force_sensitivity(K, B, M, DT), oracles.force_sensitivity(K, B, M, DT), rtol=1e-12,
                           atol=1e-12)
        eps, R = rng.normal(size=2) * 5, None if k % 2 else rotation(rng.uniform(0, 2 * np.pi))
        axes = None if k % 3 else np.array([0.0, 1.0])
        got = trajectory_modification(eps, O_p, O_v, K, B, DT, 0.01, R, axes)
        want = oracles.trajectory_modification(eps, O_p, O_v, K, B, DT, 0.01, R, axes)
        for g, w in zip(got, want):
            assert np.allclose(g, w, rtol=1e-12, atol=1e-12 * max(np.abs(w).max(), 1e-30))


def test_scheduled_rate_eqs_33_34():
    """eta = eta_max / (1 + p E_e): eta_max at E_e = 0, halved at E_e = 1/p."""
    assert scheduled_rate(0.01, 10.0, 0.0) == 0.01
    assert scheduled_rate(0.01, 10.0, 0.1) == pytest.approx(0.005)
