"""Every node parameter of the cell, declared once: name, default (its type is the parameter's), range or
choices, read-only, and description [unit].

A node declares its list (:data:`PARAMETERS`) with :func:`declare_all`, so ``ros2 param describe`` shows
the description and range, and a bad value (refused by rclpy's range check at declaration, or by a
``choices`` check here) stops the node at start-up with a :class:`ConfigError` naming the parameter. The
shipped parameter files (config/<executable>.yaml) and docs/interfaces.md are written from these lists
(ros/reference.py; a test checks them), and the orchestrator reads its defaults here.

The scenario's values (rates, geometry, schedule, ...) are not node parameters: the controller, the
learners and the simulator take the scenario's name (``scenario``) and read it (experiment/scenario.py).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from impedance_learning.core.errors import ConfigError
from sim_node.safety import SafetyLimits

from .interfaces import BAG_PROFILES, DEFAULT_RECORD_PROFILE, RECORD_PROFILES


@dataclass(frozen=True)
class Param:
    """One parameter: name, default (its type is the parameter's type), description [unit], constraints."""

    name: str
    default: Any
    description: str
    read_only: bool = False
    range: tuple[float, float] | None = None
    choices: tuple[str, ...] | None = None

    def descriptor(self):
        from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor

        text = self.description + (f" (one of: {', '.join(self.choices)})" if self.choices else "")
        d = ParameterDescriptor(description=text, read_only=self.read_only)
        if self.range is not None:
            lo, hi = self.range
            if isinstance(self.default, bool):
                pass
            elif isinstance(self.default, int):
                d.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=0)]
            else:
                d.floating_point_range = [FloatingPointRange(from_value=float(lo), to_value=float(hi), step=0.0)]
        return d


def declare_all(node, params: list[Param]) -> dict[str, Any]:
    """Declare every parameter on ``node``; returns {name: value}. Raises ConfigError naming a bad one."""
    from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException

    values = {}
    for p in params:
        try:
            value = node.declare_parameter(p.name, p.default, p.descriptor()).value
        except (InvalidParameterValueException, InvalidParameterTypeException) as exc:
            raise ConfigError(p.name, str(exc).splitlines()[0]) from exc
        if p.choices is not None and value not in p.choices:
            raise ConfigError(p.name, f"must be one of {list(p.choices)}, got {value!r}")
        if p.range is not None and not isinstance(value, bool) and not p.range[0] <= value <= p.range[1]:
            raise ConfigError(p.name, f"must be in [{p.range[0]}, {p.range[1]}], got {value!r}")
        values[p.name] = value
    return values


# -- parameters several nodes share ---------------------------------------------------------------------
SCENARIO = Param("scenario", "smoke", "scenario name (config/scenarios/NAME.yaml) or YAML path: every node of "
                 "one cell must read the same one", read_only=True)
SEED = Param("seed", -1, "random seed of the networks' initial weights; -1: the scenario's (must be the same "
             "for controller, learner and env_id)", read_only=True, range=(-1, 2**31 - 1))
DIAGNOSTICS_PERIOD = Param("diagnostics_period", 1.0, "wall-clock period of /diagnostics [s]", range=(0.05, 60.0))
SCHEDULE = [
    Param("schedule_batch", -1, "learner (PCN, VCN, FCN): steps per batch of samples (N); -1: the scenario's",
          read_only=True, range=(-1, 10000)),
    Param("schedule_delay", -1, "learner: steps from a batch's last sample to the use of its weights (D); -1: "
          "the scenario's", read_only=True, range=(-1, 10000)),
    Param("env_batch", -1, "env_id (EINs, grasp): steps per batch (N_e); -1: the scenario's", read_only=True,
          range=(-1, 10000)),
    Param("env_delay", -1, "env_id: steps from a batch's last sample to the use of its weights (D_e); -1: the "
          "scenario's", read_only=True, range=(-1, 10000)),
]
SCHEDULE_KEYS = {"schedule_batch": "batch", "schedule_delay": "delay", "env_batch": "env_batch",
                 "env_delay": "env_delay"}  # parameter -> key of the scenario's schedule section
# the step loop's processes (simulator, controller): how their threads are scheduled (fastpath.py)
DDS_SCHED_BATCH = Param("dds_sched_batch", True, "run this process's Fast DDS threads (dds.*) under SCHED_BATCH: "
                        "an arriving sample does not preempt the step loop, which takes what arrived at its next "
                        "wake-up; false: the policy the process started with", read_only=True)
LOOP_PRIORITY = Param("loop_priority", 0, "SCHED_FIFO priority (1-99) of the step loop's thread and of this "
                      "process's Fast DDS threads, as ros2_control's thread_priority; 0: the default policy "
                      "(then dds_sched_batch applies). Needs root, CAP_SYS_NICE or ulimit -r; without it a "
                      "WARN and the default policy. impedance_cell run --realtime gives the controller 50 and "
                      "the simulator 51", read_only=True, range=(0, 99))
SIM_TIME_FROM_SAMPLES = Param("sim_time_from_samples", False, "with use_sim_time: the node's sim time is the step "
                              "of the last sample received times dt (as env_id stamps its estimates), and the node "
                              "does not subscribe to /clock (one reader fewer on a topic of every step; "
                              "impedance_cell run sets it)", read_only=True)
CHECKPOINT_DIR = Param("checkpoint_dir", "checkpoints", "directory of ~/save_checkpoint and ~/load_checkpoint "
                       "(<dir>/<node>_<network>.npz; impedance_cell run: <run>/checkpoints)")

PARAMETERS: dict[str, list[Param]] = {
    "sim": [
        SCENARIO,
        Param("mode", "lockstep", "stepping: lockstep waits for each command; realtime steps at wall-clock pace",
              read_only=True, choices=("lockstep", "realtime")),
        Param("environment", "free", "environment in contact with the end-effector (the controller sets it "
              "between two steps)", choices=("free", "surface", "crank")),
        Param("surface_offset", 0.0, "the surface moved up (+) or down from the scenario's height [m] (the "
              "controller's program sets it between trials of a varied start)", range=(-0.1, 0.1)),
        Param("autostart", True, "start stepping at once; if false, wait for ~/start", read_only=True),
        Param("command_timeout", 0.05, "real-time mode: a command older than this triggers a safe stop [s]",
              read_only=True, range=(0.001, 10.0)),
        Param("safe_stop_damping", 2.0, "joint damping of the safe stop [N m s/rad]", range=(0.0, 100.0)),
        Param("workspace", list(SafetyLimits.workspace), "x_min, x_max, y_min, y_max [m]: an end point outside "
              "trips the latched safe stop (cleared by ~/reset)", read_only=True),
        Param("max_joint_velocity", SafetyLimits.max_joint_velocity, "a joint faster than this [rad/s] trips the "
              "latched safe stop (divergence)", read_only=True, range=(0.1, 1000.0)),
        Param("republish_period", 1.0, "lockstep: re-publish an unanswered state after this wall time [s]",
              range=(0.01, 60.0)),
        Param("lockstep_timeout", 5.0, "lockstep: a state unanswered for this wall time is reported as a "
              "missing command (ERROR in /diagnostics, command_timeouts); the simulator keeps waiting [s]",
              range=(0.1, 3600.0)),
        DIAGNOSTICS_PERIOD,
        Param("pose_period", 10, "publish /ee_pose every this many steps (10: 100 Hz at dt = 1 ms)",
              range=(1, 10000)),
        Param("marker_period", 100, "publish /cell/markers every this many steps (100: 10 Hz at dt = 1 ms)",
              range=(1, 100000)),
        DDS_SCHED_BATCH,
        LOOP_PRIORITY,
    ],
    "controller": [
        SCENARIO,
        SEED,
        *SCHEDULE,
        Param("publish_period", 10, "publish reference, virtual reference, impedance and F_d every this many steps",
              range=(1, 10000)),
        Param("sim_node", "/sim", "name of the simulator node (its 'environment' parameter is set)",
              read_only=True),
        Param("wait_for_weights", True, "true (lockstep): wait for the weights the schedule says are due; false "
              "(real time): never wait, use the newest of those that have arrived (taken after the answer to a "
              "state, one message per weights topic per state answered)", read_only=True),
        Param("catch_up_states", 2, "real time: when late, run the program on up to this many of the states "
              "the simulator published meanwhile (not answered: caught_up_states) before answering the newest, "
              "so that the program's steps stay the simulator's; older ones are skipped (skipped_states). 0: "
              "answer the newest only", read_only=True, range=(0, 1000)),
        Param("weight_timeout", 5.0, "lockstep: after waiting this long [s, wall] for due weights (a learner "
              "died), go on with the last weights and stop waiting (weight_timeouts, WARN)", range=(0.1, 3600.0)),
        DIAGNOSTICS_PERIOD,
        DDS_SCHED_BATCH,
        LOOP_PRIORITY,
    ],
    "learner": [SCENARIO, SEED, *SCHEDULE, CHECKPOINT_DIR, SIM_TIME_FROM_SAMPLES, DIAGNOSTICS_PERIOD],
    "env_id": [
        SCENARIO, SEED, *SCHEDULE, CHECKPOINT_DIR, SIM_TIME_FROM_SAMPLES, DIAGNOSTICS_PERIOD,
        Param("publish_period", 10, "publish F_c-hat of every this many steps in contact on /env_id/force_estimate",
              range=(1, 10000)),
    ],
    "recorder": [
        Param("output", "", "bag directory to write (must not exist or be empty); required", read_only=True),
        Param("profile", DEFAULT_RECORD_PROFILE, "recording profile: which topics to record (ros/interfaces.py; "
              "topics not of the cell, /rosout among them, always): "
              + "; ".join(f"{p} ({RECORD_PROFILES[p]})" for p in BAG_PROFILES), read_only=True, choices=BAG_PROFILES),
        Param("flush_period", 0.5, "wall-clock period at which the chunk in progress is written out; a kill -9 "
              "loses at most this much of what the recorder had taken from its queues [s]", read_only=True, range=(0.05, 60.0)),
        Param("take_period", 0.005, "wall-clock period at which queued messages are taken and written, in the "
              "order they arrived; each topic's queue holds 1000 [s]", read_only=True, range=(0.0005, 0.5)),
        DIAGNOSTICS_PERIOD,
    ],
}


def default(node: str, name: str) -> Any:
    """The declared default of parameter ``name`` of ``node``."""
    for p in PARAMETERS[node]:
        if p.name == name:
            return p.default
    raise KeyError(f"{node} declares no parameter {name!r}")


def load_scenario(values: dict[str, Any]):
    """The scenario a node's parameters name (``scenario``, and ``seed`` and the schedule parameters where
    the node declares them, -1 meaning the scenario's own), validated; ConfigError naming what is wrong."""
    from impedance_learning.experiment import scenario as scenarios

    seed = values.get("seed", -1)
    sc = scenarios.load(values["scenario"], None if seed < 0 else seed)
    changes = {}
    for param, key in SCHEDULE_KEYS.items():
        v = values.get(param, -1)
        if v == 0 or v < -1:
            raise ConfigError(param, "must be >= 1, or -1 for the scenario's")
        if v > 0:
            changes[key] = v
    return sc.replace("schedule", **changes) if changes else sc
