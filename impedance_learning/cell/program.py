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

from dataclasses import dataclass
from typing import Any, Generator, NamedTuple

import numpy as np

from impedance_learning.core.controller import ControllerConfig, ImpedanceController, Mode, Sample
from impedance_learning.core.crank import CrankCenterEstimator, CrankEnvironmentModel, GraspModel
from impedance_learning.core.metrics import TrialLog, trial_metrics
from impedance_learning.core.networks import MLP
from impedance_learning.core.trajectory import CircleTrajectory, LineTrajectory

DIVERGED = 0.3  # [m] the no-learning run is stopped at this tracking error


class Command(NamedTuple):
    tau: np.ndarray
    sample: Sample
    learn: bool  # whether the learners learn from this sample


class SetEnvironment(NamedTuple):
    kind: str  # "free", "surface" or "crank"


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


@dataclass
class ControllerSide:
    """The objects the program runs with (built by :class:`experiment.Cell` or a controller node)."""

    controller: ImpedanceController
    estimator: CrankCenterEstimator
    circle: CircleTrajectory
    crank_handle: np.ndarray  # where the crank's handle is known to be at the start (the arm is led there)
    crank_period: float
    crank_inertia_model: float
    crank_damping_model: float
    eta_d_max_crank: float
    max_push_time: float
    x_switch: float
    ein_crank: MLP  # the controller's crank EIN
    truth: dict | None = None  # crank centre/radius for reporting estimation errors (metrics only)
    end_phase: bool = False  # set from outside: end the current phase after the trial in progress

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
    dt = ctrl.cfg.dt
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
    m = trial_metrics(log, side.controller.cfg.F_d, side.x_switch, phase)
    m.update({"phase": phase, "trial": trial, "impedance": [float(x) for x in log.impedance_at_end()]})
    if extra:
        m.update(extra)
    return TrialDone(m, log)


def baseline_program(side: ControllerSide) -> Program:
    """Before learning (Fig. 7): the circle with the initial networks and no learning, stopped where the
    error reaches DIVERGED (so its RMS error is a lower bound)."""
    state = [(yield None)]
    log = yield from motion(side, state, Mode.TRACK, side.circle, side.circle.period, learn=False,
                            stop=lambda k, s: float(np.hypot(*(s.Xd - s.X))) > DIVERGED)
    yield _metrics(side, "before_learning", 0, log, {"truncated_at": log.n * log.dt})
    return []


def scenario_program(side: ControllerSide, phases) -> Program:
    """Every phase of the scenario, trial after trial without resetting the arm."""
    state = [(yield None)]
    dt = side.controller.cfg.dt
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
                log = yield from run(Mode.CONTACT, side.circle, side.circle.period, key="contact")
                yield _metrics(side, "contact", k, log)
                if side.take_end_phase():
                    break
            yield SetEnvironment("free")
        elif phase.kind == "crank":
            yield from crank_phase(side, phase, run, state)
    return []


def crank_phase(side: ControllerSide, phase, run, state) -> Program:
    """Section 5.2: lead the arm to the handle and grasp it, estimate centre and radius (eqs. 36-43), then
    the crank trials in the task frame (eqs. 44-53)."""
    ctrl = side.controller
    X_now = ctrl.model.position(state[0].q)
    handle = tuple(side.crank_handle)
    yield from run(Mode.TRACK, LineTrajectory(tuple(X_now), handle, 2.0), 2.0, learn=False)
    # hold the handle position until at rest on it (the grasp then starts without a preload)
    yield from run(Mode.TRACK, LineTrajectory(handle, handle, 1.0), 1.5, learn=False)
    yield SetEnvironment("crank")
    ctrl.q_rest = state[0].q.copy()
    est = side.estimator
    done: list[int] = []

    def estimated(k, sample):
        if est.observe(sample.X, sample.Xdot):
            done.append(k)
        return len(done) >= phase.estimation_trials

    log = yield from run(Mode.PUSH, None, side.max_push_time, learn=False, stop=estimated)
    truth = side.truth or {}
    for i, (c, r, _, _) in enumerate(est.history, start=1):
        extra = {"center_estimate": [float(c[0]), float(c[1])], "radius_estimate": float(r)}
        if truth:
            extra.update(center_error=float(np.linalg.norm(c - truth["center"])),
                         radius_error=abs(r - truth["radius"]))
        yield _metrics(side, "crank_estimation", i, log if i == len(est.history) else log.head(done[i - 1] + 1),
                       extra)
    if est.center is None:
        raise RuntimeError("crank estimation produced no estimate within max_push_time")
    yield from run(Mode.BRAKE, None, 1.0, learn=False)
    cfg = ctrl.cfg
    grasp = GraspModel(np.diag(cfg.K_model), np.diag(cfg.B_model))
    reply = yield GraspCreated(grasp)
    state[0] = reply if reply is not None else state[0]
    cm = CrankEnvironmentModel(est.center, est.radius, side.crank_inertia_model, side.crank_damping_model, grasp,
                               side.ein_crank, cfg.dt)
    ctrl.crank_model = cm
    ctrl.center = np.asarray(est.center, dtype=float)  # network inputs relative to the task centre
    # the crank circle turns the posture far from any rest posture: damp the null space, do not pull it
    ctrl.cfg = ControllerConfig(**{**cfg.__dict__, "null_stiffness": 0.0, "eta_d_max": side.eta_d_max_crank})
    start = cm.handle_angle(ctrl.model.position(state[0].q))
    traj = CircleTrajectory(tuple(est.center), float(est.radius), start, side.crank_period)
    for k in range(1, phase.trials + 1):
        log = yield from run(Mode.CRANK, traj, traj.period, key="crank")
        extra = {"K_c": [float(x) for x in grasp.K_diag], "B_c": [float(x) for x in grasp.B_diag]}
        if truth:
            extra.update(center_error=float(np.linalg.norm(est.center - truth["center"])),
                         radius_error=abs(est.radius - truth["radius"]))
        yield _metrics(side, "crank", k, log, extra)
        if side.take_end_phase():
            break
