"""Identification of the contact environment (section 4.3): the given linear model g_m (eq. 22) in parallel
with the Environment Identification Network (EIN) that outputs the force correction F_cn (eq. 23).

No positional information on the environment is given (section 5.1.2): the equilibrium position X_o^e of
eq. 22 is taken as the end-point position at the moment contact is first sensed (|F_c| > threshold).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from .compiled import piece
from .settings import setting

if TYPE_CHECKING:
    from .networks import MLP


@dataclass(frozen=True)
class LinearEnvironment:
    """K_c, B_c, M_c of eq. 22, each (2, 2) [N/m], [N s/m], [kg]. ``stiff`` marks the axes with K_c > 0;
    ``clamped`` those where the spring and viscous part is clamped at >= 0 (the stiff ones, with ``clamp``)."""

    K: np.ndarray
    B: np.ndarray
    M: np.ndarray
    clamp: bool = True
    stiff: np.ndarray = field(init=False, repr=False)
    clamped: np.ndarray = field(init=False, repr=False)

    def __post_init__(self):
        object.__setattr__(self, "stiff", np.diag(self.K) > 0.0)
        object.__setattr__(self, "clamped", self.stiff & bool(self.clamp))


@dataclass(frozen=True)
class LinearModelConfig:
    """The given environment model g_m of eq. 22 (section 5.1.2), diagonals (x, y) in the world frame;
    scenario section ``surface_model``. The paper's values equal the true surface's linear side."""

    K: tuple[float, float] = setting((0.0, 10_000.0), "diagonal of the given stiffness K_c (eq. 22)", "N/m", low=0.0)
    B: tuple[float, float] = setting((0.0, 20.0), "diagonal of the given viscosity B_c (eq. 22)", "N s/m", low=0.0)
    M: tuple[float, float] = setting((0.0, 0.1), "diagonal of the given inertia M_c (eq. 22)", "kg", low=0.0)
    clamp: bool = setting(True, "the spring and viscous part of eq. 22 clamped at >= 0 along the stiff axes (a "
                          "surface cannot pull; not printed, deviation 7); false: eq. 22 as printed")

    def environment(self) -> LinearEnvironment:
        return LinearEnvironment(np.diag(self.K), np.diag(self.B), np.diag(self.M), self.clamp)


# The surface model's contact state, one record (the compiled controller step updates it): in contact, X_o^e
# recorded at the last onset (and whether one was), the onsets so far, the steps since the last onset.
CONTACT_STATE = np.dtype([("in_contact", np.bool_), ("has_X_e", np.bool_), ("X_e", np.float64, 2),
                          ("onsets", np.int64), ("steps", np.int64)], align=True)


def linear_model_force(env: LinearEnvironment, dXo: np.ndarray, dXo_dot: np.ndarray,
                       dXo_ddot: np.ndarray) -> np.ndarray:
    """F_cm of eq. 22 (:func:`given_model_force`) as an array."""
    return np.array(given_model_force(env.K, env.B, env.M, env.clamped, dXo, dXo_dot, dXo_ddot))


@piece
def given_model_force(K, B, M, clamped, dXo, dXo_dot, dXo_ddot):
    """F_cm = K_c dX_o + B_c dX_o-dot + M_c dX_o-ddot (eq. 22), dX_o = X_o^e - X, as (F_x, F_y); the elastic
    and viscous part is clamped at >= 0 per axis where ``clamped`` (LinearEnvironment.clamped, the stiff axes
    by default: a surface pushes, it does not pull; 1 or 0, or True or False; not printed, deviation 7)."""
    f0 = (K[0, 0] * dXo[0] + K[0, 1] * dXo[1]) + (B[0, 0] * dXo_dot[0] + B[0, 1] * dXo_dot[1])
    f1 = (K[1, 0] * dXo[0] + K[1, 1] * dXo[1]) + (B[1, 0] * dXo_dot[0] + B[1, 1] * dXo_dot[1])
    if clamped[0] != 0 and f0 < 0.0:
        f0 = 0.0
    if clamped[1] != 0 and f1 < 0.0:
        f1 = 0.0
    return (f0 + (M[0, 0] * dXo_ddot[0] + M[0, 1] * dXo_ddot[1]),
            f1 + (M[1, 0] * dXo_ddot[0] + M[1, 1] * dXo_ddot[1]))


@piece
def update_contact(contact, F_c, X, threshold):
    """Contact from the sensed force, |F_c| > threshold, into ``contact`` (a CONTACT_STATE array of one):
    X_o^e is recorded at each onset (section 5.1.2: no positional information is given). Returns True in
    contact."""
    st = contact[0]
    touching = math.hypot(F_c[0], F_c[1]) > threshold
    if touching and not st.in_contact:
        st.has_X_e = True
        st.X_e[0], st.X_e[1] = X[0], X[1]
        st.onsets += 1
        st.steps = 0
    elif touching:
        st.steps += 1
    st.in_contact = touching
    return touching


@piece
def expects_contact(contact, stiff, X_d):
    """True when the given model (eq. 22 about the X_o^e recorded at the last onset) predicts contact at
    X_d: a positive penetration X_o^e - X_d along an axis where K_c > 0. Gates the force loop (F_d != 0)."""
    st = contact[0]
    if not st.has_X_e:
        return False
    return (stiff[0] != 0 and st.X_e[0] - X_d[0] > 0.0) or (stiff[1] != 0 and st.X_e[1] - X_d[1] > 0.0)


@piece
def surface_derivatives(K, B, M, J, with_ein, K_out, B_out, M_out):
    """-dF_c-hat/dX, -dF_c-hat/dX-dot, -dF_c-hat/dX-ddot of the surface's F_c-hat = F_cm + F_cn (eqs. 22-23)
    for eqs. 30 and 32, into K_out, B_out, M_out: K_c, B_c, M_c of the given model, less the EIN's
    derivatives J (2 x 8, inputs F_c, X - X_origin, X-dot, X-ddot) where ``with_ein`` (F_c, also an input,
    is the environment's)."""
    for i in range(2):
        for j in range(2):
            K_out[i, j], B_out[i, j], M_out[i, j] = K[i, j], B[i, j], M[i, j]
            if with_ein:
                K_out[i, j] -= J[i, 2 + j]
                B_out[i, j] -= J[i, 4 + j]
                M_out[i, j] -= J[i, 6 + j]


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
        self.contact_state = np.zeros(1, CONTACT_STATE)  # (updated in place by the compiled step)

    @property
    def in_contact(self) -> bool:
        return bool(self.contact_state[0]["in_contact"])

    @in_contact.setter
    def in_contact(self, value: bool) -> None:
        self.contact_state[0]["in_contact"] = bool(value)

    @property
    def X_e(self) -> np.ndarray | None:
        """X_o^e, recorded at contact onset (None before the first)."""
        st = self.contact_state[0]
        return st["X_e"].copy() if st["has_X_e"] else None

    @X_e.setter
    def X_e(self, value) -> None:
        st = self.contact_state[0]
        st["has_X_e"] = value is not None
        st["X_e"] = 0.0 if value is None else np.asarray(value, dtype=float)

    @property
    def onsets(self) -> int:
        return int(self.contact_state[0]["onsets"])

    @property
    def steps_in_contact(self) -> int:
        """Steps since the last onset."""
        return int(self.contact_state[0]["steps"])

    def update_contact(self, F_c: np.ndarray, X: np.ndarray) -> bool:
        """Contact state from the sensed force (:func:`update_contact`). Returns True in contact."""
        return bool(update_contact(self.contact_state, np.asarray(F_c, dtype=float), np.asarray(X, dtype=float),
                                   self.contact_threshold))

    def expects_contact(self, X_d: np.ndarray) -> bool:
        """:func:`expects_contact` at the planned X_d."""
        return bool(expects_contact(self.contact_state, self.env.stiff, np.asarray(X_d, dtype=float)))

    def estimate(self, F_c: np.ndarray, X: np.ndarray, Xdot: np.ndarray,
                 Xddot: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(F_c-hat, EIN inputs, F_cm): eq. 23 in contact; zero force out of contact."""
        x_in = ein_inputs(F_c, X, Xdot, Xddot, self.X_origin)
        if not self.in_contact or self.X_e is None:
            return np.zeros(2), x_in, np.zeros(2)
        F_cm = linear_model_force(self.env, self.X_e - X, -np.asarray(Xdot), -np.asarray(Xddot))
        return F_cm + self.ein.forward(x_in), x_in, F_cm
