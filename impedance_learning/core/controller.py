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
from .crank import CrankEnvironmentModel, task_rotation_angle
from .environment_model import SurfaceEnvironmentModel, identification_energy
from .errors import InputError, SingularityError, all_finite
from .impedance_law import (MAX_COND, impedance_force, null_space_posture, null_space_projection,
                            operational_space_torque, passive_gain, rotation)
from .learning import LearningRates, force_sensitivity, scheduled_rate, trajectory_modification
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


_I2 = np.eye(2)
_I2.flags.writeable = False


@dataclass(frozen=True)
class ControllerConfig:
    """Constants of the controller the paper leaves open, or gives once (F_d, the opening push); scenario
    section ``controller``. The learning rates are :class:`~impedance_learning.core.learner.LearningRates`,
    the given environment models those of environment_model.py and crank.py."""

    F_d: tuple[float, float] = setting((0.0, 5.0), "desired end-point force F_d, task frame (section 5.1.2)", "N")
    push_force: tuple[float, float] = setting((5.0, -5.0), "the opening push F on the crank handle (section "
                                              "5.2.1)", "N")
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


class ImpedanceController:
    """Computes tau from (q, q-dot, F_c, t) for the current motion; holds the virtual trajectory."""

    def __init__(self, model: ArmModel, cfg: ControllerConfig, rates: LearningRates, dt: float, pcn: MLP, vcn: MLP,
                 fcn: MLP, surface_model: SurfaceEnvironmentModel, workspace_center: np.ndarray, q_rest: np.ndarray,
                 compiled: bool = True):
        """model: the controller's own arm model (M-hat, h-hat); rates: eta_d^MAX and p of eq. 34 (the
        networks are trained elsewhere); dt: the sampling interval Delta t_s [s]. ``compiled``: free motion,
        the surface and the crank by one compiled call a step (step_kernel.impedance_step) where the model's
        dynamics are compiled and the networks are MLPs; the Python below computes the same to rounding (and
        the push and the brake)."""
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
        # with carry_virtual_trajectory (a deviation): X_v - X_d per step kept from trial to trial, (n, 4) per
        # key, and this motion's modifications, folded in by end_motion
        self.offsets: dict[str, np.ndarray] = {}
        self._pending: np.ndarray | None = None
        self._n_steps = 0
        self._key = ""
        self.O_f_zero = np.zeros((2, 2))
        # X-dot of the last step, the last rendered gains (the fallback for a non-finite output: zero gains,
        # passive, at first) and the safety check's counts, in one array (step_kernel.S_ layout)
        self._state = np.zeros(step_kernel.S_SIZE)
        self.compiled = bool(compiled) and getattr(model, "compiled", False)
        self._static_for = {}  # crank or not: (what _static_arguments were built from, them, their flags, EINs)
        self._zero4 = np.zeros(4)
        m = self.q_rest.shape[0]  # step_kernel.impedance_step's output: the torque, then the OUT_ layout
        self._out_size = m + step_kernel.OUT_SIZE
        self._out_slices = {name: slice(m + at, m + at + size) for name, at, size in (
            ("dX", step_kernel.OUT_DX, 2), ("dXdot", step_kernel.OUT_DXDOT, 2), ("pv", step_kernel.OUT_PV, 8),
            ("f_in", step_kernel.OUT_FIN, 10), ("force_error", step_kernel.OUT_FERR, 2), ("S", step_kernel.OUT_S, 4),
            ("env", step_kernel.OUT_ENV, 8), ("F_hat", step_kernel.OUT_FHAT, 2), ("X", step_kernel.OUT_X, 2),
            ("Xdot", step_kernel.OUT_XDOT, 2), ("Xv", step_kernel.OUT_XV, 2), ("O_p", step_kernel.OUT_OP, 4),
            ("O_v", step_kernel.OUT_OV, 4), ("O_f", step_kernel.OUT_OF, 4), ("F_cm", step_kernel.OUT_FCM, 2),
            ("dXd", step_kernel.OUT_DXD, 2), ("dXd_dot", step_kernel.OUT_DXD_DOT, 2), ("y_p", step_kernel.OUT_YP, 4),
            ("y_v", step_kernel.OUT_YV, 4), ("y_f", step_kernel.OUT_YF, 4), ("y_e", step_kernel.OUT_YE, 2),
            ("flags", step_kernel.OUT_EE, 4), ("X_cm", step_kernel.OUT_XCM, 2),
            ("X_cm_dot", step_kernel.OUT_XCM_DOT, 2), ("R", step_kernel.OUT_R, 4))}

    @property
    def impedance_checks(self) -> dict[str, int]:
        """How often the safety check shifted a rendered gain matrix and fell back to the last one."""
        st = self._state
        return {"shifted": int(st[step_kernel.S_SHIFTED]), "fallback": int(st[step_kernel.S_FALLBACK])}

    def start_motion(self, mode: Mode, trajectory, duration: float, key: str = "") -> None:
        """Begin a motion (one trial): the virtual trajectory starts as the planned one. ``key`` names the
        virtual trajectory carried from trial to trial where ``carry_virtual_trajectory`` is on."""
        self.mode = Mode(mode)
        self.trajectory = trajectory
        self._n_steps = int(round(duration / self.dt)) + 1
        self._key = key if self.cfg.carry_virtual_trajectory else ""
        self.virtual = np.zeros(2)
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

    def render(self, which: str, O: np.ndarray) -> np.ndarray:
        """The gain matrix the law uses this step: the network's output after the safety check
        (impedance_law.passive_gain; docs/method.md "Safety"), counted in ``impedance_checks``."""
        at = step_kernel.S_GAINS + 4 * "pvf".index(which)
        kept = self._state[at:at + 4]
        out, what = passive_gain(O, kept.reshape(2, 2).copy())
        if what:
            self._state[step_kernel.S_SHIFTED if what == "shifted" else step_kernel.S_FALLBACK] += 1.0
        kept[:] = out.ravel()
        return out

    def _xddot(self, Xdot: np.ndarray) -> np.ndarray:
        """X-ddot by the difference of this step's X-dot and the last step's (zero at the first step)."""
        st = self._state
        i = step_kernel.S_PREV
        Xddot = (Xdot - st[i:i + 2]) / self.dt if st[step_kernel.S_HAS_PREV] else np.zeros(2)
        st[step_kernel.S_HAS_PREV], st[i:i + 2] = 1.0, Xdot
        return Xddot

    def command(self, q: np.ndarray, qdot: np.ndarray, F_c: np.ndarray, step: int) -> tuple[np.ndarray, Sample]:
        """Torque for the state at ``step`` of the current motion (t = step * dt), and the step's sample."""
        if not all_finite(q, qdot, F_c):
            raise InputError("state or force is not finite")
        if self.compiled and self.mode in (Mode.TRACK, Mode.CONTACT, Mode.CRANK):
            compiled = self._compiled_command(q, qdot, F_c, step)
            if compiled is not None:
                return compiled
        cfg, dt = self.cfg, self.dt
        dyn = self.model.dynamics(q, qdot)
        kin, M_hat, h_hat = dyn.kin, dyn.M, dyn.h
        X, Xdot = kin.X, kin.Xdot
        Xddot = self._xddot(Xdot)
        tau_null = null_space_posture(q, qdot, self.q_rest, h_hat, cfg.null_stiffness, cfg.null_damping)
        mode = self.mode
        zero2 = np.zeros(2)

        if mode in (Mode.PUSH, Mode.BRAKE):
            if mode is Mode.PUSH:
                speed = float(np.hypot(Xdot[0], Xdot[1]))
                F_push = np.asarray(cfg.push_force, dtype=float)
                if speed > 0.05:  # keep pushing along the motion, with the same magnitude
                    F_push = np.hypot(*F_push) * Xdot / speed
                tau = kin.J.T @ F_push + h_hat + null_space_projection(M_hat, kin.J, tau_null - h_hat)
            else:
                tau = operational_space_torque(M_hat, h_hat, kin.J, kin.Jdot_qdot, -cfg.brake_damping * Xdot,
                                               F_c, tau_null)
            sample = Sample(mode, step, zero2, zero2, np.zeros(8), None, None, None, None, zero2, F_c, X, Xdot,
                            X, X, None, np.zeros((2, 2)), np.zeros((2, 2)), np.zeros((2, 2)), False)
            return tau, sample

        ref = self.trajectory(step * dt)
        offs = self.virtual_offsets()
        n = min(step, self._n_steps - 1)
        # the crank's task frame (eq. 41): its y axis points from X to the estimated centre
        R = rotation(task_rotation_angle(self.crank_model.center, X)) if mode is Mode.CRANK else None
        if offs is not None:  # carry_virtual_trajectory: the earlier trials' modifications of this sample
            Xv, Xv_dot = ref.X + offs[n, :2], ref.Xdot + offs[n, 2:]
        else:  # eqs. 31-32 on-line: the modifications since the force loop came on (none while it is off),
            # kept in the task frame on the crank (a radial offset stays radial as the handle turns)
            Xv, Xv_dot = ref.X + (self.virtual if R is None else R @ self.virtual), ref.Xdot
        dX, dXdot = Xv - X, Xv_dot - Xdot
        pv_in = np.concatenate((X - self.center, Xdot, dX, dXdot))
        O_p = self.render("p", self.pcn.forward(pv_in).reshape(2, 2))
        O_v = self.render("v", self.vcn.forward(pv_in).reshape(2, 2))

        force_error = f_in = S = env_in = env_part = None
        F_hat = zero2
        E_e = 0.0
        O_f = self.O_f_zero
        in_contact = force_active = False
        E_e0 = 0.0
        if mode is Mode.CONTACT:
            in_contact = self.surface_model.update_contact(F_c, X)
            if in_contact:
                F_hat, env_in, env_part = self.surface_model.estimate(F_c, X, Xdot, Xddot)
                K, B, M = self.surface_model_derivatives(env_in)
                S = force_sensitivity(K, B, M, dt)
                # the force loop acts in contact (F_d applied); with force_loop_gate only while the given model
                # also predicts contact at the planned X_d
                force_active = not cfg.force_loop_gate or self.surface_model.expects_contact(ref.X)
                if self.initial_ein is not None:  # (metrics: the EIN's share of E_e)
                    E_e0 = identification_energy(env_part + self.initial_ein.forward(env_in), F_c)
        elif mode is Mode.CRANK:
            in_contact = force_active = True
            F_hat, env_in, env_part = self.crank_model.estimate(F_c, X, Xdot, Xddot, R)
            K, B, M = self.crank_model_derivatives(env_in, R)
            S = force_sensitivity(K, B, M, dt)
            if self.initial_ein_crank is not None:
                E_e0 = identification_energy(self.crank_model.force_with(self.initial_ein_crank, env_in, env_part),
                                             F_c)
        if in_contact:
            E_e = identification_energy(F_hat, F_c)
        if force_active:
            force_error = self.F_d - F_hat if R is None else self.F_d - R.T @ F_hat
            eta_d_max = self.rates.eta_d_max if mode is Mode.CONTACT else self.rates.eta_d_max_crank
            rate = scheduled_rate(eta_d_max, self.rates.p, E_e)  # eq. 34 with this step's E_e
            if mode is Mode.CONTACT and self.surface_model.steps_in_contact * dt < cfg.onset_hold:
                rate = 0.0  # the impact transient is not a trajectory error (docs/method.md)
            axes = None
            if cfg.modify_stiff_axes_only:  # the axes the given model is stiff along: y, or radial on the crank
                axes = self.surface_model.env.stiff if R is None else self.crank_model.grasp.coupled_K
            dXd, dXd_dot = trajectory_modification(force_error, O_p, O_v, K, B, dt, rate, R, axes)
            if self._pending is not None:  # kept for the next trial by end_motion (carry_virtual_trajectory)
                self._pending[n, :2] += dXd
                self._pending[n, 2:] += dXd_dot
            else:  # eqs. 31-32: X_d keeps the modification while the force loop acts (task frame on the crank)
                self.virtual += dXd if R is None else R.T @ dXd
            Xv, Xv_dot = Xv + dXd, Xv_dot + dXd_dot
            dX, dXdot = dX + dXd, dXdot + dXd_dot
            f_in = np.concatenate((X - self.center, Xdot, dX, dXdot, F_c))
            if R is not None:  # FCN inputs in the task frame: R^T applied to each 2-vector
                f_in = (f_in.reshape(5, 2) @ R).ravel()
            O_f = self.render("f", self.fcn.forward(f_in).reshape(2, 2))

        if not force_active:  # the modification holds while the force loop acts: off again, X_v is X_d
            self.virtual[:] = 0.0
        F_act = impedance_force(O_p, O_v, O_f, dX, dXdot, ref.Xddot, force_error, R)
        tau = operational_space_torque(M_hat, h_hat, kin.J, kin.Jdot_qdot, F_act, F_c, tau_null, dyn.Minv)
        sample = Sample(mode, step, dX, dXdot, pv_in, f_in, force_error, S, env_in, F_hat, F_c, X, Xdot, ref.X,
                        Xv, R, O_p, O_v, O_f, in_contact, force_active, env_part, E_e, E_e0)
        return tau, sample

    def _static_arguments(self, crank: bool) -> tuple | None:
        """step_kernel.impedance_step's arguments after ``out``, for the crank or for free motion and the
        surface: the model's, the constants vector and flags (step_kernel.C_ and F_ layouts), the states, the
        grasp's K_c, B_c and the networks' arrays; rebuilt when an object they come from (the configuration,
        the rates, the given model, the centre, the crank model, a network) is replaced. None where a network
        is not an MLP."""
        sm, cm = self.surface_model, self.crank_model
        if crank:
            ein, ein0 = cm.ein, self.initial_ein_crank
            key = (self.cfg, self.rates, cm, cm.center, cm.grasp, cm.ein, ein0, self.center, self.F_d, self.pcn,
                   self.vcn, self.fcn)
        else:
            ein, ein0 = sm.ein, self.initial_ein
            key = (self.cfg, self.rates, sm.env, sm.X_origin, sm.contact_threshold, sm.ein, ein0, self.center,
                   self.F_d, self.pcn, self.vcn, self.fcn)
        built = self._static_for.get(crank)
        if built is not None and all(map(operator.is_, key, built[0])):
            return built[1]
        try:
            nets = (*self.pcn._kernel_args, *self.vcn._kernel_args, *self.fcn._kernel_args, *ein._kernel_args,
                    *(ein if ein0 is None else ein0)._kernel_args)
        except AttributeError:
            return None
        cfg, env, r = self.cfg, sm.env, self.rates
        crank_part = ([*cm.center, cm.radius, cm.inertia, cm.damping, *cm.grasp.coupled_K] if crank
                      else [0.0] * (step_kernel.C_SIZE - step_kernel.C_CRANK_CENTER))
        c = np.concatenate(([self.dt, cfg.null_stiffness, cfg.null_damping, sm.contact_threshold, cfg.onset_hold,
                             r.eta_d_max_crank if crank else r.eta_d_max, r.p, MAX_COND], env.K.ravel(),
                            env.B.ravel(), env.M.ravel(), env.stiff.astype(float),
                            cm.center if crank else sm.X_origin, self.center, self.F_d, crank_part))
        flags = np.array([0, cfg.force_loop_gate, cfg.modify_stiff_axes_only, cfg.sensitivity_with_ein, 0,
                          ein0 is not None, crank], dtype=np.int64)
        args = (*self.model.kernel_args, np.ascontiguousarray(c, dtype=float), flags, self._state, sm.contact_state,
                cm.grasp.params if crank else self._zero4, *nets)
        self._static_for[crank] = (key, args, flags, ein, ein0)
        return args

    def _compiled_command(self, q: np.ndarray, qdot: np.ndarray, F_c: np.ndarray,
                          step: int) -> tuple[np.ndarray, Sample] | None:
        """:meth:`command` in TRACK, CONTACT and CRANK by step_kernel.impedance_step; None where a network is not
        an MLP (a stand-in the compiled step cannot run: the Python path then)."""
        mode = self.mode
        crank = mode is Mode.CRANK
        static = self._static_arguments(crank)
        if static is None:
            return None
        m = self._out_size - step_kernel.OUT_SIZE
        if len(q) != m or len(qdot) != m or len(F_c) != 2:  # (the kernel does not check)
            raise InputError(f"expected {m} joint positions and velocities and 2 forces, got {len(q)}, {len(qdot)} "
                             f"and {len(F_c)}")
        _, _, flags, ein, ein0 = self._static_for[crank]
        pcn, vcn, fcn = self.pcn, self.vcn, self.fcn
        offs = self.virtual_offsets()
        n = min(step, self._n_steps - 1)
        flags[step_kernel.F_CONTACT], flags[step_kernel.F_CARRY] = mode is Mode.CONTACT, offs is not None
        ref = self.trajectory(step * self.dt)
        out = np.empty(self._out_size)
        if step_kernel.impedance_step(q, qdot, F_c, ref.X, ref.Xdot, ref.Xddot,
                                      self._zero4 if offs is None else offs[n], self.virtual, self.q_rest, out,
                                      *static):
            raise SingularityError("J M^-1 J^T is singular: the arm is at a kinematic singularity")
        sl = self._out_slices
        E_e, E_e0, in_contact, active = out[sl["flags"]].tolist()
        in_contact, active = in_contact != 0.0, active != 0.0
        pv_in = out[sl["pv"]]
        pcn.forwarded(pv_in, out[sl["y_p"]])
        vcn.forwarded(pv_in, out[sl["y_v"]])
        env_in = env_part = S = f_in = force_error = R = None
        O_f = self.O_f_zero
        X, Xdot = out[sl["X"]], out[sl["Xdot"]]
        if in_contact:
            env_in, S = out[sl["env"]], out[sl["S"]].reshape(2, 2)
            ein.forwarded(env_in, out[sl["y_e"]])
            if ein0 is not None:
                ein0.forwarded(None, None)  # (its buffers hold this pass; no cached input)
            if crank:  # what the crank's EIN learner needs (crank.crank_learn_step's cache)
                R = out[sl["R"]].reshape(2, 2)
                env_part = (out[sl["X_cm"]], out[sl["X_cm_dot"]], X, Xdot, R)
            else:
                env_part = out[sl["F_cm"]]
        if active:
            f_in, force_error, O_f = out[sl["f_in"]], out[sl["force_error"]], out[sl["O_f"]].reshape(2, 2)
            fcn.forwarded(f_in, out[sl["y_f"]])
            if self._pending is not None:  # kept for the next trial by end_motion (carry_virtual_trajectory)
                self._pending[n, :2] += out[sl["dXd"]]
                self._pending[n, 2:] += out[sl["dXd_dot"]]
        sample = Sample(mode, step, out[sl["dX"]], out[sl["dXdot"]], pv_in, f_in, force_error, S, env_in,
                        out[sl["F_hat"]], F_c, X, Xdot, ref.X, out[sl["Xv"]], R, out[sl["O_p"]].reshape(2, 2),
                        out[sl["O_v"]].reshape(2, 2), O_f, in_contact, active, env_part, E_e, E_e0)
        return out[:m], sample

    def surface_model_derivatives(self, env_in: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """-dF_c-hat/dX, -dF_c-hat/dX-dot, -dF_c-hat/dX-ddot of the surface's F_c-hat = F_cm + F_cn (eqs. 22-23),
        for eqs. 30 and 32: K_c, B_c, M_c of the given model, less the EIN's derivatives with respect to its
        inputs X, X-dot, X-ddot where ``sensitivity_with_ein`` (F_c, also an input, is the environment's)."""
        K, B, M = self._K, self._B, self._M
        if self.cfg.sensitivity_with_ein:
            J = self.surface_model.ein.input_jacobian(env_in)  # inputs: F_c, X - X_origin, X-dot, X-ddot
            K, B, M = K - J[:, 2:4], B - J[:, 4:6], M - J[:, 6:8]
        return K, B, M

    def crank_model_derivatives(self, env_in: np.ndarray, R: np.ndarray):
        """The same for the crank's F_c-hat = R (K_c R^T (X_cm + X_cn - X) + B_c R^T (X_cm-dot - X-dot)) (eqs.
        46-48), task frame: K_c (I - J_X), B_c - K_c J_X-dot, -K_c J_X-ddot, J the derivatives of the EIN's X_cn
        (rotated into the task frame) where ``sensitivity_with_ein``; K_c, B_c, 0 otherwise."""
        grasp = self.crank_model.grasp
        K, B = np.diag(grasp.K_diag), np.diag(grasp.B_diag)
        if not self.cfg.sensitivity_with_ein:
            return K, B, np.zeros((2, 2))
        J = self.crank_model.ein.input_jacobian(env_in)
        JX, JXd, JXdd = (R.T @ J[:, a:a + 2] @ R for a in (2, 4, 6))
        return K @ (_I2 - JX), B - K @ JXd, -(K @ JXdd)
