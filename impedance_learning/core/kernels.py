"""Compiled kernels of the per-step arithmetic: the networks' forward and backward passes (eq. 9 and
back-propagation) and the operational-space torque of eq. 4.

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

def _jit(signature):
    """Compiled for exactly ``signature`` when this module is imported (or loaded from the cache): no
    compilation in the middle of a run, and an argument of another type or layout is a TypeError."""
    return numba.njit(signature, cache=True, nogil=True, fastmath=False, boundscheck=False)


_V, _I = "float64[::1]", "int64[::1]"  # C-contiguous, writable vectors


@_jit(f"{_V}({_V}, {_V}, {_V}, {_I}, {_V}, {_V}, {_I}, {_V}, {_I})")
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


@_jit(f"void({_V}, {_V}, {_I}, {_V}, {_V}, {_I}, {_V}, {_I}, {_V}, {_V}, {_V})")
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


@_jit(f"void({_V}, {_V}, float64)")
def descend(params, grad, rate):
    """params <- params - rate * grad, in place."""
    for i in range(params.shape[0]):
        params[i] -= rate * grad[i]


_RM = numba.types.Array(numba.float64, 2, "A", readonly=True)  # any layout; writable ones convert
_RV = numba.types.Array(numba.float64, 1, "A", readonly=True)


@_jit(numba.types.Tuple((numba.float64[::1], numba.boolean))(_RM, _RM, _RV, _RV, _RV, _RV, _RV, numba.boolean,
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
