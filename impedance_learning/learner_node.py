"""``learner_node`` (node ``/learner``) and ``env_id_node`` (node ``/env_id``): on-line learning off the
controller's critical path.

The learner subscribes to ``/controller/samples``, env_id to ``/controller/env_samples`` (the controller's
samples of consecutive steps, sent when each needs them); both learn from every sample in
order at their own current weights (core/learner.py), and after each batch publish their weights,
versioned by the number of batches learned: ``/learner/weights`` (PCN, VCN, FCN) and ``/env_id/weights``
(surface EIN, crank EIN, grasp K_c/B_c). A network that did not change is sent as "unchanged".
``/env_id`` also publishes the identification error E_e (eqs. 24/49) and F_c-hat it computes, and runs
the crank estimator (eqs. 36-43) on the samples of the push: each completed estimate i is published on
``/env_id/crank_center`` and ``/env_id/crank_radius`` (transient local, so a late subscriber gets the last).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from rclpy.node import Node
from geometry_msgs.msg import PointStamped, WrenchStamped
from std_msgs.msg import Float64, Float64MultiArray
from std_srvs.srv import Trigger

from impedance_learning import messages, sim_time
from impedance_learning.cell import scenario as scenarios
from impedance_learning.cell.experiment import Cell
from impedance_learning.qos import LATCHED_QOS, STREAM_QOS
from impedance_learning.core.controller import Mode
from impedance_learning.core.crank import GraspModel
from impedance_learning.core.learner import EnvironmentLearner
from impedance_learning.diagnostics import Diagnostics
from impedance_learning.core.errors import CheckpointError, InputError
from impedance_learning.fastpath import FastPath
from impedance_learning.params import SCHEDULE_PARAMS, Param, apply_schedule, declare_all, run_node

CLOCK_POLL_S = 0.01  # the node's sim time is refreshed at least this often [s wall] (fastpath.py)

PARAMS = [
    Param("scenario", "smoke", "scenario name (config/scenarios) or YAML path (rates, network structure)",
          read_only=True),
    Param("seed", -1, "random seed of the networks; -1: the scenario's (must match the controller's)",
          read_only=True, range=(-1, 2**31 - 1)),
    Param("diagnostics_period", 1.0, "wall-clock period of /diagnostics [s]", range=(0.05, 60.0)),
    Param("publish_period", 10, "env_id: publish F_c-hat of every this many steps in contact", range=(1, 10000)),
    Param("checkpoint_dir", "checkpoints", "directory of ~/save_checkpoint and ~/load_checkpoint "
          "(<dir>/<node>_<network>.npz)"),
    Param("sim_time_from_samples", False, "with use_sim_time: the node's sim time is the step of the last "
          "sample received times dt (as env_id stamps its estimates), and the node does not subscribe to /clock "
          "(one reader fewer on a topic of every step; impedance_cell run sets it)", read_only=True),
] + SCHEDULE_PARAMS


class LearningNode(Node):
    """Shared plumbing; ``role`` is "learner" (PCN/VCN/FCN) or "env_id" (EINs and grasp)."""

    def __init__(self, role: str):
        super().__init__(role)
        self.role = role
        p = declare_all(self, PARAMS)
        self.clock_from_samples = bool(p["sim_time_from_samples"]) and sim_time.uses_sim_time(self)
        if self.clock_from_samples:
            sim_time.drop_clock_subscription(self)
        sc = scenarios.load(p["scenario"], None if p["seed"] < 0 else p["seed"])
        apply_schedule(sc.values, p)
        cell = Cell(sc, share=True)  # only its trained networks and learners are used here
        self.cell = cell
        self.nets = ({"pcn": cell.nets["pcn"], "vcn": cell.nets["vcn"], "fcn": cell.nets["fcn"]} if role == "learner"
                     else {"ein": cell.nets["ein"], "ein_crank": cell.nets["ein_crank"]})
        self.grasp: GraspModel | None = None
        self._sent = {n: net.params.copy() for n, net in self.nets.items()}
        self.version = 0
        self.schedule = cell.schedule if role == "learner" else cell.env_schedule
        self.next_step = 0  # the step of the next sample expected
        self._trained = False  # env_id: the current batch has a sample it trains on
        self.rejected = 0
        self.samples = 0
        self.learned = 0
        self.pub = self.create_publisher(Float64MultiArray, f"{role}/weights", STREAM_QOS)
        self.pub_ee = self.create_publisher(Float64, "env_id/identification_error", 10) if role == "env_id" else None
        self.pub_force = (self.create_publisher(WrenchStamped, "env_id/force_estimate", 10) if role == "env_id"
                          else None)
        if role == "env_id":  # the crank estimator of section 5.2.1, fed the push's samples
            self.estimator = cell.estimator
            self.pub_center = self.create_publisher(PointStamped, "env_id/crank_center", LATCHED_QOS)
            self.pub_radius = self.create_publisher(Float64, "env_id/crank_radius", LATCHED_QOS)
        self.dt_ns = int(round(cell.dt * 1e9))
        self.publish_period = p["publish_period"]
        # samples and /clock are handled by a thread with a fixed wait set (fastpath.py)
        self.loop = FastPath(self, clock_poll_s=CLOCK_POLL_S)
        topic = "controller/samples" if role == "learner" else "controller/env_samples"
        self.sub_samples = self.loop.create_subscription(Float64MultiArray, topic, self.on_samples, STREAM_QOS,
                                                         raw=True)
        title = "learner: PCN, VCN, FCN" if role == "learner" else "env_id: EIN, grasp"
        self.diagnostics = Diagnostics(self, title, p["diagnostics_period"], self.diagnostic_values,
                                       warn_on=("rejected_samples",), rates=("samples",), lock=self.loop.lock,
                                       endpoints=([self.pub], [self.sub_samples]))
        self.checkpoint_dir = Path(p["checkpoint_dir"])
        self.create_service(Trigger, "~/save_checkpoint", self.on_save)
        self.create_service(Trigger, "~/load_checkpoint", self.on_load)
        self.loop.start()

    # -- checkpoints (std_srvs/Trigger) ---------------------------------------------------------------
    def _paths(self) -> dict:
        return {name: self.checkpoint_dir / f"{self.role}_{name}.npz" for name in self.nets}

    def on_save(self, request, response):
        """Write the networks this node trains, as they are now."""
        try:
            self.checkpoint_dir.mkdir(parents=True, exist_ok=True)
            with self.loop.lock:
                for name, path in self._paths().items():
                    self.nets[name].save(path)
        except OSError as exc:
            response.success, response.message = False, f"cannot write {self.checkpoint_dir}: {exc}"
            return response
        response.success = True
        response.message = f"saved {', '.join(self.nets)} to {self.checkpoint_dir} at version {self.version}"
        return response

    def on_load(self, request, response):
        """Replace the networks this node trains by the checkpoint's; they reach the controller with the
        next weights this node publishes (lockstep runs that load a checkpoint are not comparable with
        in-process runs)."""
        try:
            with self.loop.lock:
                for name, path in self._paths().items():
                    self.nets[name].load(path)
        except (CheckpointError, InputError) as exc:
            response.success, response.message = False, str(exc)
            return response
        response.success, response.message = True, f"loaded {', '.join(self.nets)} from {self.checkpoint_dir}"
        return response

    def diagnostic_values(self) -> dict:
        r = self.cell.rates
        rates = ({"eta_p": r.eta_p, "eta_v": r.eta_v, "eta_f_max": r.eta_f_max, "eta_f_max_crank": r.eta_f_max_crank}
                 if self.role == "learner" else
                 {"eta_e": r.eta_e, "eta_e_crank": r.eta_e_crank, "eta_kc": r.eta_kc, "eta_bc": r.eta_bc})
        return dict(samples=self.samples, learned=self.learned, rejected_samples=self.rejected,
                    weights_version=self.version, next_step=self.next_step, **rates)

    def destroy_node(self):
        self.loop.stop()
        return super().destroy_node()

    def on_samples(self, data: bytes) -> None:
        try:
            first, samples = messages.samples_from_wire(data)
        except InputError as exc:
            self.rejected += 1
            self.diagnostics.last_reason = f"samples: {exc}"
            self.get_logger().error(f"dropped samples: {exc}", throttle_duration_sec=1.0)
            return
        if first < self.next_step:  # a replay or a stray publisher: learning it twice would corrupt the nets
            self.rejected += 1
            self.diagnostics.last_reason = f"samples from step {first}, expected {self.next_step}: old"
            self.get_logger().error(f"dropped samples from step {first}: expected {self.next_step} (old)",
                                    throttle_duration_sec=1.0)
            return
        if first > self.next_step:
            self.get_logger().error(f"samples from step {first} arrived, expected {self.next_step}: a gap")
        self.next_step = first + len(samples)
        if self.clock_from_samples and samples:
            sim_time.set_sim_time(self, (self.next_step - 1) * self.dt_ns)
        E_e = None
        for i, (s, learn) in enumerate(samples):
            k = first + i  # the step of this sample
            self.samples += 1
            self.learned += int(learn)
            if self.role == "env_id":
                if learn and EnvironmentLearner.trains_on(s):
                    self._trained = True
                elif s.mode is Mode.PUSH:
                    self.observe_push(k, s)
            if learn:
                if self.role == "learner":
                    self.cell.learner.learn(s)
                else:
                    if s.mode is Mode.CRANK and self.grasp is None:
                        cfg = self.cell.ccfg
                        self.grasp = GraspModel(np.diag(cfg.K_model), np.diag(cfg.B_model))
                        self.cell.env_learner.grasp = self.grasp
                    E = self.cell.env_learner.learn(s)
                    if self.cell.env_learner.trains_on(s):  # E_e is defined in contact only
                        E_e = E
                    if k % self.publish_period == 0 and self.cell.env_learner.trains_on(s):
                        self.pub_force.publish(messages.wrench_msg(k * self.dt_ns, self.cell.env_learner.F_hat))
            if self.schedule.ends_batch(k):
                if self.role == "learner" or self._trained:  # env_id: only batches that changed something
                    self.publish_weights((k + 1) // self.schedule.batch)
                self._trained = False
        if E_e is not None:
            self.pub_ee.publish(Float64(data=float(E_e)))

    def observe_push(self, k: int, s) -> None:
        """Feed the crank estimator (eqs. 36-43) one push sample; publish each completed estimate."""
        if self.estimator.observe(s.X, s.Xdot):
            self.pub_center.publish(messages.point_msg(k * self.dt_ns, self.estimator.center))
            self.pub_radius.publish(Float64(data=float(self.estimator.radius)))
            self.get_logger().info(f"crank estimate {self.estimator.estimates}: centre "
                                   f"({self.estimator.center[0]:.4f}, {self.estimator.center[1]:.4f}) m, "
                                   f"radius {self.estimator.radius:.4f} m")

    def publish_weights(self, version: int) -> None:
        """The weights after ``version`` batches; a network unchanged since the last bundle is sent as None."""
        self.version = version
        out = {}
        for name, net in self.nets.items():
            changed = not np.array_equal(net.params, self._sent[name])
            out[name] = net.params.copy() if changed else None
            if changed:
                self._sent[name] = net.params.copy()
        if self.role == "env_id":
            out["grasp"] = None if self.grasp is None else self.grasp.params.copy()
        self.pub.publish(messages.weights_bundle_wire(version, out))


def main(args=None) -> int:
    return run_node(lambda: LearningNode("learner"), "learner_node", args)


def env_id_main(args=None) -> int:
    return run_node(lambda: LearningNode("env_id"), "env_id_node", args)


if __name__ == "__main__":
    sys.exit(env_id_main() if "--env-id" in sys.argv else main())
