"""The cell's interfaces, listed once: every topic (name, type, publisher, QoS, period, meaning, the cell's
subscribers, the recording profiles whose bags hold it) and every service (name, type, server).

The nodes create their publishers, subscriptions and services from this table (:func:`publisher`,
:func:`subscription_qos`, :func:`service_name`), the orchestrator waits for the step loop's endpoints of
it, the recorders record what a profile holds (:func:`recorded`), the in-process recorder writes its topics
with its types and QoS, and docs/interfaces.md is written from it (ros/reference.py).
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass

from impedance_learning.core.errors import InputError

from .qos import (CLOCK_QOS, DEFAULT_QOS, DESCRIPTION_QOS, LATCHED_QOS, LATEST_QOS, STATE_PUB_QOS, STATE_QOS,
                  STREAM_QOS)

# Recording profiles (``impedance_cell run --record``, the recorder's ``profile``): which topics a run's bag
# holds, each topic naming the profiles that record it (Topic.recorded_in). ``lean`` leaves out the samples
# and weights streams between the controller and the learners: three quarters of the bytes of a graph bag
# (docs/performance.md, "Recording profiles"), read by none of impedance_cell report, play, render and the
# README's Foxglove view. A topic outside TOPICS (/rosout: the nodes' log lines, /parameter_events, another
# node's) is in every bag.
RECORD_PROFILES = {
    "lean": "what report, play, render and Foxglove's view read: every topic but the samples and weights streams",
    "all": "every topic",
    "none": "no bag, no recorder",
}
DEFAULT_RECORD_PROFILE = "lean"
NO_BAG = "none"
BAG_PROFILES = tuple(p for p in RECORD_PROFILES if p != NO_BAG)  # the profiles a recorder records
RECORD_PROFILE_KEY = "impedance_cell.record_profile"  # the profile, in a bag's metadata.yaml custom_data


@dataclass(frozen=True)
class Topic:
    """One topic. ``qos`` is what its publisher offers; ``subscriber_qos`` what the cell's subscribers
    (``subscribers``, the recorder aside) ask for, where that differs. ``step_loop``: part of the per-step
    exchange, whose endpoints must all have matched before sim time starts. ``recorded_in``: the
    recording profiles whose bags hold it."""

    name: str
    type: str
    publisher: str
    qos: object
    period: str
    meaning: str
    subscribers: tuple[str, ...] = ()
    subscriber_qos: object = None
    step_loop: bool = False
    relative: bool = True  # created by its name without the leading slash (remappable); else as it is
    recorded_in: tuple[str, ...] = BAG_PROFILES

    @property
    def as_created(self) -> str:
        return self.name.lstrip("/") if self.relative else self.name


@dataclass(frozen=True)
class Service:
    name: str
    type: str
    server: str
    meaning: str

    @property
    def as_created(self) -> str:
        """The name the server creates it by: ``~/<name>`` (the server's private namespace)."""
        return "~/" + self.name.rsplit("/", 1)[1]


TOPICS: tuple[Topic, ...] = (
    Topic("/clock", "rosgraph_msgs/msg/Clock", "sim", CLOCK_QOS, "every step",
          "sim time. Readers in the orchestrated cell: the controller and the recorder only "
          "(`sim_time_from_samples`)", subscribers=("controller",), relative=False),
    Topic("/joint_states", "sensor_msgs/msg/JointState", "sim", STATE_PUB_QOS, "every step",
          "joint position, velocity, effort (applied torque); stamp = sim time", subscribers=("controller",),
          subscriber_qos=STATE_QOS, step_loop=True),
    Topic("/ft_sensor/wrench", "geometry_msgs/msg/WrenchStamped", "sim", STATE_PUB_QOS, "every step",
          "force of the environment on the end-effector, frame `world`", subscribers=("controller",),
          subscriber_qos=STATE_QOS, step_loop=True),
    Topic("/ee_pose", "geometry_msgs/msg/PoseStamped", "sim", STATE_PUB_QOS, "every `pose_period` steps",
          "true end-effector pose, frame `world`"),
    Topic("/cell/markers", "visualization_msgs/msg/MarkerArray", "sim", STATE_PUB_QOS,
          "every `marker_period` steps",
          "the cell for Foxglove's 3D panel (namespace `cell`, frame `world`): ids 0 links, 1 joints, 2 surface "
          "or crank, 3 end-effector, 4 X_d, 5 virtual X_d, 6 crank handle"),
    Topic("/robot_description", "std_msgs/msg/String", "sim", DESCRIPTION_QOS, "once, at start",
          "the arm's URDF (as robot_state_publisher offers it)"),
    Topic("/joint_commands", "sensor_msgs/msg/JointState", "controller", STATE_PUB_QOS, "every step",
          "torques in `effort` by joint name; stamp = the `/joint_states` stamp it answers", subscribers=("sim",),
          subscriber_qos=STATE_QOS, step_loop=True),
    Topic("/controller/reference", "geometry_msgs/msg/PoseStamped", "controller", DEFAULT_QOS,
          "every `publish_period` steps", "planned X_d", subscribers=("sim",), subscriber_qos=LATEST_QOS),
    Topic("/controller/virtual_reference", "geometry_msgs/msg/PoseStamped", "controller", DEFAULT_QOS,
          "every `publish_period` steps", "X_d as modified by eqs. 31-32", subscribers=("sim",),
          subscriber_qos=LATEST_QOS),
    Topic("/controller/impedance", "std_msgs/msg/Float64MultiArray", "controller", DEFAULT_QOS,
          "every `publish_period` steps", "12 values M^-1 K, M^-1 B, M^-1 (2x2 row-major), labelled in the layout"),
    Topic("/controller/force_reference", "geometry_msgs/msg/WrenchStamped", "controller", DEFAULT_QOS,
          "every `publish_period` steps", "F_d in the world frame (R F_d) while the force loop applies it, zero "
          "otherwise"),
    Topic("/controller/samples", "std_msgs/msg/Float64MultiArray", "controller", STREAM_QOS,
          "at the end of each learner batch", "the samples of consecutive steps for the learner (layout "
          "`steps@<first step>` x 56 fields, ros/streams.py)", subscribers=("learner",), step_loop=True,
          recorded_in=("all",)),
    Topic("/controller/env_samples", "std_msgs/msg/Float64MultiArray", "controller", STREAM_QOS,
          "at the end of each learner batch, and of each env_id batch with a contact sample",
          "the same for env_id", subscribers=("env_id",), step_loop=True, recorded_in=("all",)),
    Topic("/controller/trials", "std_msgs/msg/String", "controller", LATCHED_QOS, "at the end of each trial",
          "per-trial metrics (JSON), then `{\"done\": true}`"),
    Topic("/controller/phase", "std_msgs/msg/String", "controller", LATCHED_QOS, "at the start of each phase",
          "the phase that starts (`free_motion`, `contact`, `crank`), then `done`"),
    Topic("/learner/weights", "std_msgs/msg/Float64MultiArray", "learner", STREAM_QOS, "after each batch",
          "PCN, VCN, FCN parameters, labelled `<net>@<version>` (version = batches learned; size 0: unchanged)",
          subscribers=("controller",), step_loop=True, recorded_in=("all",)),
    Topic("/env_id/weights", "std_msgs/msg/Float64MultiArray", "env_id", STREAM_QOS,
          "after each batch with a sample it trains on", "surface EIN, crank EIN, grasp K_c/B_c, the same way",
          subscribers=("controller",), step_loop=True, recorded_in=("all",)),
    Topic("/env_id/force_estimate", "geometry_msgs/msg/WrenchStamped", "env_id", DEFAULT_QOS,
          "every `publish_period` steps in contact",
          "F_c-hat (eq. 23, or 48 on the crank) at env_id's weights; stamp = the sample's step times dt"),
    Topic("/env_id/crank_center", "geometry_msgs/msg/PointStamped", "env_id", LATCHED_QOS,
          "after each estimation i", "X_oc-hat (eqs. 38-43), frame `world`; stamp = the completing sample's step "
          "times dt"),
    Topic("/env_id/crank_radius", "std_msgs/msg/Float64", "env_id", LATCHED_QOS, "after each estimation i",
          "r-hat (eqs. 39, 43) [m]"),
    Topic("/env_id/identification_error", "std_msgs/msg/Float64", "env_id", DEFAULT_QOS,
          "per samples message trained on", "E_e (eqs. 24, 49) of the last sample of each samples message that "
          "env_id trained on"),
    Topic("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray", "every node", DEFAULT_QOS,
          "every `diagnostics_period` (wall clock)", "one status per node: counters, rejected inputs, safety, "
          "`matched_endpoints` (docs/reliability.md)", relative=False),
)

SERVICES: tuple[Service, ...] = (
    Service("/sim/start", "std_srvs/srv/Trigger", "sim", "start stepping (when `autostart` is false)"),
    Service("/sim/reset", "std_srvs/srv/Trigger", "sim", "put the arm back to its initial posture (sim time "
            "continues) and clear a latched safe stop"),
    Service("/controller/next_phase", "std_srvs/srv/Trigger", "controller", "end the current phase after the "
            "trial in progress (a crank phase after its estimation); refused when no phase runs"),
    Service("/learner/save_checkpoint", "std_srvs/srv/Trigger", "learner", "write the networks the node trains "
            "to `checkpoint_dir/<node>_<network>.npz`"),
    Service("/learner/load_checkpoint", "std_srvs/srv/Trigger", "learner", "read them back; they reach the "
            "controller with the node's next weights (a missing or mismatched file is refused)"),
    Service("/env_id/save_checkpoint", "std_srvs/srv/Trigger", "env_id", "as the learner's"),
    Service("/env_id/load_checkpoint", "std_srvs/srv/Trigger", "env_id", "as the learner's"),
)

_BY_NAME = {t.name: t for t in TOPICS}
_SERVICES = {s.name: s for s in SERVICES}


def topic(name: str) -> Topic:
    return _BY_NAME[name]


def recorded(profile: str, name: str) -> bool:
    """Whether a bag of recording profile ``profile`` holds topic ``name`` (RECORD_PROFILES)."""
    t = _BY_NAME.get(name)
    return profile in (t.recorded_in if t is not None else BAG_PROFILES)


def recorded_topics(profile: str) -> tuple[str, ...]:
    """The topics of TOPICS a bag of ``profile`` holds."""
    return tuple(t.name for t in TOPICS if recorded(profile, t.name))


def topics_of(node: str) -> list[Topic]:
    """The topics ``node`` publishes (the ones every node publishes included)."""
    return [t for t in TOPICS if t.publisher in (node, "every node")]


def message_class(type_name: str):
    """The rosidl Python class of ``pkg/msg/Type`` (what rosidl_runtime_py's get_message returns)."""
    parts = type_name.split("/")
    if len(parts) != 3 or parts[1] not in ("msg", "srv"):
        raise InputError(f"not an interface type: {type_name!r}")
    try:
        return getattr(importlib.import_module(f"{parts[0]}.{parts[1]}"), parts[2])
    except (ImportError, AttributeError) as exc:
        raise InputError(f"interface type {type_name} is not installed") from exc


def publisher(node, name: str):
    """``node``'s publisher of topic ``name``, with the table's type and QoS."""
    t = _BY_NAME[name]
    return node.create_publisher(message_class(t.type), t.as_created, t.qos)


def subscription(create, name: str, callback, **kwargs):
    """A subscription to topic ``name`` with the table's type and the QoS of the cell's subscribers, made by
    ``create`` (a node's ``create_subscription``, or a FastPath loop's); ``kwargs`` go to it."""
    t = _BY_NAME[name]
    return create(message_class(t.type), t.as_created, callback, subscription_qos(name), **kwargs)


def subscription_qos(name: str):
    """The QoS the cell's subscribers of ``name`` ask for."""
    t = _BY_NAME[name]
    return t.subscriber_qos if t.subscriber_qos is not None else t.qos


def service(node, name: str, callback):
    """``node``'s server of service ``name``, with the table's type."""
    s = _SERVICES[name]
    return node.create_service(message_class(s.type), s.as_created, callback)
