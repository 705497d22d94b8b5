"""The impedance controller's step in free motion, on the surface and on the crank, compiled whole (one call
per step: controller.ImpedanceController uses it in TRACK, CONTACT and CRANK). Its own module, beside
kernels.py's passes, so that the processes that only train networks (the learner, env_id) do not load its
compiled code.

The arrays it reads and writes are laid out as the constants below say: the step's output vector (OUT_),
the constants (C_), the flags (F_), the controller's state (S_) and the surface model's contact state
(K_); controller.py and environment_model.py use the same names.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from .kernels import exact_jit, mlp_forward, operational_space_torque, planar_dynamics

_RV = numba.types.Array(numba.float64, 1, "A", readonly=True)
_VT, _MT = numba.float64[::1], numba.float64[:, ::1]

# Where each result goes in the step's output vector (after the m torques); controller.py reads them from here.
OUT_DX, OUT_DXDOT, OUT_PV, OUT_FIN, OUT_FERR, OUT_S, OUT_ENV, OUT_FHAT = 0, 2, 4, 12, 22, 24, 28, 36
OUT_X, OUT_XDOT, OUT_XV, OUT_OP, OUT_OV, OUT_OF, OUT_FCM, OUT_DXD, OUT_DXD_DOT = 38, 40, 42, 44, 48, 52, 56, 58, 60
OUT_YP, OUT_YV, OUT_YF, OUT_YE, OUT_EE, OUT_EE0, OUT_CONTACT, OUT_ACTIVE = 62, 66, 70, 74, 76, 77, 78, 79
OUT_XCM, OUT_XCM_DOT, OUT_R, OUT_SIZE = 80, 82, 84, 88  # the crank: X_cm, X_cm-dot (eq. 46), R (eq. 41)
# the constants vector: dt, K_n, D_n, contact threshold, onset hold, eta_d^MAX, p, max cond, then K_c, B_c, M_c
# (2 x 2 row-major), the stiff axes (1/0), X_origin (the EIN's), the workspace centre and F_d; on the crank
# also its estimated centre, radius, inertia and damping (eq. 46) and the axes the grasp couples (eq. 48)
C_DT, C_KN, C_DN, C_THRESHOLD, C_HOLD, C_ETA_D, C_P, C_COND, C_K, C_B, C_M, C_STIFF, C_ORIGIN, C_CENTER, C_FD = (
    0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 22, 24, 26)
C_CRANK_CENTER, C_RADIUS, C_INERTIA, C_DAMPING, C_COUPLED, C_SIZE = 28, 30, 31, 32, 33, 35
# the flags: contact mode, force_loop_gate, modify_stiff_axes_only, sensitivity_with_ein, carry, initial EIN,
# crank mode
F_CONTACT, F_GATE, F_AXES, F_SENS_EIN, F_CARRY, F_EIN0, F_CRANK = 0, 1, 2, 3, 4, 5, 6
# the controller's state: X-dot of the last step (a flag, x, y), the rendered gains p, v, f (2 x 2 each, the
# fallback of the next step), the safety check's counts (shifted, fallback)
S_HAS_PREV, S_PREV, S_GAINS, S_SHIFTED, S_FALLBACK, S_SIZE = 0, 1, 3, 15, 16, 17
# the surface model's contact state: in contact, X_o^e recorded (a flag, x, y), onsets, steps since the onset
K_IN, K_HAS_XE, K_XE, K_ONSETS, K_STEPS, K_SIZE = 0, 1, 2, 4, 5, 6

_NET = (numba.float64[::1], numba.float64[::1], numba.int64[::1], numba.float64[::1], numba.float64[::1],
        numba.int64[::1], numba.float64[::1], numba.int64[::1])  # MLP._kernel_args


@numba.njit(cache=True, nogil=True, fastmath=False, boundscheck=False)
def _render(y, which, state, out, at):
    """impedance_law.passive_gain on the network output y (2 x 2 row-major), with the last rendered matrix
    of ``which`` (state) as the fallback; the result to out[at:at + 4] and to state, counted there."""
    g = S_GAINS + 4 * which
    if not (math.isfinite(y[0]) and math.isfinite(y[1]) and math.isfinite(y[2]) and math.isfinite(y[3])):
        for j in range(4):
            out[at + j] = state[g + j]
        state[S_FALLBACK] += 1.0
        return
    b = 0.5 * (y[1] + y[2])
    lam_min = 0.5 * (y[0] + y[3]) - math.hypot(0.5 * (y[0] - y[3]), b)
    shift = 0.0
    if lam_min < 0.0:
        shift = -lam_min
        state[S_SHIFTED] += 1.0
    out[at], out[at + 1], out[at + 2], out[at + 3] = y[0] + shift, y[1], y[2], y[3] + shift
    for j in range(4):
        state[g + j] = out[at + j]


@numba.njit(cache=True, nogil=True, fastmath=False, boundscheck=False)
def _grasp_force(Xcm0, Xcm1, Xcmd0, Xcmd1, Xcn0, Xcn1, X, Xdot, R00, R01, R10, R11, grasp):
    """Eq. 48, R (K_c dX + B_c dX-dot) with dX = R^T (X_cm + X_cn - X), dX-dot = R^T (X_cm-dot - X-dot)
    (crank.crank_offsets, GraspModel.force); grasp = (K_t, K_r, B_t, B_r)."""
    e0, e1 = (Xcm0 + Xcn0) - X[0], (Xcm1 + Xcn1) - X[1]
    v0, v1 = Xcmd0 - Xdot[0], Xcmd1 - Xdot[1]
    dX0, dX1 = R00 * e0 + R10 * e1, R01 * e0 + R11 * e1
    dV0, dV1 = R00 * v0 + R10 * v1, R01 * v0 + R11 * v1
    f0, f1 = grasp[0] * dX0 + grasp[2] * dV0, grasp[1] * dX1 + grasp[3] * dV1
    return R00 * f0 + R01 * f1, R10 * f0 + R11 * f1


@numba.njit(cache=True, nogil=True, fastmath=False, boundscheck=False)
def _input_jacobian(params, inv_scale, sizes, gains, tanhs, t_off, J):
    """dy/dx of eq. 9 (networks.MLP.input_jacobian) from the tanh of the last forward pass at x, into J
    (n_outputs x n_inputs): J = diag(a_L (1 - t_L^2)) W_L ... diag(a_1 (1 - t_1^2)) W_1 diag(1 / s)."""
    n_layers = sizes.shape[0] - 1
    n_in = sizes[0]
    widest = 0
    for i in range(n_layers + 1):
        widest = max(widest, sizes[i])
    A = np.zeros((widest, n_in))
    B = np.zeros((widest, n_in))
    for j in range(n_in):
        A[j, j] = inv_scale[j]
    k = 0
    for i in range(n_layers):
        c, r = sizes[i], sizes[i + 1]
        t, g = t_off[i], gains[i]
        for row in range(r):
            th = tanhs[t + row]
            f = g * (1.0 - th * th)
            base = k + row * (c + 1)
            for j in range(n_in):
                s = 0.0
                for col in range(c):
                    s += params[base + col] * A[col, j]
                B[row, j] = f * s
        k += r * (c + 1)
        A, B = B, A
    for row in range(sizes[n_layers]):
        for j in range(n_in):
            J[row, j] = A[row, j]


@exact_jit(numba.int64(_RV, _RV, _RV, _RV, _RV, _RV, _RV, _VT, _RV, _VT, _MT, _VT, _VT, _MT, _VT, _VT, _RV,
                  numba.int64[::1], _VT, _VT, _RV, *_NET, *_NET, *_NET, *_NET, *_NET))
def impedance_step(q, qdot, F_c, Xd, Xd_dot, Xd_ddot, offset, virtual, q_rest, out,
                   link, tool, friction, pts, scratch, col, c, flags, state, contact, grasp,
                   p_w, p_s, p_n, p_g, p_i, p_io, p_t, p_to, v_w, v_s, v_n, v_g, v_i, v_io, v_t, v_to,
                   f_w, f_s, f_n, f_g, f_i, f_io, f_t, f_to, e_w, e_s, e_n, e_g, e_i, e_io, e_t, e_to,
                   e0_w, e0_s, e0_n, e0_g, e0_i, e0_io, e0_t, e0_to):
    """One step of controller.ImpedanceController.command in free motion (TRACK), on the surface (CONTACT)
    and on the crank (CRANK, in the task frame R of eq. 41): the model's dynamics (planar_dynamics), the
    virtual trajectory (eqs. 31-32), the PCN/VCN forward passes and their safety check, contact detection,
    F_c-hat = F_cm + F_cn (eqs. 22-23) or the crank's F_c-hat (eqs. 46-48, ``grasp`` = K_c, B_c diagonals)
    with the EIN's input derivatives (eq. 30's sensitivity), the rate of eq. 34, the FCN, F_act (eqs. 6,
    13, 27, 44) and tau (eq. 4 with the null-space term). The same arithmetic as controller.py's Python
    path, written out element by element. Results go to ``out`` (the OUT_ layout after the m torques);
    ``virtual`` (eqs. 31-32 on-line), ``state`` and ``contact`` (the S_ and K_ layouts) are updated in place;
    ``offset`` is the carried X_d modification of this sample (flag F_CARRY) or unused. The arguments after
    ``out`` change seldom (controller._static_arguments keeps them): the model's (ArmModel.kernel_args), the
    constants, the states, the grasp, and the networks PCN, VCN, FCN, EIN and the EIN at its initial weights
    (the crank's EIN and its initial copy on the crank), each as networks.MLP._kernel_args, their activations
    left in their buffers as MLP.forward leaves them. Returns 0, or 1 at a kinematic singularity."""
    m = q.shape[0]
    o = m  # where the OUT_ layout starts
    dt = c[C_DT]
    X, Xdot, Jdq, h = np.empty(2), np.empty(2), np.empty(2), np.empty(m)
    J, M, Minv = np.empty((2, m)), np.empty((m, m)), np.empty((m, m))
    qa, qda = np.empty(m), np.empty(m)  # (C-contiguous and writable, as planar_dynamics's signature says)
    qa[:] = q
    qda[:] = qdot
    planar_dynamics(qa, qda, link, tool, friction, X, Xdot, Jdq, h, pts, J, scratch, M, Minv, col)
    Xddot0 = Xddot1 = 0.0
    if state[S_HAS_PREV] != 0.0:
        Xddot0 = (Xdot[0] - state[S_PREV]) / dt
        Xddot1 = (Xdot[1] - state[S_PREV + 1]) / dt
    state[S_HAS_PREV], state[S_PREV], state[S_PREV + 1] = 1.0, Xdot[0], Xdot[1]
    tau_null = np.empty(m)
    for i in range(m):
        tau_null[i] = h[i] - c[C_KN] * (q[i] - q_rest[i]) - c[C_DN] * qdot[i]
    crank = flags[F_CRANK] != 0
    R00, R01, R10, R11 = 1.0, 0.0, 0.0, 1.0
    if crank:  # eq. 41: the task frame's y axis points from X to the estimated centre (crank.task_rotation_angle)
        alpha = math.atan2(-(c[C_CRANK_CENTER] - X[0]), c[C_CRANK_CENTER + 1] - X[1]) % (2.0 * math.pi)
        if alpha >= 2.0 * math.pi:
            alpha = 0.0
        R00, R10 = math.cos(alpha), math.sin(alpha)
        R01, R11 = -R10, R00
    # the virtual trajectory: the carried modifications of this sample, or those since the force loop came on
    # (kept in the task frame on the crank)
    if flags[F_CARRY]:
        Xv0, Xv1, Xvd0, Xvd1 = Xd[0] + offset[0], Xd[1] + offset[1], Xd_dot[0] + offset[2], Xd_dot[1] + offset[3]
    elif crank:
        Xv0 = Xd[0] + (R00 * virtual[0] + R01 * virtual[1])
        Xv1 = Xd[1] + (R10 * virtual[0] + R11 * virtual[1])
        Xvd0, Xvd1 = Xd_dot[0], Xd_dot[1]
    else:
        Xv0, Xv1, Xvd0, Xvd1 = Xd[0] + virtual[0], Xd[1] + virtual[1], Xd_dot[0], Xd_dot[1]
    dX0, dX1, dXd0, dXd1 = Xv0 - X[0], Xv1 - X[1], Xvd0 - Xdot[0], Xvd1 - Xdot[1]
    pv = out[o + OUT_PV:o + OUT_PV + 8]
    pv[0], pv[1] = X[0] - c[C_CENTER], X[1] - c[C_CENTER + 1]
    pv[2], pv[3], pv[4], pv[5], pv[6], pv[7] = Xdot[0], Xdot[1], dX0, dX1, dXd0, dXd1
    y = mlp_forward(p_w, pv, p_s, p_n, p_g, p_i, p_io, p_t, p_to)
    out[o + OUT_YP:o + OUT_YP + 4] = y
    _render(y, 0, state, out, o + OUT_OP)
    y = mlp_forward(v_w, pv, v_s, v_n, v_g, v_i, v_io, v_t, v_to)
    out[o + OUT_YV:o + OUT_YV + 4] = y
    _render(y, 1, state, out, o + OUT_OV)
    Op = out[o + OUT_OP:o + OUT_OP + 4]
    Ov = out[o + OUT_OV:o + OUT_OV + 4]
    for j in range(4):
        out[o + OUT_OF + j] = 0.0
    for j in range(2):
        out[o + OUT_FHAT + j] = 0.0
    E_e = E_e0 = 0.0
    in_contact = active = False
    Kc, Bc = np.empty(4), np.empty(4)
    if flags[F_CONTACT]:
        touching = math.hypot(F_c[0], F_c[1]) > c[C_THRESHOLD]  # SurfaceEnvironmentModel.update_contact
        if touching and contact[K_IN] == 0.0:
            contact[K_HAS_XE], contact[K_XE], contact[K_XE + 1] = 1.0, X[0], X[1]
            contact[K_ONSETS] += 1.0
            contact[K_STEPS] = 0.0
        elif touching:
            contact[K_STEPS] += 1.0
        contact[K_IN] = 1.0 if touching else 0.0
        in_contact = touching
        env = out[o + OUT_ENV:o + OUT_ENV + 8]  # ein_inputs
        env[0], env[1] = F_c[0], F_c[1]
        env[2], env[3] = X[0] - c[C_ORIGIN], X[1] - c[C_ORIGIN + 1]
        env[4], env[5], env[6], env[7] = Xdot[0], Xdot[1], Xddot0, Xddot1
        if in_contact and contact[K_HAS_XE] != 0.0:  # SurfaceEnvironmentModel.estimate: F_cm (eq. 22) + F_cn
            dXo0, dXo1 = contact[K_XE] - X[0], contact[K_XE + 1] - X[1]
            for i in range(2):
                f = (c[C_K + 2 * i] * dXo0 + c[C_K + 2 * i + 1] * dXo1) + (
                    c[C_B + 2 * i] * -Xdot[0] + c[C_B + 2 * i + 1] * -Xdot[1])
                if c[C_STIFF + i] != 0.0 and f < 0.0:
                    f = 0.0
                out[o + OUT_FCM + i] = f + (c[C_M + 2 * i] * -Xddot0 + c[C_M + 2 * i + 1] * -Xddot1)
            y = mlp_forward(e_w, env, e_s, e_n, e_g, e_i, e_io, e_t, e_to)
            out[o + OUT_YE:o + OUT_YE + 2] = y
            for i in range(2):
                out[o + OUT_FHAT + i] = out[o + OUT_FCM + i] + y[i]
            for j in range(4):  # the given model's K_c, B_c, M_c less the EIN's input derivatives (eq. 30)
                Kc[j], Bc[j] = c[C_K + j], c[C_B + j]
            Mc = c[C_M:C_M + 4].copy()
            if flags[F_SENS_EIN]:
                Je = np.empty((2, 8))
                _input_jacobian(e_w, e_s, e_n, e_g, e_t, e_to, Je)
                for i in range(2):
                    for j in range(2):
                        Kc[2 * i + j] -= Je[i, 2 + j]
                        Bc[2 * i + j] -= Je[i, 4 + j]
                        Mc[2 * i + j] -= Je[i, 6 + j]
            for j in range(4):  # eq. 30
                out[o + OUT_S + j] = Kc[j] * (dt * dt) + Bc[j] * dt + Mc[j]
            active = flags[F_GATE] == 0  # expects_contact at the planned X_d
            for i in range(2):
                if c[C_STIFF + i] != 0.0 and contact[K_XE + i] - Xd[i] > 0.0:
                    active = True
            if flags[F_EIN0]:  # (metrics: E_e with the EIN at its initial weights)
                y0 = mlp_forward(e0_w, env, e0_s, e0_n, e0_g, e0_i, e0_io, e0_t, e0_to)
                d0 = out[o + OUT_FCM] + y0[0] - F_c[0]
                d1 = out[o + OUT_FCM + 1] + y0[1] - F_c[1]
                E_e0 = 0.5 * (d0 * d0 + d1 * d1)
    if crank:  # CrankEnvironmentModel.estimate: the handle one step ahead (eq. 46), X_cn, the grasp (eq. 48)
        in_contact = active = True
        cc0, cc1, r = c[C_CRANK_CENTER], c[C_CRANK_CENTER + 1], c[C_RADIUS]
        d0, d1 = X[0] - cc0, X[1] - cc1
        phi_m = math.atan2(d1, d0)
        phidot_m = (d0 * Xdot[1] - d1 * Xdot[0]) / (d0 * d0 + d1 * d1)
        cs, sn = math.cos(phi_m), math.sin(phi_m)
        torque = r * (-sn * -F_c[0] + cs * -F_c[1])  # the handle feels -F_c
        phidot = phidot_m + dt * (torque - c[C_DAMPING] * phidot_m) / c[C_INERTIA]
        phi = phi_m + dt * phidot
        cs, sn = math.cos(phi), math.sin(phi)
        Xcm0, Xcm1 = cc0 + r * cs, cc1 + r * sn
        rp = r * phidot
        Xcmd0, Xcmd1 = rp * -sn, rp * cs
        out[o + OUT_XCM], out[o + OUT_XCM + 1] = Xcm0, Xcm1
        out[o + OUT_XCM_DOT], out[o + OUT_XCM_DOT + 1] = Xcmd0, Xcmd1
        out[o + OUT_R], out[o + OUT_R + 1], out[o + OUT_R + 2], out[o + OUT_R + 3] = R00, R01, R10, R11
        env = out[o + OUT_ENV:o + OUT_ENV + 8]  # ein_inputs about the crank's centre
        env[0], env[1], env[2], env[3] = F_c[0], F_c[1], X[0] - cc0, X[1] - cc1
        env[4], env[5], env[6], env[7] = Xdot[0], Xdot[1], Xddot0, Xddot1
        y = mlp_forward(e_w, env, e_s, e_n, e_g, e_i, e_io, e_t, e_to)  # X_cn
        out[o + OUT_YE:o + OUT_YE + 2] = y
        F0, F1 = _grasp_force(Xcm0, Xcm1, Xcmd0, Xcmd1, y[0], y[1], X, Xdot, R00, R01, R10, R11, grasp)
        out[o + OUT_FHAT], out[o + OUT_FHAT + 1] = F0, F1
        # controller.crank_model_derivatives: K_c (I - J_X), B_c - K_c J_X-dot, -K_c J_X-ddot, task frame
        Kt, Kr, Bt, Br = grasp[0], grasp[1], grasp[2], grasp[3]
        Kc[0], Kc[1], Kc[2], Kc[3] = Kt, 0.0, 0.0, Kr
        Bc[0], Bc[1], Bc[2], Bc[3] = Bt, 0.0, 0.0, Br
        Mc = np.zeros(4)
        if flags[F_SENS_EIN]:
            Je = np.empty((2, 8))
            _input_jacobian(e_w, e_s, e_n, e_g, e_t, e_to, Je)
            for blk in range(3):
                a = 2 + 2 * blk  # R^T J[:, a:a + 2] R
                T00 = R00 * Je[0, a] + R10 * Je[1, a]
                T01 = R00 * Je[0, a + 1] + R10 * Je[1, a + 1]
                T10 = R01 * Je[0, a] + R11 * Je[1, a]
                T11 = R01 * Je[0, a + 1] + R11 * Je[1, a + 1]
                J00, J01 = T00 * R00 + T01 * R10, T00 * R01 + T01 * R11
                J10, J11 = T10 * R00 + T11 * R10, T10 * R01 + T11 * R11
                if blk == 0:  # K_c (I - J_X), K_c diagonal
                    Kc[0], Kc[1] = Kt * (1.0 - J00) + 0.0 * (0.0 - J10), Kt * (0.0 - J01) + 0.0 * (1.0 - J11)
                    Kc[2], Kc[3] = 0.0 * (1.0 - J00) + Kr * (0.0 - J10), 0.0 * (0.0 - J01) + Kr * (1.0 - J11)
                elif blk == 1:  # B_c - K_c J_X-dot
                    Bc[0], Bc[1] = Bt - (Kt * J00 + 0.0 * J10), 0.0 - (Kt * J01 + 0.0 * J11)
                    Bc[2], Bc[3] = 0.0 - (0.0 * J00 + Kr * J10), Br - (0.0 * J01 + Kr * J11)
                else:  # -K_c J_X-ddot
                    Mc[0], Mc[1] = -(Kt * J00 + 0.0 * J10), -(Kt * J01 + 0.0 * J11)
                    Mc[2], Mc[3] = -(0.0 * J00 + Kr * J10), -(0.0 * J01 + Kr * J11)
        for j in range(4):  # eq. 30
            out[o + OUT_S + j] = Kc[j] * (dt * dt) + Bc[j] * dt + Mc[j]
        if flags[F_EIN0]:  # (metrics: E_e with the crank's EIN at its initial weights)
            y0 = mlp_forward(e0_w, env, e0_s, e0_n, e0_g, e0_i, e0_io, e0_t, e0_to)
            G0, G1 = _grasp_force(Xcm0, Xcm1, Xcmd0, Xcmd1, y0[0], y0[1], X, Xdot, R00, R01, R10, R11, grasp)
            d0, d1 = G0 - F_c[0], G1 - F_c[1]
            E_e0 = 0.5 * (d0 * d0 + d1 * d1)
    if in_contact:  # eq. 24
        d0, d1 = out[o + OUT_FHAT] - F_c[0], out[o + OUT_FHAT + 1] - F_c[1]
        E_e = 0.5 * (d0 * d0 + d1 * d1)
    fe0 = fe1 = 0.0
    if active:
        F0, F1 = out[o + OUT_FHAT], out[o + OUT_FHAT + 1]
        if crank:  # F_d - R^T F_c-hat (eq. 45)
            fe0, fe1 = c[C_FD] - (R00 * F0 + R10 * F1), c[C_FD + 1] - (R01 * F0 + R11 * F1)
        else:
            fe0, fe1 = c[C_FD] - F0, c[C_FD + 1] - F1
        out[o + OUT_FERR], out[o + OUT_FERR + 1] = fe0, fe1
        rate = c[C_ETA_D] / (1.0 + c[C_P] * E_e)  # eq. 34
        if not crank and contact[K_STEPS] * dt < c[C_HOLD]:
            rate = 0.0
        # eqs. 31-32: Delta X_d = -rate dt^2 O_p^T K_c eps, Delta X_d-dot = -rate dt O_v^T B_c eps
        k0, k1 = Kc[0] * fe0 + Kc[1] * fe1, Kc[2] * fe0 + Kc[3] * fe1
        b0, b1 = Bc[0] * fe0 + Bc[1] * fe1, Bc[2] * fe0 + Bc[3] * fe1
        sp, sv = -rate * (dt * dt), -rate * dt
        m0, m1 = sp * (Op[0] * k0 + Op[2] * k1), sp * (Op[1] * k0 + Op[3] * k1)
        n0, n1 = sv * (Ov[0] * b0 + Ov[2] * b1), sv * (Ov[1] * b0 + Ov[3] * b1)
        if flags[F_AXES]:  # the stiff axes, or on the crank the coupled ones
            ax = C_COUPLED if crank else C_STIFF
            m0, m1, n0, n1 = m0 * c[ax], m1 * c[ax + 1], n0 * c[ax], n1 * c[ax + 1]
        if crank:  # into the world frame
            m0, m1 = R00 * m0 + R01 * m1, R10 * m0 + R11 * m1
            n0, n1 = R00 * n0 + R01 * n1, R10 * n0 + R11 * n1
        out[o + OUT_DXD], out[o + OUT_DXD + 1], out[o + OUT_DXD_DOT], out[o + OUT_DXD_DOT + 1] = m0, m1, n0, n1
        if not flags[F_CARRY]:
            if crank:  # kept in the task frame
                virtual[0] += R00 * m0 + R10 * m1
                virtual[1] += R01 * m0 + R11 * m1
            else:
                virtual[0] += m0
                virtual[1] += m1
        Xv0, Xv1 = Xv0 + m0, Xv1 + m1
        dX0, dX1, dXd0, dXd1 = dX0 + m0, dX1 + m1, dXd0 + n0, dXd1 + n1
        fin = out[o + OUT_FIN:o + OUT_FIN + 10]
        fin[0], fin[1], fin[2], fin[3] = X[0] - c[C_CENTER], X[1] - c[C_CENTER + 1], Xdot[0], Xdot[1]
        fin[4], fin[5], fin[6], fin[7], fin[8], fin[9] = dX0, dX1, dXd0, dXd1, F_c[0], F_c[1]
        if crank:  # the FCN's inputs in the task frame: R^T applied to each 2-vector
            for j in range(5):
                a, b = fin[2 * j], fin[2 * j + 1]
                fin[2 * j], fin[2 * j + 1] = a * R00 + b * R10, a * R01 + b * R11
        y = mlp_forward(f_w, fin, f_s, f_n, f_g, f_i, f_io, f_t, f_to)
        out[o + OUT_YF:o + OUT_YF + 4] = y
        _render(y, 2, state, out, o + OUT_OF)
    else:
        virtual[0] = virtual[1] = 0.0
    Of = out[o + OUT_OF:o + OUT_OF + 4]
    # F_act = O_p dX + O_v dX-dot - O_f eps + X_d-ddot (eqs. 6, 13, 27)
    F_act = np.empty(2)
    if crank:  # R (O_p R^T dX + O_v R^T dX-dot) - R O_f eps + X_d-ddot (eq. 44)
        a0, a1 = R00 * dX0 + R10 * dX1, R01 * dX0 + R11 * dX1
        b0, b1 = R00 * dXd0 + R10 * dXd1, R01 * dXd0 + R11 * dXd1
        t0 = (Op[0] * a0 + Op[1] * a1) + (Ov[0] * b0 + Ov[1] * b1)
        t1 = (Op[2] * a0 + Op[3] * a1) + (Ov[2] * b0 + Ov[3] * b1)
        g0, g1 = Of[0] * fe0 + Of[1] * fe1, Of[2] * fe0 + Of[3] * fe1
        F_act[0] = (R00 * t0 + R01 * t1) - (R00 * g0 + R01 * g1) + Xd_ddot[0]
        F_act[1] = (R10 * t0 + R11 * t1) - (R10 * g0 + R11 * g1) + Xd_ddot[1]
    else:
        for i in range(2):
            f = (Op[2 * i] * dX0 + Op[2 * i + 1] * dX1) + (Ov[2 * i] * dXd0 + Ov[2 * i + 1] * dXd1)
            if active:
                f = f - (Of[2 * i] * fe0 + Of[2 * i + 1] * fe1)
            F_act[i] = f + Xd_ddot[i]
    out[o + OUT_DX], out[o + OUT_DX + 1], out[o + OUT_DXDOT], out[o + OUT_DXDOT + 1] = dX0, dX1, dXd0, dXd1
    out[o + OUT_X], out[o + OUT_X + 1], out[o + OUT_XDOT], out[o + OUT_XDOT + 1] = X[0], X[1], Xdot[0], Xdot[1]
    out[o + OUT_XV], out[o + OUT_XV + 1] = Xv0, Xv1
    out[o + OUT_EE], out[o + OUT_EE0] = E_e, E_e0
    out[o + OUT_CONTACT] = 1.0 if in_contact else 0.0
    out[o + OUT_ACTIVE] = 1.0 if active else 0.0
    tau, ok = operational_space_torque(Minv, J, h, Jdq, F_act, F_c, tau_null, True, c[C_COND])
    out[:m] = tau
    return 0 if ok else 1
