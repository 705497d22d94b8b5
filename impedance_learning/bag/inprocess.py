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
F_c-hat, crank estimates) and ``/diagnostics``; the report needs none of them. What it writes is in every
recording profile that writes a bag (ros/interfaces.py): the profile, named in metadata.yaml's
``custom_data``, changes nothing in-process (:func:`topics_for` refuses one that would leave a topic out).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from rclpy.serialization import serialize_message
from std_msgs.msg import Float64, String

from impedance_learning.core.errors import ConfigError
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


def topics_for(profile: str) -> tuple[interfaces.Topic, ...]:
    """The topics the in-process recorder writes under recording profile ``profile``: TOPICS and the
    profile's in common, which must be all of TOPICS (each is written per step or per trial); ConfigError
    naming the profile otherwise."""
    chosen = tuple(t for t in TOPICS if interfaces.recorded(profile, t.name))
    if chosen != TOPICS:
        left_out = [t.name for t in TOPICS if t not in chosen]
        raise ConfigError("record", f"{profile}: the in-process recorder cannot leave out {', '.join(left_out)}")
    return chosen


def offered(topic: interfaces.Topic) -> list[dict]:
    """The topic's offered QoS as rosbag2 writes it in a bag."""
    q = topic.qos
    return [qos_dict(q.reliability.name.lower(), q.durability.name.lower(), q.depth)]


def _joint_values(states: list) -> np.ndarray:
    """/joint_states' values of SimStates: positions, velocities, efforts, (n, 3 m)."""
    return np.hstack([np.array([s.q for s in states]), np.array([s.qdot for s in states]),
                      np.array([s.tau for s in states])])


class InProcessRecorder:
    def __init__(self, directory: Path, joint_names: list[str], dt: float, urdf: str,
                 profile: str = interfaces.DEFAULT_RECORD_PROFILE):
        topics = topics_for(profile)
        self.bag = BagWriter(Path(directory), custom_data={interfaces.RECORD_PROFILE_KEY: profile})
        for topic in topics:
            self.bag.add_topic(topic.name, topic.type, offered(topic))
        self.wire = wire.JointStateWire(joint_names)
        self.n = n = len(joint_names)
        js = self.wire
        # the per-step messages, written a block at a time (bag/blocks.py): the same bytes as one by one
        # (values as the simulator's states and the controller's torques: numpy turns a block of them into
        # arrays at once, far quicker than a step at a time)
        kinds = [FixedKind("/clock", 0, lambda ns, v: wire.clock_wire(ns)),
                 FixedKind("/ft_sensor/wrench", 2, wire.wrench_wire, extract=lambda states: [s.F_c for s in states]),
                 FixedKind("/joint_states", 3 * n, lambda ns, v: js.encode(ns, v[:n], v[n:2 * n], v[2 * n:]),
                           extract=_joint_values),
                 FixedKind("/joint_commands", n, lambda ns, v: js.encode(ns, (), (), v), extract=lambda taus: taus),
                 FixedKind("/env_id/identification_error", 1,
                           lambda ns, v: serialize_message(Float64(data=float(v[0]))), stamped=False),
                 FixedKind("/ee_pose", 4, wire.pose_values_wire),
                 FixedKind("/controller/reference", 4, wire.pose_values_wire),
                 FixedKind("/controller/virtual_reference", 4, wire.pose_values_wire),
                 FixedKind("/controller/impedance", 12, lambda ns, v: wire.impedance_values_wire(v), stamped=False)]
        self.block = MessageBlock(self.bag, kinds)
        (self._clock, self._wrench, self._joints, self._command, self._E_e, self._pose, self._reference,
         self._virtual, self._impedance) = range(len(kinds))
        self._unturned = wire.yaw_quaternion(0.0)  # (the references' orientation)
        self._wrench_states = self.block.objects(self._wrench)
        self._joint_states = self.block.objects(self._joints)
        self._commands = self.block.objects(self._command)
        self._code = {t.name: self.block.bytes_code(t.name) for t in topics}
        self._state_group = self.block.group((self._clock, self._wrench, self._joints))  # a state's messages
        self.block.add_bytes(self._code["/robot_description"], 0, serialize_message(String(data=urdf)))
        self.marker_wire = markers.MarkerWire()
        self.dt_ns = int(round(dt * 1e9))
        self._ns = 0
        self._refs = (None, None)  # X_d and the virtual X_d of the last command, for the markers

    def _bytes(self, topic: str, data: bytes, ns: int) -> None:
        self.block.add_bytes(self._code[topic], ns, data)

    def state(self, k: int, sim, state=None) -> None:
        """The simulator node's messages for state k; ``state``: the simulator's SimState of it, kept (its
        arrays are never changed after), else taken from ``sim`` (sim.state())."""
        ns = self._ns = k * self.dt_ns
        st = sim.state() if state is None else state
        self._wrench_states.append(st)
        self._joint_states.append(st)
        self.block.mark(self._state_group, ns)
        if k % POSE_PERIOD == 0:
            X, _ = sim.end_point()
            self.block.add(self._pose, ns, (X[0], X[1], *wire.yaw_quaternion(float(sim.q.sum()))))
        if k % MARKER_PERIOD == 0:
            self._bytes("/cell/markers", self.marker_wire.simulator(ns, sim, *self._refs), ns)

    def command(self, k: int, tau, sample) -> None:
        """The controller node's answer to state k."""
        ns = k * self.dt_ns
        if len(tau) == self.n:
            self._commands.append(tau)  # (the controller's torque of a step is a new array, never changed)
            self.block.mark(self._command, ns)
        else:  # (not a command the controller sends; encoded as the node would)
            self._bytes("/joint_commands", self.wire.encode(ns, (), (), [float(t) for t in tau]), ns)
        if k % PUBLISH_PERIOD == 0:  # the simulator node's markers show the last reference it received
            self._refs = (sample.Xd, sample.Xv)
            add = self.block.add
            add(self._reference, ns, (sample.Xd[0], sample.Xd[1], *self._unturned))
            add(self._virtual, ns, (sample.Xv[0], sample.Xv[1], *self._unturned))
            add(self._impedance, ns, (*sample.O_p.ravel().tolist(), *sample.O_v.ravel().tolist(),
                                      *sample.O_f.ravel().tolist()))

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


def recorder_for(directory: Path, scenario, profile: str = interfaces.DEFAULT_RECORD_PROFILE):
    """What run_scenario takes as ``recorder``: a function of the in-process cell making its bag."""
    def make(cell) -> InProcessRecorder:
        return InProcessRecorder(Path(directory), cell.sim.arm.joint_names, cell.dt, scenario.urdf.read_text(),
                                 profile)

    return make
