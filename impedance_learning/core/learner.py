"""On-line learning from the controller's samples.

:class:`Learner` trains PCN/VCN in free motion (eqs. 14-20) and the FCN in contact (eqs. 28-30) with the
time-varying rate of eq. 33; :class:`EnvironmentLearner` trains the EIN (eqs. 24-26 / 49-51) and the
crank grasp K_c, B_c (eqs. 52-53). Each works on its own networks at their current weights; how the
weights reach the controller is :mod:`schedule`'s business.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .controller import Mode, Sample
from .crank import GraspModel, crank_learn_step
from .environment_model import surface_ein_step
from .learning import LearningRates, force_output_gradient, scheduled_rate, tracking_output_gradients
from .settings import setting

if TYPE_CHECKING:
    from .networks import MLP


@dataclass(frozen=True)
class LearnerConfig:
    """What the learner does besides the learning rules; scenario section ``learner``."""

    fresh_fcn_for_crank: bool = setting(True, "the crank's FCN starts from its initial weights (section 5.2.3: "
                                        "networks 'identical' in structure to the contact task's); false: it "
                                        "starts from the FCN the contact phase learned")


class Learner:
    """PCN/VCN/FCN learning, one step per sample: PCN/VCN from free-motion samples (TRACK), the FCN from
    samples with the force loop on. The PCN and VCN are thus frozen during contact (section 4.4)."""

    def __init__(self, rates: LearningRates, dt: float, pcn: MLP, vcn: MLP, fcn: MLP,
                 cfg: LearnerConfig = LearnerConfig()):
        self.rates = rates
        self.dt = dt
        self.cfg = cfg
        self.pcn, self.vcn, self.fcn = pcn, vcn, fcn
        self._fcn_initial = fcn.params.copy() if cfg.fresh_fcn_for_crank else None

    def learn(self, s: Sample) -> None:
        if s.mode is Mode.CRANK and self._fcn_initial is not None:  # the first crank sample: a fresh FCN
            self.fcn.set_params(self._fcn_initial)
            self._fcn_initial = None
        r = self.rates
        if s.mode is Mode.TRACK:
            g_p, g_v = tracking_output_gradients(s.dX, s.dXdot, self.dt)
            self.pcn.descend_at(s.pv_inputs, g_p, r.eta_p)
            self.vcn.descend_at(s.pv_inputs, g_v, r.eta_v)
        elif s.force_active:
            eta_max = r.eta_f_max if s.mode is Mode.CONTACT else r.eta_f_max_crank
            eta_f = scheduled_rate(eta_max, r.p, s.E_e)  # eq. 33
            self.fcn.descend_at(s.f_inputs, force_output_gradient(s.force_error, s.S), eta_f)


class EnvironmentLearner:
    """EIN learning for the surface (eqs. 25-26) and the crank (eqs. 50-53, with the grasp model)."""

    def __init__(self, rates: LearningRates, ein: MLP, ein_crank: MLP):
        self.rates = rates
        self.ein, self.ein_crank = ein, ein_crank
        self.grasp: GraspModel | None = None
        self.F_hat: np.ndarray | None = None  # F_c-hat of the last sample learned (eq. 23 or 48)

    @staticmethod
    def trains_on(s: Sample) -> bool:
        """Whether :meth:`learn` can change a weight for this sample (contact with the surface or the crank):
        the one rule by which the controller knows which batches of env_id's weights to wait for."""
        return s.in_contact and s.mode in (Mode.CONTACT, Mode.CRANK)

    def learn(self, s: Sample) -> float:
        """One step; returns E_e at the learner's weights before the step (0 out of contact)."""
        if not self.trains_on(s):
            return 0.0
        r = self.rates
        if s.mode is Mode.CONTACT:
            E_e, self.F_hat = surface_ein_step(self.ein, s.env_inputs, s.env_part, s.F_c, r.eta_e)
        else:
            E_e, self.F_hat = crank_learn_step(self.ein_crank, self.grasp, s.env_inputs, s.env_part, s.F_c,
                                               r.eta_e_crank, r.eta_kc, r.eta_bc)
        return E_e


def compile_pieces() -> None:
    """Compile (or load from numba's cache) the law's pieces the learners call from Python (eq. 33's rate,
    eqs. 47-48's grasp), at a node's start-up rather than at the first sample that needs them."""
    from .crank import grasp_deflection, grasp_spring

    z2, eye = np.zeros(2), np.eye(2)
    scheduled_rate(1.0, 1.0, 0.0)
    grasp_deflection(z2, z2, z2, z2, z2, eye)
    grasp_spring(eye, eye, 0.0, 0.0, 0.0, 0.0, eye)
