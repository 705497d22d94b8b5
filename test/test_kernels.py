"""Tests of impedance_learning.core.kernels: each compiled pass against the numpy formula it replaces."""

import numpy as np
import pytest

from impedance_learning.core import kernels
from impedance_learning.core.networks import MLP, NetworkConfig


def make(sizes, hidden_gain, seed=0):
    return MLP(NetworkConfig(sizes, 3.0, tuple(np.linspace(0.5, 2.0, sizes[0])), hidden_gain=hidden_gain,
                             init_range=0.8), np.random.default_rng(seed))


def numpy_layers(net: MLP, x: np.ndarray):
    """Eq. 9 with numpy matrix products: each layer's input (with the trailing 1) and its tanh."""
    sizes = net.cfg.sizes
    inputs, tanhs, a, k = [], [], x / np.asarray(net.cfg.input_scale), 0
    for i in range(len(sizes) - 1):
        c, r = sizes[i], sizes[i + 1]
        Wb = net.params[k:k + r * (c + 1)].reshape(r, c + 1)
        k += r * (c + 1)
        inputs.append(np.append(a, 1.0))
        tanhs.append(np.tanh(Wb @ inputs[-1]))
        a = net._gains[i] * tanhs[-1]
    return inputs, tanhs, a


NETS = [((3, 5, 2), 1.0), ((8, 20, 20, 4), 1.0), ((8, 20, 20, 4), 1.3), ((4, 2), 1.0)]


@pytest.mark.parametrize("sizes, hidden_gain", NETS)
def test_forward_equals_numpy_matrix_products(sizes, hidden_gain):
    """mlp_forward's outputs equal eq. 9 computed with numpy products to 1e-14 (relative to the largest)."""
    net = make(sizes, hidden_gain)
    x = np.random.default_rng(1).normal(size=sizes[0])
    _, _, expected = numpy_layers(net, x)
    y = net.forward(x)
    assert np.max(np.abs(y - expected)) <= 1e-14 * np.max(np.abs(expected))


@pytest.mark.parametrize("sizes, hidden_gain", NETS)
def test_backward_equals_numpy_back_propagation(sizes, hidden_gain):
    """mlp_backward's dE/dw equals back-propagation with numpy outer products to 1e-14 (relative)."""
    net = make(sizes, hidden_gain)
    rng = np.random.default_rng(2)
    x, dE_dy = rng.normal(size=sizes[0]), rng.normal(size=sizes[-1])
    inputs, tanhs, _ = numpy_layers(net, x)
    blocks, delta, k_end = [], dE_dy, net.n_params
    for i in range(len(sizes) - 2, -1, -1):
        c, r = sizes[i], sizes[i + 1]
        delta = delta * net._gains[i] * (1.0 - tanhs[i] ** 2)
        blocks.insert(0, np.outer(delta, inputs[i]).ravel())
        W = net.params[k_end - r * (c + 1):k_end].reshape(r, c + 1)[:, :-1]
        k_end -= r * (c + 1)
        delta = delta @ W
    expected = np.concatenate(blocks)
    net.forward(x)
    grad = net.gradient(dE_dy)
    assert np.max(np.abs(grad - expected)) <= 1e-14 * np.max(np.abs(expected))


def test_descend_subtracts_rate_times_the_gradient():
    """descend: w <- w - rate * dE/dw, exactly."""
    net = make((3, 5, 2), 1.3)
    x, g = np.array([0.1, -0.4, 0.7]), np.array([0.3, -1.1])
    net.forward(x)
    p0, grad = net.params.copy(), net.gradient(g).copy()
    net.descend(g, 0.25)
    assert np.array_equal(net.params, p0 - 0.25 * grad)


def numpy_torque(M, J, h, Jdq, F_act, F_c, tau0):
    """Eq. 4 with the null-space term, written with numpy inverses (impedance_law's docstring)."""
    Minv = np.linalg.inv(M)
    M_x = np.linalg.inv(J @ Minv @ J.T)
    Jbar_T = M_x @ J @ Minv
    if tau0 is None:
        return J.T @ (Jbar_T @ h - F_c + M_x @ (F_act - Jdq))
    return J.T @ (Jbar_T @ (h - tau0) - F_c + M_x @ (F_act - Jdq)) + tau0


def random_arm_terms(seed):
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(4, 4))
    M = A @ A.T + 4 * np.eye(4)
    J = rng.normal(size=(2, 4))
    h, tau0 = rng.normal(size=4), rng.normal(size=4)
    Jdq, F_act, F_c = rng.normal(size=2), rng.normal(size=2), rng.normal(size=2)
    return M, J, h, Jdq, F_act, F_c, tau0


@pytest.mark.parametrize("null_space", [True, False])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_torque_equals_the_matrix_formula(seed, null_space):
    """operational_space_torque equals eq. 4 written with numpy inverses to 1e-12 (relative), with and
    without the null-space term."""
    M, J, h, Jdq, F_act, F_c, tau0 = random_arm_terms(seed)
    tau0 = tau0 if null_space else None
    expected = numpy_torque(M, J, h, Jdq, F_act, F_c, tau0)
    tau, ok = kernels.operational_space_torque(np.linalg.inv(M), J, h, Jdq, F_act, F_c,
                                               h if tau0 is None else tau0, null_space, 1e8)
    assert ok
    assert np.max(np.abs(tau - expected)) <= 1e-12 * np.max(np.abs(expected))


def test_torque_takes_column_major_and_read_only_arrays():
    """Pinocchio's matrices come column-major and messages' vectors read-only: same torque, to the bit."""
    M, J, h, Jdq, F_act, F_c, tau0 = random_arm_terms(3)
    Minv = np.linalg.inv(M)
    a = kernels.operational_space_torque(Minv, J, h, Jdq, F_act, F_c, tau0, True, 1e8)[0]
    F_ro = np.frombuffer(F_c.tobytes())
    assert not F_ro.flags.writeable
    b = kernels.operational_space_torque(np.asfortranarray(Minv), np.asfortranarray(J), h, Jdq, F_act, F_ro,
                                         tau0, True, 1e8)[0]
    assert np.array_equal(a, b)


def test_torque_at_a_singularity_is_not_ok():
    """A rank-1 Jacobian (J M^-1 J^T singular) gives ok = False, not a huge torque."""
    M, J, h, Jdq, F_act, F_c, tau0 = random_arm_terms(4)
    J[1] = 2.0 * J[0]
    _, ok = kernels.operational_space_torque(np.linalg.inv(M), J, h, Jdq, F_act, F_c, tau0, True, 1e8)
    assert not ok


def test_a_kernel_refuses_another_type_instead_of_compiling_mid_run():
    """Compiled once for their signatures: a float32 argument is a TypeError, and nothing is compiled."""
    net = make((3, 5, 2), 1.0)
    with pytest.raises(TypeError):
        kernels.mlp_forward(net.params.astype(np.float32), np.zeros(3), net._inv_scale, net._sizes, net._gains,
                            net._inputs, net._in_off, net._tanhs, net._t_off)
    assert len(kernels.mlp_forward.signatures) == 1
