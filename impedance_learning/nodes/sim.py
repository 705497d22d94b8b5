"""``sim_node`` (node ``/sim``): the simulated arm and its environments as a ROS 2 node.

Publishes sim time on ``/clock`` and, every step, ``/joint_states``, ``/ft_sensor/wrench`` and
``/ee_pose``; accepts torques on ``/joint_commands``. In lockstep mode (default) the simulator advances
only when the command answering the current state (same stamp) has arrived; in real-time mode it steps
on a wall-clock timer holding the last command, and a command older than ``command_timeout`` triggers a
safe stop (zero torque plus joint damping). Malformed commands are logged, counted in ``/diagnostics``
and dropped; they never reach the physics.

One commander: while ``/joint_commands`` has more than one publisher matched, no command is applied (a
message carries no identity of its publisher that rclpy exposes, so the rightful one cannot be told from
a rogue): lockstep waits, real time makes its safe stop. Said once at ERROR with the publishers' node
names, counted (``command_conflicts``, ``refused_commands``), and over when one publisher is left.
"""

from __future__ import annotations

import collections
import sys
import time

import numpy as np
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from std_msgs.msg import String

from impedance_learning.core.errors import ConfigError, ImpedanceError, InputError
from impedance_learning.experiment.roles import build_simulator
from impedance_learning.ros import interfaces, markers, wire
from impedance_learning.ros.diagnostics import Diagnostics
from impedance_learning.ros.fastpath import IDLE_WAKE_NS as IDLE_WAIT_NS
from impedance_learning.ros.fastpath import FastPath, take_newest
from impedance_learning.ros.parameters import PARAMETERS, declare_all, load_scenario
from impedance_learning.ros.process import run_node

from sim_node.deadlines import next_deadline
from sim_node.physics import EnvironmentKind
from sim_node.safety import SafetyLimits, safe_stop_torque, violation

UNKNOWN_NODE = "_NODE_NAME_UNKNOWN_"  # what rmw names a publisher whose node it has not heard of yet


class SimNode(Node):
    def __init__(self):
        super().__init__("sim")
        p = declare_all(self, PARAMETERS["sim"])
        sc = load_scenario(p)
        # the true arm at the start posture, with the scenario's surface and crank (the same builder as
        # the in-process runner's: the graph and one process simulate the same physics)
        self.sim = build_simulator(sc)
        self.sim.set_environment(p["environment"], p["surface_offset"])
        arm = self.sim.arm
        self.names = arm.joint_names
        self.q0 = self.sim.q.copy()
        self.dt_ns = int(round(sc.dt * 1e9))
        self.lockstep = p["mode"] == "lockstep"
        self.timeout_ns = int(p["command_timeout"] * 1e9)
        self.damping = p["safe_stop_damping"]
        self.counters = {"steps": 0, "rejected_commands": 0, "stale_commands": 0, "republished_states": 0,
                         "deadline_misses": 0, "safe_stop_steps": 0,
                         "held_commands": 0, "failed_steps": 0, "command_timeouts": 0, "safety_trips": 0,
                         "command_conflicts": 0, "refused_commands": 0}
        self.conflict = ""  # while /joint_commands has more than one publisher: what the ERROR said
        self._names_unknown = False  # (a publisher's node name not on the graph yet)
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

        self.pub_clock = interfaces.publisher(self, "/clock")
        self.pub_js = interfaces.publisher(self, "/joint_states")
        self.pub_wrench = interfaces.publisher(self, "/ft_sensor/wrench")
        self.pub_pose = interfaces.publisher(self, "/ee_pose")
        # the arm's URDF, latched as robot_state_publisher offers it (Foxglove, RViz and the bag read it)
        self.pub_description = interfaces.publisher(self, "/robot_description")
        self.pub_description.publish(String(data=sc.urdf.read_text()))
        # the cell for Foxglove's 3D panel: arm, environment, end-effector, X_d and virtual X_d (markers.py)
        self.marker_period = p["marker_period"]
        self.pub_markers = interfaces.publisher(self, "/cell/markers")
        # the controller's X_d and virtual X_d (100 Hz), taken as CDR bytes when a marker is due (10 Hz) and
        # parsed for it only: no thread wakes up for them (fastpath.take_newest)
        self._refs: dict[str, bytes | None] = {"reference": None, "virtual_reference": None}
        self._ref_subs = {name: self._polled(f"/controller/{name}") for name in self._refs}
        # the per-step topics, published as CDR bytes (fastpath.FastPath.raw_publisher)
        self.publish_wrench, self.publish_js, self.publish_clock = (
            self.loop.raw_publisher(pub) for pub in (self.pub_wrench, self.pub_js, self.pub_clock))
        self.wire = wire.JointStateWire(self.names)  # /joint_states and /joint_commands as CDR bytes
        self.marker_wire = markers.MarkerWire()  # /cell/markers from a template
        # lockstep waits for each command; real time takes the newest at each deadline (passive: the loop
        # wakes on its deadlines only, and a command's latency comes from its reception time)
        self.sub_cmd = interfaces.subscription(self.loop.create_subscription, "/joint_commands", self.on_command,
                                               raw=True, passive=not self.lockstep, with_info=True)
        interfaces.service(self, "/sim/start", self.on_start)
        interfaces.service(self, "/sim/reset", self.on_reset)
        self.add_on_set_parameters_callback(self.on_parameters)
        self.diagnostics = Diagnostics(self, "sim: physics", p["diagnostics_period"], self.diagnostic_values,
                                       warn_on=("rejected_commands", "deadline_misses", "safe_stop_steps",
                                                "command_conflicts"),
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

    def _polled(self, name: str):
        """A polled raw subscription of topic ``name``: taken when needed, no thread wakes for it."""
        t = interfaces.topic(name)
        return self.loop.create_polled_subscription(interfaces.message_class(t.type), t.as_created,
                                                    interfaces.subscription_qos(name), raw=True)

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
        self.publish_wrench(wire.wrench_wire(ns, self.sim._F_c))
        self.publish_js(self.wire.encode(ns, self.sim.q, self.sim.qdot, self.sim._tau))
        self.publish_clock(wire.clock_wire(ns))
        if self.sim.steps % self.pose_period == 0:
            X, _ = self.sim.end_point()
            self.pub_pose.publish(wire.pose_wire(ns, X, float(np.sum(self.sim.q))))
        if self.sim.steps % self.marker_period == 0:
            self.publish_markers(ns)
        self._last_publish_wall = time.monotonic()
        self._last_publish_ns = time.time_ns()  # the clock of a message's received_timestamp

    def publish_markers(self, ns: int) -> None:
        for name, sub in self._ref_subs.items():
            self._refs[name] = take_newest(sub) or self._refs[name]
        X_d, X_v = (None if b is None else wire.pose_xy_from_wire(b)
                    for b in (self._refs["reference"], self._refs["virtual_reference"]))
        self.pub_markers.publish(self.marker_wire.simulator(ns, self.sim, X_d, X_v))

    def on_command(self, data: bytes, info: dict) -> None:
        try:
            ns, tau = wire.joint_command_from_wire(self.wire, data)
        except InputError as exc:
            self.reject(str(exc))
            return
        received_ns = info.get("received_timestamp") or time.time_ns()  # (0 or absent: an RMW without it)
        if ns == self.stamp_ns and received_ns >= self._last_publish_ns:
            self._latency.append((received_ns - self._last_publish_ns) * 1e-9)
        if not self.one_commander():
            self.counters["refused_commands"] += 1
            return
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

    def one_commander(self) -> bool:
        """Whether ``/joint_commands`` has at most one publisher matched (rmw's count, about 2 us): commands
        are applied only then. A second one starts a conflict, said once at ERROR with the publishers' node
        names (as the graph shows them by then) and counted; /diagnostics names them as they become known
        (a participant's node names reach the graph apart from its endpoints: looked up again at each status
        while one is unknown, :meth:`diagnostic_values`); it ends when one publisher is left."""
        n = self.sub_cmd.get_publisher_count()
        if n <= 1:
            if self.conflict:
                self.get_logger().info("one publisher on /joint_commands again: commands applied")
                if self.diagnostics.error == self.conflict:
                    self.diagnostics.error = ""
                self.conflict = ""
            return True
        if not self.conflict:
            self.conflict = self._conflict_message(n)
            self.counters["command_conflicts"] += 1
            self.diagnostics.error = self.conflict
            self.get_logger().error(self.conflict)
        return False

    def _conflict_message(self, n: int) -> str:
        """What a conflict of ``n`` publishers says: their node names as the graph shows them now."""
        names = sorted(i.node_name for i in self.get_publishers_info_by_topic("/joint_commands"))
        self._names_unknown = len(names) < n or UNKNOWN_NODE in names
        return (f"{n} publishers on /joint_commands ({', '.join(names) or 'not on the graph yet'}): "
                f"no command applied until one is left")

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
            self.diagnostics.log("error", "step failed", f"step failed: {exc}")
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
        if not self.one_commander():  # two commanders: none is obeyed (on_command refused what came)
            tau, safe = self._tau, True
        elif (time.monotonic() - self._tau_wall) * 1e9 > self.timeout_ns:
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
            if self.running and not self._stalled and not self.conflict and waited > self.lockstep_timeout:
                self._stalled = True
                self.counters["command_timeouts"] += 1
                self.diagnostics.error = (f"no command for step {self.sim.steps} within lockstep_timeout "
                                          f"({self.lockstep_timeout:g} s): is the controller running?")
                self.get_logger().error(self.diagnostics.error)

    def reject(self, reason: str) -> None:
        self.counters["rejected_commands"] += 1
        self.diagnostics.last_reason = reason
        self.diagnostics.log("warning", "dropped /joint_commands", f"dropped /joint_commands: {reason}")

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
        """``environment`` and ``surface_offset``, set together (one request) or alone, between two steps."""
        kind, offset = None, None
        for prm in params:
            if prm.name == "environment":
                if prm.value not in ("free", "surface", "crank"):
                    return SetParametersResult(successful=False, reason="environment: free, surface or crank")
                kind = prm.value
            elif prm.name == "surface_offset":
                offset = float(prm.value)
        if kind is not None or offset is not None:
            with self.loop.lock:
                self.sim.set_environment(EnvironmentKind(kind) if kind else self.sim.kind, offset)
            self.get_logger().info(f"environment set to {self.sim.kind.value}, surface offset "
                                   f"{self.sim.surface_offset:+.4f} m")
        return SetParametersResult(successful=True)

    def diagnostic_values(self) -> dict:
        n = self.sub_cmd.get_publisher_count()
        if self.conflict and self._names_unknown and n > 1:  # the conflict's publishers, named as they come
            message = self._conflict_message(n)
            if self.diagnostics.error == self.conflict:
                self.diagnostics.error = message
            self.conflict = message
        lat = sorted(self._latency)
        pct = {f"command_latency_{name}_us": round(1e6 * lat[min(len(lat) - 1, int(q * len(lat)))])
               for name, q in (("p50", 0.5), ("p90", 0.9), ("p99", 0.99))} if lat else {}
        extra = max(0, n - 1)  # (no command is applied while > 0)
        return dict(self.counters, **pct, extra_command_publishers=extra, sim_time_s=self.stamp_ns * 1e-9,
                    torque_saturations=self.sim.saturations,
                    environment=self.sim.kind.value, mode="lockstep" if self.lockstep else "realtime",
                    dds_threads_batched=self.loop.dds_threads_batched,
                    dds_threads_fifo=self.loop.dds_threads_fifo, loop_policy=self.loop.loop_policy)


def main(args=None) -> int:
    return run_node(SimNode, "sim_node", args)


if __name__ == "__main__":
    sys.exit(main())
