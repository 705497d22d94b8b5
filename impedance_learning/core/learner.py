"""On-line learning from the controller's samples: PCN/VCN in free motion (eqs. 14-20), EIN (eqs. 24-26 /
49-53) and FCN (eqs. 28-30) with the time-varying rate of eq. 33 in contact.
"""

from __future__ import annotations

from dataclasses import dataclass

from .controller import Mode, Sample
from .crank import CrankEnvironmentModel
from .environment_model import SurfaceEnvironmentModel
from .learning import force_output_gradient, scheduled_rate, tracking_output_gradients
from .networks import MLP


@dataclass(frozen=True)
class LearningRates:
    """Learning rates of sections 5.1.1, 5.1.2 and 5.2.3 (retuned values are listed in docs/method.md)."""

    eta_p: float = 13_000.0
    eta_v: float = 15.0
    eta_f_max: float = 1e-4
    eta_e: float = 1e-3
    p: float = 10.0
    eta_f_max_crank: float = 5e-3
    eta_e_crank: float = 1e-4
    eta_kc: float = 100.0
    eta_bc: float = 50.0


class Learner:
    """Applies one learning step per sample. ``learn_tracking`` is switched off after free motion (the PCN
    and VCN are frozen during contact, section 4.4)."""

    def __init__(self, rates: LearningRates, dt: float, pcn: MLP, vcn: MLP, fcn: MLP,
                 surface_model: SurfaceEnvironmentModel):
        self.rates = rates
        self.dt = dt
        self.pcn, self.vcn, self.fcn = pcn, vcn, fcn
        self.surface_model = surface_model
        self.crank_model: CrankEnvironmentModel | None = None
        self.learn_tracking = True
        self.learn_force = True

    def learn(self, s: Sample) -> float:
        """Learn from one sample; returns E_e of the sample (0 out of contact)."""
        r = self.rates
        E_e = 0.0
        if s.mode is Mode.TRACK and self.learn_tracking:
            g_p, g_v = tracking_output_gradients(s.dX, s.dXdot, self.dt)
            self.pcn.descend_at(s.pv_inputs, g_p, r.eta_p)
            self.vcn.descend_at(s.pv_inputs, g_v, r.eta_v)
        elif s.mode in (Mode.CONTACT, Mode.CRANK) and s.in_contact:
            if s.mode is Mode.CONTACT:
                E_e = self.surface_model.learn(s.env_inputs, s.F_hat, s.F_c, r.eta_e)
                eta_f = scheduled_rate(r.eta_f_max, r.p, E_e)
            else:
                E_e = self.crank_model.learn(s.env_inputs, s.F_hat, s.F_c, r.eta_e_crank, r.eta_kc, r.eta_bc)
                eta_f = scheduled_rate(r.eta_f_max_crank, r.p, E_e)
            if self.learn_force and s.force_active:
                self.fcn.descend_at(s.f_inputs, force_output_gradient(s.force_error, s.S), eta_f)
        return E_e

