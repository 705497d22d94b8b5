"""Independent oracles of the compiled law: the paper's equations written again with numpy, in matrix form, so
that the tests can hold each compiled piece (impedance_law, learning, environment_model, crank) and the
composed step (step_kernel.impedance_step) against a second, plain reading of the same equations, and the
arm's dynamics (core.arm_model on kernels.planar_dynamics) against Pinocchio's algorithms. The package has
no second copy of the law or of the dynamics; this module is that copy, and only the tests import it."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from impedance_learning.core.arm_model import TOOL_FRAME, Dynamics, Kinematics, ModelErrorConfig
from impedance_learning.core.controller import ImpedanceController, Mode, Sample
from impedance_learning.core.impedance_law import null_space_posture, operational_space_torque


class PinocchioArm:
    """The arm's dynamics by Pinocchio's own algorithms (computeAllTerms, computeMinverse, ABA, frame
    kinematics): the oracle of core.arm_model.ArmModel (kernels.planar_dynamics), with its model error."""

    def __init__(self, urdf_path, error: ModelErrorConfig | None = None):
        self.model = pin.buildModelFromUrdf(str(urdf_path))
        if error is not None and error.mass_scale != 1.0:
            for i in range(1, self.model.njoints):
                inertia = self.model.inertias[i]
                self.model.inertias[i] = pin.Inertia(inertia.mass * error.mass_scale, inertia.lever,
                                                     inertia.inertia * error.mass_scale)
        self.friction = np.array(self.model.damping, dtype=float)
        if error is not None and not error.friction_known:
            self.friction = np.zeros(self.model.nv)
        self.data = self.model.createData()
        self.tool = self.model.getFrameId(TOOL_FRAME)

    def dynamics(self, q, qdot) -> Dynamics:
        model, data = self.model, self.data
        pin.computeAllTerms(model, data, q, qdot)
        J = pin.getFrameJacobian(model, data, self.tool, pin.LOCAL_WORLD_ALIGNED)[:2]
        acc = pin.getFrameClassicalAcceleration(model, data, self.tool, pin.LOCAL_WORLD_ALIGNED).linear[:2]
        X = pin.updateFramePlacement(model, data, self.tool).translation[:2].copy()
        M = data.M.copy()
        M = np.triu(M) + np.triu(M, 1).T
        Minv = pin.computeMinverse(model, data, q).copy()
        Minv = np.triu(Minv) + np.triu(Minv, 1).T
        return Dynamics(Kinematics(X, J @ qdot, J.copy(), acc.copy()), M, Minv, data.nle + self.friction * qdot)

    def forward_dynamics(self, q, qdot, tau) -> np.ndarray:
        """theta-ddot by the articulated-body algorithm."""
        return pin.aba(self.model, self.data, q, qdot, tau - self.friction * qdot).copy()

    def joint_positions(self, q) -> np.ndarray:
        pin.forwardKinematics(self.model, self.data, q)
        pin.updateFramePlacement(self.model, self.data, self.tool)
        points = [self.data.oMi[i].translation[:2] for i in range(1, self.model.njoints)]
        points.append(self.data.oMf[self.tool].translation[:2])
        return np.array(points, dtype=float)


def rotation(alpha: float) -> np.ndarray:
    """R(alpha) of eqs. 41 and 44."""
    c, s = np.cos(alpha), np.sin(alpha)
    return np.array([[c, -s], [s, c]])


def passive_gain(O: np.ndarray, fallback: np.ndarray) -> tuple[np.ndarray, str]:
    """The safety check: a non-finite O is replaced by the fallback; a symmetric part with a negative
    eigenvalue is shifted by -lambda_min I (numpy's eigenvalues). Returns (matrix, "" / "shifted" / "fallback")."""
    if not np.all(np.isfinite(O)):
        return fallback, "fallback"
    lam_min = float(np.linalg.eigvalsh(0.5 * (O + O.T)).min())
    if lam_min < 0.0:
        return O - lam_min * np.eye(2), "shifted"
    return O, ""


def impedance_force(O_p, O_v, O_f, dX, dXdot, Xd_ddot, force_error, R=None) -> np.ndarray:
    """F_act of eqs. 6, 13, 27 and 44 in matrix form; force_error None: free motion."""
    R = np.eye(2) if R is None else R
    F = R @ (O_p @ (R.T @ dX) + O_v @ (R.T @ dXdot))
    if force_error is not None:
        F = F - R @ (O_f @ force_error)
    return F + Xd_ddot


def force_sensitivity(K, B, M, dt) -> np.ndarray:
    """Eq. 30's S = K_c dt^2 + B_c dt + M_c."""
    return K * dt**2 + B * dt + M


def trajectory_modification(force_error, O_p, O_v, K, B, dt, rate, R=None, axes=None):
    """Eqs. 31-32: Delta X_d = -rate R (O_p^T K_c eps) dt^2 and Delta X_d-dot = -rate R (O_v^T B_c eps) dt."""
    dXd = -rate * dt**2 * (O_p.T @ (K @ force_error))
    dXd_dot = -rate * dt * (O_v.T @ (B @ force_error))
    if axes is not None:
        dXd, dXd_dot = dXd * axes, dXd_dot * axes
    if R is not None:
        dXd, dXd_dot = R @ dXd, R @ dXd_dot
    return dXd, dXd_dot


def given_model_force(K, B, M, stiff, dXo, dXo_dot, dXo_ddot) -> np.ndarray:
    """Eq. 22 with the elastic and viscous part clamped at >= 0 where ``stiff`` (LinearEnvironment.clamped)."""
    f = K @ dXo + B @ dXo_dot
    f = np.where(np.asarray(stiff, bool) & (f < 0.0), 0.0, f)
    return f + M @ dXo_ddot


def task_rotation_angle(center, X) -> float:
    """Eq. 41's alpha in [0, 2 pi)."""
    u = np.asarray(center) - np.asarray(X)
    alpha = float(np.arctan2(-u[0], u[1]) % (2.0 * np.pi))
    return 0.0 if alpha >= 2.0 * np.pi else alpha


def predict_handle(center, radius, inertia, damping, dt, F_c, X, Xdot):
    """Eq. 46 one step ahead from the measured handle angle and rate."""
    d = np.asarray(X) - center
    phi_m = float(np.arctan2(d[1], d[0]))
    phidot_m = float(d[0] * Xdot[1] - d[1] * Xdot[0]) / float(d @ d)
    torque = radius * float(np.array([-np.sin(phi_m), np.cos(phi_m)]) @ (-np.asarray(F_c)))
    phidot = phidot_m + dt * (torque - damping * phidot_m) / inertia
    phi = phi_m + dt * phidot
    return (center + radius * np.array([np.cos(phi), np.sin(phi)]),
            radius * phidot * np.array([-np.sin(phi), np.cos(phi)]))


def grasp_force(K_c, B_c, X_cm, X_cm_dot, X_cn, X, Xdot, R) -> np.ndarray:
    """Eq. 48: R (K_c R^T (X_cm + X_cn - X) + B_c R^T (X_cm-dot - X-dot))."""
    return R @ (K_c @ (R.T @ (X_cm + X_cn - X)) + B_c @ (R.T @ (X_cm_dot - Xdot)))


def grasp_derivatives(K_c, B_c, J, R, with_ein):
    """K_c (I - J_X), B_c - K_c J_X-dot, -K_c J_X-ddot with J_. = R^T J[:, .] R (task frame)."""
    if not with_ein:
        return K_c, B_c, np.zeros((2, 2))
    JX, JXd, JXdd = (R.T @ J[:, a:a + 2] @ R for a in (2, 4, 6))
    return K_c @ (np.eye(2) - JX), B_c - K_c @ JXd, -(K_c @ JXdd)


def input_jacobian(net, x) -> np.ndarray:
    """dy/dx of eq. 9 by the chain rule in numpy, layer by layer."""
    h = np.asarray(x, dtype=float) * net._inv_scale
    J = np.diag(net._inv_scale)
    k = 0
    for (r, c), g in zip(net._shapes, net._gains):
        block = net.params[k:k + r * (c + 1)].reshape(r, c + 1)
        k += r * (c + 1)
        W = block[:, :c]
        t = np.tanh(W @ h + block[:, c])
        J = (g * (1.0 - t * t))[:, None] * (W @ J)
        h = g * t
    return J


class PythonController(ImpedanceController):
    """The controller's step written with the oracles above, on the controller's own state records (the
    virtual trajectory, the gains' fallbacks and counts, the surface's contact state): what
    step_kernel.impedance_step must compute, read again from the equations."""

    def _render_py(self, which: str, O: np.ndarray) -> np.ndarray:
        st = self._state[0]
        kept = st["gains"]["pvf".index(which)]
        out, what = passive_gain(O, kept.copy())
        if what:
            st[what] += 1
        kept[:] = out
        return out

    def _contact_py(self, F_c, X) -> bool:
        sm = self.surface_model
        st = sm.contact_state[0]
        touching = math.hypot(F_c[0], F_c[1]) > sm.contact_threshold
        if touching and not st["in_contact"]:
            st["has_X_e"], st["X_e"], st["steps"] = True, X, 0
            st["onsets"] += 1
        elif touching:
            st["steps"] += 1
        st["in_contact"] = touching
        return touching

    def _integrate_py(self, cm, F_c, X, Xdot):
        """Eq. 46 integrated over the motion from the handle measured at its start (the STATE record's)."""
        st = self._state[0]
        h = st["handle"]
        if not st["handle_set"]:
            d = np.asarray(X) - cm.center
            h[0] = math.atan2(d[1], d[0])
            h[1] = float(d[0] * Xdot[1] - d[1] * Xdot[0]) / float(d @ d)
            st["handle_set"] = True
        else:
            tangent = np.array([-math.sin(h[0]), math.cos(h[0])])
            torque = cm.radius * float(tangent @ (-np.asarray(F_c)))
            h[1] = h[1] + cm.dt * (torque - cm.damping * h[1]) / cm.inertia
            h[0] = h[0] + cm.dt * h[1]
        return (cm.center + cm.radius * np.array([math.cos(h[0]), math.sin(h[0])]),
                cm.radius * h[1] * np.array([-math.sin(h[0]), math.cos(h[0])]))

    def command(self, q, qdot, F_c, step):
        if self.mode in (Mode.PUSH, Mode.BRAKE):
            return super().command(q, qdot, F_c, step)
        cfg, dt, mode = self.cfg, self.dt, self.mode
        dyn = self.model.dynamics(q, qdot)
        kin = dyn.kin
        X, Xdot = kin.X, kin.Xdot
        Xddot = self._xddot(Xdot)
        tau_null = null_space_posture(q, qdot, self.q_rest, dyn.h, cfg.null_stiffness, cfg.null_damping)
        ref = self.trajectory(step * dt)
        offs = self.virtual_offsets()
        n = min(step, self._n_steps - 1)
        R = rotation(task_rotation_angle(self.crank_model.center, X)) if mode is Mode.CRANK else None
        if offs is not None:
            Xv, Xv_dot = ref.X + offs[n, :2], ref.Xdot + offs[n, 2:]
        else:
            Xv, Xv_dot = ref.X + (self.virtual if R is None else R @ self.virtual), ref.Xdot
        dX, dXdot = Xv - X, Xv_dot - Xdot
        pv_in = np.concatenate((X - self.center, Xdot, dX, dXdot))
        O_p = self._render_py("p", self.pcn.forward(pv_in).reshape(2, 2))
        O_v = self._render_py("v", self.vcn.forward(pv_in).reshape(2, 2))
        force_error = f_in = S = env_in = env_part = None
        F_hat, E_e, E_e0 = np.zeros(2), 0.0, 0.0
        O_f = np.zeros((2, 2))
        in_contact = force_active = False
        sm, cm = self.surface_model, self.crank_model
        if mode is Mode.CONTACT:
            in_contact = self._contact_py(F_c, X)
            env_in = np.concatenate((F_c, X - sm.X_origin, Xdot, Xddot))
            if in_contact:
                env = sm.env
                env_part = given_model_force(env.K, env.B, env.M, env.clamped, sm.X_e - X, -Xdot, -Xddot)
                F_hat = env_part + sm.ein.forward(env_in)
                K, B, M = env.K, env.B, env.M
                if cfg.sensitivity_with_ein:
                    J = input_jacobian(sm.ein, env_in)
                    K, B, M = K - J[:, 2:4], B - J[:, 4:6], M - J[:, 6:8]
                S = force_sensitivity(K, B, M, dt)
                force_active = not cfg.force_loop_gate or bool(((sm.X_e - ref.X) > 0.0)[env.stiff].any())
                if self.initial_ein is not None:
                    E_e0 = 0.5 * float(np.sum((env_part + self.initial_ein.forward(env_in) - F_c) ** 2))
        elif mode is Mode.CRANK:
            in_contact = force_active = True
            if cm.one_step:
                X_cm, X_cm_dot = predict_handle(cm.center, cm.radius, cm.inertia, cm.damping, dt, F_c, X, Xdot)
            else:
                X_cm, X_cm_dot = self._integrate_py(cm, F_c, X, Xdot)
            env_in = np.concatenate((F_c, X - cm.center, Xdot, Xddot))
            g = cm.grasp
            F_hat = grasp_force(g.K_c, g.B_c, X_cm, X_cm_dot, cm.ein.forward(env_in), X, Xdot, R)
            env_part = (X_cm, X_cm_dot, X, Xdot, R)
            J = input_jacobian(cm.ein, env_in)
            K, B, M = grasp_derivatives(g.K_c, g.B_c, J, R, cfg.sensitivity_with_ein)
            S = force_sensitivity(K, B, M, dt)
            if self.initial_ein_crank is not None:
                G = grasp_force(g.K_c, g.B_c, X_cm, X_cm_dot, self.initial_ein_crank.forward(env_in), X, Xdot, R)
                E_e0 = 0.5 * float(np.sum((G - F_c) ** 2))
        if in_contact:
            E_e = 0.5 * float(np.sum((F_hat - F_c) ** 2))
        if force_active:
            force_error = self.F_d - F_hat if R is None else self.F_d - R.T @ F_hat
            rate = (self.rates.eta_d_max if R is None else self.rates.eta_d_max_crank) / (1.0 + self.rates.p * E_e)
            if R is None and sm.steps_in_contact * dt < cfg.onset_hold:
                rate = 0.0
            axes = None
            if cfg.modify_stiff_axes_only:
                axes = sm.env.stiff if R is None else cm.grasp.coupled_K
            dXd, dXd_dot = trajectory_modification(force_error, O_p, O_v, K, B, dt, rate, R, axes)
            if self._pending is not None:
                self._pending[n, :2] += dXd
                self._pending[n, 2:] += dXd_dot
            else:
                self.virtual += dXd if R is None else R.T @ dXd
            Xv, dX, dXdot = Xv + dXd, dX + dXd, dXdot + dXd_dot
            f_in = np.concatenate((X - self.center, Xdot, dX, dXdot, F_c))
            if R is not None:
                f_in = (f_in.reshape(5, 2) @ R).ravel()
            O_f = self._render_py("f", self.fcn.forward(f_in).reshape(2, 2))
        else:
            self.virtual[:] = 0.0
        F_act = impedance_force(O_p, O_v, O_f, dX, dXdot, ref.Xddot, force_error, R)
        tau = operational_space_torque(dyn.M, dyn.h, kin.J, kin.Jdot_qdot, F_act, F_c, tau_null, dyn.Minv)
        sample = Sample(mode, step, dX, dXdot, pv_in, f_in, force_error, S, env_in if in_contact else None, F_hat,
                        F_c, X, Xdot, ref.X, Xv, R, O_p, O_v, O_f, in_contact, force_active, env_part, E_e, E_e0)
        return tau, sample
