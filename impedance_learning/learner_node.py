"""``learner_node`` (node ``/learner``) and ``env_id_node`` (node ``/env_id``): on-line learning off the
controller's critical path.

Both subscribe to ``/controller/samples`` (batches of the controller's samples), learn from every sample in
order at their own current weights (core/learner.py), and after each batch publish their weights,
versioned by the number of batches learned: ``/learner/weights`` (PCN, VCN, FCN) and ``/env_id/weights``
(surface EIN, crank EIN, grasp K_c/B_c). A network that did not change is sent as "unchanged".
``/env_id`` also publishes the identification error E_e (eqs. 24/49) it computes.
"""

from __future__ import annotations

import sys

import numpy as np
from rclpy.node import Node
from std_msgs.msg import Float64, Float64MultiArray

from impedance_learning import messages
from impedance_learning.cell import scenario as scenarios
from impedance_learning.cell.experiment import Cell
from impedance_learning.qos import STREAM_QOS
from impedance_learning.core.controller import Mode
from impedance_learning.core.crank import GraspModel
from impedance_learning.core.errors import InputError
from impedance_learning.params import Param, declare_all, run_node

PARAMS = [
    Param("scenario", "smoke", "scenario name (config/scenarios) or YAML path (rates, network structure)",
          read_only=True),
    Param("seed", -1, "random seed of the networks; -1: the scenario's (must match the controller's)",
          read_only=True, range=(-1, 2**31 - 1)),
]


class LearningNode(Node):
    """Shared plumbing; ``role`` is "learner" (PCN/VCN/FCN) or "env_id" (EINs and grasp)."""

    def __init__(self, role: str):
        super().__init__(role)
        self.role = role
        p = declare_all(self, PARAMS)
        sc = scenarios.load(p["scenario"], None if p["seed"] < 0 else p["seed"])
        cell = Cell(sc, share=True)  # only its trained networks and learners are used here
        self.cell = cell
        self.nets = ({"pcn": cell.nets["pcn"], "vcn": cell.nets["vcn"], "fcn": cell.nets["fcn"]} if role == "learner"
                     else {"ein": cell.nets["ein"], "ein_crank": cell.nets["ein_crank"]})
        self.grasp: GraspModel | None = None
        self._sent = {n: net.params.copy() for n, net in self.nets.items()}
        self.version = 0
        self.rejected = 0
        self.pub = self.create_publisher(Float64MultiArray, f"{role}/weights", STREAM_QOS)
        self.pub_ee = self.create_publisher(Float64, "env_id/identification_error", 10) if role == "env_id" else None
        self.create_subscription(Float64MultiArray, "controller/samples", self.on_samples, STREAM_QOS)

    def on_samples(self, msg: Float64MultiArray) -> None:
        try:
            batch, samples = messages.samples_from_msg(msg)
        except InputError as exc:
            self.rejected += 1
            self.get_logger().error(f"dropped samples: {exc}")
            return
        if batch != self.version:
            self.get_logger().error(f"samples batch {batch} arrived, expected {self.version}: out of order")
        E_e = None
        for s, learn in samples:
            if not learn:
                continue
            if self.role == "learner":
                self.cell.learner.learn(s)
            else:
                if s.mode is Mode.CRANK and self.grasp is None:
                    cfg = self.cell.ccfg
                    self.grasp = GraspModel(np.diag(cfg.K_model), np.diag(cfg.B_model))
                    self.cell.env_learner.grasp = self.grasp
                E_e = self.cell.env_learner.learn(s)
        self.version = batch + 1
        out = {}
        for name, net in self.nets.items():
            changed = not np.array_equal(net.params, self._sent[name])
            out[name] = net.params.copy() if changed else None
            if changed:
                self._sent[name] = net.params.copy()
        if self.role == "env_id":
            out["grasp"] = None if self.grasp is None else self.grasp.params.copy()
            if E_e is not None:
                self.pub_ee.publish(Float64(data=float(E_e)))
        self.pub.publish(messages.weights_bundle_msg(self.version, out))


def main(args=None) -> int:
    return run_node(lambda: LearningNode("learner"), "learner_node", args)


def env_id_main(args=None) -> int:
    return run_node(lambda: LearningNode("env_id"), "env_id_node", args)


if __name__ == "__main__":
    sys.exit(env_id_main() if "--env-id" in sys.argv else main())
