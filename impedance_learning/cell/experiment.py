"""The in-process experiment: simulator, controller side and learners in one process, in lockstep.

``Cell`` builds every object of the method from a :class:`Scenario`; ``Cell.drive`` runs a controller-side
program (cell/program.py) against the simulator; ``run_scenario`` runs the no-learning baseline and the
scenario's phases and returns per-trial metrics. Per step: the weights due at step k are applied
(core/schedule.py), the program computes tau_k from the state at k, the simulator advances to k + 1, the
learners learn from sample k.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from impedance_learning.core.arm_model import ArmModel, ModelErrorConfig
from impedance_learning.core.controller import ControllerConfig, ImpedanceController, Mode
from impedance_learning.core.crank import CrankCenterEstimator, GraspModel
from impedance_learning.core.environment_model import LinearEnvironment, SurfaceEnvironmentModel
from impedance_learning.core.learner import EnvironmentLearner, Learner, LearningRates
from impedance_learning.core.schedule import LearningSchedule, WeightSync
from impedance_learning.core.metrics import TrialLog
from impedance_learning.core.networks import MLP, NetworkConfig
from impedance_learning.core.trajectory import CircleTrajectory
from sim_node.environments import CrankConfig, SurfaceConfig
from sim_node.physics import ArmSimulator, EnvironmentKind

from .program import (Command, ControllerSide, GraspCreated, Measured, PhaseStarted, SetEnvironment, TrialDone,
                      baseline_program, motion, scenario_program)
from .scenario import Scenario, config_dir

# Input scales: typical magnitudes of the inputs, so the networks see O(1) values.
PV_SCALE = (0.1, 0.1, 0.2, 0.2, 0.01, 0.01, 0.05, 0.05)  # X - c [m], X-dot [m/s], dX [m], dX-dot [m/s]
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


ENV_NETWORKS = ("ein", "ein_crank")  # trained by env_id; PCN, VCN and FCN by the learner


def schedules(values: dict) -> tuple[LearningSchedule, LearningSchedule]:
    """(learner schedule, env_id schedule) of a scenario's ``schedule`` block: ``batch``/``delay`` for the
    learner (PCN, VCN, FCN), ``env_batch``/``env_delay`` for env_id (EINs, grasp; default: the same)."""
    learner = LearningSchedule(int(values["batch"]), int(values["delay"]))
    env = LearningSchedule(int(values.get("env_batch", values["batch"])), int(values.get("env_delay", values["delay"])))
    return learner, env


class Cell:
    """Every object of one experiment, built from a scenario."""

    def __init__(self, scenario: Scenario, share: bool | None = None):
        """share: let the controller use the learners' networks (default: when the schedule is immediate)."""
        v = scenario.values
        self.scenario = scenario
        self.dt = float(v["dt"])
        urdf = Path(v["urdf"]) if Path(v["urdf"]).is_absolute() else config_dir() / v["urdf"]
        self.urdf = urdf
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
        self.schedule, self.env_schedule = schedules(v["schedule"])
        self.sync = WeightSync(self.schedule)  # PCN, VCN, FCN: the learner's
        self.env_sync = WeightSync(self.env_schedule)  # the EINs and the grasp model: env_id's
        self.nets = build_networks(v, rng)  # trained by the learners
        # the controller's networks: the same objects on an immediate schedule, else copies kept in sync
        self.share = self.schedule.immediate if share is None else share
        self.env_share = self.env_schedule.immediate if share is None else share
        self.used = {}
        for name, net in self.nets.items():
            env = name in ENV_NETWORKS
            self.used[name] = net if (self.env_share if env else self.share) else copy_network(net)
            if self.used[name] is not net:  # shared networks need no hand-over
                (self.env_sync if env else self.sync).add_pair(net, self.used[name])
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
        k = v["crank"]
        handle = np.asarray(self.crank_cfg.center) + self.crank_cfg.radius * np.array(
            [np.cos(self.crank_cfg.phi0), np.sin(self.crank_cfg.phi0)])
        self.side = ControllerSide(
            controller=self.controller, estimator=self.estimator, circle=self.circle, crank_handle=handle,
            crank_period=float(k["period"]), crank_inertia_model=float(k["inertia_model"]),
            crank_damping_model=float(k["damping_model"]), eta_d_max_crank=float(r["eta_d_max_crank"]),
            max_push_time=float(v["estimation"]["max_push_time"]), x_switch=self.surface_cfg.x_switch,
            ein_crank=self.used["ein_crank"],
            truth={"center": np.asarray(self.crank_cfg.center, dtype=float), "radius": self.crank_cfg.radius})

    # -- the in-process runner ----------------------------------------------------------------------------
    def drive(self, program, on_trial=None, recorder=None):
        """Run a controller-side program against the simulator, learning on the schedule.

        Per step: apply the weights due at step k, the program computes tau_k from the state at k, the
        simulator advances to k + 1, the learners learn from sample k. A ``recorder``
        (recording.InProcessRecorder) is given each state, command, trial and phase as the nodes publish them.
        """
        sim, learner, env_learner, sync, env_sync = self.sim, self.learner, self.env_learner, self.sync, self.env_sync
        event = next(program)
        state = sim.state()
        try:
            while True:
                if recorder is not None:
                    recorder.state(sim.steps, sim)
                sync.before_step(sim.steps)
                env_sync.before_step(sim.steps)
                event = program.send(Measured(state.q, state.qdot, state.F_c))
                while not isinstance(event, Command):
                    if isinstance(event, SetEnvironment):
                        sim.set_environment(EnvironmentKind(event.kind))
                        state = sim.state()
                    elif isinstance(event, GraspCreated):
                        self._add_grasp(event.grasp)
                    elif isinstance(event, TrialDone):
                        if on_trial is not None:
                            on_trial(event)
                        if recorder is not None:
                            recorder.trial(event.metrics)
                    elif isinstance(event, PhaseStarted) and recorder is not None:
                        recorder.text("/controller/phase", event.kind)
                    event = program.send(Measured(state.q, state.qdot, state.F_c))
                k = sim.steps
                if recorder is not None:
                    recorder.command(k, event.tau, event.sample)
                state = sim.step(event.tau)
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
        trained = grasp_used if self.env_share else GraspModel(np.diag(grasp_used.K_diag), np.diag(grasp_used.B_diag))
        if trained is not grasp_used:
            self.env_sync.add_pair(trained, grasp_used)
        self.env_learner.grasp = trained

    def run_motion(self, mode: Mode, trajectory, duration: float, key: str = "", learn: bool = True) -> TrialLog:
        """One motion on its own (benchmarks, tests)."""
        out = []

        def one():
            state = [(yield None)]
            out.append((yield from motion(self.side, state, mode, trajectory, duration, key, learn)))

        self.drive(one())
        return out[0]


def run_scenario(scenario: Scenario, progress=print, share: bool | None = None, bag: Path | None = None) -> dict:
    """Run every phase of the scenario; returns the run summary (the content of run.json). With ``bag``,
    the messages the node graph would publish are written there as a rosbag2 bag (recording.py)."""
    wall0 = time.perf_counter()
    trials: list[dict] = []
    records: list[TrialRecord] = []

    def on_trial(done: TrialDone):
        trials.append(done.metrics)
        records.append(TrialRecord(done.metrics["phase"], done.metrics["trial"], done.metrics, done.log))
        progress(format_row(done.metrics))

    progress(format_header())
    base = Cell(scenario, share)  # before learning: the same start on a separate copy of the cell
    base.drive(baseline_program(base.side), on_trial)
    cell = Cell(scenario, share)
    recorder = None
    if bag is not None:
        from .recording import InProcessRecorder

        recorder = InProcessRecorder(bag, cell.model.joint_names, cell.dt, cell.urdf.read_text())
    done = False
    try:
        cell.drive(scenario_program(cell.side, scenario.phases), on_trial, recorder)
        done = True
    finally:  # an interrupted run's bag is finished too, without the "done" phase
        if recorder is not None:
            recorder.close(done)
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
        "schedule": dict(scenario.values["schedule"]),
        "trials": trials,
        "_records": records,
    }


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
