"""``sim_node`` (node ``/sim``): the simulated arm and its environments as a ROS 2 node.

Publishes sim time on ``/clock`` and, every step, ``/joint_states``, ``/ft_sensor/wrench`` and
``/ee_pose``; accepts torques on ``/joint_commands``. In lockstep mode (default) the simulator advances
only when the command answering the current state (same stamp) has arrived; in real-time mode it steps
on a wall-clock timer holding the last command, and a command older than ``command_timeout`` triggers a
safe stop (zero torque plus joint damping). Malformed commands are logged, counted in ``/diagnostics``
and dropped; they never reach the physics.
"""

from __future__ import annotations

import collections
import sys
import time
from pathlib import Path

import numpy as np
from geometry_msgs.msg import PoseStamped, WrenchStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from visualization_msgs.msg import MarkerArray
from std_srvs.srv import Trigger

from impedance_learning import messages
from impedance_learning.diagnostics import Diagnostics
from impedance_learning.fastpath import IDLE_WAKE_NS as IDLE_WAIT_NS
from impedance_learning.fastpath import FastPath, take_newest
from impedance_learning.core.arm_model import ArmModel, check_planar_arm
from impedance_learning.core.errors import ConfigError, ImpedanceError, InputError, ModelError
from impedance_learning.params import DDS_SCHED_PARAM, LOOP_PRIORITY_PARAM, Param, declare_all, run_node
from impedance_learning.qos import CLOCK_QOS, DESCRIPTION_QOS, STATE_PUB_QOS, STATE_QOS

from .deadlines import next_deadline
from .environments import CrankConfig, SurfaceConfig
from .physics import ArmSimulator, EnvironmentKind
from .safety import SafetyLimits, safe_stop_torque, violation

PARAMS = [
    Param("urdf", "", "path of the arm's URDF; empty: config/arm.urdf of the package", read_only=True),
    Param("dt", 0.001, "simulation step [s]", read_only=True, range=(1e-5, 0.01)),
    Param("mode", "lockstep", "stepping: lockstep waits for each command; realtime steps at wall-clock pace",
          read_only=True, choices=("lockstep", "realtime")),
    Param("environment", "free", "environment in contact with the end-effector",
          choices=("free", "surface", "crank")),
    Param("initial_positions", [1.2, 0.6, 0.6, 0.6], "guess for the initial joint angles [rad]; refined by IK "
          "onto initial_end_point", read_only=True),
    Param("initial_end_point", [0.0, 0.0], "initial end-point position X [m]", read_only=True),
    Param("command_timeout", 0.05, "real-time mode: a command older than this triggers a safe stop [s]",
          read_only=True, range=(0.001, 10.0)),
    Param("safe_stop_damping", 2.0, "joint damping of the safe stop [N m s/rad]", range=(0.0, 100.0)),
    Param("workspace", list(SafetyLimits.workspace), "x_min, x_max, y_min, y_max [m]: an end point outside "
          "trips the latched safe stop (cleared by ~/reset)", read_only=True),
    Param("max_joint_velocity", SafetyLimits.max_joint_velocity, "a joint faster than this [rad/s] trips the "
          "latched safe stop (divergence)", read_only=True, range=(0.1, 1000.0)),
    Param("republish_period", 1.0, "lockstep: re-publish an unanswered state after this wall time [s]",
          range=(0.01, 60.0)),
    Param("lockstep_timeout", 5.0, "lockstep: a state unanswered for this wall time is reported as a missing "
          "command (ERROR in /diagnostics, command_timeouts); the simulator keeps waiting [s]",
          range=(0.1, 3600.0)),
    Param("autostart", True, "start stepping at once; if false, wait for ~/start", read_only=True),
    Param("diagnostics_period", 1.0, "wall-clock period of /diagnostics [s]", range=(0.05, 60.0)),
    Param("pose_period", 10, "publish /ee_pose every this many steps (10: 100 Hz at dt = 1 ms)",
          range=(1, 10000)),
    Param("marker_period", 100, "publish /cell/markers every this many steps (100: 10 Hz at dt = 1 ms)",
          range=(1, 100000)),
    DDS_SCHED_PARAM,
    LOOP_PRIORITY_PARAM,
]


class SimNode(Node):
    def __init__(self):
        super().__init__("sim")
        p = declare_all(self, PARAMS)
        urdf = Path(p["urdf"]) if p["urdf"] else _package_config() / "arm.urdf"
        try:
            arm = ArmModel(urdf)
            check_planar_arm(arm)
        except ModelError as exc:
            raise ConfigError("urdf", str(exc)) from exc
        if len(p["initial_positions"]) != arm.n_joints:
            raise ConfigError("initial_positions", f"needs {arm.n_joints} values")
        if len(p["initial_end_point"]) != 2:
            raise ConfigError("initial_end_point", "needs 2 values")
        q0 = arm.inverse_kinematics(np.asarray(p["initial_end_point"], float),
                                    np.asarray(p["initial_positions"], float))
        self.sim = ArmSimulator(arm, q0, p["dt"], SurfaceConfig(), CrankConfig())
        self.sim.set_environment(p["environment"])
        self.names = arm.joint_names
        self.q0 = q0
        self.dt_ns = int(round(p["dt"] * 1e9))
        self.lockstep = p["mode"] == "lockstep"
        self.timeout_ns = int(p["command_timeout"] * 1e9)
        self.damping = p["safe_stop_damping"]
        self.counters = {"steps": 0, "rejected_commands": 0, "stale_commands": 0, "republished_states": 0,
                         "deadline_misses": 0, "safe_stop_steps": 0,
                         "held_commands": 0, "failed_steps": 0, "command_timeouts": 0, "safety_trips": 0}
        ws = [float(v) for v in p["workspace"]]
        if len(ws) != 4 or not (ws[0] < ws[1] and ws[2] < ws[3]):
            raise ConfigError("workspace", f"must be [x_min, x_max, y_min, y_max] with min < max, got {ws}")
        self.limits = SafetyLimits(tuple(ws), p["max_joint_velocity"])
        self.tripped = ""  # why the latched safe stop holds, if it does
        self.lockstep_timeout = p["lockstep_timeout"]
        self._step_wall = time.monotonic()  # wall time of the last step (lockstep: the wait for its answer)
        self._stalled = False
        self._tau_step = -1
        self.safe_stopped = False
        self.running = p["autostart"]
        self._tau = np.zeros(arm.n_joints)
        self._tau_wall = time.monotonic()
        self._last_publish_wall = time.monotonic()
        self._last_publish_ns = time.time_ns()
        self._latency = collections.deque(maxlen=1000)  # wall time from a state to its command [s]
        self.pose_period = p["pose_period"]
        self.loop = FastPath(self, batch_dds=p["dds_sched_batch"], priority=p["loop_priority"])

        self.pub_clock = self.create_publisher(Clock, "/clock", CLOCK_QOS)
        self.pub_js = self.create_publisher(JointState, "joint_states", STATE_PUB_QOS)
        self.pub_wrench = self.create_publisher(WrenchStamped, "ft_sensor/wrench", STATE_PUB_QOS)
        self.pub_pose = self.create_publisher(PoseStamped, "ee_pose", STATE_PUB_QOS)
        # the arm's URDF, latched as robot_state_publisher offers it (Foxglove, RViz and the bag read it)
        self.pub_description = self.create_publisher(String, "robot_description", DESCRIPTION_QOS)
        self.pub_description.publish(String(data=urdf.read_text()))
        # the cell for Foxglove's 3D panel: arm, environment, end-effector, X_d and virtual X_d (messages.py)
        self.marker_period = p["marker_period"]
        self.pub_markers = self.create_publisher(MarkerArray, "cell/markers", STATE_PUB_QOS)
        # the controller's X_d and virtual X_d (100 Hz), taken as CDR bytes when a marker is due (10 Hz) and
        # parsed for it only: no thread wakes up for them (fastpath.take_newest)
        self._refs: dict[str, bytes | None] = {"reference": None, "virtual_reference": None}
        self._ref_subs = {name: self.loop.create_polled_subscription(PoseStamped, f"controller/{name}", 1, raw=True)
                          for name in self._refs}
        # the per-step topics, published as CDR bytes (fastpath.FastPath.raw_publisher)
        self.publish_wrench, self.publish_js, self.publish_clock = (
            self.loop.raw_publisher(pub) for pub in (self.pub_wrench, self.pub_js, self.pub_clock))
        self.wire = messages.JointStateWire(self.names)  # /joint_states and /joint_commands as CDR bytes
        self.marker_wire = messages.MarkerWire()  # /cell/markers from a template (messages.py)
        # lockstep waits for each command; real time takes the newest at each deadline (passive: the loop
        # wakes on its deadlines only, and a command's latency comes from its reception time)
        self.sub_cmd = self.loop.create_subscription(JointState, "joint_commands", self.on_command, STATE_QOS,
                                                     raw=True, passive=not self.lockstep, with_info=True)
        self.create_service(Trigger, "~/start", self.on_start)
        self.create_service(Trigger, "~/reset", self.on_reset)
        self.add_on_set_parameters_callback(self.on_parameters)
        self.diagnostics = Diagnostics(self, "sim: physics", p["diagnostics_period"], self.diagnostic_values,
                                       warn_on=("rejected_commands", "deadline_misses", "safe_stop_steps",
                                                "extra_command_publishers"),
                                       rates=("steps",), lock=self.loop.lock,
                                       endpoints=([self.pub_js, self.pub_wrench], [self.sub_cmd]))
        if self.lockstep:
            self.create_timer(p["republish_period"], self.republish_if_idle)
        else:
            self._deadline_ns = time.monotonic_ns()
            self.loop.on_idle = self.realtime_tick
        with self.loop.lock:
            if self.running:
                self.start_stepping()
        self.loop.start()

    def destroy_node(self):
        self.loop.stop()
        self.get_logger().info(f"stopped at step {self.sim.steps} (sim time {self.stamp_ns * 1e-9:.3f} s)")
        return super().destroy_node()

    # -- stepping -------------------------------------------------------------------------------------
    @property
    def stamp_ns(self) -> int:
        return self.sim.steps * self.dt_ns

    def start_stepping(self) -> None:
        self.running = True
        self._deadline_ns = time.monotonic_ns()
        self._tau_wall = self._step_wall = time.monotonic()
        self.publish_state()

    def publish_state(self) -> None:
        """The state of the current step: what the controller waits for first, then /clock, then the rest."""
        ns = self.stamp_ns
        self.publish_wrench(messages.wrench_wire(ns, self.sim._F_c))
        self.publish_js(self.wire.encode(ns, self.sim.q, self.sim.qdot, self.sim._tau))
        self.publish_clock(messages.clock_wire(ns))
        if self.sim.steps % self.pose_period == 0:
            X, _ = self.sim.end_point()
            self.pub_pose.publish(messages.pose_wire(ns, X, float(np.sum(self.sim.q))))
        if self.sim.steps % self.marker_period == 0:
            self.publish_markers(ns)
        self._last_publish_wall = time.monotonic()
        self._last_publish_ns = time.time_ns()  # the clock of a message's received_timestamp

    def publish_markers(self, ns: int) -> None:
        for name, sub in self._ref_subs.items():
            self._refs[name] = take_newest(sub) or self._refs[name]
        X_d, X_v = (None if b is None else messages.pose_xy_from_wire(b)
                    for b in (self._refs["reference"], self._refs["virtual_reference"]))
        self.pub_markers.publish(self.marker_wire.simulator(ns, self.sim, X_d, X_v))

    def on_command(self, data: bytes, info: dict) -> None:
        try:
            ns, tau = messages.joint_command_from_wire(self.wire, data)
        except InputError as exc:
            self.reject(str(exc))
            return
        received_ns = info.get("received_timestamp") or time.time_ns()  # (0 or absent: an RMW without it)
        if ns == self.stamp_ns and received_ns >= self._last_publish_ns:
            self._latency.append((received_ns - self._last_publish_ns) * 1e-9)
        if self.lockstep:
            if not self.running or ns != self.stamp_ns:
                self.counters["stale_commands"] += 1
                return
            self.advance(tau)
        else:  # real time: the newest answer is applied, unless it answers no state yet or is too old
            if ns > self.stamp_ns or self.stamp_ns - ns > self.timeout_ns:
                self.counters["stale_commands"] += 1
                return
            received_ago = max(0.0, (time.time_ns() - received_ns) * 1e-9)  # taken at the deadline after it came
            self._tau, self._tau_wall, self._tau_step = tau, time.monotonic() - received_ago, ns // self.dt_ns

    def advance(self, tau: np.ndarray, safe_stop: bool = False) -> None:
        """One step with tau, or with the safe-stop torque (``safe_stop``, or the latched trip of the
        workspace and divergence check, made on the state before the step)."""
        if not self.tripped:
            X, _ = self.sim.end_point()
            reason = violation(self.limits, X, self.sim.qdot)
            if reason:
                self.tripped = reason
                self.counters["safety_trips"] += 1
                self.diagnostics.error = f"safe stop: {reason}"
                self.get_logger().error(f"safe stop (zero torque, joint damping) until ~/reset: {reason}")
        if self.tripped or safe_stop:
            self.counters["safe_stop_steps"] += 1
            tau = safe_stop_torque(self.damping, self.sim.qdot)
        try:
            self.sim.step(tau)
        except ImpedanceError as exc:  # never let one step take the node down; the state is unchanged
            self.counters["failed_steps"] += 1
            self.diagnostics.error = f"step failed: {exc}"
            self.get_logger().error(f"step failed: {exc}", throttle_duration_sec=1.0)
            return
        self.counters["steps"] += 1
        self._step_wall = time.monotonic()
        if self._stalled:
            self._stalled = False
            self.diagnostics.error = ""
            self.get_logger().info("commands again: stepping resumed")
        self.publish_state()

    def realtime_tick(self, now_ns: int) -> int:
        """Real-time mode (in the step loop's thread): take the step that is due, if one is; returns how long
        the loop may wait for commands before the next deadline [ns]. A step that starts more than one
        period after its deadline is a deadline miss; the schedule then restarts from now (sim time slips
        rather than catching up in a burst the controller could not answer)."""
        if not self.running:
            return IDLE_WAIT_NS
        if now_ns < self._deadline_ns:
            return self._deadline_ns - now_ns
        if now_ns - self._deadline_ns > self.dt_ns:
            self.counters["deadline_misses"] += 1
        self._deadline_ns = next_deadline(self._deadline_ns, now_ns, self.dt_ns)
        if (time.monotonic() - self._tau_wall) * 1e9 > self.timeout_ns:
            if not self.safe_stopped:
                self.get_logger().error("no command for command_timeout: safe stop (zero torque, joint damping)")
            self.safe_stopped = True
            self.diagnostics.error = "safe stop: no command within command_timeout"
            tau, safe = self._tau, True  # advance() applies zero torque plus joint damping
        else:
            if self.safe_stopped and not self.tripped:
                self.diagnostics.error = ""
            self.safe_stopped = False
            tau, safe = self._tau, False
            if self._tau_step != self.sim.steps:  # no command answered this state yet: the last one is held
                self.counters["held_commands"] += 1
        self.advance(tau, safe)
        return max(0, self._deadline_ns - time.monotonic_ns())

    def republish_if_idle(self) -> None:
        with self.loop.lock:
            if self.running and time.monotonic() - self._last_publish_wall > 0.5:
                self.counters["republished_states"] += 1
                self.publish_state()
            waited = time.monotonic() - self._step_wall
            if self.running and not self._stalled and waited > self.lockstep_timeout:
                self._stalled = True
                self.counters["command_timeouts"] += 1
                self.diagnostics.error = (f"no command for step {self.sim.steps} within lockstep_timeout "
                                          f"({self.lockstep_timeout:g} s): is the controller running?")
                self.get_logger().error(self.diagnostics.error)

    def reject(self, reason: str) -> None:
        self.counters["rejected_commands"] += 1
        self.diagnostics.last_reason = reason
        self.get_logger().warning(f"dropped /joint_commands: {reason}", throttle_duration_sec=1.0)

    # -- services and parameters ---------------------------------------------------------------------
    def on_start(self, request, response):
        with self.loop.lock:
            response.success = not self.running
            response.message = "started" if not self.running else "already running"
            if not self.running:
                self.start_stepping()
        return response

    def on_reset(self, request, response):
        with self.loop.lock:
            self.sim.q[:] = self.q0
            self.sim.qdot[:] = 0.0
            self.sim.set_environment(self.sim.kind)
            if self.tripped:
                self.get_logger().info(f"safe stop cleared by ~/reset (was: {self.tripped})")
            self.tripped, self.diagnostics.error = "", ""
            response.success, response.message = True, "arm reset to the initial posture (sim time continues)"
            if self.running:
                self.publish_state()
        return response

    def on_parameters(self, params) -> SetParametersResult:
        for prm in params:
            if prm.name == "environment":
                if prm.value not in ("free", "surface", "crank"):
                    return SetParametersResult(successful=False, reason="environment: free, surface or crank")
                with self.loop.lock:
                    self.sim.set_environment(EnvironmentKind(prm.value))
                self.get_logger().info(f"environment set to {prm.value}")
        return SetParametersResult(successful=True)

    def diagnostic_values(self) -> dict:
        lat = sorted(self._latency)
        pct = {f"command_latency_{name}_us": round(1e6 * lat[min(len(lat) - 1, int(q * len(lat)))])
               for name, q in (("p50", 0.5), ("p90", 0.9), ("p99", 0.99))} if lat else {}
        # rclpy gives no publisher identity with a message, so commands cannot be filtered by source: a second
        # publisher on /joint_commands is reported (WARN) instead
        extra = max(0, self.count_publishers("joint_commands") - 1)
        return dict(self.counters, **pct, extra_command_publishers=extra, sim_time_s=self.stamp_ns * 1e-9,
                    torque_saturations=self.sim.saturations,
                    environment=self.sim.kind.value, mode="lockstep" if self.lockstep else "realtime",
                    dds_threads_batched=self.loop.dds_threads_batched,
                    dds_threads_fifo=self.loop.dds_threads_fifo, loop_policy=self.loop.loop_policy)


def _package_config() -> Path:
    from impedance_learning.cell.scenario import config_dir

    return config_dir()


def main(args=None) -> int:
    return run_node(SimNode, "sim_node", args)


if __name__ == "__main__":
    sys.exit(main())
