"""Identification of the contact environment (section 4.3): the given linear model g_m (eq. 22) in parallel
with the Environment Identification Network (EIN) that outputs the force correction F_cn (eq. 23).

No positional information on the environment is given (section 5.1.2): the equilibrium position X_o^e of
eq. 22 is taken as the end-point position at the moment contact is first sensed (|F_c| > threshold).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from .loading import LazyModule
from .settings import setting

step_kernel = LazyModule("impedance_learning.core.step_kernel", globals(), "step_kernel")  # (the layout)

if TYPE_CHECKING:
    from .networks import MLP


@dataclass(frozen=True)
class LinearEnvironment:
    """K_c, B_c, M_c of eq. 22, each (2, 2) [N/m], [N s/m], [kg]. ``stiff`` marks the axes with K_c > 0."""

    K: np.ndarray
    B: np.ndarray
    M: np.ndarray
    stiff: np.ndarray = field(init=False, repr=False)

    def __post_init__(self):
        object.__setattr__(self, "stiff", np.diag(self.K) > 0.0)


@dataclass(frozen=True)
class LinearModelConfig:
    """The given environment model g_m of eq. 22 (section 5.1.2), diagonals (x, y) in the world frame;
    scenario section ``surface_model``. The paper's values equal the true surface's linear side."""

    K: tuple[float, float] = setting((0.0, 10_000.0), "diagonal of the given stiffness K_c (eq. 22)", "N/m", low=0.0)
    B: tuple[float, float] = setting((0.0, 20.0), "diagonal of the given viscosity B_c (eq. 22)", "N s/m", low=0.0)
    M: tuple[float, float] = setting((0.0, 0.1), "diagonal of the given inertia M_c (eq. 22)", "kg", low=0.0)

    def environment(self) -> LinearEnvironment:
        return LinearEnvironment(np.diag(self.K), np.diag(self.B), np.diag(self.M))


def linear_model_force(env: LinearEnvironment, dXo: np.ndarray, dXo_dot: np.ndarray,
                       dXo_ddot: np.ndarray) -> np.ndarray:
    """F_cm = K_c dX_o + B_c dX_o-dot + M_c dX_o-ddot (eq. 22), dX_o = X_o^e - X; the elastic and viscous
    part is clamped at >= 0 per axis where the stiffness is non-zero (a surface pushes, it does not pull)."""
    f = env.K @ dXo + env.B @ dXo_dot
    np.maximum(f, 0.0, out=f, where=env.stiff)
    return f + env.M @ dXo_ddot


def identification_energy(F_hat: np.ndarray, F_c: np.ndarray) -> float:
    """E_e = 1/2 (F_c-hat - F_c)^T (F_c-hat - F_c) (eqs. 24, 49) [N^2]."""
    d = F_hat - F_c
    return 0.5 * float(d @ d)


def ein_inputs(F_c: np.ndarray, X: np.ndarray, Xdot: np.ndarray, Xddot: np.ndarray,
               X_origin: np.ndarray) -> np.ndarray:
    """The EIN's 8 inputs: end-point force, position (relative to X_origin), velocity, acceleration."""
    return np.concatenate((F_c, X - X_origin, Xdot, Xddot))


def surface_ein_step(ein: MLP, x_in: np.ndarray, F_cm: np.ndarray, F_c: np.ndarray,
                     rate: float) -> tuple[float, np.ndarray]:
    """One EIN step (eqs. 25-26) at ``ein``'s current weights: F_c-hat = F_cm + F_cn (eq. 23),
    dE_e/dF_cn = F_c-hat - F_c. Returns E_e (eq. 24) and F_c-hat, both before the step."""
    F_hat = F_cm + ein.output_at(x_in)
    ein.descend_at(x_in, F_hat - F_c, rate)
    return identification_energy(F_hat, F_c), F_hat


class SurfaceEnvironmentModel:
    """F_c-hat = F_cm + F_cn (eq. 23) for the contact task, with contact detection (controller side).

    ``estimate`` evaluates the given model and the controller's EIN; the EIN is trained elsewhere
    (:func:`surface_ein_step`) from the sample's inputs and F_cm.
    """

    def __init__(self, env: LinearEnvironment, ein: MLP, contact_threshold: float, X_origin: np.ndarray):
        self.env = env
        self.ein = ein
        self.contact_threshold = float(contact_threshold)
        self.X_origin = np.asarray(X_origin, dtype=float)
        # the contact state in one array (step_kernel.K_ layout; the compiled controller step updates it):
        # in contact, X_o^e recorded at the last onset, the onsets, the steps since the last onset
        self.contact_state = np.zeros(step_kernel.K_SIZE)

    @property
    def in_contact(self) -> bool:
        return bool(self.contact_state[step_kernel.K_IN])

    @in_contact.setter
    def in_contact(self, value: bool) -> None:
        self.contact_state[step_kernel.K_IN] = float(bool(value))

    @property
    def X_e(self) -> np.ndarray | None:
        """X_o^e, recorded at contact onset (None before the first)."""
        st = self.contact_state
        return st[step_kernel.K_XE:step_kernel.K_XE + 2].copy() if st[step_kernel.K_HAS_XE] else None

    @X_e.setter
    def X_e(self, value) -> None:
        st = self.contact_state
        st[step_kernel.K_HAS_XE] = value is not None
        st[step_kernel.K_XE:step_kernel.K_XE + 2] = 0.0 if value is None else np.asarray(value, dtype=float)

    @property
    def onsets(self) -> int:
        return int(self.contact_state[step_kernel.K_ONSETS])

    @property
    def steps_in_contact(self) -> int:
        """Steps since the last onset."""
        return int(self.contact_state[step_kernel.K_STEPS])

    def update_contact(self, F_c: np.ndarray, X: np.ndarray) -> bool:
        """Contact state from the sensed force; records X_o^e at each onset. Returns True in contact."""
        st = self.contact_state
        touching = float(np.hypot(F_c[0], F_c[1])) > self.contact_threshold
        if touching and not st[step_kernel.K_IN]:
            self.X_e = X
            st[step_kernel.K_ONSETS] += 1.0
            st[step_kernel.K_STEPS] = 0.0
        elif touching:
            st[step_kernel.K_STEPS] += 1.0
        st[step_kernel.K_IN] = float(touching)
        return touching

    def expects_contact(self, X_d: np.ndarray) -> bool:
        """True when the model (eq. 22 about the X_o^e recorded at the last onset) predicts contact at X_d:
        a positive penetration X_o^e - X_d along an axis where K_c > 0. Gates the force loop (F_d != 0)."""
        if self.X_e is None:
            return False
        return bool(((self.X_e - X_d) > 0.0)[self.env.stiff].any())

    def estimate(self, F_c: np.ndarray, X: np.ndarray, Xdot: np.ndarray,
                 Xddot: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(F_c-hat, EIN inputs, F_cm): eq. 23 in contact; zero force out of contact."""
        x_in = ein_inputs(F_c, X, Xdot, Xddot, self.X_origin)
        if not self.in_contact or self.X_e is None:
            return np.zeros(2), x_in, np.zeros(2)
        F_cm = linear_model_force(self.env, self.X_e - X, -Xdot, -Xddot)
        return F_cm + self.ein.forward(x_in), x_in, F_cm
