"""Tests of impedance_learning.core.networks."""

import numpy as np
import pytest

from impedance_learning.core.errors import CheckpointError, ConfigError, InputError
from impedance_learning.core.networks import MLP, NetworkConfig


def make(sizes=(8, 20, 20, 4), gain=100.0, init=0.01, seed=0, hidden_gain=1.3):
    return MLP(NetworkConfig(sizes, gain, (0.5,) * sizes[0], hidden_gain=hidden_gain, init_range=init),
               np.random.default_rng(seed))


@pytest.mark.parametrize("hidden_gain", [1.0, 1.3])
def test_gradient_matches_finite_differences(hidden_gain):
    """Back-propagated dE/dw equals central finite differences of E = g . y (rel. error < 1e-6)."""
    net = make(init=0.5, hidden_gain=hidden_gain)
    rng = np.random.default_rng(1)
    x, g = rng.normal(size=8), rng.normal(size=4)
    net.forward(x)
    grad = net.gradient(g).copy()
    p0 = net.params.copy()
    num = np.empty_like(p0)
    eps = 1e-6
    for i in range(p0.size):
        net.params[:] = p0
        net.params[i] += eps
        up = net.forward(x) @ g
        net.params[:] = p0
        net.params[i] -= eps
        num[i] = (up - net.forward(x) @ g) / (2 * eps)
    net.params[:] = p0
    assert np.max(np.abs(num - grad)) <= 1e-6 * np.max(np.abs(grad))


def test_initial_weights_within_range():
    """Initial |w| < 0.01 (section 5.1.1)."""
    net = make()
    assert np.all(np.abs(net.params) < 0.01)


def test_outputs_bounded_by_output_gain():
    """Outputs never exceed a_i of eq. 9, even for huge inputs."""
    net = make(init=5.0)
    y = net.forward(np.full(8, 1e6))
    assert np.all(np.abs(y) <= 100.0)


def test_descend_lowers_a_quadratic_loss():
    """Repeated descent on E = 1/2 |y - y*|^2 brings y within 1e-3 of y*."""
    net = make(sizes=(3, 10, 2), gain=2.0, init=0.3)
    x, target = np.array([0.3, -0.2, 0.1]), np.array([0.5, -0.7])
    for _ in range(3000):
        y = net.forward(x)
        net.descend(y - target, 0.05)
    assert np.allclose(net.forward(x), target, atol=1e-3)


def test_save_load_roundtrip(tmp_path):
    """A saved network loads into a fresh one with identical outputs."""
    a, b = make(seed=1, init=0.5), make(seed=2, init=0.5)
    a.save(tmp_path / "pcn.npz")
    b.load(tmp_path / "pcn.npz")
    x = np.linspace(-1, 1, 8)
    assert np.array_equal(a.forward(x), b.forward(x))


def test_load_refuses_other_structure(tmp_path):
    """Loading a checkpoint of another shape raises CheckpointError."""
    make(sizes=(10, 20, 20, 4)).save(tmp_path / "fcn.npz")
    with pytest.raises(CheckpointError):
        make().load(tmp_path / "fcn.npz")


def test_config_rejects_wrong_input_scale_length():
    """A NetworkConfig whose input_scale does not match the input layer names the field."""
    with pytest.raises(ConfigError, match="input_scale"):
        NetworkConfig((8, 4), 1.0, (1.0,) * 7)


def test_forward_refuses_an_input_of_the_wrong_length():
    """The compiled pass does not check bounds, so forward does: 7 inputs for 8 is an InputError."""
    with pytest.raises(InputError, match="expected 8 inputs"):
        make().forward(np.zeros(7))


def test_forward_takes_a_read_only_input():
    """An input decoded from a message (a read-only array) gives the same outputs as a writable copy."""
    net, x = make(init=0.5), np.linspace(-1, 1, 8)
    ro = np.frombuffer(x.tobytes())
    assert not ro.flags.writeable
    assert np.array_equal(net.forward(ro), net.forward(x.copy()))


def test_each_networks_input_scales_follow_their_scenario_factor():
    """experiment.networks: networks.pv_input_scale, f_input_scale, ein_input_scale multiply the input scales
    of PCN/VCN, FCN and both EINs (the unprinted table's variants); 1 keeps the fixed scales exactly."""
    from impedance_learning.experiment.networks import EIN_SCALE, F_SCALE, PV_SCALE, NetworkGains, network_configs

    base = network_configs(NetworkGains())
    assert base["pcn"].input_scale == PV_SCALE and base["fcn"].input_scale == F_SCALE
    assert base["ein"].input_scale == base["ein_crank"].input_scale == EIN_SCALE
    scaled = network_configs(NetworkGains(pv_input_scale=3.0, f_input_scale=0.5, ein_input_scale=2.0))
    for name, factor, scale in (("pcn", 3.0, PV_SCALE), ("vcn", 3.0, PV_SCALE), ("fcn", 0.5, F_SCALE),
                                ("ein", 2.0, EIN_SCALE), ("ein_crank", 2.0, EIN_SCALE)):
        assert scaled[name].input_scale == pytest.approx([factor * x for x in scale], rel=1e-15), name
