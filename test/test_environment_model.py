"""Tests of impedance_learning.core.environment_model and the crank environment model (eqs. 21-26, 46-53)."""

import numpy as np
import pytest

from impedance_learning.core.crank import CrankEnvironmentModel, GraspModel, crank_learn_step
from impedance_learning.core.environment_model import (LinearEnvironment, LinearModelConfig, SurfaceEnvironmentModel,
                                                       identification_energy, linear_model_force,
                                                       surface_ein_step)
from impedance_learning.core.impedance_law import rotation
from impedance_learning.core.networks import MLP, NetworkConfig

import oracles

ENV = LinearEnvironment(np.diag([0.0, 1e4]), np.diag([0.0, 20.0]), np.diag([0.0, 0.1]))


def ein(gain=20.0, seed=0, init=0.01):
    return MLP(NetworkConfig((8, 20, 20, 2), gain, (10, 10, 0.1, 0.1, 0.2, 0.2, 2, 2), init_range=init),
               np.random.default_rng(seed))


def test_linear_model_is_eq_22():
    """F_cm = K dX_o + B dX_o-dot + M dX_o-ddot in y, 0 in x (1e-12)."""
    f = linear_model_force(ENV, np.array([0.3, 1e-3]), np.array([0.1, 0.01]), np.array([2.0, -1.0]))
    assert f == pytest.approx([0.0, 1e4 * 1e-3 + 20 * 0.01 + 0.1 * -1.0], abs=1e-12)


def test_the_clamp_of_eq_22_is_an_option():
    """A surface cannot pull: with the clamp (default) F_cm's spring and viscous part is >= 0 along the stiff
    axis; without it (surface_model.clamp: false) eq. 22 as printed, a pull of -K 1 mm - B 0.01 m/s."""
    args = (np.array([0.3, -1e-3]), np.array([0.1, -0.01]), np.zeros(2))
    assert linear_model_force(ENV, *args) == pytest.approx([0.0, 0.0], abs=1e-12)
    loose = LinearEnvironment(ENV.K, ENV.B, ENV.M, clamp=False)
    assert linear_model_force(loose, *args) == pytest.approx([0.0, -1e4 * 1e-3 - 20 * 0.01], abs=1e-12)
    assert LinearModelConfig(clamp=False).environment().clamped.tolist() == [False, False]
    assert LinearModelConfig().environment().clamped.tolist() == [False, True]


def test_the_given_models_force_and_derivatives_equal_the_oracles():
    """given_model_force (eq. 22, clamped where stiff) and surface_derivatives (compiled) against
    test/oracles.py on 100 random full models, deflections and EIN derivatives (1e-12 of the scale)."""
    from impedance_learning.core import environment_model as em

    rng = np.random.default_rng(14)
    for k in range(100):
        K, B, M = (rng.normal(size=(2, 2)) * s for s in (1e4, 20.0, 0.1))
        stiff = rng.uniform(size=2) < 0.5
        dXo, v, a = rng.normal(size=2) * 1e-3, rng.normal(size=2) * 0.1, rng.normal(size=2)
        got = em.given_model_force(K, B, M, stiff, dXo, v, a)
        want = oracles.given_model_force(K, B, M, stiff, dXo, v, a)
        assert np.allclose(got, want, rtol=1e-12, atol=1e-12 * np.abs(K).max())
        J, with_ein = rng.normal(size=(2, 8)), bool(k % 2)
        out = [np.empty((2, 2)) for _ in range(3)]
        em.surface_derivatives(K, B, M, J, with_ein, *out)
        for g, w, blk in zip(out, (K, B, M), (2, 4, 6)):
            assert np.array_equal(g, w - J[:, blk:blk + 2] if with_ein else w)


def test_contact_onset_records_equilibrium_position():
    """X_o^e is the end-point position at the first step with |F_c| above the threshold."""
    m = SurfaceEnvironmentModel(ENV, ein(), 0.05, np.zeros(2))
    assert not m.update_contact(np.array([0.0, 0.01]), np.array([0.0, -0.08]))
    assert m.update_contact(np.array([0.0, 0.2]), np.array([0.01, -0.09]))
    m.update_contact(np.array([0.0, 3.0]), np.array([0.02, -0.0905]))
    assert np.array_equal(m.X_e, [0.01, -0.09]) and m.onsets == 1 and m.steps_in_contact == 1


def test_force_loop_gate_follows_model_penetration():
    """expects_contact is True only where the planned X_d lies below the recorded surface point."""
    m = SurfaceEnvironmentModel(ENV, ein(), 0.05, np.zeros(2))
    m.update_contact(np.array([0.0, 1.0]), np.array([0.0, -0.09]))
    assert m.expects_contact(np.array([0.5, -0.095])) and not m.expects_contact(np.array([0.0, -0.085]))


def test_estimate_is_zero_out_of_contact():
    """Out of contact F_c-hat = 0 (no environment model applies)."""
    m = SurfaceEnvironmentModel(ENV, ein(), 0.05, np.zeros(2))
    F_hat, _, F_cm = m.estimate(np.zeros(2), np.zeros(2), np.zeros(2), np.zeros(2))
    assert np.array_equal(F_hat, np.zeros(2)) and np.array_equal(F_cm, np.zeros(2))


def test_ein_learning_reduces_identification_error():
    """Repeated EIN steps (eqs. 25-26) on one sample cut E_e by > 100x."""
    m = SurfaceEnvironmentModel(ENV, ein(), 0.05, np.zeros(2))
    X = np.array([-0.05, -0.092])
    m.update_contact(np.array([0.0, 1.0]), np.array([-0.05, -0.09]))
    F_c = np.array([0.0, 4.0])  # the "real" environment differs from the model's 20 N
    F_hat, x_in, F_cm = m.estimate(F_c, X, np.zeros(2), np.zeros(2))
    E0 = identification_energy(F_hat, F_c)
    assert F_cm[1] == pytest.approx(20.0)
    for _ in range(300):
        _, x_in, F_cm = m.estimate(F_c, X, np.zeros(2), np.zeros(2))
        surface_ein_step(m.ein, x_in, F_cm, F_c, 1e-3)
    assert identification_energy(m.estimate(F_c, X, np.zeros(2), np.zeros(2))[0], F_c) < E0 / 100


def test_ein_step_on_a_copy_equals_step_on_the_original():
    """surface_ein_step recomputes F_c-hat at the learner's weights: on an identical copy it gives the same
    E_e and the same new weights as on the controller's own network."""
    m = SurfaceEnvironmentModel(ENV, ein(init=0.3), 0.05, np.zeros(2))
    m.update_contact(np.array([0.0, 1.0]), np.array([-0.05, -0.09]))
    twin = ein(init=0.3)
    F_c, X = np.array([0.0, 4.0]), np.array([-0.05, -0.092])
    _, x_in, F_cm = m.estimate(F_c, X, np.zeros(2), np.zeros(2))
    (E_twin, F_twin), (E, F) = surface_ein_step(twin, x_in.copy(), F_cm, F_c, 1e-3), surface_ein_step(
        m.ein, x_in, F_cm, F_c, 1e-3)
    assert E_twin == E and np.array_equal(F_twin, F)
    assert np.array_equal(F, m.estimate(F_c, X, np.zeros(2), np.zeros(2))[0]) is False  # the step changed it
    assert np.array_equal(twin.params, m.ein.params)


def make_crank(seed=0, K_t=300.0):
    return CrankEnvironmentModel(np.array([0.2, 0.0]), 0.2, 0.066, 0.0,
                                 GraspModel(np.diag([K_t, 1e4]), np.diag([2.0, 20.0])),
                                 ein(gain=0.005, seed=seed, init=0.3), 1e-3)


def crank_estimate(cm, F_c, X, Xdot, Xddot, R):
    """(F_c-hat, EIN inputs, cache) of one crank sample, as the compiled step makes them (the handle by
    eq. 46 one step ahead)."""
    from impedance_learning.core import crank
    from impedance_learning.core.environment_model import ein_inputs

    x0, x1, v0, v1 = crank.predict_handle(cm.center, cm.radius, cm.inertia, cm.damping, cm.dt, F_c, X, Xdot)
    X_cm, X_cm_dot = np.array([x0, x1]), np.array([v0, v1])
    x_in = ein_inputs(F_c, X, Xdot, Xddot, cm.center)
    return cm.grasp.force(X_cm, X_cm_dot, cm.ein.forward(x_in), X, Xdot, R), x_in, (X_cm, X_cm_dot, X, Xdot, R)


def crank_learn(cm, x_in, cache, F_c, rate_ein, rate_k, rate_b):
    return crank_learn_step(cm.ein, cm.grasp, x_in, cache, F_c, rate_ein, rate_k, rate_b)


def crank_sample():
    X = np.array([0.2, 0.0]) + 0.2005 * np.array([np.cos(4.0), np.sin(4.0)])
    return np.array([1.0, 3.0]), X, np.array([0.1, -0.2]), np.array([0.5, 0.3]), rotation(1.3)


def test_crank_ein_gradient_matches_finite_differences():
    """The EIN step of eqs. 50-51 equals -rate * dE_e/dw from finite differences (1e-5 rel)."""
    F_c, X, V, A, R = crank_sample()
    cm = make_crank()
    F_hat, x_in, cache = crank_estimate(cm, F_c, X, V, A, R)
    p0 = cm.ein.params.copy()
    crank_learn(cm, x_in, cache, F_c, 1.0, 0.0, 0.0)
    step = cm.ein.params - p0

    def E(p):
        c = make_crank()
        c.ein.params[:] = p
        return identification_energy(crank_estimate(c, F_c, X, V, A, R)[0], F_c)

    # E_e carries K_c (1e4 N/m) times the rounding of the grasp deflection, about 1e-12 of noise: central
    # differences over 1e-6 turn that into up to 7e-7 of error, over 1e-5 into 1e-7 (truncation as small)
    h = 1e-5
    grad = np.zeros_like(p0)
    for i in range(p0.size):
        e = np.zeros_like(p0)
        e[i] = h
        grad[i] = (E(p0 + e) - E(p0 - e)) / (2 * h)
    assert np.allclose(step, -grad, rtol=1e-5, atol=1e-9 * np.abs(grad).max())


def test_crank_grasp_steps_are_the_gradient_of_eqs_52_53():
    """Delta K_c and Delta B_c (eqs. 52-53) are -rate * dE_e/dK_c and -rate * dE_e/dB_c, every entry of
    the full matrices (finite differences, 1e-5 rel), as printed."""
    F_c, X, V, A, R = crank_sample()
    cm = make_crank()
    _, x_in, cache = crank_estimate(cm, F_c, X, V, A, R)
    p0 = cm.grasp.params
    rates = np.array([1e-3] * 4 + [2e-4] * 4)
    crank_learn(cm, x_in, cache, F_c, 0.0, 1e-3, 2e-4)
    step = cm.grasp.params - p0

    def E(p):
        c = make_crank()
        c.grasp.set_params(p)
        return identification_energy(crank_estimate(c, F_c, X, V, A, R)[0], F_c)

    grad = np.array([(E(p0 + h * e) - E(p0 - h * e)) / (2 * h)
                     for e, h in zip(np.eye(8), [1e-3] * 4 + [1e-4] * 4)])
    assert np.all(grad != 0.0)
    assert np.allclose(step, -rates * grad, rtol=1e-5, atol=1e-12)


def test_a_grasp_adapted_where_coupled_keeps_its_uncoupled_entries():
    """adapt_all false (a deviation): only the entries non-zero initially move; diagonal (a deviation):
    the off-diagonal entries stay 0 whatever the gradient."""
    F_c, X, V, A, R = crank_sample()
    for adapt_all, diagonal in ((False, True), (False, False), (True, True)):
        cm = CrankEnvironmentModel(np.array([0.2, 0.0]), 0.2, 0.066, 0.0,
                                   GraspModel(np.diag([100.0 * adapt_all, 1e4]), np.diag([1.0 * adapt_all, 20.0]),
                                              adapt_all, diagonal),  # (tangential > 0: off their bound)
                                   ein(gain=0.005, init=0.3), 1e-3)
        _, x_in, cache = crank_estimate(cm, F_c, X, V, A, R)
        before = cm.grasp.params
        crank_learn(cm, x_in, cache, F_c, 0.0, 1e-3, 1e-3)
        moved = cm.grasp.params != before
        want = np.zeros(8, bool)
        want[[3, 7]] = True  # K_r, B_r
        if adapt_all:
            want[[0, 4]] = True
        assert np.array_equal(moved, want), (adapt_all, diagonal, moved)