"""``learner_node`` (node ``/learner``): PCN and VCN learning in free motion (eqs. 14-20), FCN learning in
contact (eqs. 28-30, with the rate of eq. 33), from the controller's samples on ``/controller/samples``;
the weights go back on ``/learner/weights`` after every batch (nodes/learning.py)."""

from __future__ import annotations

import sys

from impedance_learning.experiment.roles import build_learner
from impedance_learning.ros.process import run_node

from .learning import LearningNode


class LearnerNode(LearningNode):
    samples_topic = "/controller/samples"
    weights_topic = "/learner/weights"
    title = "learner: PCN, VCN, FCN"

    def __init__(self):
        super().__init__("learner")

    def build(self, sc, p: dict) -> dict:
        self.learner = build_learner(sc)
        return {"pcn": self.learner.pcn, "vcn": self.learner.vcn, "fcn": self.learner.fcn}

    def schedule_of(self, sc):
        return sc.schedule.learner

    def learn(self, k: int, sample, learn: bool) -> bool:
        if learn:
            self.learner.learn(sample)
        return learn

    def rate_values(self) -> dict:
        r = self.rates
        return {"eta_p": r.eta_p, "eta_v": r.eta_v, "eta_f_max": r.eta_f_max, "eta_f_max_crank": r.eta_f_max_crank}


def main(args=None) -> int:
    return run_node(LearnerNode, "learner_node", args)


if __name__ == "__main__":
    sys.exit(main())
