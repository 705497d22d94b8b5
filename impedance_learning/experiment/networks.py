"""The four networks of section 5 (PCN, VCN, FCN, EIN; the crank task has its own EIN): their structure,
input scales and output gains, and their initial weights from a seed.

Every role that uses a network (the controller, the learner, env_id) builds it from the same seed and gets
the same initial weights: the five parameter vectors are drawn in a fixed order from one generator
(:data:`ORDER`), and a role builds networks only for the names it uses.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from impedance_learning.core.networks import MLP, NetworkConfig, initial_parameters
from impedance_learning.core.settings import setting

# Input scales: typical magnitudes of the inputs, so the networks see O(1) values.
PV_SCALE = (0.1, 0.1, 0.2, 0.2, 0.01, 0.01, 0.05, 0.05)  # X - c [m], X-dot [m/s], dX [m], dX-dot [m/s]
F_SCALE = PV_SCALE + (10.0, 10.0)  # + F_c [N]
EIN_SCALE = (10.0, 10.0, 0.1, 0.1, 0.2, 0.2, 2.0, 2.0)  # F_c [N], X [m], X-dot [m/s], X-ddot [m/s^2]

ORDER = ("pcn", "vcn", "fcn", "ein", "ein_crank")  # the order in which initial weights are drawn
LEARNER_NETWORKS = ("pcn", "vcn", "fcn")  # trained by the learner
ENV_NETWORKS = ("ein", "ein_crank")  # trained by env_id


@dataclass(frozen=True)
class NetworkGains:
    """The a_i of eq. 9 and the initial weights' range (section 5.1.1); scenario section ``networks``."""

    pv_output_gain: float = setting(100.0, "PCN/VCN output limit a_i ('within -100 to 100', section 5.1.1)",
                                    above=0.0)
    f_output_gain: float = setting(1.0, "FCN output limit a_i (not printed)", "1/kg", above=0.0)
    ein_output_gain: float = setting(20.0, "surface EIN output limit (F_cn, eq. 23; not printed)", "N", above=0.0)
    ein_crank_output_gain: float = setting(0.005, "crank EIN output limit (X_cn, eq. 47; not printed)", "m",
                                           above=0.0)
    hidden_gain: float = setting(1.0, "hidden units' a_i", above=0.0)
    pv_input_scale: float = setting(1.0, "PCN/VCN input scales (PV_SCALE, not printed) times this", above=0.0)
    f_input_scale: float = setting(1.0, "FCN input scales (F_SCALE, not printed) times this", above=0.0)
    ein_input_scale: float = setting(1.0, "both EINs' input scales (EIN_SCALE, not printed) times this", above=0.0)
    init_range: float = setting(0.01, "initial |w| below this (section 5.1.1)", above=0.0)


def network_configs(gains: NetworkGains) -> dict[str, NetworkConfig]:
    """Structure of each network (section 5): PCN/VCN 8-20-20-4, FCN 10-20-20-4, EINs 8-20-20-2."""
    common = dict(hidden_gain=gains.hidden_gain, init_range=gains.init_range)
    pv, f, e = (tuple(gain * x for x in scale) for gain, scale in ((gains.pv_input_scale, PV_SCALE),
                                                                   (gains.f_input_scale, F_SCALE),
                                                                   (gains.ein_input_scale, EIN_SCALE)))
    return {
        "pcn": NetworkConfig((8, 20, 20, 4), gains.pv_output_gain, pv, **common),
        "vcn": NetworkConfig((8, 20, 20, 4), gains.pv_output_gain, pv, **common),
        "fcn": NetworkConfig((10, 20, 20, 4), gains.f_output_gain, f, **common),
        "ein": NetworkConfig((8, 20, 20, 2), gains.ein_output_gain, e, **common),
        "ein_crank": NetworkConfig((8, 20, 20, 2), gains.ein_crank_output_gain, e, **common),
    }


def initial_networks(gains: NetworkGains, seed: int, names=ORDER) -> dict[str, MLP]:
    """The networks named, at their initial weights for ``seed`` (the same for every role)."""
    configs = network_configs(gains)
    rng = np.random.default_rng(seed)
    drawn = {name: initial_parameters(configs[name], rng) for name in ORDER}
    return {name: MLP(configs[name], params=drawn[name]) for name in names}


def copy_network(net: MLP) -> MLP:
    """A second network of the same structure and parameters (the controller's copy)."""
    return MLP(net.cfg, params=net.params)
