"""The experiment as a step-driven program: the controller side of the cell, written once.

:func:`scenario_program` is a generator. It is sent the measured state (joint angles, velocities and the
sensed force, as ``/joint_states`` and ``/ft_sensor/wrench`` carry them) and yields what the controller
side does next:

- :class:`Command`: a torque answering that state, and the sample the learners learn from;
- :class:`SetEnvironment`: a request to the simulator to select an environment before the next step;
- :class:`GraspCreated`: the crank task's grasp model, which the environment learner must also train;
- :class:`TrialDone`: a finished trial's metrics;
- :class:`PhaseStarted`: the next phase of the scenario begins.

Setting :attr:`ControllerSide.end_phase` (the controller node's ``~/next_phase`` service) ends the current
phase after the trial in progress; a crank phase still completes its centre and radius estimation.

The in-process runner (:mod:`experiment`) drives it against the simulator object; a controller node can
drive it against topics. It never reads the simulator's truth: only what a real controller measures.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any, Generator, NamedTuple

import numpy as np

from impedance_learning.core.controller import ImpedanceController, Mode, Sample
from impedance_learning.core.crank import (CrankCenterEstimator, CrankEnvironmentModel, CrankModelConfig, GraspModel,
                                           refit_geometry)
from impedance_learning.core.errors import EstimationError
from impedance_learning.core.metrics import TrialLog, trial_metrics
from impedance_learning.core.networks import MLP
from impedance_learning.core.settings import setting
from impedance_learning.core.trajectory import CircleTrajectory, LineTrajectory


@dataclass(frozen=True)
class VariedStartConfig:
    """Each contact trial from another initial condition (the paper's claim of section 6: its method "is
    applicable even if the initial condition was changed at every trial"); scenario section
    ``varied_start``. Before each contact trial a start is drawn uniformly within these half-ranges, and
    the arm moves there; zero (the default): every trial starts where the last ended, as in the paper's runs."""

    start_angle: float = setting(0.0, "the trial's start point on the circle: its angle moves by up to this",
                                 "rad", low=0.0)
    posture: float = setting(0.0, "the arm's rest posture (null space, redundancy) moves by up to this per joint",
                             "rad", low=0.0)
    surface_height: float = setting(0.0, "the surface moves up or down by up to this (the controller is not told)",
                                    "m", low=0.0)
    seed: int = setting(0, "the draws' seed (with the scenario's seed)", low=0)
    transfer_time: float = setting(2.0, "the move to the trial's start point", "s", above=0.0)

    @property
    def active(self) -> bool:
        return bool(self.start_angle or self.posture or self.surface_height)


@dataclass(frozen=True)
class ProgramConfig:
    """The timing of the experiment around the learned motions; scenario section ``program``."""

    crank_period: float = setting(8.0, "duration of one crank revolution (section 5.2.3: 8 s)", "s", above=0.0)
    approach_time: float = setting(2.0, "the move from the end of the last phase to the crank handle", "s",
                                   above=0.0)
    hold_time: float = setting(1.5, "holding still on the handle before it is grasped", "s", above=0.0)
    max_push_time: float = setting(5.0, "the estimation push (section 5.2.1) ends after this at the latest",
                                   "s", above=0.0)
    brake_time: float = setting(1.0, "bringing the end-point to rest after the push", "s", above=0.0)
    handle_error: float = setting(0.0, "the arm is led to the true handle position plus this along x before the "
                                  "grasp (0: the paper's arm grasps the handle; a measure of deviation 7)", "m")
    baseline_stop: float = setting(0.3, "the no-learning run (before_learning) stops at this tracking error",
                                   "m", above=0.0)


class Command(NamedTuple):
    tau: np.ndarray
    sample: Sample
    learn: bool  # whether the learners learn from this sample


class SetEnvironment(NamedTuple):
    kind: str  # "free", "surface" or "crank"
    surface_offset: float | None = None  # [m] the surface moved from its configured height (None: unchanged)


class GraspCreated(NamedTuple):
    grasp: GraspModel  # the controller's copy; the learner side makes its own from the same initial values


class TrialDone(NamedTuple):
    metrics: dict
    log: TrialLog


class PhaseStarted(NamedTuple):
    kind: str  # "free_motion", "contact" or "crank"
    trials: int  # the phase's planned number of trials


class Measured(NamedTuple):
    """What the controller side receives each step (from /joint_states and /ft_sensor/wrench)."""

    q: np.ndarray
    qdot: np.ndarray
    F_c: np.ndarray


class ProgramEvents:
    """What a driver of the program does with the events that are not a step's answer (the in-process
    runner and the controller node subclass it; by default nothing)."""

    def grasp_created(self, grasp: GraspModel) -> None:
        pass

    def trial_done(self, done: TrialDone) -> None:
        pass

    def phase_started(self, started: PhaseStarted) -> None:
        pass


def next_answer(program: Generator, measured: Measured, events: ProgramEvents) -> Command | SetEnvironment:
    """Send the program the state of a step and hand ``events`` what it yields until it answers: a
    :class:`Command` (the step's torque) or a :class:`SetEnvironment` request, which the driver carries out
    before it sends a state again. The one dispatcher of the program's events; StopIteration when the
    program ends."""
    event = program.send(measured)
    while not isinstance(event, (Command, SetEnvironment)):
        if isinstance(event, GraspCreated):
            events.grasp_created(event.grasp)
        elif isinstance(event, TrialDone):
            events.trial_done(event)
        elif isinstance(event, PhaseStarted):
            events.phase_started(event)
        else:
            raise TypeError(f"the program yielded {event!r}")
        event = program.send(measured)
    return event


@dataclass
class ControllerSide:
    """The objects the program runs with (roles.build_controller_side: the in-process runner's and the
    controller node's)."""

    controller: ImpedanceController
    estimator: CrankCenterEstimator
    circle: CircleTrajectory
    crank_handle: np.ndarray  # where the crank's handle is known to be at the start (the arm is led there)
    program: ProgramConfig
    crank_model: CrankModelConfig  # the given crank model (eq. 46) and initial grasp (eq. 48)
    x_switch: float  # where the surface's model changes (metrics only: the force error's exclusion)
    y_surface: float  # the true surface's configured height (metrics only: the lift-off)
    ein_crank: MLP  # the controller's crank EIN
    truth: dict | None = None  # crank centre/radius for reporting estimation errors (metrics only)
    end_phase: bool = False  # set from outside: end the current phase after the trial in progress
    varied_start: VariedStartConfig = VariedStartConfig()
    draws: np.random.Generator | None = None  # the varied starts' draws (roles.build_controller_side)
    rest_posture: np.ndarray | None = None  # the null-space rest posture before the varied starts

    def networks(self) -> dict[str, MLP]:
        """The networks the controller side uses, by name (networks.ORDER)."""
        c = self.controller
        return {"pcn": c.pcn, "vcn": c.vcn, "fcn": c.fcn, "ein": c.surface_model.ein, "ein_crank": self.ein_crank}

    def take_end_phase(self) -> bool:
        """True once per request to end the phase."""
        asked, self.end_phase = self.end_phase, False
        return asked


Program = Generator[Any, Measured, list]


def motion(side: ControllerSide, state: list, mode: Mode, trajectory, duration: float, key: str = "",
           learn: bool = True, stop=None, t0: float = 0.0) -> Generator[Any, Measured, TrialLog]:
    """One motion of ``duration`` s starting at sim time t0; ``state`` is a one-element list holding the
    latest Measured."""
    ctrl = side.controller
    dt = ctrl.dt
    ctrl.start_motion(mode, trajectory, duration, key)
    n = int(round(duration / dt))
    log = TrialLog.allocate(n, t0=t0, dt=dt)
    for k in range(n):
        m = state[0]
        tau, sample = ctrl.command(m.q, m.qdot, m.F_c, k)
        state[0] = yield Command(tau, sample, learn)
        log.record(k, sample, sample.E_e)
        if stop is not None and stop(k, sample):
            log.truncate(k + 1)
            break
    ctrl.end_motion()
    return log


def _metrics(side: ControllerSide, phase: str, trial: int, log: TrialLog, extra: dict | None = None):
    offset = (extra or {}).get("surface_offset") or 0.0  # (varied_start moves the surface)
    m = trial_metrics(log, side.controller.cfg.F_d, side.x_switch, phase, side.y_surface + offset)
    m.update({"phase": phase, "trial": trial, "impedance": [float(x) for x in log.impedance_at_end()]})
    if extra:
        m.update(extra)
    return TrialDone(m, log)


def baseline_program(side: ControllerSide) -> Program:
    """Before learning (Fig. 7): the circle with the initial networks and no learning, stopped where the
    error reaches ``program.baseline_stop`` (so its RMS error is a lower bound)."""
    state = [(yield None)]
    limit = side.program.baseline_stop
    log = yield from motion(side, state, Mode.TRACK, side.circle, side.circle.period, learn=False,
                            stop=lambda k, s: float(np.hypot(*(s.Xd - s.X))) > limit)
    yield _metrics(side, "before_learning", 0, log, {"truncated_at": log.n * log.dt})
    return []


def scenario_program(side: ControllerSide, phases) -> Program:
    """Every phase of the scenario, trial after trial without resetting the arm."""
    state = [(yield None)]
    dt = side.controller.dt
    clock = [0.0]  # sim time at the start of the next motion [s]

    def run(*args, **kwargs):
        log = yield from motion(side, state, *args, t0=clock[0], **kwargs)
        clock[0] += log.n * dt
        return log

    for phase in phases:
        side.end_phase = False  # a request made between phases applies to none
        yield PhaseStarted(phase.kind, phase.trials)
        if phase.kind == "free_motion":
            prev = None
            for k in range(1, phase.trials + 1):
                log = yield from run(Mode.TRACK, side.circle, side.circle.period)
                done = _metrics(side, "free_motion", k, log)
                yield done
                rms = done.metrics["rms_tracking_error"]
                if k >= phase.min_trials and prev is not None and rms > phase.converge_ratio * prev:
                    break
                if side.take_end_phase():
                    break
                prev = rms
        elif phase.kind == "contact":
            yield SetEnvironment("surface")
            for k in range(1, phase.trials + 1):
                circle, extra = side.circle, None
                if side.varied_start.active:
                    circle, extra = yield from varied_start(side, run, state)
                log = yield from run(Mode.CONTACT, circle, circle.period, key="contact")
                yield _metrics(side, "contact", k, log, extra)
                if side.take_end_phase():
                    break
            yield SetEnvironment("free", 0.0 if side.varied_start.active else None)
        elif phase.kind == "crank":
            yield from crank_phase(side, phase, run, state)
    return []


def varied_start(side: ControllerSide, run, state):
    """Draw a trial's initial condition (VariedStartConfig), move the surface and the arm to it; returns the
    trial's circle and the draws (for run.json)."""
    cfg, rng, ctrl = side.varied_start, side.draws, side.controller
    d_angle = float(rng.uniform(-cfg.start_angle, cfg.start_angle))
    d_posture = rng.uniform(-cfg.posture, cfg.posture, ctrl.q_rest.size)
    d_height = float(rng.uniform(-cfg.surface_height, cfg.surface_height))
    yield SetEnvironment("surface", d_height)
    circle = replace(side.circle, start_angle=side.circle.start_angle + d_angle)
    if side.rest_posture is None:
        side.rest_posture = ctrl.q_rest.copy()
    ctrl.q_rest = side.rest_posture + d_posture
    X_now = ctrl.model.position(state[0].q)
    start = tuple(circle(0.0).X)
    yield from run(Mode.TRACK, LineTrajectory(tuple(X_now), start, cfg.transfer_time), cfg.transfer_time, learn=False)
    return circle, {"start_angle_offset": d_angle, "surface_offset": d_height,
                    "posture_offset": [float(x) for x in d_posture]}


def crank_phase(side: ControllerSide, phase, run, state) -> Program:
    """Section 5.2: lead the arm to the handle and grasp it, estimate centre and radius (eqs. 36-43), then
    the crank trials in the task frame (eqs. 44-53)."""
    ctrl, pc = side.controller, side.program
    X_now = ctrl.model.position(state[0].q)
    handle = (float(side.crank_handle[0]) + pc.handle_error, float(side.crank_handle[1]))
    yield from run(Mode.TRACK, LineTrajectory(tuple(X_now), handle, pc.approach_time), pc.approach_time, learn=False)
    # hold the handle position until at rest on it (the grasp then starts without a preload)
    yield from run(Mode.TRACK, LineTrajectory(handle, handle, pc.hold_time), pc.hold_time, learn=False)
    yield SetEnvironment("crank")
    ctrl.q_rest = state[0].q.copy()
    est = side.estimator
    done: list[int] = []

    def estimated(k, sample):
        if est.observe(sample.X, sample.Xdot):
            done.append(k)
        return len(done) >= phase.estimation_trials

    log = yield from run(Mode.PUSH, None, pc.max_push_time, learn=False, stop=estimated)
    truth = side.truth or {}
    for i, (c, r, _, _) in enumerate(est.history, start=1):
        extra = {"center_estimate": [float(c[0]), float(c[1])], "radius_estimate": float(r)}
        if truth:
            extra.update(center_error=float(np.linalg.norm(c - truth["center"])),
                         radius_error=abs(r - truth["radius"]))
        yield _metrics(side, "crank_estimation", i, log if i == len(est.history) else log.head(done[i - 1] + 1),
                       extra)
    if est.center is None:
        raise EstimationError(f"the crank estimation produced no estimate within max_push_time "
                              f"({pc.max_push_time:g} s): the handle did not turn fast enough (v0) or far enough")
    if est.cfg.given and truth:  # the probe: no estimation error in the crank trials
        est.center, est.radius = np.array(truth["center"], dtype=float), float(truth["radius"])
    yield from run(Mode.BRAKE, None, pc.brake_time, learn=False)
    grasp = side.crank_model.grasp()
    reply = yield GraspCreated(grasp)
    state[0] = reply if reply is not None else state[0]
    model = side.crank_model

    def use_geometry(center, radius) -> CircleTrajectory:
        """The crank model, the task centre of the network inputs and the desired circle on this geometry,
        from where the arm is (the estimate's before the first trial, a refit's before each later one)."""
        cm = CrankEnvironmentModel(center, radius, model.inertia, model.damping, grasp, side.ein_crank, ctrl.dt,
                                   model.one_step)
        ctrl.crank_model, ctrl.center = cm, np.asarray(center, dtype=float)
        start = cm.handle_angle(ctrl.model.position(state[0].q))
        return CircleTrajectory(tuple(center), float(radius), start, pc.crank_period)

    traj = use_geometry(est.center, est.radius)
    # the null space pulls towards the posture the crank trials start in (without, it drifts trial by trial)
    ctrl.q_rest = state[0].q.copy()
    ctrl.cfg = replace(ctrl.cfg, null_stiffness=ctrl.cfg.crank_null_stiffness)
    for k in range(1, phase.trials + 1):
        log = yield from run(Mode.CRANK, traj, traj.period, key="crank")
        extra = {"K_c": [float(x) for x in grasp.K_c.ravel()], "B_c": [float(x) for x in grasp.B_c.ravel()],
                 "center_estimate": [float(x) for x in est.center], "radius_estimate": float(est.radius)}
        if truth:
            extra.update(center_error=float(np.linalg.norm(est.center - truth["center"])),
                         radius_error=abs(est.radius - truth["radius"]))
        yield _metrics(side, "crank", k, log, extra)
        if side.take_end_phase():
            break
        if est.cfg.refine and k < phase.trials and np.count_nonzero(log.contact) >= 3:
            # the extension: the next trial's geometry from this trial's handle path (refit_geometry)
            center, radius = refit_geometry(log.X[log.contact], log.F_c[log.contact], log.R[log.contact],
                                            float(grasp.K_c[1, 1]) or model.K_c[1])
            est.center, est.radius = center, radius
            traj = use_geometry(center, radius)
