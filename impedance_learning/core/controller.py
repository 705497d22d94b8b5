"""The impedance controller (Figs. 2, 3, 5): reference and virtual trajectories, PCN/VCN/FCN forward passes,
the environment estimate F_c-hat and the torque of eq. 4. It computes; it never learns (see learner.py).

Time is passed in (``t`` since the start of the current motion), never read.
"""

from __future__ import annotations

import operator
from dataclasses import dataclass
from enum import Enum
from typing import TYPE_CHECKING

import numpy as np

from .arm_model import ArmModel
from .crank import GRASP, CrankEnvironmentModel, grasp_derivatives
from .environment_model import SurfaceEnvironmentModel, surface_derivatives
from .errors import InputError, SingularityError, all_finite
from .impedance_law import MAX_COND, null_space_posture, null_space_projection, operational_space_torque
from .learning import LearningRates
from .loading import LazyModule
from .settings import setting

step_kernel = LazyModule("impedance_learning.core.step_kernel", globals(), "step_kernel")  # on first use

if TYPE_CHECKING:
    from .networks import MLP


class Mode(str, Enum):
    """What the controller does in a phase of the experiment."""

    TRACK = "track"  # free motion along the reference (PCN/VCN)
    CONTACT = "contact"  # the reference with the surface below it (PCN/VCN/FCN, surface model + EIN)
    PUSH = "push"  # crank estimation: exert a force on the handle (section 5.2.1)
    BRAKE = "brake"  # bring the end-point to rest
    CRANK = "crank"  # crank rotation in the task frame (eqs. 44-53)


@dataclass(frozen=True)
class ControllerConfig:
    """Constants of the controller the paper leaves open, or gives once (F_d, the opening push); scenario
    section ``controller``. The learning rates are :class:`~impedance_learning.core.learner.LearningRates`,
    the given environment models those of environment_model.py and crank.py."""

    F_d: tuple[float, float] = setting((0.0, 5.0), "desired end-point force F_d, task frame (section 5.1.2)", "N")
    push_force: tuple[float, float] = setting((5.0, -5.0), "the opening push F on the crank handle (section "
                                              "5.2.1)", "N")
    push_filter: float = setting(0.1, "the push follows the direction of X-dot low-passed with this time "
                                 "constant (deviation 6; 0: X-dot's own direction, which pumps a vibration of the "
                                 "arm on the grasp at slow pushes)", "s", low=0.0)
    brake_damping: float = setting(30.0, "F_act = -b X-dot while braking after the push", "1/s", low=0.0)
    null_stiffness: float = setting(2.0, "null-space posture stiffness K_n (redundancy)",
                                    "N m/rad", low=0.0)
    null_damping: float = setting(1.0, "null-space joint damping D_n", "N m s/rad", low=0.0)
    crank_null_stiffness: float = setting(2.0, "K_n on the crank, towards the posture the crank trials start "
                                          "in (0: the posture drifts from trial to trial, docs/method.md)",
                                          "N m/rad", low=0.0)
    onset_hold: float = setting(0.1, "X_d is not modified for this long after a contact onset", "s", low=0.0)
    carry_virtual_trajectory: bool = setting(False, "deviation, off by default (docs/method.md): keep each "
                                             "trial's X_d modifications per sample and add them, smoothed over "
                                             "ilc_window, from the next trial on (iterative learning); the paper's "
                                             "eqs. 31-32 modify X_d on-line within the trial")
    ilc_window: float = setting(0.05, "with carry_virtual_trajectory: moving average over a trial's X_d "
                                "modifications before they are kept", "s", above=0.0)
    contact_threshold: float = setting(0.05, "contact is sensed when |F_c| exceeds this", "N", low=0.0)
    force_loop_gate: bool = setting(True, "a deviation (docs/method.md): the force loop acts only "
                                    "while the given model, about the contact's onset point, also predicts contact "
                                    "at the planned X_d; the paper applies F_d whenever in contact")
    modify_stiff_axes_only: bool = setting(True, "a deviation (docs/method.md): eqs. 31-32 modify X_d only along "
                                           "the axes the given model is stiff along (y on the surface, radial on "
                                           "the crank); as printed the PCN's off-diagonal gains also move it along "
                                           "the surface or the tangent, where no force is controlled")
    sensitivity_with_ein: bool = setting(True, "dF_c-hat/dX of eqs. 30 and 32 includes the EIN's term (eq. 23); "
                                         "false: the given model's only")


@dataclass
class Sample:
    """Everything the learners need from one control step (the controller's outgoing sample)."""

    mode: Mode
    step: int  # index within the current motion
    dX: np.ndarray
    dXdot: np.ndarray
    pv_inputs: np.ndarray  # PCN/VCN inputs
    f_inputs: np.ndarray | None  # FCN inputs (None: no force loop this step)
    force_error: np.ndarray | None  # F_d - R^T F_c-hat, task frame
    S: np.ndarray | None  # force sensitivity of eq. 30, task frame
    env_inputs: np.ndarray | None
    F_hat: np.ndarray
    F_c: np.ndarray
    X: np.ndarray
    Xdot: np.ndarray
    Xd: np.ndarray  # planned X_d
    Xv: np.ndarray  # virtual (modified) X_d
    R: np.ndarray | None
    O_p: np.ndarray
    O_v: np.ndarray
    O_f: np.ndarray
    in_contact: bool
    force_active: bool = False  # F_d applied and the FCN / virtual trajectory learn this step
    env_part: object = None  # what the EIN learner needs besides env_inputs: F_cm (surface) or the crank cache
    E_e: float = 0.0  # 1/2 |F_c-hat - F_c|^2 of this step with the controller's weights (eqs. 24, 49)
    E_e_initial: float = 0.0  # the same with the EIN at its initial weights (metrics: what learning it did)


class _StepRecords:
    """step_kernel.STEP records, one per step, handed out from blocks of :attr:`BLOCK` (one allocation and
    one field view each per block, not per step): a step's field is a row of its field's array (a view, as
    the step's Sample keeps it; a block lives while a Sample of it does)."""

    BLOCK = 1024

    def __init__(self):
        self._i = self.BLOCK

    def next(self) -> tuple[np.ndarray, int, dict]:
        """(the record, an array of one, its row i, every field's array over the block)."""
        if self._i == self.BLOCK:
            self._block = np.empty(self.BLOCK, step_kernel.STEP)
            self._fields = {name: self._block[name] for name in step_kernel.STEP.names}
            self._i = 0
        i = self._i
        self._i += 1
        return self._block[i:i + 1], i, self._fields


def push_direction(u: np.ndarray, prev: np.ndarray | None, dt: float, time_constant: float) -> np.ndarray:
    """The estimation push's direction of motion (section 5.2.1, deviation 6): the unit X-dot direction ``u``
    low-passed, first order with ``time_constant`` (``controller.push_filter``), from ``prev`` (None: start
    at ``u``). Not normalised. Without the filter the push follows every vibration of the arm on the grasp
    and pumps it (docs/method.md)."""
    if prev is None:
        return np.array(u, dtype=float)
    return prev + (dt / (time_constant + dt)) * (u - prev)


class ImpedanceController:
    """Computes tau from (q, q-dot, F_c, t) for the current motion; holds the virtual trajectory."""

    def __init__(self, model: ArmModel, cfg: ControllerConfig, rates: LearningRates, dt: float, pcn: MLP, vcn: MLP,
                 fcn: MLP, surface_model: SurfaceEnvironmentModel, workspace_center: np.ndarray, q_rest: np.ndarray):
        """model: the controller's own arm model (M-hat, h-hat; its kernel_args go into the compiled step);
        rates: eta_d^MAX and p of eq. 34 (the networks, MLPs, are trained elsewhere); dt: the sampling
        interval Delta t_s [s]. Free motion, the surface and the crank are one compiled call a step
        (step_kernel.impedance_step); the push and the brake are computed here."""
        self.model = model
        self.cfg = cfg
        self.rates = rates
        self.dt = float(dt)
        self.pcn, self.vcn, self.fcn = pcn, vcn, fcn
        self.surface_model = surface_model
        self.crank_model: CrankEnvironmentModel | None = None
        # frozen copies of the EINs at their initial weights, for the metrics (E_e without EIN learning)
        self.initial_ein: MLP | None = None
        self.initial_ein_crank: MLP | None = None
        self.center = np.asarray(workspace_center, dtype=float)
        self.q_rest = np.asarray(q_rest, dtype=float)
        self.F_d = np.asarray(cfg.F_d, dtype=float)
        self._K, self._B, self._M = surface_model.env.K, surface_model.env.B, surface_model.env.M
        self.mode = Mode.TRACK
        self.trajectory = None
        # eqs. 31-32 on-line: the modifications of X_d accumulated since the force loop came on, (2,) [m]; the
        # desired velocity is modified by each step's own Delta X_d-dot (docs/method.md)
        self.virtual = np.zeros(2)
        self._push_dir = None
        # with carry_virtual_trajectory (a deviation): X_v - X_d per step kept from trial to trial, (n, 4) per
        # key, and this motion's modifications, folded in by end_motion
        self.offsets: dict[str, np.ndarray] = {}
        self._pending: np.ndarray | None = None
        self._n_steps = 0
        self._key = ""
        self.O_f_zero = np.zeros((2, 2))
        # X-dot of the last step, the last rendered gains (the fallback for a non-finite output: zero gains,
        # passive, at first) and the safety check's counts (a step_kernel.STATE record)
        self._state = np.zeros(1, step_kernel.STATE)
        self._arguments_for = {}  # crank or not: (what _arguments were built from, them, the EINs)
        self._zero4 = np.zeros(4)
        self._no_grasp = np.zeros(1, GRASP)
        self._records = _StepRecords()

    @property
    def impedance_checks(self) -> dict[str, int]:
        """How often the safety check shifted a rendered gain matrix and fell back to the last one."""
        st = self._state[0]
        return {"shifted": int(st["shifted"]), "fallback": int(st["fallback"])}

    def F_d_world(self, s: Sample) -> np.ndarray:
        """The desired force of a step in the world frame, R F_d (F_d is given in the task frame, section
        5.1.2; eqs. 27 and 44 compare it with R^T F_c-hat; on the surface R is the identity, ``s.R`` None),
        while the force loop applies it; zero otherwise (2,) [N]."""
        if not s.force_active:
            return np.zeros(2)
        return self.F_d.copy() if s.R is None else s.R @ self.F_d

    def start_motion(self, mode: Mode, trajectory, duration: float, key: str = "") -> None:
        """Begin a motion (one trial): the virtual trajectory starts as the planned one. ``key`` names the
        virtual trajectory carried from trial to trial where ``carry_virtual_trajectory`` is on."""
        self.mode = Mode(mode)
        self.trajectory = trajectory
        self._n_steps = int(round(duration / self.dt)) + 1
        self._key = key if self.cfg.carry_virtual_trajectory else ""
        self.virtual = np.zeros(2)
        self._state[0]["handle_set"] = False  # (eq. 46 integrated afresh from the handle at the motion's start)
        self._push_dir = None  # (the push's low-passed direction of motion)
        if self._key and self._key not in self.offsets:
            self.offsets[self._key] = np.zeros((self._n_steps, 4))
        self._pending = np.zeros((self._n_steps, 4)) if self._key else None

    def end_motion(self) -> None:
        """With ``carry_virtual_trajectory``: keep this motion's X_d modifications (eqs. 31-32) for the next
        trial, smoothed by a centred moving average of ``ilc_window`` (a Q-filter: without it, per-sample
        updates at contact transients pile up)."""
        if self._pending is None:
            return
        w = max(1, int(round(self.cfg.ilc_window / self.dt)) | 1)
        kernel = np.ones(w) / w
        offs = self.offsets[self._key]
        for j in range(4):
            offs[:, j] += np.convolve(self._pending[:, j], kernel, mode="same")
        self._pending = None

    def virtual_offsets(self) -> np.ndarray | None:
        return self.offsets.get(self._key)

    def _xddot(self, Xdot: np.ndarray) -> np.ndarray:
        """X-ddot by the difference of this step's X-dot and the last step's (zero at the first step)."""
        st = self._state[0]
        Xddot = (Xdot - st["prev_Xdot"]) / self.dt if st["has_prev"] else np.zeros(2)
        st["has_prev"], st["prev_Xdot"] = True, Xdot
        return Xddot

    def command(self, q: np.ndarray, qdot: np.ndarray, F_c: np.ndarray, step: int) -> tuple[np.ndarray, Sample]:
        """Torque for the state at ``step`` of the current motion (t = step * dt), and the step's sample."""
        if not all_finite(q, qdot, F_c):
            raise InputError("state or force is not finite")
        if self.mode not in (Mode.PUSH, Mode.BRAKE):
            return self._compiled_command(q, qdot, F_c, step)
        cfg = self.cfg
        dyn = self.model.dynamics(q, qdot)
        kin, M_hat, h_hat = dyn.kin, dyn.M, dyn.h
        X, Xdot = kin.X, kin.Xdot
        self._xddot(Xdot)
        tau_null = null_space_posture(q, qdot, self.q_rest, h_hat, cfg.null_stiffness, cfg.null_damping)
        if self.mode is Mode.PUSH:
            speed = float(np.hypot(Xdot[0], Xdot[1]))
            F_push = np.asarray(cfg.push_force, dtype=float)
            if speed > 0.05:  # keep pushing along the motion, with the same magnitude
                if cfg.push_filter > 0.0:
                    self._push_dir = push_direction(Xdot / speed, self._push_dir, self.dt, cfg.push_filter)
                    F_push = np.hypot(*F_push) * self._push_dir / max(float(np.hypot(*self._push_dir)), 1e-12)
                else:
                    F_push = np.hypot(*F_push) * Xdot / speed
            tau = kin.J.T @ F_push + h_hat + null_space_projection(M_hat, kin.J, tau_null - h_hat)
        else:
            tau = operational_space_torque(M_hat, h_hat, kin.J, kin.Jdot_qdot, -cfg.brake_damping * Xdot, F_c,
                                           tau_null)
        zero2, zero22 = np.zeros(2), np.zeros((2, 2))
        sample = Sample(self.mode, step, zero2, zero2, np.zeros(8), None, None, None, None, zero2, F_c, X, Xdot, X, X,
                        None, zero22, zero22, zero22, False)
        return tau, sample

    def _arguments(self, crank: bool) -> tuple:
        """step_kernel.impedance_step's arguments after ``step``, for the crank or for free motion and the
        surface: the model's, the SETUP record of constants and flags, the states, the grasp and the networks'
        arrays; rebuilt when an object they come from (the configuration, the rates, the given model, the
        centre, the crank model, a network) is replaced, or the motion's mode or carrying."""
        sm, cm = self.surface_model, self.crank_model
        if crank:
            ein, ein0 = cm.ein, self.initial_ein_crank
            key = (self.cfg, self.rates, cm, cm.center, cm.grasp, cm.ein, ein0, self.center, self.F_d, self.pcn,
                   self.vcn, self.fcn, self.mode, bool(self._key))
        else:
            ein, ein0 = sm.ein, self.initial_ein
            key = (self.cfg, self.rates, sm.env, sm.X_origin, sm.contact_threshold, sm.ein, ein0, self.center,
                   self.F_d, self.pcn, self.vcn, self.fcn, self.mode, bool(self._key))
        built = self._arguments_for.get(crank)
        if built is not None and all(map(operator.is_, key, built[0])):
            return built[1]
        try:
            nets = tuple(n._kernel_args for n in (self.pcn, self.vcn, self.fcn, ein, ein if ein0 is None else ein0))
        except AttributeError as exc:
            raise TypeError(f"the controller's networks must be MLPs (networks.MLP): {exc}") from None
        cfg, env, r = self.cfg, sm.env, self.rates
        setup = np.zeros(1, step_kernel.SETUP)
        c = setup[0]
        c["dt"], c["K_n"], c["D_n"] = self.dt, cfg.null_stiffness, cfg.null_damping
        c["contact_threshold"], c["onset_hold"], c["p"], c["max_cond"] = (sm.contact_threshold, cfg.onset_hold, r.p,
                                                                          MAX_COND)
        c["eta_d_max"] = r.eta_d_max_crank if crank else r.eta_d_max
        c["K"], c["B"], c["M"], c["stiff"], c["clamped"] = env.K, env.B, env.M, env.stiff, env.clamped
        c["axes"] = 1.0  # the axes the given model is stiff along (y), or radial on the crank, or all
        if cfg.modify_stiff_axes_only:
            c["axes"] = cm.grasp.coupled_K if crank else env.stiff.astype(float)
        c["origin"], c["center"], c["F_d"] = sm.X_origin, self.center, self.F_d
        if crank:
            c["crank_center"], c["radius"], c["inertia"], c["damping"] = cm.center, cm.radius, cm.inertia, cm.damping
            c["one_step"] = cm.one_step
        c["gate"], c["sensitivity_with_ein"] = cfg.force_loop_gate, cfg.sensitivity_with_ein
        c["initial_ein"], c["crank"] = ein0 is not None, crank
        c["contact"], c["carry"] = self.mode is Mode.CONTACT, bool(self._key)  # (the motion's: its offsets are carried)
        args = (self.model.kernel_args, setup, self._state, sm.contact_state,
                cm.grasp.matrices if crank else self._no_grasp, *nets)
        self._arguments_for[crank] = (key, args, ein, ein0)
        return args

    def _compiled_command(self, q: np.ndarray, qdot: np.ndarray, F_c: np.ndarray,
                          step: int) -> tuple[np.ndarray, Sample]:
        """:meth:`command` in TRACK, CONTACT and CRANK by step_kernel.impedance_step (its compiled entry point:
        every argument's type is the signature's, checked here or built by :meth:`_arguments`)."""
        mode = self.mode
        crank = mode is Mode.CRANK
        args = self._arguments(crank)
        m = self.q_rest.shape[0]
        if not (type(q) is type(qdot) is type(F_c) is np.ndarray
                and q.dtype == qdot.dtype == F_c.dtype == np.float64):
            q, qdot, F_c = (np.asarray(v, dtype=np.float64) for v in (q, qdot, F_c))
        if q.shape != (m,) or qdot.shape != (m,) or F_c.shape != (2,):  # (the kernel does not check)
            raise InputError(f"expected {m} joint positions and velocities and 2 forces, got shapes {q.shape}, "
                             f"{qdot.shape} and {F_c.shape}")
        _, _, ein, ein0 = self._arguments_for[crank]
        offs = self.virtual_offsets()
        n = min(step, self._n_steps - 1)
        ref = self.trajectory(step * self.dt)
        tau = np.empty(m)
        rec, i, f = self._records.next()
        if step_kernel.impedance_step_entry(q, qdot, F_c, ref.X, ref.Xdot, ref.Xddot,
                                            self._zero4 if offs is None else offs[n], self.virtual, self.q_rest, tau,
                                            rec, *args):
            raise SingularityError("J M^-1 J^T is singular: the arm is at a kinematic singularity")
        in_contact, active = f["in_contact"].item(i), f["force_active"].item(i)
        pv_in = f["pv_inputs"][i]
        self.pcn.forwarded(pv_in, f["y_p"][i])
        self.vcn.forwarded(pv_in, f["y_v"][i])
        env_in = env_part = S = f_in = force_error = R = None
        O_f = self.O_f_zero
        X, Xdot = f["X"][i], f["Xdot"][i]
        if in_contact:
            env_in, S = f["env_inputs"][i], f["S"][i]
            ein.forwarded(env_in, f["y_e"][i])
            if ein0 is not None:
                ein0.forwarded(None, None)  # (its buffers hold this pass; no cached input)
            if crank:  # what the crank's EIN learner needs (crank.crank_learn_step's cache)
                R = f["R"][i]
                env_part = (f["X_cm"][i], f["X_cm_dot"][i], X, Xdot, R)
            else:
                env_part = f["F_cm"][i]
        if active:
            f_in, force_error, O_f = f["f_inputs"][i], f["force_error"][i], f["O_f"][i]
            self.fcn.forwarded(f_in, f["y_f"][i])
            if self._pending is not None:  # kept for the next trial by end_motion (carry_virtual_trajectory)
                self._pending[n, :2] += f["dXd"][i]
                self._pending[n, 2:] += f["dXd_dot"][i]
        sample = Sample(mode, step, f["dX"][i], f["dXdot"][i], pv_in, f_in, force_error, S, env_in, f["F_hat"][i], F_c,
                        X, Xdot, ref.X, f["Xv"][i], R, f["O_p"][i], f["O_v"][i], O_f, in_contact, active, env_part,
                        f["E_e"].item(i), f["E_e_initial"].item(i))
        return tau, sample

    def surface_model_derivatives(self, env_in: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """-dF_c-hat/dX, -dF_c-hat/dX-dot, -dF_c-hat/dX-ddot of the surface's F_c-hat at these EIN inputs
        (environment_model.surface_derivatives, as the compiled step forms them for eqs. 30 and 32)."""
        env = self.surface_model.env
        with_ein = self.cfg.sensitivity_with_ein
        J = self.surface_model.ein.input_jacobian(env_in) if with_ein else np.zeros((2, 8))
        K, B, M = np.empty((2, 2)), np.empty((2, 2)), np.empty((2, 2))
        surface_derivatives(env.K, env.B, env.M, J, with_ein, K, B, M)
        return K, B, M

    def crank_model_derivatives(self, env_in: np.ndarray, R: np.ndarray):
        """The same for the crank's F_c-hat (eqs. 46-48), task frame (crank.grasp_derivatives)."""
        grasp = self.crank_model.grasp
        with_ein = self.cfg.sensitivity_with_ein
        J = self.crank_model.ein.input_jacobian(env_in) if with_ein else np.zeros((2, 8))
        K, B, M = np.empty((2, 2)), np.empty((2, 2)), np.empty((2, 2))
        grasp_derivatives(grasp.K_c, grasp.B_c, J, np.ascontiguousarray(R, dtype=float), with_ein, K, B, M)
        return K, B, M
