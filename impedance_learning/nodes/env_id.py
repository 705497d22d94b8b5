"""``env_id_node`` (node ``/env_id``): environment identification, from the controller's samples on
``/controller/env_samples``. It trains the surface EIN (eqs. 24-26) and, on the crank, the crank EIN and
the grasp K_c, B_c (eqs. 49-53); it publishes their weights on ``/env_id/weights`` after every batch with a
sample it trains on, the identification error E_e (eqs. 24, 49) and F_c-hat it computes, and runs the
crank estimator (eqs. 36-43) on the samples of the push: each completed estimate i is published on
``/env_id/crank_center`` and ``/env_id/crank_radius`` (transient local, so a late subscriber gets the last).
"""

from __future__ import annotations

import sys

from std_msgs.msg import Float64

from impedance_learning.core.controller import Mode
from impedance_learning.core.crank import CrankCenterEstimator
from impedance_learning.experiment.roles import build_env_learner
from impedance_learning.ros import conversions, interfaces
from impedance_learning.ros.process import run_node

from .learning import LearningNode


class EnvIdNode(LearningNode):
    samples_topic = "/controller/env_samples"
    weights_topic = "/env_id/weights"
    title = "env_id: EIN, grasp"

    def __init__(self):
        super().__init__("env_id")

    def build(self, sc, p: dict) -> dict:
        self.env_learner = build_env_learner(sc)
        self.crank_model = sc.crank_model  # the initial grasp, built when the crank starts
        self.estimator = CrankCenterEstimator(sc.estimation)  # section 5.2.1, fed the push's samples
        self.publish_period = p["publish_period"]
        self.E_e: float | None = None  # of the last sample trained on in the current samples message
        self.pub_ee = interfaces.publisher(self, "/env_id/identification_error")
        self.pub_force = interfaces.publisher(self, "/env_id/force_estimate")
        self.pub_center = interfaces.publisher(self, "/env_id/crank_center")
        self.pub_radius = interfaces.publisher(self, "/env_id/crank_radius")
        return {"ein": self.env_learner.ein, "ein_crank": self.env_learner.ein_crank}

    def schedule_of(self, sc):
        return sc.schedule.env

    def publishes_every_batch(self) -> bool:
        return False  # only batches that changed something (the controller knows which: trains_on)

    def learn(self, k: int, s, learn: bool) -> bool:
        el = self.env_learner
        if s.mode is Mode.PUSH:
            self.observe_push(k, s)
        if not learn:
            return False
        if s.mode is Mode.CRANK and el.grasp is None:
            el.grasp = self.crank_model.grasp()
        E = el.learn(s)
        if not el.trains_on(s):
            return False
        self.E_e = E  # (E_e is defined in contact only)
        if k % self.publish_period == 0:
            self.pub_force.publish(conversions.wrench_msg(k * self.dt_ns, el.F_hat))
        return True

    def after_samples(self) -> None:
        if self.E_e is not None:
            self.pub_ee.publish(Float64(data=float(self.E_e)))
            self.E_e = None

    def weights(self) -> dict:
        out = super().weights()
        grasp = self.env_learner.grasp
        out["grasp"] = None if grasp is None else grasp.params.copy()
        return out

    def observe_push(self, k: int, s) -> None:
        """Feed the crank estimator (eqs. 36-43) one push sample; publish each completed estimate."""
        est = self.estimator
        if est.observe(s.X, s.Xdot):
            self.pub_center.publish(conversions.point_msg(k * self.dt_ns, est.center))
            self.pub_radius.publish(Float64(data=float(est.radius)))
            self.get_logger().info(f"crank estimate {est.estimates}: centre ({est.center[0]:.4f}, "
                                   f"{est.center[1]:.4f}) m, radius {est.radius:.4f} m")

    def rate_values(self) -> dict:
        r = self.rates
        return {"eta_e": r.eta_e, "eta_e_crank": r.eta_e_crank, "eta_kc": r.eta_kc, "eta_bc": r.eta_bc}


def main(args=None) -> int:
    return run_node(EnvIdNode, "env_id_node", args)


if __name__ == "__main__":
    sys.exit(main())
