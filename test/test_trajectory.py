"""Tests of impedance_learning.core.trajectory."""

import numpy as np

from impedance_learning.core.trajectory import CircleTrajectory, LineTrajectory, quintic


def test_quintic_boundary_conditions():
    """s = 0, 1 and zero first and second derivatives at both ends (to 1e-12)."""
    for t, s_expected in ((0.0, 0.0), (8.0, 1.0)):
        s, sd, sdd = quintic(t, 8.0)
        assert abs(s - s_expected) < 1e-12 and abs(sd) < 1e-12 and abs(sdd) < 1e-12


def test_circle_closes_and_starts_at_rest():
    """One revolution returns to its start with zero velocity and acceleration (1e-12)."""
    c = CircleTrajectory((-0.1, 0.0), 0.1, 0.3, 8.0)
    a, b = c(0.0), c(8.0)
    assert np.allclose(a.X, b.X, atol=1e-12)
    for ref in (a, b):
        assert np.allclose(ref.Xdot, 0, atol=1e-12) and np.allclose(ref.Xddot, 0, atol=1e-12)


def test_circle_derivatives_match_finite_differences():
    """X_d-dot and X_d-ddot agree with central differences of X_d (1e-6 relative)."""
    c = CircleTrajectory((0.0, 0.0), 0.2, 0.0, 8.0)
    h = 1e-5
    for t in (1.0, 3.3, 6.1):
        v = (c(t + h).X - c(t - h).X) / (2 * h)
        a = (c(t + h).Xdot - c(t - h).Xdot) / (2 * h)
        assert np.allclose(c(t).Xdot, v, rtol=1e-6, atol=1e-9)
        assert np.allclose(c(t).Xddot, a, rtol=1e-6, atol=1e-8)


def test_circle_stays_on_radius_and_turns_counterclockwise():
    """|X_d - centre| = r everywhere and the angular velocity is non-negative."""
    c = CircleTrajectory((0.2, 0.0), 0.2, 1.0, 8.0)
    for t in np.linspace(0, 8, 41):
        ref = c(t)
        d = ref.X - np.array([0.2, 0.0])
        assert abs(np.hypot(*d) - 0.2) < 1e-12
        assert d[0] * ref.Xdot[1] - d[1] * ref.Xdot[0] >= -1e-12


def test_line_reaches_goal_at_rest():
    """A point-to-point motion ends at the goal with zero velocity."""
    ln = LineTrajectory((0.0, 0.0), (0.1, -0.2), 2.0)
    end = ln(2.0)
    assert np.allclose(end.X, [0.1, -0.2]) and np.allclose(end.Xdot, 0)
