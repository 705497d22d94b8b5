"""``controller_node`` (node ``/controller``): the impedance law, PCN/VCN/FCN forward passes, F_c-hat, the
reference and virtual trajectories, driven step by step by the scenario program (experiment/program.py).

Each ``/joint_states`` + ``/ft_sensor/wrench`` pair of one stamp is answered with a ``/joint_commands``
message of that stamp. Samples go to the learner on ``/controller/samples`` and to env_id on
``/controller/env_samples``, in batches of consecutive steps; weights come back on ``/learner/weights``
and ``/env_id/weights`` and are used from the step the schedule says (core/schedule.py): the controller waits for them rather than use others, so a lockstep run is
deterministic. Environment changes are requests to the simulator's ``environment`` parameter, made while
the simulator waits for the next command. Each phase is announced on ``/controller/phase`` (transient
local); ``~/next_phase`` (std_srvs/Trigger) ends the current phase after the trial in progress.
"""

from __future__ import annotations

import json
import sys
import time

import numpy as np
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from std_msgs.msg import String

from impedance_learning.core.crank import GRASP
from impedance_learning.core.errors import ImpedanceError, InputError
from impedance_learning.core.learner import EnvironmentLearner
from impedance_learning.core.loading import load_now
from impedance_learning.core.schedule import StreamedWeights
from impedance_learning.experiment.networks import ENV_NETWORKS, LEARNER_NETWORKS
from impedance_learning.experiment.program import (Measured, PhaseStarted, ProgramEvents, SetEnvironment, TrialDone,
                                                   next_answer, scenario_program)
from impedance_learning.experiment.roles import build_controller_side
from impedance_learning.ros import interfaces, streams, wire
from impedance_learning.ros.diagnostics import Diagnostics
from impedance_learning.ros.fastpath import IDLE_WAKE_NS, FastPath
from impedance_learning.ros.parameters import PARAMETERS, declare_all, load_scenario
from impedance_learning.ros.process import run_node

WRENCH_POLL_NS = 100_000  # a joint state without its wrench: look for the wrench again after this long,
WRENCH_POLL_LIMIT_NS = 10_000_000  # for at most this long after the joint state came

LEARNER_NETS = LEARNER_NETWORKS
# The node's sim time (its log stamps) is refreshed from /clock this often [s wall]; the step itself goes
# by the stamps of /joint_states, so /clock need not be taken every step (fastpath.py).
CLOCK_POLL_S = 0.01
ENV_NETS = ENV_NETWORKS + ("grasp",)


class ControllerNode(Node, ProgramEvents):
    def __init__(self):
        super().__init__("controller")
        p = declare_all(self, PARAMETERS["controller"])
        sc = load_scenario(p)
        # the controller side of the cell, with its own networks (the learners train theirs from the same
        # initial weights and stream them back)
        self.side = build_controller_side(sc)
        load_now("impedance_learning.core.step_kernel")  # the compiled step (numba) now, not at the first one
        self.rates = sc.rates
        self.schedule, self.env_schedule = sc.schedule.learner, sc.schedule.env
        # samples not sent yet, per learner, as message rows (streams.sample_row, built once per step for
        # both): {"learner": (first step, rows), "env_id": ...}; the last batch encoded, (first, n, bytes),
        # is sent as it is when the other learner's batch is the same
        self._unsent = {"learner": (0, []), "env_id": (0, [])}
        self._encoded: tuple[int, int, bytes] = (-1, 0, b"")
        self.dt_ns = int(round(sc.dt * 1e9))
        self.names = self.side.controller.model.joint_names
        self.program = scenario_program(self.side, sc.phases)
        next(self.program)
        self.publish_period = p["publish_period"]
        # the weights the learners stream, applied at the steps the schedules say (core/schedule.py); env_id
        # publishes weights only for batches with a sample it trains on (EnvironmentLearner.trains_on): the
        # controller notes which ones those are, and waits for exactly them
        self.weights = StreamedWeights({"learner": self.schedule, "env_id": self.env_schedule},
                                       {"learner": LEARNER_NETS, "env_id": ENV_NETS}, dict(self.side.networks()),
                                       sparse=("env_id",))
        sizes = {name: net.params.size for name, net in self.side.networks().items()}
        sizes["grasp"] = GRASP.itemsize // 8  # K_c, B_c (float64): the grasp model comes with the crank
        self._weights_limit = {source: streams.weights_bundle_limit({n: sizes[n] for n in names})
                               for source, names in (("learner", LEARNER_NETS), ("env_id", ENV_NETS))}
        self._init_step_inputs()
        self.counters = {"rejected_states": 0, "rejected_weights": 0, "steps": 0, "repeated_states": 0, "weight_waits": 0,
                         "weight_wait_s": 0.0, "late_weight_steps": 0, "failed_steps": 0, "resent_commands": 0,
                         "weight_timeouts": 0, "late_wrenches": 0, "caught_up_states": 0, "skipped_states": 0}
        self.wait_for_weights = p["wait_for_weights"]
        self.catch_up_states = p["catch_up_states"]  # real time: the missed states the program still runs on
        self.weight_timeout = p["weight_timeout"]
        self.gave_up_waiting = False  # set once a wait for weights timed out
        self._wait_start = 0.0
        self._k = 0  # the step the program is answering
        self.done = False

        self.pub_cmd = interfaces.publisher(self, "/joint_commands")
        self.pub_ref = interfaces.publisher(self, "/controller/reference")
        self.pub_vref = interfaces.publisher(self, "/controller/virtual_reference")
        self.pub_imp = interfaces.publisher(self, "/controller/impedance")
        self.pub_fd = interfaces.publisher(self, "/controller/force_reference")
        self.pub_samples = {"learner": interfaces.publisher(self, "/controller/samples"),
                            "env_id": interfaces.publisher(self, "/controller/env_samples")}
        self.pub_trials = interfaces.publisher(self, "/controller/trials")
        self.pub_phase = interfaces.publisher(self, "/controller/phase")
        self.phase = ""
        interfaces.service(self, "/controller/next_phase", self.on_next_phase)
        # the step loop's inputs are served by a thread of their own (fastpath.py); the rest by the executor
        # real time: every queued state is taken first and only the newest answered (a late controller
        # catches up instead of answering states the simulator has left); lockstep answers each in turn
        self.loop = FastPath(self, clock_poll_s=CLOCK_POLL_S, drain=not self.wait_for_weights,
                             batch_dds=p["dds_sched_batch"], priority=p["loop_priority"])
        self.loop.on_idle = self.answer_newest if not self.wait_for_weights else self.wrench_due
        self.wire = wire.JointStateWire(self.names)  # the per-step topics travel as CDR bytes
        self.loop_subs = [
            self._subscribe("/joint_states", self.on_joint_states),
            # the wrench comes just before its joint state and is taken when that wakes the loop (passive)
            self._subscribe("/ft_sensor/wrench", self.on_wrench, passive=True),
            # real time: a weights message is taken after the answer to a state, one per source per state
            # answered (FastPath rationed): the loop never waits on learning (docs/performance.md)
            self._subscribe("/learner/weights", lambda m: self.on_weights("learner", m),
                            rationed=not self.wait_for_weights),
            self._subscribe("/env_id/weights", lambda m: self.on_weights("env_id", m),
                            rationed=not self.wait_for_weights)]
        self.publish_cmd = self.loop.raw_publisher(self.pub_cmd)  # the per-step command, as CDR bytes
        self.sim_params = self.create_client(SetParameters, f"{p['sim_node']}/set_parameters")
        self.diagnostics = Diagnostics(self, "controller: impedance law", p["diagnostics_period"],
                                       self.diagnostic_values, warn_on=("rejected_states", "rejected_weights",
                                                                        "impedance_fallbacks", "weight_timeouts"),
                                       rates=("steps",), lock=self.loop.lock,
                                       endpoints=([self.pub_cmd, *self.pub_samples.values()], self.loop_subs))
        self.create_timer(0.1, self.check_weight_wait, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.loop.start()

    def _init_step_inputs(self) -> None:
        """The states, wrenches and answers in flight between the step loop's callbacks."""
        self._js: dict[int, tuple[np.ndarray, np.ndarray]] = {}  # stamp -> (q, q-dot)
        self._wrench: dict[int, np.ndarray] = {}
        self._wrench_poll_until_ns = 0  # wrench_due looks for a missing wrench until then
        self._waiting: tuple | None = None  # (k, Measured) while a request or weights are outstanding
        self._last_cmd: tuple[int, bytes] | None = None  # (stamp, CDR bytes) of the last command sent
        self._answer_ns = 0
        self._quiet = False  # catch_up: the program runs on a state that is not answered
        self._js_wall: dict[int, int] = {}  # stamp -> when its joint state was taken [monotonic ns]
        self._step_cost_ns = 0  # the recent cost of answering a state (an average over about 8)
        self._state_wall_ns = 0  # when the state being answered was taken

    def _subscribe(self, name: str, callback, passive: bool = False, rationed: bool = False):
        """A raw subscription of the step loop to topic ``name``."""
        return interfaces.subscription(self.loop.create_subscription, name, callback, raw=True, passive=passive,
                                       rationed=rationed)

    def check_weight_wait(self) -> None:
        """Lockstep: a wait for due weights longer than weight_timeout means a learner is gone; go on with the
        weights at hand from now on (as in real time), rather than hold the cell forever."""
        with self.loop.lock:
            if self._waiting is None or self._waiting[2] != "weights":
                return
            if time.monotonic() - self._wait_start <= self.weight_timeout:
                return
            k, m, _ = self._waiting
            self._waiting = None
            self.counters["weight_timeouts"] += 1
            self.counters["weight_wait_s"] += time.monotonic() - self._wait_start
            self.gave_up_waiting = True  # (not wait_for_weights: that also selects the real-time answer path)
            self.get_logger().warning(f"no due weights for {self.weight_timeout:g} s at step {k}: going on with "
                                      "the last weights (a learner died?); no longer waiting for weights")
            self.step(k, m)

    def diagnostic_values(self) -> dict:
        r = self.rates
        checks = self.side.controller.impedance_checks
        return dict(self.counters, weight_wait_s=round(self.counters["weight_wait_s"], 3),
                    learner_version=self.weights.versions["learner"],
                    env_id_version=self.weights.versions["env_id"],
                    eta_d_max=r.eta_d_max, eta_d_max_crank=r.eta_d_max_crank, p=r.p,
                    impedance_shifted=checks["shifted"], impedance_fallbacks=checks["fallback"], done=self.done,
                    dds_threads_batched=self.loop.dds_threads_batched,
                    dds_threads_fifo=self.loop.dds_threads_fifo, loop_policy=self.loop.loop_policy)

    def destroy_node(self):
        self.loop.stop()
        return super().destroy_node()

    # -- inputs ---------------------------------------------------------------------------------------
    def on_joint_states(self, data: bytes) -> None:
        try:
            ns, q, qdot, _ = wire.joint_state_from_wire(self.wire, data)
        except InputError as exc:
            self.reject("rejected_states", "/joint_states", exc)
            return
        self._js[ns] = (q, qdot)
        self._js_wall[ns] = time.monotonic_ns()  # when it was taken (catch_up_budget)
        self._wrench_poll_until_ns = time.monotonic_ns() + WRENCH_POLL_LIMIT_NS
        if self.wait_for_weights:
            self.try_step(ns)

    def reject(self, counter: str, topic: str, exc: Exception) -> None:
        """A malformed input: counted in /diagnostics, logged (at most once a second), dropped."""
        self.counters[counter] += 1
        self.diagnostics.last_reason = f"{topic}: {exc}"
        self.diagnostics.log("warning", f"dropped {topic}", f"dropped {topic}: {exc}")

    def on_wrench(self, data: bytes) -> None:
        try:
            ns, F = wire.wrench_from_wire(data)
        except InputError as exc:
            self.reject("rejected_states", "/ft_sensor/wrench", exc)
            return
        self._wrench[ns] = F
        if ns in self._js:  # its joint state came first: the loop had to look again (wrench_due)
            self.counters["late_wrenches"] += 1
        if self.wait_for_weights:
            self.try_step(ns)

    def on_weights(self, source: str, data: bytes) -> None:
        if len(data) > self._weights_limit[source]:  # junk: not even decoded (streams.weights_bundle_limit)
            self.reject("rejected_weights", f"/{source}/weights",
                        InputError(f"{len(data)} bytes, longer than any bundle ({self._weights_limit[source]})"))
            return
        try:
            version, nets = streams.weights_bundle_from_wire(data)
        except InputError as exc:
            self.reject("rejected_weights", f"/{source}/weights", exc)
            return
        problem = self.weights.receive(source, version, nets)
        if problem:
            self.reject("rejected_weights", f"/{source}/weights", InputError(problem))
            return
        if self._waiting is not None and self._waiting[2] == "weights":
            k, m, _ = self._waiting
            self._waiting = None
            self.counters["weight_wait_s"] += time.monotonic() - self._wait_start
            self.step(k, m)

    def answer_newest(self, now_ns: int) -> int:
        """Real time (FastPath.on_idle, after the queued messages were taken): answer the newest state
        that has both its joint state and its wrench; older ones are dropped by try_step."""
        both = self._js.keys() & self._wrench.keys()
        if both:
            self.try_step(max(both))
        return self.wrench_due(now_ns)

    def wrench_due(self, now_ns: int) -> int:
        """FastPath.on_idle: how long the loop may wait. The wrench subscription is not waited on; if a
        joint state came without its wrench (not yet delivered), look again after WRENCH_POLL_NS."""
        newest = max(self._js, default=None)
        if newest is None or newest in self._wrench or now_ns > self._wrench_poll_until_ns:
            return IDLE_WAKE_NS  # (a wrench lost for good: the next wake-up or state looks again)
        return WRENCH_POLL_NS

    # -- the step -------------------------------------------------------------------------------------
    def try_step(self, ns: int) -> None:
        if self.done or self._waiting is not None or ns not in self._js or ns not in self._wrench:
            return
        older = sorted(t for t in self._js.keys() & self._wrench.keys() if self._answer_ns < t < ns)
        n = self.catch_up_budget(ns, len(older)) if older else 0
        behind = [(t, self._js[t], self._wrench[t]) for t in older[len(older) - n:]]
        self.counters["skipped_states"] += len(older) - n
        q, qdot = self._js.pop(ns)
        F = self._wrench.pop(ns)
        self._state_wall_ns = self._js_wall.pop(ns, time.monotonic_ns())  # (the answer's: advance)
        for old in [t for t in self._js if t < ns]:
            del self._js[old]
            self._js_wall.pop(old, None)
        for old in [t for t in self._wrench if t < ns]:
            del self._wrench[old]
        if behind:  # real time, late: catch up
            self.catch_up(behind)
            if self.done or self._waiting is not None:
                return
        # k counts the states answered: the stamp's step in lockstep; in real time the simulator may have
        # stepped more often (holding a command), and the program, schedule and samples go by k
        if ns <= self._answer_ns and self.counters["steps"]:  # a state answered already (re-published)
            self.counters["repeated_states"] += 1
            if self._last_cmd is not None and self._last_cmd[0] == ns:  # our answer was lost (a queue
                self.publish_cmd(self._last_cmd[1])  # flooded by another publisher): send it again
                self.counters["resent_commands"] += 1
            return
        self._answer_ns = ns
        t0 = time.monotonic_ns()
        self.step(self.counters["steps"], Measured(q, qdot, F))
        cost = time.monotonic_ns() - t0  # what answering a state costs now: catch_up_budget's estimate
        self._step_cost_ns += (cost - self._step_cost_ns) // 8 if self._step_cost_ns else cost

    def catch_up_budget(self, ns: int, missed: int) -> int:
        """How many of ``missed`` states to run the program on before answering state ``ns``: at most
        catch_up_states, and only as many as leave the newest's answer in time (within one period of its
        arrival, at the recent cost per step). A controller late for want of CPU skips instead of catching
        up, which would make every answer after late too."""
        if self.wait_for_weights or not self.counters["steps"]:
            return 0
        now = time.monotonic_ns()
        waited = now - self._js_wall.get(ns, now)
        fit = (self.dt_ns - waited) // max(self._step_cost_ns, 1) - 1  # steps that fit besides the newest
        return int(min(self.catch_up_states, missed, max(0, fit)))

    def catch_up(self, behind: list) -> None:
        """Real time: run the program on states the simulator published while this controller was late
        (oldest first), without answering them: the simulator has stepped on with a held command, but the
        program's time, its reference and the crank's one-step prediction (eq. 46) stay with the simulator's
        steps. Their commands are not sent; their samples are learned as any others."""
        self._quiet = True
        try:
            for t, (q, qdot), F in behind:
                if self.done or self._waiting is not None:
                    return
                self._answer_ns = t
                self.counters["caught_up_states"] += 1
                self.step(self.counters["steps"], Measured(q, qdot, F))
        finally:
            self._quiet = False

    def step(self, k: int, m: Measured) -> None:
        """Step k with the weights due then; in lockstep, once they have arrived."""
        late = self.weights.apply(k, wait=self.wait_for_weights and not self.gave_up_waiting)
        if late is None:
            self._waiting = (k, m, "weights")
            self.counters["weight_waits"] += 1
            self._wait_start = time.monotonic()
            return
        self.counters["late_weight_steps"] += int(late)
        self.advance(k, m)

    def advance(self, k: int, m: Measured) -> None:
        """Run the program on the state of step k until it answers with a command (or makes a request)."""
        self._k = k
        try:
            event = next_answer(self.program, m, self)
            if isinstance(event, SetEnvironment):
                self._waiting = (k, m, "environment")
                self.request_environment(event, k, m)
                return
        except StopIteration:
            self.finish()
            return
        except ImpedanceError as exc:
            self.counters["failed_steps"] += 1
            self.diagnostics.error = f"step {k} failed: {exc}"
            self.get_logger().error(f"step {k} failed: {exc}")
            return
        ns = self._answer_ns  # the command answers the state it was computed from
        if not self._quiet:  # (a state caught up with is not answered: catch_up)
            self._last_cmd = (ns, self.wire.encode(ns, (), (), event.tau))
            self.publish_cmd(self._last_cmd[1])
            # real time: the weights topics may give one message each again, and more until half a period
            # after this state came (the rest of the period is the next state's)
            self.loop.new_step(self._state_wall_ns + self.dt_ns // 2)
        self.counters["steps"] += 1
        s = event.sample
        row = streams.sample_row(s, event.learn)
        for _, rows in self._unsent.values():
            rows.append(row)
        env_batch = k // self.env_schedule.batch
        if event.learn and EnvironmentLearner.trains_on(s):
            self.weights.expect("env_id", env_batch)
        # send what the learners need now: at the end of a learner batch, and of an env batch env_id trains on
        if self.schedule.ends_batch(k):
            self.send_samples("learner", k)
        if self.schedule.ends_batch(k) or (self.env_schedule.ends_batch(k)
                                           and self.weights.expects("env_id", env_batch)):
            self.send_samples("env_id", k)
        if k % self.publish_period == 0:
            self.pub_ref.publish(wire.pose_wire(ns, s.Xd))
            self.pub_vref.publish(wire.pose_wire(ns, s.Xv))
            self.pub_imp.publish(wire.impedance_wire(s.O_p, s.O_v, s.O_f))
            self.pub_fd.publish(wire.wrench_wire(ns, self.side.controller.F_d_world(s)))

    def send_samples(self, to: str, k: int) -> None:
        """Send ``to`` (learner or env_id) its samples up to step k: the learner at the end of each of its
        batches; env_id then too, and at once at the end of a batch it trains on (its weights are due soon)."""
        first, rows = self._unsent[to]
        if self._encoded[:2] != (first, len(rows)):
            self._encoded = (first, len(rows), streams.sample_rows_wire(first, rows))
        self.pub_samples[to].publish(self._encoded[2])
        self._unsent[to] = (k + 1, [])

    def request_environment(self, event: SetEnvironment, k: int, m: Measured) -> None:
        """Set the simulator's environment (and surface offset) while it waits for step k's command, then carry
        on."""
        if not self.sim_params.service_is_ready():  # not discovered yet: try again shortly
            timer = None

            def retry():
                timer.cancel()
                with self.loop.lock:
                    self.request_environment(event, k, m)

            # on the steady clock: sim time stands still while the simulator waits for this step's command
            timer = self.create_timer(0.05, retry, clock=Clock(clock_type=ClockType.STEADY_TIME))
            return
        kind = event.kind
        params = [ParameterMsg(name="environment", value=ParameterValue(type=ParameterType.PARAMETER_STRING,
                                                                       string_value=kind))]
        if event.surface_offset is not None:
            params.append(ParameterMsg(name="surface_offset", value=ParameterValue(
                type=ParameterType.PARAMETER_DOUBLE, double_value=float(event.surface_offset))))
        req = SetParameters.Request(parameters=params)
        future = self.sim_params.call_async(req)

        def resume(_):
            with self.loop.lock:
                self._waiting = None
                self.get_logger().info(f"environment -> {kind} at step {k}")
                self.advance(k, m)

        future.add_done_callback(resume)

    # -- the program's events (ProgramEvents) ----------------------------------------------------------
    def grasp_created(self, grasp) -> None:
        self.weights.targets["grasp"] = grasp  # env_id streams its weights

    def trial_done(self, done: TrialDone) -> None:
        self.publish_trial(done.metrics)

    def phase_started(self, started: PhaseStarted) -> None:
        self.phase = started.kind
        self.pub_phase.publish(String(data=started.kind))
        self.get_logger().info(f"phase {started.kind} starts at step {self._k}")

    def on_next_phase(self, request, response):
        """End the current phase after the trial in progress (a crank phase after its estimation)."""
        with self.loop.lock:
            if self.done or not self.phase:
                response.success, response.message = False, "no phase is running"
                return response
            self.side.end_phase = True
            response.success = True
            response.message = f"{self.phase} ends after the trial in progress"
        self.get_logger().info(response.message)
        return response

    def publish_trial(self, metrics: dict) -> None:
        self.pub_trials.publish(String(data=json.dumps(metrics, default=float)))
        self.get_logger().info(f"{metrics['phase']} trial {metrics['trial']} done")

    def finish(self) -> None:
        self.done = True
        self.phase = "done"
        # the final counts before "done": run.json keeps the last status the orchestrator got, and the
        # 1 Hz timer's last one may be up to a second (more than a short run) old
        self.diagnostics.publish()
        self.pub_phase.publish(String(data="done"))
        self.pub_trials.publish(String(data=json.dumps({"done": True})))
        self.get_logger().info(f"scenario done: {self.counters['steps']} steps, waited for weights "
                               f"{self.counters['weight_waits']} times, {self.counters['weight_wait_s']:.2f} s")


def main(args=None) -> int:
    return run_node(ControllerNode, "controller_node", args)


if __name__ == "__main__":
    sys.exit(main())
