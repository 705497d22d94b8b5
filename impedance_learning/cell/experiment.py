"""The in-process experiment: simulator, controller and learners in one process, stepped in lockstep.

``Cell`` builds every object of the method from a :class:`Scenario`; ``run_scenario`` drives the phases
(free motion, contact, crank) trial after trial without resetting the arm, and returns per-trial metrics.
Per-step order (the schedule, docs/method.md): the controller computes tau_k from the state at step k with
the current weights, the simulator advances to k+1, the learners update the weights from sample k.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from impedance_learning.core.arm_model import ArmModel, ModelErrorConfig
from impedance_learning.core.controller import ControllerConfig, ImpedanceController, Mode
from impedance_learning.core.crank import CrankCenterEstimator, CrankEnvironmentModel, GraspModel
from impedance_learning.core.environment_model import LinearEnvironment, SurfaceEnvironmentModel
from impedance_learning.core.learner import EnvironmentLearner, Learner, LearningRates
from impedance_learning.core.schedule import LearningSchedule, WeightSync
from impedance_learning.core.metrics import TrialLog, trial_metrics
from impedance_learning.core.networks import MLP, NetworkConfig
from impedance_learning.core.trajectory import CircleTrajectory, LineTrajectory
from sim_node.environments import CrankConfig, SurfaceConfig
from sim_node.physics import ArmSimulator, EnvironmentKind

from .scenario import Scenario, config_dir

# Input scales: typical magnitudes of the inputs, so the networks see O(1) values.
PV_SCALE = (0.1, 0.1, 0.2, 0.2, 0.01, 0.01, 0.05, 0.05)  # X - c [m], X-dot [m/s], dX [m], dX-dot [m/s]
DIVERGED = 0.3  # [m] the no-learning run is stopped at this tracking error
F_SCALE = PV_SCALE + (10.0, 10.0)  # + F_c [N]
EIN_SCALE = (10.0, 10.0, 0.1, 0.1, 0.2, 0.2, 2.0, 2.0)  # F_c [N], X [m], X-dot [m/s], X-ddot [m/s^2]


def copy_network(net: MLP) -> MLP:
    """A second network of the same structure and parameters (the controller's copy)."""
    twin = MLP(net.cfg, np.random.default_rng(0))
    twin.set_params(net.params)
    return twin


def build_networks(values: dict, rng: np.random.Generator) -> dict[str, MLP]:
    n = values["networks"]
    common = dict(hidden_gain=n["hidden_gain"], init_range=n["init_range"])
    return {
        "pcn": MLP(NetworkConfig((8, 20, 20, 4), n["pv_output_gain"], PV_SCALE, **common), rng),
        "vcn": MLP(NetworkConfig((8, 20, 20, 4), n["pv_output_gain"], PV_SCALE, **common), rng),
        "fcn": MLP(NetworkConfig((10, 20, 20, 4), n["f_output_gain"], F_SCALE, **common), rng),
        "ein": MLP(NetworkConfig((8, 20, 20, 2), n["ein_output_gain"], EIN_SCALE, **common), rng),
        "ein_crank": MLP(NetworkConfig((8, 20, 20, 2), n["ein_crank_output_gain"], EIN_SCALE, **common), rng),
    }


@dataclass
class TrialRecord:
    phase: str
    trial: int
    metrics: dict
    log: TrialLog = field(repr=False)


class Cell:
    """Every object of one experiment, built from a scenario."""

    def __init__(self, scenario: Scenario, share: bool | None = None):
        """share: let the controller use the learners' networks (default: when the schedule is immediate)."""
        v = scenario.values
        self.scenario = scenario
        self.dt = float(v["dt"])
        urdf = Path(v["urdf"]) if Path(v["urdf"]).is_absolute() else config_dir() / v["urdf"]
        truth = ArmModel(urdf)
        err = v["model_error"]
        self.model = ArmModel(urdf, ModelErrorConfig(float(err["mass_scale"]), bool(err["friction_known"])))
        c = v["circle"]
        self.circle = CircleTrajectory(tuple(c["center"]), float(c["radius"]), float(c["start_angle"]),
                                       float(c["period"]))
        q0 = truth.inverse_kinematics(self.circle(0.0).X, np.asarray(v["q_guess"], dtype=float))
        s = v["surface"]
        self.surface_cfg = SurfaceConfig(y_surface=float(s["y_surface"]), x_switch=float(s["x_switch"]))
        k = v["crank"]
        self.crank_cfg = CrankConfig(center=tuple(k["center"]), radius=float(k["radius"]),
                                     inertia=float(k["inertia"]), damping=float(k["damping"]),
                                     phi0=np.deg2rad(float(k["phi0_deg"])), K_grasp=float(k["K_grasp"]),
                                     B_grasp=float(k["B_grasp"]))
        self.sim = ArmSimulator(truth, q0, self.dt, self.surface_cfg, self.crank_cfg)
        rng = np.random.default_rng(scenario.seed)
        self.schedule = LearningSchedule(int(v["schedule"]["batch"]), int(v["schedule"]["delay"]))
        self.sync = WeightSync(self.schedule)
        self.nets = build_networks(v, rng)  # trained by the learners
        # the controller's networks: the same objects on an immediate schedule, else copies kept in sync
        self.share = self.schedule.immediate if share is None else share
        self.used = dict(self.nets) if self.share else {k: copy_network(n) for k, n in self.nets.items()}
        for name in self.nets:
            self.sync.add_pair(self.nets[name], self.used[name])
        r = v["rates"]
        self.ccfg = ControllerConfig(dt=self.dt, eta_d_max=float(r["eta_d_max"]), p=float(r["p"]),
                                     onset_hold=float(v["onset_hold"]))
        env = LinearEnvironment(np.diag([0.0, 1e4]), np.diag([0.0, 20.0]), np.diag([0.0, 0.1]))
        self.surface_model = SurfaceEnvironmentModel(env, self.used["ein"], float(v["contact_threshold"]),
                                                     np.asarray(c["center"], float))
        self.controller = ImpedanceController(self.model, self.ccfg, self.used["pcn"], self.used["vcn"],
                                              self.used["fcn"], self.surface_model, np.asarray(c["center"], float),
                                              q0)
        self.rates = LearningRates(eta_p=r["eta_p"], eta_v=r["eta_v"], eta_f_max=r["eta_f_max"], eta_e=r["eta_e"],
                                   p=r["p"], eta_f_max_crank=r["eta_f_max_crank"], eta_e_crank=r["eta_e_crank"],
                                   eta_kc=r["eta_kc"], eta_bc=r["eta_bc"])
        self.learner = Learner(self.rates, self.dt, self.nets["pcn"], self.nets["vcn"], self.nets["fcn"])
        self.env_learner = EnvironmentLearner(self.rates, self.nets["ein"], self.nets["ein_crank"])
        e = v["estimation"]
        self.estimator = CrankCenterEstimator(v0=float(e["v0"]), v1=float(e["v1"]), gamma=float(e["gamma"]),
                                              min_angle=float(e["min_angle"]))
        self.steps = 0

    # -- one motion -------------------------------------------------------------------------------------
    def run_motion(self, mode: Mode, trajectory, duration: float, key: str = "", learn: bool = True,
                   on_step=None) -> TrialLog:
        """Run one motion of ``duration`` seconds in ``mode``; returns the per-step log."""
        ctrl, sim, learner, env_learner, sync = self.controller, self.sim, self.learner, self.env_learner, self.sync
        ctrl.start_motion(mode, trajectory, duration, key)
        n = int(round(duration / self.dt))
        log = TrialLog.allocate(n, t0=sim.t)
        state = sim.state()
        k0 = sim.steps
        for k in range(n):
            sync.before_step(k0 + k)
            tau, sample = ctrl.command(state.q, state.qdot, state.F_c, k)
            state = sim.step(tau)
            if learn:
                learner.learn(sample)
                env_learner.learn(sample)
            sync.learned(k0 + k)
            log.record(k, sample, sample.E_e)
            if on_step is not None and on_step(k, sample, state):
                log.truncate(k + 1)
                break
        ctrl.end_motion()
        self.steps += log.n
        return log


def _impedance(log: TrialLog) -> list[float]:
    return [float(x) for x in log.impedance_at_end()]


def run_scenario(scenario: Scenario, progress=print, share: bool | None = None) -> dict:
    """Run every phase of the scenario; returns the run summary (the content of run.json)."""
    wall0 = time.perf_counter()
    cell = Cell(scenario, share)
    trials: list[dict] = []
    records: list[TrialRecord] = []

    def emit(phase: str, trial: int, log: TrialLog, extra: dict | None = None):
        m = trial_metrics(log, cell.ccfg.F_d, cell.surface_cfg.x_switch, phase)
        m.update({"phase": phase, "trial": trial})
        m["impedance"] = _impedance(log)
        if extra:
            m.update(extra)
        trials.append(m)
        records.append(TrialRecord(phase, trial, m, log))
        progress(format_row(m))

    progress(format_header())
    # Before learning (Fig. 7 "before learning"): the same start, no learning, on a separate copy of the cell.
    # Without feedback the arm drifts; the motion is cut where the error exceeds DIVERGED (so the reported
    # no-learning error is a lower bound).
    base = Cell(scenario, share)
    log = base.run_motion(Mode.TRACK, base.circle, base.circle.period, learn=False,
                          on_step=lambda k, s, st: float(np.hypot(*(s.Xd - s.X))) > DIVERGED)
    emit("before_learning", 0, log, {"truncated_at": float(log.n * cell.dt)})

    for phase in scenario.phases:
        if phase.kind == "free_motion":
            cell.learner.learn_tracking = True
            prev = None
            for k in range(1, phase.trials + 1):
                log = cell.run_motion(Mode.TRACK, cell.circle, cell.circle.period)
                emit("free_motion", k, log)
                rms = trials[-1]["rms_tracking_error"]
                if k >= phase.min_trials and prev is not None and rms > phase.converge_ratio * prev:
                    break
                prev = rms
            cell.learner.learn_tracking = False
        elif phase.kind == "contact":
            cell.sim.set_environment(EnvironmentKind.SURFACE)
            for k in range(1, phase.trials + 1):
                log = cell.run_motion(Mode.CONTACT, cell.circle, cell.circle.period, key="contact")
                emit("contact", k, log)
            cell.sim.set_environment(EnvironmentKind.FREE)
        elif phase.kind == "crank":
            run_crank_phase(cell, scenario, phase, emit)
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
        "schedule": {"batch": cell.schedule.batch, "delay": cell.schedule.delay},
        "trials": trials,
        "_records": records,
    }


def run_crank_phase(cell: Cell, scenario: Scenario, phase, emit) -> None:
    v = scenario.values["crank"]
    cfg = cell.crank_cfg
    handle = np.asarray(cfg.center) + cfg.radius * np.array([np.cos(cfg.phi0), np.sin(cfg.phi0)])
    X_now = cell.sim.end_point()[0]
    cell.run_motion(Mode.TRACK, LineTrajectory(tuple(X_now), tuple(handle), 2.0), 2.0, learn=False)
    # hold the handle position until at rest on it (the grasp then starts without a preload)
    cell.run_motion(Mode.TRACK, LineTrajectory(tuple(handle), tuple(handle), 1.0), 1.5, learn=False)
    cell.sim.set_environment(EnvironmentKind.CRANK)
    cell.controller.q_rest = cell.sim.q.copy()
    est = cell.estimator
    truth_c, truth_r = np.asarray(cfg.center), cfg.radius
    done = []

    def on_step(k, sample, state):
        if est.observe(sample.X, sample.Xdot):
            done.append(k)
        return len(done) >= phase.estimation_trials

    max_t = float(scenario.values["estimation"]["max_push_time"])
    log = cell.run_motion(Mode.PUSH, None, max_t, learn=False, on_step=on_step)
    for i, (c, r, c_raw, r_raw) in enumerate(est.history, start=1):
        emit("crank_estimation", i, log if i == len(est.history) else log.head(done[i - 1] + 1),
             {"center_error": float(np.linalg.norm(c - truth_c)), "radius_error": abs(r - truth_r),
              "center_estimate": [float(c[0]), float(c[1])], "radius_estimate": float(r)})
    if est.center is None:
        raise RuntimeError("crank estimation produced no estimate within max_push_time")
    cell.run_motion(Mode.BRAKE, None, 1.0, learn=False)
    K0, B0 = np.diag(cell.ccfg.K_model), np.diag(cell.ccfg.B_model)
    grasp = GraspModel(K0, B0)  # trained by the environment learner
    grasp_used = grasp if cell.share else GraspModel(K0, B0)
    cell.sync.add_pair(grasp, grasp_used)
    cell.env_learner.grasp = grasp
    cm = CrankEnvironmentModel(est.center, est.radius, float(v["inertia_model"]), float(v["damping_model"]),
                               grasp_used, cell.used["ein_crank"], cell.dt)
    cell.controller.crank_model = cm
    cell.controller.center = np.asarray(est.center, dtype=float)  # network inputs relative to the task centre
    # the crank circle turns the posture far from any rest posture: damp the null space, do not pull it
    cell.controller.cfg = ControllerConfig(**{**cell.ccfg.__dict__, "null_stiffness": 0.0,
                                              "eta_d_max": float(scenario.values["rates"]["eta_d_max_crank"])})
    start = cm.handle_angle(cell.sim.end_point()[0])
    traj = CircleTrajectory(tuple(est.center), float(est.radius), start, float(v["period"]))
    for k in range(1, phase.trials + 1):
        log = cell.run_motion(Mode.CRANK, traj, traj.period, key="crank")
        emit("crank", k, log, {"center_error": float(np.linalg.norm(est.center - truth_c)),
                               "radius_error": abs(est.radius - truth_r),
                               "K_c": [float(x) for x in grasp.K_diag], "B_c": [float(x) for x in grasp.B_diag]})


COLUMNS = [("phase", "{:<16}"), ("trial", "{:>3}"), ("t_end", "{:>7.1f}"), ("rms_tracking_error", "{:>9.2e}"),
           ("max_tracking_error", "{:>9.2e}"), ("rms_force_error", "{:>8.3f}"), ("peak_force", "{:>8.1f}"),
           ("mean_E_e", "{:>9.3g}"), ("center_error", "{:>9.2e}"), ("radius_error", "{:>9.2e}")]


def format_header() -> str:
    names = ["phase", "k", "t_end[s]", "rms_e[m]", "max_e[m]", "rms_dF[N]", "peak_F[N]", "mean_E_e", "e_oc[m]",
             "e_r[m]"]
    widths = [16, 3, 7, 9, 9, 8, 8, 9, 9, 9]
    return " ".join(f"{n:>{w}}" if i else f"{n:<{w}}" for i, (n, w) in enumerate(zip(names, widths)))


def format_row(m: dict) -> str:
    out = []
    for key, fmt in COLUMNS:
        val = m.get(key)
        if val is None:
            width = int("".join(ch for ch in fmt.split(":")[1].split(".")[0] if ch.isdigit()) or 8)
            out.append(" " * (width - 1) + "-")
        else:
            out.append(fmt.format(val))
    return " ".join(out)
