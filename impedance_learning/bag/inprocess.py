"""The in-process runner's bag: the messages the node graph would publish, to the same topics.

:class:`InProcessRecorder` is handed to :meth:`experiment.runner.InProcessCell.drive`. Per step k it writes what the
simulator node publishes for state k (``/clock``, ``/ft_sensor/wrench``, ``/joint_states``, every
``pose_period`` steps ``/ee_pose``), then what the controller node publishes in answer
(``/joint_commands``, every ``publish_period`` steps ``/controller/reference``, ``virtual_reference`` and
``impedance``), the trials and phases (``/controller/trials``, ``/controller/phase``), env_id's E_e of each sample it trains on
(``/env_id/identification_error``) and, first,
``/robot_description``, and every ``marker_period`` steps ``/cell/markers`` (with the X_d and virtual X_d
of the last reference message, as the simulator node shows the last it received), serialised
exactly as the nodes serialise them (ros/wire.py), with the topics' QoS (ros/interfaces.py). Log times are sim time:
k dt for everything of step k. Not written in-process: the learners' other topics (weights, samples,
F_c-hat, crank estimates) and ``/diagnostics``; the report needs none of them.
"""

from __future__ import annotations

import json
from pathlib import Path

from rclpy.serialization import serialize_message
from std_msgs.msg import Float64, String

from impedance_learning.ros import interfaces, markers, wire
from impedance_learning.ros.parameters import default

from .blocks import FixedKind, MessageBlock
from .writer import BagWriter, qos_dict

# the periods of the nodes' defaults, as a graph run with the shipped parameter files has them
POSE_PERIOD = default("sim", "pose_period")
MARKER_PERIOD = default("sim", "marker_period")
PUBLISH_PERIOD = default("controller", "publish_period")
# what the in-process runner writes: every topic the graph's simulator and controller publish but the
# samples for the learners (which learn in the same process), and env_id's E_e
TOPICS = tuple(t for t in interfaces.TOPICS if (t.publisher in ("sim", "controller") and not t.name.endswith("samples"))
               or t.name == "/env_id/identification_error")


def offered(topic: interfaces.Topic) -> list[dict]:
    """The topic's offered QoS as rosbag2 writes it in a bag."""
    q = topic.qos
    return [qos_dict(q.reliability.name.lower(), q.durability.name.lower(), q.depth)]


class InProcessRecorder:
    def __init__(self, directory: Path, joint_names: list[str], dt: float, urdf: str):
        self.bag = BagWriter(Path(directory))
        for topic in TOPICS:
            self.bag.add_topic(topic.name, topic.type, offered(topic))
        self.wire = wire.JointStateWire(joint_names)
        self.n = n = len(joint_names)
        js = self.wire
        # the per-step messages, written a block at a time (bag/blocks.py): the same bytes as one by one
        kinds = [FixedKind("/clock", 0, lambda ns, v: wire.clock_wire(ns)),
                 FixedKind("/ft_sensor/wrench", 2, wire.wrench_wire),
                 FixedKind("/joint_states", 3 * n, lambda ns, v: js.encode(ns, v[:n], v[n:2 * n], v[2 * n:])),
                 FixedKind("/joint_commands", n, lambda ns, v: js.encode(ns, (), (), v)),
                 FixedKind("/env_id/identification_error", 1,
                           lambda ns, v: serialize_message(Float64(data=float(v[0]))), stamped=False)]
        self.block = MessageBlock(self.bag, kinds)
        self._clock, self._wrench, self._joints, self._command, self._E_e = range(len(kinds))
        self._code = {t.name: self.block.bytes_code(t.name) for t in TOPICS}
        self.block.add_bytes(self._code["/robot_description"], 0, serialize_message(String(data=urdf)))
        self.marker_wire = markers.MarkerWire()
        self.dt_ns = int(round(dt * 1e9))
        self._ns = 0
        self._refs = (None, None)  # X_d and the virtual X_d of the last command, for the markers

    def _bytes(self, topic: str, data: bytes, ns: int) -> None:
        self.block.add_bytes(self._code[topic], ns, data)

    def state(self, k: int, sim) -> None:
        """The simulator node's messages for state k."""
        ns = self._ns = k * self.dt_ns
        add = self.block.add
        add(self._clock, ns, ())
        add(self._wrench, ns, sim._F_c.tolist())
        add(self._joints, ns, sim.q.tolist() + sim.qdot.tolist() + sim._tau.tolist())
        if k % POSE_PERIOD == 0:
            X, _ = sim.end_point()
            self._bytes("/ee_pose", wire.pose_wire(ns, X, float(sim.q.sum())), ns)
        if k % MARKER_PERIOD == 0:
            self._bytes("/cell/markers", self.marker_wire.simulator(ns, sim, *self._refs), ns)

    def command(self, k: int, tau, sample) -> None:
        """The controller node's answer to state k."""
        ns = k * self.dt_ns
        effort = tau.tolist() if hasattr(tau, "tolist") else list(tau)
        if len(effort) == self.n:
            self.block.add(self._command, ns, effort)
        else:  # (not a command the controller sends; encoded as the node would)
            self._bytes("/joint_commands", self.wire.encode(ns, (), (), effort), ns)
        if k % PUBLISH_PERIOD == 0:  # the simulator node's markers show the last reference it received
            self._refs = (sample.Xd, sample.Xv)
            self._bytes("/controller/reference", wire.pose_wire(ns, sample.Xd), ns)
            self._bytes("/controller/virtual_reference", wire.pose_wire(ns, sample.Xv), ns)
            self._bytes("/controller/impedance", wire.impedance_wire(sample.O_p, sample.O_v, sample.O_f), ns)

    def identification_error(self, k: int, E_e: float) -> None:
        """env_id's E_e (eq. 24 / 49) of a sample it trained on (in contact)."""
        self.block.add(self._E_e, k * self.dt_ns, (float(E_e),))

    def text(self, topic: str, data: str) -> None:
        self._bytes(topic, serialize_message(String(data=data)), self._ns)

    def trial(self, metrics: dict) -> None:
        self.text("/controller/trials", json.dumps(metrics, default=float))

    def close(self, done: bool = True) -> None:
        """Finish the bag (once; a second call does nothing)."""
        if self.bag.closed:
            return
        if done:
            self.text("/controller/phase", "done")
            self.text("/controller/trials", json.dumps({"done": True}))
        try:
            self.block.flush()
        finally:
            self.bag.close()


def recorder_for(directory: Path, scenario):
    """What run_scenario takes as ``recorder``: a function of the in-process cell making its bag."""
    def make(cell) -> InProcessRecorder:
        return InProcessRecorder(Path(directory), cell.sim.arm.joint_names, cell.dt, scenario.urdf.read_text())

    return make
