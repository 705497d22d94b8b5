"""Environments of section 5: free space, the contact surface of 5.1.2 and the crank of 5.2 (ROS-free).

Each environment returns the force F_c it exerts on the end-effector (eq. 1), computed from the
environment's own state and the end-point state, never from the controller. Forces that depend on the
end-point acceleration (the environment inertia M_c of eq. 22) are returned as an affine function of the
acceleration, ``F_c = f0 + A @ Xddot``, so the simulator can solve the coupled dynamics implicitly.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from impedance_learning.core.settings import setting


@dataclass(frozen=True)
class SurfaceConfig:
    """The floor of task 1 (section 5.1.2, Fig. 6): the plane y = y_surface, the arm above it.

    Penetration dy_o = y_surface - y > 0. For x < x_switch the linear model of eq. 22 holds
    (K_c, B_c, M_c in y, zero in x); for x >= x_switch the nonlinear model of eq. 35 (as corrected in
    docs/method.md): F_cy = K_cy dy_o^2 + B_cy dy_o dy_o-dot + M_cy dy_o-ddot. The tangential force is 0.
    The elastic+viscous part is clamped at >= 0 (a surface can push, not pull).
    """

    y_surface: float = setting(-0.09, "height of the floor (1 cm above the bottom of the default circle)", "m")
    x_switch: float = setting(-0.1, "the linear model holds for x below this, eq. 35 beyond (section 5.1.2)", "m")
    K_lin: float = setting(10_000.0, "true stiffness on the linear side (eq. 22)", "N/m", low=0.0)
    B_lin: float = setting(20.0, "true viscosity on the linear side (eq. 22)", "N s/m", low=0.0)
    M_lin: float = setting(0.1, "true inertia on the linear side (eq. 22)", "kg", low=0.0)
    K_nl: float = setting(1_000_000.0, "K_cy of eq. 35 (the nonlinear side)", "N/m^2", low=0.0)
    B_nl: float = setting(2_000.0, "B_cy of eq. 35, on dy_o dy_o-dot (docs/method.md)", "N s/m^2", low=0.0)
    M_nl: float = setting(0.1, "M_cy of eq. 35", "kg", low=0.0)


def surface_force(cfg: SurfaceConfig, X: np.ndarray, Xdot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Surface force on the end-point as (f0, A) with F_c = f0 + A @ Xddot (eqs. 22 and 35), [N], [kg]."""
    f0 = np.zeros(2)
    A = np.zeros((2, 2))
    dy = cfg.y_surface - X[1]
    if dy <= 0.0:
        return f0, A
    dy_dot = -Xdot[1]
    if X[0] < cfg.x_switch:
        f0[1] = max(0.0, cfg.K_lin * dy + cfg.B_lin * dy_dot)
        A[1, 1] = -cfg.M_lin  # M_c * dy_o-ddot with dy_o-ddot = -y-ddot
    else:
        f0[1] = max(0.0, cfg.K_nl * dy * dy + cfg.B_nl * dy * dy_dot)
        A[1, 1] = -cfg.M_nl
    return f0, A


@dataclass(frozen=True)
class CrankConfig:
    """The crank of section 5.2 (Fig. 13) and the viscoelastic grasp holding its handle (the truth: scenario
    section ``crank``; the controller's model is core.crank.CrankModelConfig).

    The true crank obeys I_c phi-ddot + B_phi phi-dot = tau (eq. 46 with the true values), where tau is the
    torque of the force the end-effector applies to the handle. The handle X_c = X_oc + r (cos phi, sin phi)
    is connected to the end-effector by a spring-damper K_grasp, B_grasp, diagonal in the handle's frame
    (tangential, radial). The paper prints the controller's initial model of it (K_c = diag(0, 1e4) N/m,
    B_c = diag(0, 20) N s/m) and names I_c and B_phi as the crank's model errors, not the true grasp: the
    default is the given radial grasp in both axes (a handle held as firmly along the path as across it),
    so that the given model is wrong in I_c, B_phi and the tangential entries only. Scenario ``crank_grasp``
    holds an anisotropic grasp that differs from the given one in both axes (docs/method.md).
    """

    center: tuple[float, float] = setting((0.2, 0.0), "centre of rotation X_oc (section 5.2.3)", "m")
    radius: float = setting(0.2, "radius r (section 5.2.3)", "m", above=0.0)
    inertia: float = setting(0.133, "moment of inertia I_c of eq. 46 (the printed 'Nm' read as kg m^2)",
                             "kg m^2", above=0.0)
    damping: float = setting(0.5, "viscous friction B_phi of eq. 46", "N m s/rad", low=0.0)
    phi0_deg: float = setting(225.0, "initial handle angle (225: the opening push (5, -5) N is tangential)",
                              "deg")
    K_grasp: tuple[float, float] = setting((10_000.0, 10_000.0), "stiffness of the grasp between handle and "
                                           "end-effector (tangential, radial)", "N/m", low=0.0)
    B_grasp: tuple[float, float] = setting((20.0, 20.0), "viscosity of the grasp (tangential, radial)", "N s/m",
                                           low=0.0)

    @property
    def phi0(self) -> float:
        """The initial handle angle [rad]."""
        return float(np.deg2rad(self.phi0_deg))

    def handle(self) -> np.ndarray:
        """The handle's initial position X_c [m]."""
        return np.asarray(self.center, dtype=float) + self.radius * np.array([np.cos(self.phi0), np.sin(self.phi0)])


@dataclass(frozen=True)
class CrankVariedConfig:
    """Another crank per seed (issue: "any reasonable crank"); scenario section ``crank_varied``. The true
    crank is drawn about section ``crank``: its centre moved by up to ``center`` in x and y, its radius by up
    to ``radius``, its inertia and friction scaled by a factor between 1/``inertia`` and ``inertia`` (and
    1/``damping`` .. ``damping``; log-uniform), its handle's start angle moved by up to ``start_angle``.
    The controller's given crank model (section ``crank_model``) stays as it is. Defaults: no draw."""

    center: float = setting(0.0, "the crank's centre moves by up to this in x and in y", "m", low=0.0)
    radius: float = setting(0.0, "the crank's radius moves by up to this", "m", low=0.0)
    inertia: float = setting(1.0, "I_c is scaled by a factor within 1/this .. this (log-uniform)", low=1.0)
    damping: float = setting(1.0, "B_phi is scaled by a factor within 1/this .. this (log-uniform)", low=1.0)
    start_angle: float = setting(0.0, "the handle's start angle moves by up to this", "deg", low=0.0)
    seed: int = setting(0, "the draws' seed (with the scenario's seed)", low=0)

    @property
    def active(self) -> bool:
        return bool(self.center or self.radius or self.inertia != 1.0 or self.damping != 1.0 or self.start_angle)

    def draw(self, crank: CrankConfig, rng: np.random.Generator) -> CrankConfig:
        """A crank drawn about ``crank`` with ``rng``."""
        from dataclasses import replace

        u = rng.uniform(-1.0, 1.0, 6)
        cx, cy = crank.center
        return replace(crank, center=(float(cx + self.center * u[0]), float(cy + self.center * u[1])),
                       radius=float(crank.radius + self.radius * u[2]),
                       inertia=float(crank.inertia * self.inertia ** u[3]),
                       damping=float(crank.damping * self.damping ** u[4]),
                       phi0_deg=float(crank.phi0_deg + self.start_angle * u[5]))


class Crank:
    """State (phi, phi-dot) of the true crank, integrated with the arm by the simulator."""

    def __init__(self, cfg: CrankConfig):
        self.cfg = cfg
        self.center = np.array(cfg.center, dtype=float)
        self._K = np.asarray(cfg.K_grasp, dtype=float)  # (tangential, radial), once: force() runs every step
        self._B = np.asarray(cfg.B_grasp, dtype=float)
        self.phi = float(cfg.phi0)
        self.phidot = 0.0

    def handle(self) -> tuple[np.ndarray, np.ndarray]:
        """Handle position X_c [m] and velocity [m/s]."""
        c, s = np.cos(self.phi), np.sin(self.phi)
        r = self.cfg.radius
        return self.center + r * np.array([c, s]), r * self.phidot * np.array([-s, c])

    def force(self, X: np.ndarray, Xdot: np.ndarray) -> np.ndarray:
        """Grasp force on the end-effector F_c = R (K R^T (X_c - X) + B R^T (X_c-dot - X-dot)) [N], R the
        handle's frame (tangential, radial towards the centre)."""
        Xc, Xc_dot = self.handle()
        c, s = np.cos(self.phi), np.sin(self.phi)
        R = np.array([[-s, -c], [c, -s]])  # columns: tangential (counter-clockwise), radial (to the centre)
        return R @ (self._K * (R.T @ (Xc - X)) + self._B * (R.T @ (Xc_dot - Xdot)))

    def step(self, F_c: np.ndarray, dt: float) -> None:
        """Advance eq. 46 (true I_c, B_phi) by dt, semi-implicit Euler; the handle feels -F_c."""
        c, s = np.cos(self.phi), np.sin(self.phi)
        torque = self.cfg.radius * float(np.dot([-s, c], -F_c))
        phiddot = (torque - self.cfg.damping * self.phidot) / self.cfg.inertia
        self.phidot += dt * phiddot
        self.phi += dt * self.phidot
