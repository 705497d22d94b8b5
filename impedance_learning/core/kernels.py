"""Compiled kernels of the per-step arithmetic: the networks' forward and backward passes (eq. 9 and
back-propagation), the operational-space torque of eq. 4 and the planar arm's M, h and tool kinematics of
eq. 1 (the controller's model). The controller's whole step, built from these, is step_kernel.py's.

Why compiled: in the node graph the controller's step runs with cold caches, right after the simulator's
on the same CPU, and there each small numpy call costs several times what it costs in a loop in one
process (a forward pass about 58 us against 10 us, docs/method.md "Speed of the node graph"). One
compiled call per pass instead of ten numpy calls touches far less memory. The kernels are plain loops in
IEEE double precision (no fastmath), compiled by numba on first use and cached beside this file (or in
numba's per-user cache where that is not writable); the callers in networks.py and impedance_law.py check
shapes first, since the kernels do not.
"""

from __future__ import annotations

import math

import numba
import numpy as np

def exact_jit(signature):
    """Compiled for exactly ``signature`` when this module is imported (or loaded from the cache): no
    compilation in the middle of a run, and an argument of another type or layout is a TypeError."""
    return numba.njit(signature, cache=True, nogil=True, fastmath=False, boundscheck=False)


_V, _I = "float64[::1]", "int64[::1]"  # C-contiguous, writable vectors


@exact_jit(f"{_V}({_V}, {_V}, {_V}, {_I}, {_V}, {_V}, {_I}, {_V}, {_I})")
def mlp_forward(params, x, inv_scale, sizes, gains, inputs, in_off, tanhs, t_off):
    """Eq. 9 layer by layer: each layer's input (with a trailing 1) goes to ``inputs`` at ``in_off[i]``,
    its tanh (before the gain a_i) to ``tanhs`` at ``t_off[i]``; returns the outputs a_L tanh(...), a new
    array. Layer i's block [W_i | b_i] is row-major in ``params``."""
    n_layers = sizes.shape[0] - 1
    a0 = in_off[0]
    for j in range(sizes[0]):
        inputs[a0 + j] = x[j] * inv_scale[j]
    inputs[a0 + sizes[0]] = 1.0
    k = 0
    for i in range(n_layers):
        c, r = sizes[i], sizes[i + 1]
        a, t = in_off[i], t_off[i]
        for row in range(r):
            s = 0.0
            base = k + row * (c + 1)
            for col in range(c + 1):
                s += params[base + col] * inputs[a + col]
            tanhs[t + row] = math.tanh(s)
        k += r * (c + 1)
        if i < n_layers - 1:
            nxt, g = in_off[i + 1], gains[i]
            for row in range(r):
                inputs[nxt + row] = g * tanhs[t + row]
            inputs[nxt + r] = 1.0
    r, t, g = sizes[n_layers], t_off[n_layers - 1], gains[n_layers - 1]
    y = np.empty(r)
    for row in range(r):
        y[row] = g * tanhs[t + row]
    return y


@exact_jit(f"void({_V}, {_V}, {_I}, {_V}, {_V}, {_I}, {_V}, {_I}, {_V}, {_V}, {_V})")
def mlp_backward(params, dE_dy, sizes, gains, inputs, in_off, tanhs, t_off, grad, delta, delta_next):
    """dE/dw of every parameter into ``grad`` (same layout as ``params``) by back-propagation through the
    activations the last :func:`mlp_forward` left in ``inputs`` and ``tanhs``; ``delta`` and
    ``delta_next`` are scratch buffers of the widest layer's size."""
    n_layers = sizes.shape[0] - 1
    r_last = sizes[n_layers]
    for j in range(r_last):
        delta[j] = dE_dy[j]
    ends = params.shape[0]  # where the block of the layer being differentiated ends (the last first)
    for i in range(n_layers - 1, -1, -1):
        c, r = sizes[i], sizes[i + 1]
        a, t, g = in_off[i], t_off[i], gains[i]
        k = ends - r * (c + 1)
        for row in range(r):
            th = tanhs[t + row]
            d = delta[row] * g * (1.0 - th * th)
            delta[row] = d
            base = k + row * (c + 1)
            for col in range(c + 1):
                grad[base + col] = d * inputs[a + col]
        if i:
            for col in range(c):
                s = 0.0
                for row in range(r):
                    s += delta[row] * params[k + row * (c + 1) + col]
                delta_next[col] = s
            for col in range(c):
                delta[col] = delta_next[col]
        ends = k


@exact_jit(f"void({_V}, {_V}, {_I}, {_V}, {_V}, {_I}, float64[:, ::1])")
def mlp_input_jacobian(params, inv_scale, sizes, gains, tanhs, t_off, J):
    """dy/dx of eq. 9 from the tanh that the last :func:`mlp_forward` at x left in ``tanhs``, into J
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


@exact_jit(f"void({_V}, {_V}, float64)")
def descend(params, grad, rate):
    """params <- params - rate * grad, in place."""
    for i in range(params.shape[0]):
        params[i] -= rate * grad[i]


_RM = numba.types.Array(numba.float64, 2, "A", readonly=True)  # any layout; writable ones convert
_RV = numba.types.Array(numba.float64, 1, "A", readonly=True)


@exact_jit(numba.types.Tuple((numba.float64[::1], numba.boolean))(_RM, _RM, _RV, _RV, _RV, _RV, _RV, numba.boolean,
                                                           numba.float64))
def operational_space_torque(M_inv, J, h_hat, Jdot_qdot, F_act, F_c, tau_null, use_null, max_cond):
    """Eq. 4 with the null-space term (impedance_law.operational_space_torque says what it computes), for
    a 2 x m Jacobian. Returns (tau, ok); ok is False at a kinematic singularity (det of J M^-1 J^T at
    most (trace)^2 / max_cond), and tau is then zeros."""
    m = J.shape[1]
    MinvJT = np.zeros((m, 2))
    for i in range(m):
        for j in range(2):
            s = 0.0
            for k in range(m):
                s += M_inv[i, k] * J[j, k]
            MinvJT[i, j] = s
    a = b = c = d = 0.0
    for k in range(m):
        a += J[0, k] * MinvJT[k, 0]
        b += J[0, k] * MinvJT[k, 1]
        c += J[1, k] * MinvJT[k, 0]
        d += J[1, k] * MinvJT[k, 1]
    tau = np.zeros(m)
    det = a * d - b * c
    if det <= (a + d) ** 2 / max_cond:
        return tau, False
    # M_x = [[d, -b], [-c, a]] / det; Jbar^T = M_x MinvJT^T, (2, m)
    e0 = F_act[0] - Jdot_qdot[0]
    e1 = F_act[1] - Jdot_qdot[1]
    mx00, mx01, mx10, mx11 = d / det, -b / det, -c / det, a / det
    u0 = -F_c[0] + mx00 * e0 + mx01 * e1
    u1 = -F_c[1] + mx10 * e0 + mx11 * e1
    for k in range(m):
        hk = h_hat[k] - tau_null[k] if use_null else h_hat[k]
        u0 += (mx00 * MinvJT[k, 0] + mx01 * MinvJT[k, 1]) * hk
        u1 += (mx10 * MinvJT[k, 0] + mx11 * MinvJT[k, 1]) * hk
    for k in range(m):
        tau[k] = J[0, k] * u0 + J[1, k] * u1
        if use_null:
            tau[k] += tau_null[k]
    return tau, True


_M = "float64[:, ::1]"  # C-contiguous, writable matrices


@exact_jit(f"void({_V}, {_V}, {_M}, {_V}, {_V}, {_V}, {_V}, {_V}, {_V}, {_M}, {_M}, {_V}, {_M}, {_M}, {_V})")
def planar_dynamics(q, qdot, link, tool, friction, X, Xdot, Jdq, h, pts, J, scratch, M, Minv, col):
    """Kinematics of the tool point, M(theta) and h(theta, theta-dot) of eq. 1 for a planar chain of
    revolute joints about z (arm_model.ArmModel.dynamics says what each output is). ``link`` holds one row
    per joint: the joint's placement in its parent's frame (x, y, angle), then its body's mass, centre of
    mass (x, y) in the joint's frame and rotational inertia about z through the centre of mass; ``tool``
    is the tool point (x, y) in the last joint's frame. By Kane's equations: M = sum_i m_i Jc_i^T Jc_i +
    I_i Jw_i^T Jw_i, h = sum_i m_i Jc_i^T (Jc-dot theta-dot)_i + friction theta-dot (with theta-ddot = 0 no
    link accelerates angularly, and about z there is no gyroscopic term). Minv by Cholesky (M is symmetric
    positive definite). ``pts`` (m, 6): per joint its origin, the velocity and the acceleration of it at
    theta-ddot = 0; ``scratch`` (2 m) and ``col`` (m) are work buffers.

    Long: one pass down the chain and one Cholesky, in the order Kane's equations take them; split, each
    part would need the whole chain's per-link quantities passed to it."""
    m = q.shape[0]
    ox = oy = vx = vy = ax = ay = 0.0
    th = w = 0.0
    for i in range(m):
        c, s = math.cos(th), math.sin(th)
        rx = c * link[i, 0] - s * link[i, 1]
        ry = s * link[i, 0] + c * link[i, 1]
        # the joint's origin, its velocity and its acceleration (theta-ddot = 0) from the parent's
        ax += -w * w * rx
        ay += -w * w * ry
        vx += -w * ry
        vy += w * rx
        ox += rx
        oy += ry
        pts[i, 0], pts[i, 1], pts[i, 2], pts[i, 3], pts[i, 4], pts[i, 5] = ox, oy, vx, vy, ax, ay
        th += link[i, 2] + q[i]
        w += qdot[i]
    for a in range(m):
        h[a] = friction[a] * qdot[a]
        for b in range(m):
            M[a, b] = 0.0
    # each body's centre of mass (the Jacobian columns of joints 0..i), then the tool point's
    th = w = 0.0
    for i in range(m + 1):
        if i < m:
            th += link[i, 2] + q[i]
            w += qdot[i]
            px, py = link[i, 4], link[i, 5]
            k = i
        else:
            px, py = tool[0], tool[1]
            k = m - 1
        c, s = math.cos(th), math.sin(th)
        rx = c * px - s * py
        ry = s * px + c * py
        Px, Py = pts[k, 0] + rx, pts[k, 1] + ry
        Pax = pts[k, 4] - w * w * rx  # the point's acceleration at theta-ddot = 0
        Pay = pts[k, 5] - w * w * ry
        for j in range(k + 1):
            scratch[2 * j] = -(Py - pts[j, 1])
            scratch[2 * j + 1] = Px - pts[j, 0]
        if i < m:
            mass, izz = link[i, 3], link[i, 6]
            for a in range(k + 1):
                h[a] += mass * (scratch[2 * a] * Pax + scratch[2 * a + 1] * Pay)
                for b in range(k + 1):
                    M[a, b] += mass * (scratch[2 * a] * scratch[2 * b] + scratch[2 * a + 1] * scratch[2 * b + 1]) + izz
        else:
            X[0], X[1] = Px, Py
            Jdq[0], Jdq[1] = Pax, Pay
            for j in range(m):
                J[0, j] = scratch[2 * j]
                J[1, j] = scratch[2 * j + 1]
            Xdot[0] = Xdot[1] = 0.0
            for j in range(m):
                Xdot[0] += J[0, j] * qdot[j]
                Xdot[1] += J[1, j] * qdot[j]
    # Minv: M = L L^T (L in Minv's lower triangle, scratch), then each column of the inverse
    L = Minv
    for a in range(m):
        for b in range(a + 1):
            s = M[a, b]
            for k in range(b):
                s -= L[a, k] * L[b, k]
            if a == b:
                scratch[a] = math.sqrt(s) if s > 0.0 else math.nan
            else:
                L[a, b] = s / scratch[b]
        L[a, a] = scratch[a]
    # the inverse of L in place of its lower triangle, then Minv = L^-T L^-1
    for a in range(m):
        L[a, a] = 1.0 / L[a, a]
        for b in range(a):
            s = 0.0
            for k in range(b, a):
                s -= L[a, k] * L[k, b]
            L[a, b] = s * L[a, a]
    for a in range(m):
        for b in range(a + 1):  # (L^-T L^-1)[a, b] = sum_k Linv[k, a] Linv[k, b], k >= a
            s = 0.0
            for k in range(a, m):
                s += L[k, a] * L[k, b]
            col[b] = s
        for b in range(a + 1):  # into the upper triangle (L's diagonal a is no longer needed)
            Minv[b, a] = col[b]
    for a in range(m):
        for b in range(a):
            Minv[a, b] = Minv[b, a]

