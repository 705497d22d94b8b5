"""What the learner and env_id nodes share: on-line learning off the controller's critical path.

Each subscribes to its samples topic (the controller's samples of consecutive steps, sent when it needs
them), learns from every sample in order at its own current weights (core/learner.py, through
:meth:`LearningNode.learn`), and after each batch publishes its weights, versioned by the number of
batches learned (ros/streams.py); a network that did not change is sent as "unchanged". Both save and
load checkpoints of the networks they train.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from rclpy.node import Node

from impedance_learning.core.errors import CheckpointError, InputError
from impedance_learning.core.learning import LearningRates
from impedance_learning.core.learner import compile_pieces
from impedance_learning.core.loading import load_now
from impedance_learning.core.schedule import LearningSchedule
from impedance_learning.ros import interfaces, sim_time, streams
from impedance_learning.ros.diagnostics import Diagnostics
from impedance_learning.ros.fastpath import FastPath
from impedance_learning.ros.parameters import PARAMETERS, declare_all, load_scenario

CLOCK_POLL_S = 0.01  # the node's sim time is refreshed at least this often [s wall] (fastpath.py)


class LearningNode(Node):
    """The base of the learner and env_id: samples in, weights out, checkpoints.

    A subclass sets :attr:`samples_topic`, :attr:`weights_topic` and :attr:`title`, builds its networks in
    :meth:`build` and learns one sample in :meth:`learn`.
    """

    samples_topic = ""
    weights_topic = ""
    title = ""

    def __init__(self, name: str):
        super().__init__(name)
        p = declare_all(self, PARAMETERS[name])
        self.clock_from_samples = bool(p["sim_time_from_samples"]) and sim_time.uses_sim_time(self)
        if self.clock_from_samples:
            sim_time.drop_clock_subscription(self)
        sc = load_scenario(p)
        self.rates: LearningRates = sc.rates
        self.nets = self.build(sc, p)
        load_now("impedance_learning.core.kernels")  # the compiled passes (numba) now, not at the first step
        compile_pieces()  # and the law's pieces the learners call
        self.schedule: LearningSchedule = self.schedule_of(sc)
        self._sent = {n: net.params.copy() for n, net in self.nets.items()}
        self.version = 0
        self._changed = False  # the current batch has changed a weight
        self.next_step = 0  # the step of the next sample expected
        self.rejected = 0
        self.samples = 0
        self.learned = 0
        self.dt_ns = int(round(sc.dt * 1e9))
        self.pub = interfaces.publisher(self, self.weights_topic)
        # samples and /clock are handled by a thread with a fixed wait set (fastpath.py)
        self.loop = FastPath(self, clock_poll_s=CLOCK_POLL_S)
        self.sub_samples = interfaces.subscription(self.loop.create_subscription, self.samples_topic,
                                                   self.on_samples, raw=True)
        self.diagnostics = Diagnostics(self, self.title, p["diagnostics_period"], self.diagnostic_values,
                                       warn_on=("rejected_samples",), rates=("samples",), lock=self.loop.lock,
                                       endpoints=([self.pub], [self.sub_samples]))
        self.checkpoint_dir = Path(p["checkpoint_dir"])
        interfaces.service(self, f"/{name}/save_checkpoint", self.on_save)
        interfaces.service(self, f"/{name}/load_checkpoint", self.on_load)
        self.loop.start()

    # -- what a subclass provides ------------------------------------------------------------------------
    def build(self, sc, p: dict) -> dict:
        """The networks this node trains, by name; the learning objects they need."""
        raise NotImplementedError

    def schedule_of(self, sc) -> LearningSchedule:
        raise NotImplementedError

    def learn(self, k: int, sample, learn: bool) -> bool:
        """Take the sample of step k (``learn``: whether it is to be learned); True if it changed a weight
        this node publishes (a batch that changed none is not published, where that is the rule)."""
        raise NotImplementedError

    def after_samples(self) -> None:
        """After a samples message has been taken."""

    def weights(self) -> dict:
        """The weights to publish, by name: the networks' (None where unchanged since the last bundle)."""
        out = {}
        for name, net in self.nets.items():
            changed = not np.array_equal(net.params, self._sent[name])
            out[name] = net.params.copy() if changed else None
            if changed:
                self._sent[name] = net.params.copy()
        return out

    def publishes_every_batch(self) -> bool:
        """Whether every batch's weights are published, or only those of batches that changed a weight."""
        return True

    def rate_values(self) -> dict:
        return {}

    # -- samples in, weights out -------------------------------------------------------------------------
    def on_samples(self, data: bytes) -> None:
        try:
            first, samples = streams.samples_from_wire(data)
        except InputError as exc:
            self.rejected += 1
            self.diagnostics.last_reason = f"samples: {exc}"
            self.diagnostics.log("error", "dropped samples", f"dropped samples: {exc}")
            return
        if first < self.next_step:  # a replay or a stray publisher: learning it twice would corrupt the nets
            self.rejected += 1
            self.diagnostics.last_reason = f"samples from step {first}, expected {self.next_step}: old"
            self.diagnostics.log("error", "dropped samples", f"dropped samples from step {first}: expected "
                                 f"{self.next_step} (old)")
            return
        if first > self.next_step:
            self.get_logger().error(f"samples from step {first} arrived, expected {self.next_step}: a gap")
        self.next_step = first + len(samples)
        if self.clock_from_samples and samples:
            sim_time.set_sim_time(self, (self.next_step - 1) * self.dt_ns)
        for i, (s, learn) in enumerate(samples):
            k = first + i  # the step of this sample
            self.samples += 1
            self.learned += int(learn)
            self._changed |= self.learn(k, s, learn)
            if self.schedule.ends_batch(k):  # (a batch may span two samples messages)
                if self.publishes_every_batch() or self._changed:
                    self.publish_weights((k + 1) // self.schedule.batch)
                self._changed = False
        self.after_samples()

    def publish_weights(self, version: int) -> None:
        """The weights after ``version`` batches."""
        self.version = version
        self.pub.publish(streams.weights_bundle_wire(version, self.weights()))

    # -- checkpoints (std_srvs/Trigger) ------------------------------------------------------------------
    def _paths(self) -> dict:
        return {name: self.checkpoint_dir / f"{self.get_name()}_{name}.npz" for name in self.nets}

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
        return dict(samples=self.samples, learned=self.learned, rejected_samples=self.rejected,
                    weights_version=self.version, next_step=self.next_step, **self.rate_values())

    def destroy_node(self):
        self.loop.stop()
        return super().destroy_node()
