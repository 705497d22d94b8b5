"""The in-process experiment: simulator, controller side and learners in one process, in lockstep.

:class:`InProcessCell` composes the four roles (roles.py) for a :class:`Scenario`; ``drive`` runs a
controller-side program (program.py) against the simulator; :func:`run_scenario` runs the no-learning
baseline and the scenario's phases and returns per-trial metrics. Per step: the weights due at step k are
applied (core/schedule.py), the program computes tau_k from the state at k, the simulator advances to
k + 1, the learners learn from sample k. ROS-free: a recorder (bag/inprocess.py) can be handed in.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

from impedance_learning.core.controller import Mode
from impedance_learning.core.crank import GraspModel
from impedance_learning.core.errors import EstimationError, RunDiverged, RunStopped, SimulationError
from impedance_learning.core.metrics import TrialLog
from impedance_learning.core.schedule import WeightSync
from sim_node.physics import EnvironmentKind

from .networks import ENV_NETWORKS, copy_network, initial_networks
from .program import (Measured, PhaseStarted, ProgramEvents, SetEnvironment, TrialDone, baseline_program, motion,
                      next_answer, scenario_program)
from .roles import build_controller_side, build_env_learner, build_learner, build_simulator
from .scenario import Scenario
from .table import format_header, format_row


@dataclass
class TrialRecord:
    phase: str
    trial: int
    metrics: dict
    log: TrialLog = field(repr=False)


class InProcessCell:
    """The four roles of one experiment in one process, built from a scenario."""

    def __init__(self, scenario: Scenario, share: bool | None = None):
        """share: let the controller use the learners' networks (default: when the schedule is immediate)."""
        sc = scenario
        self.scenario = sc
        self.dt = sc.dt
        self.sim = build_simulator(sc)
        self.schedule, self.env_schedule = sc.schedule.learner, sc.schedule.env
        self.sync = WeightSync(self.schedule)  # PCN, VCN, FCN: the learner's
        self.env_sync = WeightSync(self.env_schedule)  # the EINs and the grasp model: env_id's
        self.nets = initial_networks(sc.networks, sc.seed)  # trained by the learners
        # the controller's networks: the same objects on an immediate schedule, else copies kept in sync
        self.share = self.schedule.immediate if share is None else share
        self.env_share = self.env_schedule.immediate if share is None else share
        self.used = {}
        for name, net in self.nets.items():
            env = name in ENV_NETWORKS
            self.used[name] = net if (self.env_share if env else self.share) else copy_network(net)
            if self.used[name] is not net:  # shared networks need no hand-over
                (self.env_sync if env else self.sync).add_pair(net, self.used[name])
        self.learner = build_learner(sc, self.nets)
        self.env_learner = build_env_learner(sc, self.nets)
        self.side = build_controller_side(sc, self.used)
        self.controller = self.side.controller
        # the torques the simulator applies, one step each, before the controller's next state, for its tau_k
        # (k, tau_k -> [torque, ...]); None: tau_k alone. bench/holds.py emulates a real-time cell's late
        # commands with it
        self.actuate = None

    # -- the in-process runner ----------------------------------------------------------------------------
    def drive(self, program, on_trial=None, recorder=None, on_phase=None):
        """Run a controller-side program against the simulator, learning on the schedule.

        Per step: apply the weights due at step k, the program computes tau_k from the state at k, the
        simulator advances to k + 1, the learners learn from sample k. A ``recorder``
        (bag/inprocess.py) is given each state, command, trial and phase as the nodes publish them;
        ``on_phase`` each phase's kind as it starts.
        """
        sim, learner, env_learner, sync, env_sync = self.sim, self.learner, self.env_learner, self.sync, self.env_sync
        events = _DriveEvents(self, on_trial, recorder, on_phase)
        next(program)
        state = sim.state()
        try:
            while True:
                if recorder is not None:
                    recorder.state(sim.steps, sim, state)
                sync.before_step(sim.steps)
                env_sync.before_step(sim.steps)
                event = next_answer(program, Measured(state.q, state.qdot, state.F_c), events)
                while isinstance(event, SetEnvironment):  # selected before the step, then measured again
                    sim.set_environment(EnvironmentKind(event.kind), event.surface_offset)
                    state = sim.state()
                    event = next_answer(program, Measured(state.q, state.qdot, state.F_c), events)
                k = sim.steps
                if recorder is not None:
                    recorder.command(k, event.tau, event.sample)
                if self.actuate is None:
                    state = sim.step(event.tau)
                else:
                    for tau in self.actuate(k, event.tau):
                        state = sim.step(tau)
                if event.learn:
                    learner.learn(event.sample)
                    E_e = env_learner.learn(event.sample)
                    if recorder is not None and env_learner.trains_on(event.sample):
                        recorder.identification_error(k, E_e)
                sync.learned(k)
                env_sync.learned(k)
        except StopIteration:  # (the state after the last step was recorded before the program ended)
            pass

    def _add_grasp(self, grasp_used: GraspModel) -> None:
        """The environment learner trains its own grasp model (the same one when sharing)."""
        trained = grasp_used if self.env_share else grasp_used.copy()
        if trained is not grasp_used:
            self.env_sync.add_pair(trained, grasp_used)
        self.env_learner.grasp = trained

    def run_motion(self, mode: Mode, trajectory, duration: float, key: str = "", learn: bool = True,
                   recorder=None) -> TrialLog:
        """One motion on its own (benchmarks, tests), recorded where a ``recorder`` is given (as drive's)."""
        out = []

        def one():
            state = [(yield None)]
            out.append((yield from motion(self.side, state, mode, trajectory, duration, key, learn)))

        self.drive(one(), recorder=recorder)
        return out[0]


class _DriveEvents(ProgramEvents):
    """The in-process runner's answer to the program's events: env_id's grasp model, the callbacks and the
    recorder."""

    def __init__(self, cell: InProcessCell, on_trial, recorder, on_phase):
        self.cell, self.on_trial, self.recorder, self.on_phase = cell, on_trial, recorder, on_phase

    def grasp_created(self, grasp: GraspModel) -> None:
        self.cell._add_grasp(grasp)

    def trial_done(self, done: TrialDone) -> None:
        if self.on_trial is not None:
            self.on_trial(done)
        if self.recorder is not None:
            self.recorder.trial(done.metrics)

    def phase_started(self, started: PhaseStarted) -> None:
        if self.on_phase is not None:
            self.on_phase(started.kind)
        if self.recorder is not None:
            self.recorder.text("/controller/phase", started.kind)


def run_scenario(scenario: Scenario, progress=print, share: bool | None = None, recorder=None) -> dict:
    """Run every phase of the scenario; returns the run summary (the content of run.json). ``recorder``,
    a function of the :class:`InProcessCell` (bag/inprocess.py), makes the recorder that is handed the
    messages the node graph would publish; it is closed at the end, also of an interrupted run.

    A loop that diverges (the simulator's SimulationError) raises :class:`RunDiverged`, a crank that could
    not be estimated (EstimationError) :class:`RunStopped`; their ``summary`` has the trials done up to
    there, status ``diverged`` or ``no_estimate`` and where: phase, step, sim time."""
    wall0 = time.perf_counter()
    trials: list[dict] = []
    records: list[TrialRecord] = []
    phase = ["before_learning"]

    def on_trial(done: TrialDone):
        trials.append(done.metrics)
        records.append(TrialRecord(done.metrics["phase"], done.metrics["trial"], done.metrics, done.log))
        progress(format_row(done.metrics))

    progress(format_header())
    base = InProcessCell(scenario, share)  # before learning: the same start on a separate copy of the cell
    cell = base
    rec = None
    done = False
    try:
        base.drive(baseline_program(base.side), on_trial)
        cell = InProcessCell(scenario, share)
        rec = None if recorder is None else recorder(cell)
        cell.drive(scenario_program(cell.side, scenario.phases), on_trial, rec, on_phase=phase.append)
        done = True
    except (SimulationError, EstimationError) as exc:
        summary = _summary(scenario, cell, wall0, trials, records)
        diverged = isinstance(exc, SimulationError)
        summary.update(status="diverged" if diverged else "no_estimate", error=str(exc),
                       where={"phase": phase[-1], "step": cell.sim.steps, "sim_time_s": cell.sim.t,
                              "trials_done": sum(t["phase"] != "before_learning" for t in trials)})
        raise (RunDiverged if diverged else RunStopped)(str(exc), summary) from exc
    finally:  # an interrupted run's bag is finished too, without the "done" phase
        if rec is not None:
            rec.close(done)
    return _summary(scenario, cell, wall0, trials, records)


def _summary(scenario: Scenario, cell: InProcessCell, wall0: float, trials: list[dict],
             records: list[TrialRecord]) -> dict:
    wall = time.perf_counter() - wall0
    sim_time = cell.sim.t
    return {
        "scenario": scenario.name,
        "scenario_file": scenario.source,
        "seed": scenario.seed,
        "wall_time_s": wall,
        "sim_time_s": sim_time,
        "real_time_factor": sim_time / wall if wall > 0 else None,
        "torque_saturations": cell.sim.saturations,
        "schedule": scenario.values["schedule"],
        "trials": trials,
        "_records": records,
    }
