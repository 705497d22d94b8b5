"""The impedance controller's step in free motion, on the surface and on the crank, compiled whole: one call
per step (controller.ImpedanceController in TRACK, CONTACT and CRANK). It holds no equation of its own: it
composes the pieces of the law (compiled.py), each written once in the module of its concept, with the
compiled passes of kernels.py, and no Python runs between them. Its own module, so that the processes
that only train networks (the learner, env_id) do not load it.

What goes in and out is named: the step's results are a :data:`STEP` record, the constants and flags a
:data:`SETUP` record, the controller's state a :data:`STATE` record, the surface model's contact state an
environment_model.CONTACT_STATE record and the grasp a crank.GRASP record (each an array of one).
"""

from __future__ import annotations


import numba
import numpy as np

from . import crank, environment_model, impedance_law, learning
from .compiled import compile_composed
from .kernels import mlp_forward, mlp_input_jacobian, operational_space_torque, planar_dynamics

_F, _B, _I = np.float64, np.bool_, np.int64

# The constants of a motion and the flags of the step (controller._setup fills it).
SETUP = np.dtype([
    ("dt", _F), ("K_n", _F), ("D_n", _F), ("contact_threshold", _F), ("onset_hold", _F), ("eta_d_max", _F),
    ("p", _F), ("max_cond", _F),
    # the given surface model (eq. 22; stiff, clamped: 1 or 0 per axis)
    ("K", _F, (2, 2)), ("B", _F, (2, 2)), ("M", _F, (2, 2)), ("stiff", _F, 2), ("clamped", _F, 2),
    ("axes", _F, 2),  # eqs. 31-32 modify X_d along these task-frame axes (ones: all, as printed)
    ("origin", _F, 2), ("center", _F, 2), ("F_d", _F, 2),  # the EIN's X_origin, the workspace centre, F_d
    ("crank_center", _F, 2), ("radius", _F), ("inertia", _F), ("damping", _F),  # the crank's estimates (eq. 46)
    ("one_step", _B),  # eq. 46 as a one-step predictor (a deviation) instead of integrated over the motion
    ("contact", _B), ("gate", _B), ("sensitivity_with_ein", _B), ("carry", _B), ("initial_ein", _B), ("crank", _B),
], align=True)
# The controller's state between steps: X-dot of the last step (for X-ddot), the last rendered gains p, v, f
# (the fallback of the next step), the safety check's counts, and eq. 46's integrated handle (phi-hat,
# phi-hat-dot; handle_set: false at a motion's start).
STATE = np.dtype([("has_prev", _B), ("prev_Xdot", _F, 2), ("gains", _F, (3, 2, 2)), ("shifted", _I),
                  ("fallback", _I), ("handle", _F, 2), ("handle_set", _B)], align=True)
# One step's results besides the torque (controller.Sample takes its arrays from here).
STEP = np.dtype([
    ("X", _F, 2), ("Xdot", _F, 2), ("Xv", _F, 2), ("dX", _F, 2), ("dXdot", _F, 2),
    ("pv_inputs", _F, 8), ("y_p", _F, 4), ("y_v", _F, 4), ("O_p", _F, (2, 2)), ("O_v", _F, (2, 2)),
    ("env_inputs", _F, 8), ("y_e", _F, 2), ("F_cm", _F, 2), ("F_hat", _F, 2), ("S", _F, (2, 2)),
    ("X_cm", _F, 2), ("X_cm_dot", _F, 2), ("R", _F, (2, 2)),  # the crank: eq. 46's handle, eq. 41's R
    ("force_error", _F, 2), ("dXd", _F, 2), ("dXd_dot", _F, 2), ("f_inputs", _F, 10), ("y_f", _F, 4),
    ("O_f", _F, (2, 2)), ("E_e", _F), ("E_e_initial", _F), ("in_contact", _B), ("force_active", _B),
], align=True)

# the law's pieces, compiled (numba calls them from the step without Python between)
_passive_gain, _impedance_force = impedance_law.passive_gain.kernel, impedance_law.impedance_force.kernel
_given_model_force = environment_model.given_model_force.kernel
_update_contact, _expects_contact = environment_model.update_contact.kernel, environment_model.expects_contact.kernel
_surface_derivatives = environment_model.surface_derivatives.kernel
_task_rotation, _predict_handle = crank.task_rotation.kernel, crank.predict_handle.kernel
_integrate_handle = crank.integrate_handle.kernel
_grasp_force, _grasp_derivatives = crank.grasp_force.kernel, crank.grasp_derivatives.kernel
_force_sensitivity, _scheduled_rate = learning.force_sensitivity.kernel, learning.scheduled_rate.kernel
_trajectory_modification = learning.trajectory_modification.kernel
PIECE_MODULES = ("impedance_learning.core.impedance_law", "impedance_learning.core.environment_model",
                 "impedance_learning.core.crank", "impedance_learning.core.learning",
                 "impedance_learning.core.kernels", "impedance_learning.core.compiled")

_JIT = {"cache": True, "nogil": True, "fastmath": False, "boundscheck": False}


@numba.njit(**_JIT)
def _forward(net, x):
    """networks.MLP.forward by its ``_kernel_args`` (the activations stay in its buffers)."""
    return mlp_forward(net[0], x, net[1], net[2], net[3], net[4], net[5], net[6], net[7])


@numba.njit(**_JIT)
def _render(y, which, st, into):
    """impedance_law.passive_gain of the network output y (4, row-major) into ``into``, with the last
    rendered matrix of ``which`` as the fallback, counted in the state."""
    what = _passive_gain(y.reshape((2, 2)), st.gains[which], into)
    if what == 1:
        st.shifted += 1
    elif what == 2:
        st.fallback += 1


@numba.njit(**_JIT)
def _copy(src, dst):
    for i in range(src.shape[0]):
        dst[i] = src[i]


@numba.njit(**_JIT)
def _surface(c, o, contact, F_c, X, Xdot, Xddot, Xd, ein, ein0, K, B, M):
    """CONTACT: contact detection, F_c-hat = F_cm + F_cn (eqs. 22-23) with the derivatives of eq. 30 into
    K, B, M; returns (in contact, the force loop active, E_e with the EIN at its initial weights)."""
    in_contact = _update_contact(contact, F_c, X, c.contact_threshold)
    env = np.empty(8)  # environment_model.ein_inputs
    env[0], env[1], env[2], env[3] = F_c[0], F_c[1], X[0] - c.origin[0], X[1] - c.origin[1]
    env[4], env[5], env[6], env[7] = Xdot[0], Xdot[1], Xddot[0], Xddot[1]
    _copy(env, o.env_inputs)
    st = contact[0]
    if not (in_contact and st.has_X_e):
        return in_contact, False, 0.0
    dXo = np.empty(2)
    dXo[0], dXo[1] = st.X_e[0] - X[0], st.X_e[1] - X[1]
    o.F_cm[0], o.F_cm[1] = _given_model_force(c.K, c.B, c.M, c.clamped, dXo, -Xdot, -Xddot)
    y = _forward(ein, env)
    _copy(y, o.y_e)
    o.F_hat[0], o.F_hat[1] = o.F_cm[0] + y[0], o.F_cm[1] + y[1]
    Je = np.empty((2, 8))
    if c.sensitivity_with_ein:
        mlp_input_jacobian(ein[0], ein[1], ein[2], ein[3], ein[6], ein[7], Je)
    _surface_derivatives(c.K, c.B, c.M, Je, c.sensitivity_with_ein, K, B, M)
    _force_sensitivity(K, B, M, c.dt, o.S)
    active = not c.gate or _expects_contact(contact, c.stiff, Xd)
    E_e0 = 0.0
    if c.initial_ein:  # (metrics: E_e with the EIN at its initial weights)
        y0 = _forward(ein0, env)
        d0, d1 = o.F_cm[0] + y0[0] - F_c[0], o.F_cm[1] + y0[1] - F_c[1]
        E_e0 = 0.5 * (d0 * d0 + d1 * d1)
    return in_contact, active, E_e0


@numba.njit(**_JIT)
def _crank(c, o, st, grasp, F_c, X, Xdot, Xddot, R, ein, ein0, K, B, M):
    """CRANK: the model's handle by eq. 46 (integrated, or one step ahead where ``one_step``), X_cn from the
    EIN (eq. 47), F_c-hat of the grasp (eq. 48) with the derivatives of eq. 30 into K, B, M (task frame);
    returns E_e with the EIN at its initial weights."""
    g = grasp[0]
    if c.one_step:
        o.X_cm[0], o.X_cm[1], o.X_cm_dot[0], o.X_cm_dot[1] = _predict_handle(c.crank_center, c.radius, c.inertia,
                                                                             c.damping, c.dt, F_c, X, Xdot)
    else:
        o.X_cm[0], o.X_cm[1], o.X_cm_dot[0], o.X_cm_dot[1] = _integrate_handle(
            c.crank_center, c.radius, c.inertia, c.damping, c.dt, F_c, X, Xdot, st.handle, not st.handle_set)
        st.handle_set = True
    env = np.empty(8)  # environment_model.ein_inputs about the crank's centre
    env[0], env[1], env[2], env[3] = F_c[0], F_c[1], X[0] - c.crank_center[0], X[1] - c.crank_center[1]
    env[4], env[5], env[6], env[7] = Xdot[0], Xdot[1], Xddot[0], Xddot[1]
    _copy(env, o.env_inputs)
    y = _forward(ein, env)  # X_cn
    _copy(y, o.y_e)
    o.F_hat[0], o.F_hat[1] = _grasp_force(g.K_c, g.B_c, o.X_cm, o.X_cm_dot, y, X, Xdot, R)
    Je = np.empty((2, 8))
    if c.sensitivity_with_ein:
        mlp_input_jacobian(ein[0], ein[1], ein[2], ein[3], ein[6], ein[7], Je)
    _grasp_derivatives(g.K_c, g.B_c, Je, R, c.sensitivity_with_ein, K, B, M)
    _force_sensitivity(K, B, M, c.dt, o.S)
    if not c.initial_ein:
        return 0.0
    y0 = _forward(ein0, env)  # (metrics: E_e with the crank's EIN at its initial weights)
    G0, G1 = _grasp_force(g.K_c, g.B_c, o.X_cm, o.X_cm_dot, y0, X, Xdot, R)
    d0, d1 = G0 - F_c[0], G1 - F_c[1]
    return 0.5 * (d0 * d0 + d1 * d1)


@numba.njit(**_JIT)
def _virtual_trajectory(c, Xd, Xd_dot, offset, virtual, R, X, Xdot):
    """X_v (the planned X_d with the carried modifications of this sample, or those since the force loop
    came on, kept in the task frame on the crank), dX = X_v - X and dX-dot = X_v-dot - X-dot."""
    Xv, Xvd = np.empty(2), np.empty(2)
    for i in range(2):
        if c.carry:
            Xv[i], Xvd[i] = Xd[i] + offset[i], Xd_dot[i] + offset[2 + i]
        elif c.crank:
            Xv[i], Xvd[i] = Xd[i] + (R[i, 0] * virtual[0] + R[i, 1] * virtual[1]), Xd_dot[i]
        else:
            Xv[i], Xvd[i] = Xd[i] + virtual[i], Xd_dot[i]
    dX, dXd = np.empty(2), np.empty(2)
    for i in range(2):
        dX[i], dXd[i] = Xv[i] - X[i], Xvd[i] - Xdot[i]
    return Xv, dX, dXd


@numba.njit(**_JIT)
def _force_loop(c, o, st, contact, fcn, X, Xdot, F_c, R, K, B, E_e, Xv, dX, dXd, virtual, fe):
    """The force loop of a step in contact: the force error F_d - R^T F_c-hat (eqs. 27, 45) into fe, the
    rate of eq. 34, X_d's modification (eqs. 31-32) added to X_v, dX, dX-dot and (unless carried) to
    ``virtual``, and the FCN's pass with its safety check."""
    dt = c.dt
    F0, F1 = o.F_hat[0], o.F_hat[1]
    fe[0] = c.F_d[0] - (R[0, 0] * F0 + R[1, 0] * F1)
    fe[1] = c.F_d[1] - (R[0, 1] * F0 + R[1, 1] * F1)
    rate = _scheduled_rate(c.eta_d_max, c.p, E_e)
    if not c.crank and contact[0].steps * dt < c.onset_hold:
        rate = 0.0  # the impact transient is not a trajectory error (docs/method.md)
    m0, m1, n0, n1 = _trajectory_modification(fe, o.O_p, o.O_v, K, B, dt, rate, c.axes, R)
    o.dXd[0], o.dXd[1], o.dXd_dot[0], o.dXd_dot[1] = m0, m1, n0, n1
    if not c.carry:  # X_d keeps the modification while the force loop acts (task frame on the crank)
        virtual[0] += R[0, 0] * m0 + R[1, 0] * m1
        virtual[1] += R[0, 1] * m0 + R[1, 1] * m1
    Xv[0], Xv[1] = Xv[0] + m0, Xv[1] + m1
    dX[0], dX[1], dXd[0], dXd[1] = dX[0] + m0, dX[1] + m1, dXd[0] + n0, dXd[1] + n1
    fin = np.empty(10)
    fin[0], fin[1], fin[2], fin[3] = X[0] - c.center[0], X[1] - c.center[1], Xdot[0], Xdot[1]
    fin[4], fin[5], fin[6], fin[7], fin[8], fin[9] = dX[0], dX[1], dXd[0], dXd[1], F_c[0], F_c[1]
    for j in range(5):  # the FCN's inputs in the task frame: R^T applied to each 2-vector
        a, b = fin[2 * j], fin[2 * j + 1]
        fin[2 * j], fin[2 * j + 1] = a * R[0, 0] + b * R[1, 0], a * R[0, 1] + b * R[1, 1]
    _copy(fin, o.f_inputs)
    o.force_error[0], o.force_error[1] = fe[0], fe[1]
    y = _forward(fcn, fin)
    _copy(y, o.y_f)
    _render(y, 2, st, o.O_f)


_V, _RV = numba.float64[::1], numba.types.Array(numba.float64, 1, "A", readonly=True)
_MODEL = numba.types.Tuple((numba.float64[:, ::1], _V, _V, numba.float64[:, ::1], _V, _V))  # ArmModel.kernel_args
_NET = numba.types.Tuple((_V, _V, numba.int64[::1], _V, _V, numba.int64[::1], _V, numba.int64[::1]))  # MLP's
_SIGNATURE = numba.int64(_RV, _RV, _RV, _RV, _RV, _RV, _RV, _V, _RV, _V,
                         *(numba.types.Array(numba.from_dtype(d), 1, "C") for d in (STEP,)), _MODEL,
                         *(numba.types.Array(numba.from_dtype(d), 1, "C")
                           for d in (SETUP, STATE, environment_model.CONTACT_STATE, crank.GRASP)),
                         _NET, _NET, _NET, _NET, _NET)


def impedance_step(q, qdot, F_c, Xd, Xd_dot, Xd_ddot, offset, virtual, q_rest, tau, step, model, setup, state,
                   contact, grasp, pcn, vcn, fcn, ein, ein0):
    """One step of controller.ImpedanceController.command in free motion (TRACK), on the surface (CONTACT)
    and on the crank (CRANK, in the task frame R of eq. 41): the model's dynamics (kernels.planar_dynamics),
    the virtual trajectory (eqs. 31-32), the PCN/VCN forward passes and their safety check
    (impedance_law.passive_gain), F_c-hat and its derivatives (environment_model's pieces on the surface,
    crank's on the crank), eq. 30's sensitivity and eq. 34's rate (learning's), the FCN, F_act
    (impedance_law.impedance_force: eqs. 6, 13, 27, 44) and tau (eq. 4 with the null-space term) into
    ``tau``. ``step`` gets the results (a STEP record); ``virtual`` (X_d's modification, kept in the task
    frame on the crank), ``state`` and ``contact`` are updated in place; ``offset`` is the carried X_d
    modification of this sample (setup's ``carry``) or unused. ``model`` is ArmModel.kernel_args, the
    networks PCN, VCN, FCN, EIN and the EIN at its initial weights each networks.MLP._kernel_args (their
    activations left in their buffers as MLP.forward leaves them). Returns 0, or 1 at a kinematic
    singularity."""
    m = q.shape[0]
    o, c, st = step[0], setup[0], state[0]
    dt = c.dt
    X, Xdot, Jdq, h = np.empty(2), np.empty(2), np.empty(2), np.empty(m)
    J, Mq, Minv = np.empty((2, m)), np.empty((m, m)), np.empty((m, m))
    qa, qda = np.empty(m), np.empty(m)  # (C-contiguous and writable, as planar_dynamics's signature says)
    qa[:] = q
    qda[:] = qdot
    planar_dynamics(qa, qda, model[0], model[1], model[2], X, Xdot, Jdq, h, model[3], J, model[4], Mq, Minv,
                    model[5])
    Xddot = np.zeros(2)
    if st.has_prev:
        Xddot[0], Xddot[1] = (Xdot[0] - st.prev_Xdot[0]) / dt, (Xdot[1] - st.prev_Xdot[1]) / dt
    st.has_prev, st.prev_Xdot[0], st.prev_Xdot[1] = True, Xdot[0], Xdot[1]
    tau_null = np.empty(m)
    for i in range(m):
        tau_null[i] = h[i] - c.K_n * (q[i] - q_rest[i]) - c.D_n * qdot[i]
    crank_mode = c.crank
    R = np.eye(2)
    if crank_mode:  # eq. 41: the task frame's y axis points from X to the estimated centre
        _task_rotation(c.crank_center, X, R)
    Xv, dX, dXd = _virtual_trajectory(c, Xd, Xd_dot, offset, virtual, R, X, Xdot)
    pv = np.empty(8)
    pv[0], pv[1], pv[2], pv[3] = X[0] - c.center[0], X[1] - c.center[1], Xdot[0], Xdot[1]
    pv[4], pv[5], pv[6], pv[7] = dX[0], dX[1], dXd[0], dXd[1]
    _copy(pv, o.pv_inputs)
    y = _forward(pcn, pv)
    _copy(y, o.y_p)
    _render(y, 0, st, o.O_p)
    y = _forward(vcn, pv)
    _copy(y, o.y_v)
    _render(y, 1, st, o.O_v)
    for i in range(2):
        o.F_hat[i] = 0.0
        for j in range(2):
            o.O_f[i, j] = 0.0
    K, B, M = np.empty((2, 2)), np.empty((2, 2)), np.empty((2, 2))
    E_e = E_e0 = 0.0
    in_contact = active = False
    if c.contact:
        in_contact, active, E_e0 = _surface(c, o, contact, F_c, X, Xdot, Xddot, Xd, ein, ein0, K, B, M)
    if crank_mode:
        in_contact = active = True
        for i in range(2):
            for j in range(2):
                o.R[i, j] = R[i, j]
        E_e0 = _crank(c, o, st, grasp, F_c, X, Xdot, Xddot, R, ein, ein0, K, B, M)
    if in_contact:  # eq. 24
        d0, d1 = o.F_hat[0] - F_c[0], o.F_hat[1] - F_c[1]
        E_e = 0.5 * (d0 * d0 + d1 * d1)
    fe = np.zeros(2)
    if active:
        _force_loop(c, o, st, contact, fcn, X, Xdot, F_c, R, K, B, E_e, Xv, dX, dXd, virtual, fe)
    else:
        virtual[0] = virtual[1] = 0.0
    F_act = np.empty(2)
    F_act[0], F_act[1] = _impedance_force(o.O_p, o.O_v, o.O_f, dX, dXd, Xd_ddot, fe, R)  # eqs. 6, 13, 27, 44
    for i in range(2):
        o.X[i], o.Xdot[i], o.Xv[i], o.dX[i], o.dXdot[i] = X[i], Xdot[i], Xv[i], dX[i], dXd[i]
    o.E_e, o.E_e_initial, o.in_contact, o.force_active = E_e, E_e0, in_contact, active
    t, ok = operational_space_torque(Minv, J, h, Jdq, F_act, F_c, tau_null, True, c.max_cond)
    tau[:] = t
    return 0 if ok else 1


impedance_step = compile_composed(impedance_step, _SIGNATURE, PIECE_MODULES + (__name__,))
# The compiled code's own entry, without the dispatcher's type resolution (about 5 us a call here: the
# tuples' arrays are typed one by one in Python). Its caller passes exactly the signature's types.
impedance_step_entry = impedance_step.overloads[impedance_step.signatures[0]].entry_point
