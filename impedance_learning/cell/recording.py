"""The in-process runner's bag: the messages the node graph would publish, to the same topics.

:class:`InProcessRecorder` is handed to :meth:`experiment.Cell.drive`. Per step k it writes what the
simulator node publishes for state k (``/clock``, ``/ft_sensor/wrench``, ``/joint_states``, every
``pose_period`` steps ``/ee_pose``), then what the controller node publishes in answer
(``/joint_commands``, every ``publish_period`` steps ``/controller/reference``, ``virtual_reference`` and
``impedance``), the trials and phases (``/controller/trials``, ``/controller/phase``), env_id's E_e of each sample it trains on
(``/env_id/identification_error``) and, first,
``/robot_description``, and every ``marker_period`` steps ``/cell/markers`` (with the X_d and virtual X_d
of the last reference message, as the simulator node shows the last it received), serialised
exactly as the nodes serialise them (messages.py), with the topics' QoS (qos.py). Log times are sim time:
k dt for everything of step k. Not written in-process: the learners' other topics (weights, samples,
F_c-hat, crank estimates) and ``/diagnostics``; the report needs none of them.
"""

from __future__ import annotations

import json
from pathlib import Path

from rclpy.serialization import serialize_message
from std_msgs.msg import Float64, String

from impedance_learning import messages
from impedance_learning.bag import BagWriter, qos_dict
from impedance_learning.qos import CLOCK_QOS, DESCRIPTION_QOS, LATCHED_QOS, STATE_PUB_QOS

POSE_PERIOD = 10  # the simulator node's default pose_period
MARKER_PERIOD = 100  # the simulator node's default marker_period
PUBLISH_PERIOD = 10  # the controller node's default publish_period


def _qos(profile) -> list[dict]:
    return [qos_dict(profile.reliability.name.lower(), profile.durability.name.lower(), profile.depth)]


_DEFAULT_QOS = [qos_dict("reliable", "volatile", 10)]  # create_publisher(..., 10)
TOPICS = {
    "/clock": ("rosgraph_msgs/msg/Clock", _qos(CLOCK_QOS)),
    "/ft_sensor/wrench": ("geometry_msgs/msg/WrenchStamped", _qos(STATE_PUB_QOS)),
    "/joint_states": ("sensor_msgs/msg/JointState", _qos(STATE_PUB_QOS)),
    "/ee_pose": ("geometry_msgs/msg/PoseStamped", _qos(STATE_PUB_QOS)),
    "/joint_commands": ("sensor_msgs/msg/JointState", _qos(STATE_PUB_QOS)),
    "/controller/reference": ("geometry_msgs/msg/PoseStamped", _DEFAULT_QOS),
    "/controller/virtual_reference": ("geometry_msgs/msg/PoseStamped", _DEFAULT_QOS),
    "/controller/impedance": ("std_msgs/msg/Float64MultiArray", _DEFAULT_QOS),
    "/controller/trials": ("std_msgs/msg/String", _qos(LATCHED_QOS)),
    "/controller/phase": ("std_msgs/msg/String", _qos(LATCHED_QOS)),
    "/robot_description": ("std_msgs/msg/String", _qos(DESCRIPTION_QOS)),
    "/cell/markers": ("visualization_msgs/msg/MarkerArray", _qos(STATE_PUB_QOS)),
    "/env_id/identification_error": ("std_msgs/msg/Float64", _DEFAULT_QOS),
}


class InProcessRecorder:
    def __init__(self, directory: Path, joint_names: list[str], dt: float, urdf: str):
        self.bag = BagWriter(Path(directory))
        for name, (type_name, qos) in TOPICS.items():
            self.bag.add_topic(name, type_name, qos)
        self.bag.write("/robot_description", serialize_message(String(data=urdf)), 0)
        self.wire = messages.JointStateWire(joint_names)
        self.marker_wire = messages.MarkerWire()
        self.dt_ns = int(round(dt * 1e9))
        self._ns = 0
        self._refs = (None, None)  # X_d and the virtual X_d of the last command, for the markers

    def state(self, k: int, sim) -> None:
        """The simulator node's messages for state k."""
        ns = self._ns = k * self.dt_ns
        self.bag.write("/clock", messages.clock_wire(ns), ns)
        self.bag.write("/ft_sensor/wrench", messages.wrench_wire(ns, sim._F_c), ns)
        self.bag.write("/joint_states", self.wire.encode(ns, sim.q, sim.qdot, sim._tau), ns)
        if k % POSE_PERIOD == 0:
            X, _ = sim.end_point()
            self.bag.write("/ee_pose", messages.pose_wire(ns, X, float(sim.q.sum())), ns)
        if k % MARKER_PERIOD == 0:
            self.bag.write("/cell/markers", self.marker_wire.simulator(ns, sim, *self._refs), ns)

    def command(self, k: int, tau, sample) -> None:
        """The controller node's answer to state k."""
        ns = k * self.dt_ns
        self.bag.write("/joint_commands", self.wire.encode(ns, (), (), tau), ns)
        if k % PUBLISH_PERIOD == 0:  # the simulator node's markers show the last reference it received
            self._refs = (sample.Xd, sample.Xv)
            self.bag.write("/controller/reference", messages.pose_wire(ns, sample.Xd), ns)
            self.bag.write("/controller/virtual_reference", messages.pose_wire(ns, sample.Xv), ns)
            self.bag.write("/controller/impedance",
                           messages.impedance_wire(sample.O_p, sample.O_v, sample.O_f), ns)

    def identification_error(self, k: int, E_e: float) -> None:
        """env_id's E_e (eq. 24 / 49) of a sample it trained on (in contact)."""
        self.bag.write("/env_id/identification_error", serialize_message(Float64(data=float(E_e))), k * self.dt_ns)

    def text(self, topic: str, data: str) -> None:
        self.bag.write(topic, serialize_message(String(data=data)), self._ns)

    def trial(self, metrics: dict) -> None:
        self.text("/controller/trials", json.dumps(metrics, default=float))

    def close(self, done: bool = True) -> None:
        if done:
            self.text("/controller/phase", "done")
            self.text("/controller/trials", json.dumps({"done": True}))
        self.bag.close()
