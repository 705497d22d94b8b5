"""Desired end-point trajectories with fifth-order polynomial time scaling (section 5, ref. [14]).

s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5, tau = t / T in [0, 1], has s(0) = 0, s(1) = 1 and zero first and
second derivatives at both ends, so each revolution starts and ends at rest.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .settings import setting


def quintic(t: float, T: float) -> tuple[float, float, float]:
    """s, s-dot [1/s], s-ddot [1/s^2] of the quintic time scaling at time t of a motion of duration T."""
    tau = min(max(t / T, 0.0), 1.0)
    s = tau ** 3 * (10.0 - 15.0 * tau + 6.0 * tau * tau)
    sd = 30.0 * tau ** 2 * (1.0 - tau) ** 2 / T
    sdd = 60.0 * tau * (1.0 - tau) * (1.0 - 2.0 * tau) / (T * T)
    return s, sd, sdd


class Reference(NamedTuple):
    """X_d, X_d-dot, X_d-ddot at one instant, each (2,) [m], [m/s], [m/s^2]."""

    X: np.ndarray
    Xdot: np.ndarray
    Xddot: np.ndarray


@dataclass(frozen=True)
class CircleTrajectory:
    """One counter-clockwise revolution of a circle in ``period`` seconds (task 1: 8 s; crank: 8 s).
    Scenario section ``circle``: task 1's circle (the paper prints no centre, radius or start)."""

    center: tuple[float, float] = setting((-0.1, 0.0), "centre of the circle (x, y)", "m")
    radius: float = setting(0.1, "radius", "m", above=0.0)
    start_angle: float = setting(0.0, "angle of the start point, from +x", "rad")
    period: float = setting(8.0, "duration T of one revolution, quintic time scaling", "s", above=0.0)

    def __call__(self, t: float) -> Reference:
        """Reference at time t in [0, period] since the start of the revolution."""
        s, sd, sdd = quintic(t, self.period)
        ang = self.start_angle + 2.0 * math.pi * s
        w = 2.0 * math.pi * sd
        wd = 2.0 * math.pi * sdd
        c, sn = math.cos(ang), math.sin(ang)
        r = self.radius
        X = np.array([self.center[0] + r * c, self.center[1] + r * sn])
        Xdot = np.array([-r * sn * w, r * c * w])
        Xddot = np.array([-r * c * w * w - r * sn * wd, -r * sn * w * w + r * c * wd])
        return Reference(X, Xdot, Xddot)


@dataclass(frozen=True)
class LineTrajectory:
    """Point-to-point straight-line motion from ``start`` to ``goal`` in ``duration`` s (quintic)."""

    start: tuple[float, float]
    goal: tuple[float, float]
    duration: float

    def __call__(self, t: float) -> Reference:
        s, sd, sdd = quintic(t, self.duration)
        a, b = np.asarray(self.start, dtype=float), np.asarray(self.goal, dtype=float)
        d = b - a
        return Reference(a + s * d, sd * d, sdd * d)
