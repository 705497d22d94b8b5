"""Tests of impedance_learning.core.crank."""

import numpy as np
import pytest

from impedance_learning.core.crank import (CrankCenterEstimator, EstimatorConfig, GraspModel, fit_circle, handle_path,
                                           intersect_normals, refit_geometry, task_rotation_angle)
from impedance_learning.core.errors import InputError
from impedance_learning.core.impedance_law import rotation

import oracles


def circle_samples(center, r, phi0, omega, n, dt=1e-3):
    for k in range(n):
        phi = phi0 + omega * k * dt
        yield (np.array(center) + r * np.array([np.cos(phi), np.sin(phi)]),
               r * omega * np.array([-np.sin(phi), np.cos(phi)]))


def test_intersection_recovers_centre_and_radius():
    """Two exact samples of a circle give X_oc and r to 1e-12 (eqs. 38-40)."""
    (Xa, Va), = list(circle_samples((0.2, 0.0), 0.2, 1.0, 1.0, 1))
    (Xb, Vb), = list(circle_samples((0.2, 0.0), 0.2, 2.0, 1.0, 1))
    c, r = intersect_normals(Xa, Va, Xb, Vb)
    assert np.allclose(c, [0.2, 0.0], atol=1e-12) and r == pytest.approx(0.2, abs=1e-12)


def test_intersection_handles_clockwise_motion():
    """Clockwise motion gives the same centre and a positive radius."""
    (Xa, Va), = list(circle_samples((0.1, -0.3), 0.15, 1.0, -2.0, 1))
    (Xb, Vb), = list(circle_samples((0.1, -0.3), 0.15, 0.2, -2.0, 1))
    c, r = intersect_normals(Xa, Va, Xb, Vb)
    assert np.allclose(c, [0.1, -0.3], atol=1e-12) and r == pytest.approx(0.15, abs=1e-12)


def test_estimator_recovers_crank_from_synthetic_motion():
    """On-line estimation (eqs. 36-43) from a sampled rotation converges to X_oc, r within 1e-9."""
    est = CrankCenterEstimator(EstimatorConfig(v0=0.1, v1=0.15, gamma=0.7, min_angle=0.5))
    for X, V in circle_samples((0.2, 0.0), 0.2, np.deg2rad(225), 2.5, 4000):
        est.observe(X, V)
    assert est.estimates >= 3
    assert np.allclose(est.center, [0.2, 0.0], atol=1e-9) and est.radius == pytest.approx(0.2, abs=1e-9)


def test_estimator_waits_for_speed_v0():
    """Below v0 no sample is used: no estimate from slow motion."""
    est = CrankCenterEstimator(EstimatorConfig(v0=0.5, v1=0.15, min_angle=0.5))
    for X, V in circle_samples((0.2, 0.0), 0.2, 0.0, 1.0, 3000):  # 0.2 m/s < v0
        est.observe(X, V)
    assert est.estimates == 0


def test_iterative_filter_is_eqs_42_43():
    """The second estimate is gamma * new + (1 - gamma) * previous."""
    est = CrankCenterEstimator(EstimatorConfig(v0=0.0, v1=0.0, gamma=0.25, min_angle=0.1))
    est.observe(np.array([0.0, -1.0]), np.array([1.0, 0.0]))
    est.observe(np.array([1.0, 0.0]), np.array([0.0, 1.0]))  # circle about 0 with r = 1
    est.observe(np.array([2.0, -1.0]), np.array([1.0, 0.0]))
    est.observe(np.array([4.0, 1.0]), np.array([0.0, 1.0]))  # circle about (2, 1), r = 2
    assert est.radius == pytest.approx(0.25 * 2.0 + 0.75 * 1.0)
    assert np.allclose(est.center, 0.25 * np.array([2.0, 1.0]))


def test_task_frame_y_axis_points_to_centre():
    """R(alpha) (0, 1) is the unit vector from X to X_oc (eq. 41), with alpha in [0, 2 pi)."""
    centre = np.array([0.2, 0.0])
    for phi in np.linspace(0, 2 * np.pi, 13):
        X = centre + 0.2 * np.array([np.cos(phi), np.sin(phi)])
        alpha = task_rotation_angle(centre, X)
        assert 0 <= alpha < 2 * np.pi
        assert np.allclose(rotation(alpha) @ [0, 1], (centre - X) / 0.2, atol=1e-12)


@pytest.mark.parametrize("adapt_all, diagonal", [(True, False), (False, True), (True, True)])
def test_a_grasp_copy_adapts_the_same_entries(adapt_all, diagonal):
    """GraspModel.copy (the learner's own copy of the controller's grasp) adapts the entries the original
    does: every entry of the full matrices as printed, the diagonals only, or only the radial ones."""
    a = GraspModel(np.diag([0.0, 1e4]), np.diag([0.0, 20.0]), adapt_all, diagonal)
    b = a.copy()
    for g in (a, b):
        g.adapt(np.array([-1.0, -1.0]), np.array([1e-3, 1e-3]), np.array([1e-2, 1e-2]), 100.0, 50.0)
    np.testing.assert_array_equal(a.params, b.params)
    assert (b.K_c[0, 0] > 0.0) == adapt_all and b.K_c[1, 1] > 1e4 and (b.K_c[0, 1] != 0.0) == (not diagonal)


@pytest.mark.parametrize("bound", [4.0, 1.5])
def test_each_grasp_entry_stays_within_its_bound(bound):
    """A diagonal entry within [0, bound x the initial maximum], an off-diagonal one within +-bound x it (the
    bounds the paper does not print; crank_model.bound, 4 by default); a copy keeps them."""
    g = GraspModel(np.diag([0.0, 1e4]), np.diag([0.0, 20.0]), bound=bound).copy()
    K, B = bound * 1e4, bound * 20.0
    for sign in (1.0, -1.0):
        for _ in range(3):
            g.adapt(np.array([sign, -sign]), np.array([1.0, 1.0]), np.array([1.0, 1.0]), 1e6, 1e6)
        assert g.K_c.min() >= -K and g.K_c.max() <= K and np.diag(g.K_c).min() >= 0.0
        assert g.B_c.min() >= -B and g.B_c.max() <= B and np.diag(g.B_c).min() >= 0.0
        assert abs(g.K_c[0, 1]) == K and abs(g.B_c[1, 0]) == B


def test_the_compiled_pieces_equal_the_oracles():
    """task_rotation, predict_handle (eq. 46), grasp_force (eq. 48) and grasp_derivatives (compiled) against
    test/oracles.py's numpy readings, on 100 random handle states, full (not only diagonal) K_c, B_c and EIN
    derivatives, with and without the EIN's part (1e-12 of the scale)."""
    from impedance_learning.core import crank

    rng = np.random.default_rng(13)
    for k in range(100):
        center, X, Xdot, F_c = rng.normal(size=2) * 0.2, rng.normal(size=2) * 0.2, rng.normal(size=2), rng.normal(size=2)
        assert crank.task_rotation_angle(center, X) == pytest.approx(oracles.task_rotation_angle(center, X), abs=1e-12)
        R = np.empty((2, 2))
        crank.task_rotation(center, X, R)
        assert np.allclose(R, rotation(oracles.task_rotation_angle(center, X)), rtol=0, atol=1e-12)
        got = crank.predict_handle(center, 0.2, 0.066, 0.01, 1e-3, F_c, X, Xdot)
        want = np.concatenate(oracles.predict_handle(center, 0.2, 0.066, 0.01, 1e-3, F_c, X, Xdot))
        assert np.allclose(got, want, rtol=1e-12, atol=1e-12)
        K, B, J = rng.normal(size=(2, 2)) * 1e4, rng.normal(size=(2, 2)) * 20, rng.normal(size=(2, 8))
        X_cm, X_cm_dot, X_cn = want[:2], want[2:], rng.normal(size=2) * 1e-3
        got = crank.grasp_force(K, B, X_cm, X_cm_dot, X_cn, X, Xdot, R)
        want = oracles.grasp_force(K, B, X_cm, X_cm_dot, X_cn, X, Xdot, R)
        assert np.allclose(got, want, rtol=1e-12, atol=1e-12 * np.abs(want).max())
        with_ein = bool(k % 2)
        out = [np.empty((2, 2)) for _ in range(3)]
        crank.grasp_derivatives(K, B, J, R, with_ein, *out)
        for g, w in zip(out, oracles.grasp_derivatives(K, B, J, R, with_ein)):
            assert np.allclose(g, w, rtol=1e-12, atol=1e-11 * np.abs(K).max())


def test_the_streamed_grasp_is_k_c_then_b_c_row_major():
    """GraspModel.params, the vector streamed to the controller, is K_c then B_c row-major (8 numbers), the
    matrices the compiled step reads, and set_params writes them there."""
    g = GraspModel(np.diag([0.0, 1e4]), np.diag([0.0, 20.0]))
    assert np.array_equal(g.params, [0.0, 0.0, 0.0, 1e4, 0.0, 0.0, 0.0, 20.0])
    g.set_params(np.arange(1.0, 9.0))
    assert np.array_equal(g.K_c, [[1.0, 2.0], [3.0, 4.0]]) and np.array_equal(g.B_c, [[5.0, 6.0], [7.0, 8.0]])
    assert np.array_equal(g.matrices[0]["K_c"], [[1.0, 2.0], [3.0, 4.0]])

def test_the_integrated_handle_starts_measured_and_then_follows_eq_46_alone():
    """integrate_handle: at the motion's start phi-hat and phi-hat-dot are the handle's measured through the
    end-effector; then, with no force, I-hat phi-ddot + B-hat phi-dot = 0 alone moves it: phi-hat(t) =
    phi0 + w0 I/B (1 - exp(-B t / I)) (semi-implicit Euler at 1 ms: within 1e-3 rad after 2 s), whatever the
    end-effector does meanwhile."""
    from impedance_learning.core import crank

    center, r, I, B, dt = np.array([0.2, 0.0]), 0.2, 0.066, 0.05, 1e-3
    phi0, w0 = 1.0, 0.8
    X = center + r * np.array([np.cos(phi0), np.sin(phi0)])
    Xdot = r * w0 * np.array([-np.sin(phi0), np.cos(phi0)])
    handle = np.zeros(2)
    out = crank.integrate_handle(center, r, I, B, dt, np.zeros(2), X, Xdot, handle, True)
    assert handle == pytest.approx([phi0, w0], abs=1e-12) and out[:2] == pytest.approx(X, abs=1e-12)
    for _ in range(2000):
        out = crank.integrate_handle(center, r, I, B, dt, np.zeros(2), center, np.zeros(2), handle, False)
    want = phi0 + w0 * I / B * (1.0 - np.exp(-B * 2.0 / I))
    assert handle[0] == pytest.approx(want, abs=1e-3)
    assert out[:2] == pytest.approx(center + r * np.array([np.cos(handle[0]), np.sin(handle[0])]), abs=1e-12)


def test_the_circle_fit_recovers_centre_and_radius_from_an_arc():
    """fit_circle: a third of a circle (no noise) gives its centre and radius to 1e-12 m."""
    ang = np.linspace(0.3, 2.4, 200)
    P = np.column_stack((0.2 + 0.18 * np.cos(ang), -0.05 + 0.18 * np.sin(ang)))
    c, r = fit_circle(P)
    assert c == pytest.approx([0.2, -0.05], abs=1e-12) and r == pytest.approx(0.18, abs=1e-12)
    with pytest.raises(InputError):
        fit_circle(P[:2])


def test_the_handle_path_is_eq_48_inverted_along_the_radial_axis():
    """handle_path: an end-effector 0.5 mm inside the handle's circle with the radial force K_r dX it feels
    (eq. 48, K_t = 0) is put back on the circle (1e-12 m), and the refitted geometry is the true crank's."""
    center, radius, K_r = np.array([0.2, 0.0]), 0.2, 1e4
    ang = np.linspace(0.0, 2.0 * np.pi, 400, endpoint=False)
    u = np.column_stack((np.cos(ang), np.sin(ang)))
    X = center + (radius - 5e-4) * u  # the handle pulls outwards: it is 0.5 mm further out
    Rs = np.array([rotation(task_rotation_angle(center, x)).ravel() for x in X])  # task y axis towards the centre
    F_c = 5.0 * u  # towards the handle, away from the centre: (R^T F_c)_r = -5 N
    P = handle_path(X, F_c, Rs, K_r)
    assert np.abs(np.linalg.norm(P - center, axis=1) - radius).max() < 1e-12
    c, r = refit_geometry(X, F_c, Rs, K_r)
    assert c == pytest.approx(center, abs=1e-12) and r == pytest.approx(radius, abs=1e-12)
