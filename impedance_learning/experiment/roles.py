"""One builder per role of the cell, from a scenario: the simulator, the controller side, the learner and
env_id. Each builds what its role uses and nothing else; the in-process runner (runner.py) composes all
four, and each node of the graph builds its own.

The networks a role uses are built from the scenario's seed (networks.py), so that the controller's copies
and the learners' networks start equal wherever they are built; the in-process runner may hand one set of
networks to several roles instead.
"""

from __future__ import annotations

import numpy as np

from impedance_learning.core.arm_model import ArmModel
from impedance_learning.core.controller import ImpedanceController
from impedance_learning.core.crank import CrankCenterEstimator
from impedance_learning.core.environment_model import SurfaceEnvironmentModel
from impedance_learning.core.learner import EnvironmentLearner, Learner
from impedance_learning.core.networks import MLP
from sim_node.physics import ArmSimulator

from .networks import ENV_NETWORKS, LEARNER_NETWORKS, ORDER, copy_network, initial_networks
from .program import ControllerSide
from .scenario import Scenario


def start_posture(model: ArmModel, sc: Scenario) -> np.ndarray:
    """The joint angles that put the end point at the circle's start, found from ``q_guess`` (the
    kinematics are the same in every model of the arm: the model error is in its masses)."""
    return model.inverse_kinematics(sc.circle(0.0).X, np.asarray(sc.cell.q_guess, dtype=float))


def build_simulator(sc: Scenario) -> ArmSimulator:
    """The true arm (the URDF, no model error) at the start posture, with the scenario's surface and crank."""
    arm = ArmModel(sc.urdf)
    return ArmSimulator(arm, start_posture(arm, sc), sc.dt, sc.surface, sc.true_crank)


def build_controller_side(sc: Scenario, networks: dict[str, MLP] | None = None) -> ControllerSide:
    """The controller side (the program's objects): the controller's own arm model (with the scenario's
    model error), its PCN, VCN, FCN and EINs (``networks``, or its own at the seed's initial weights),
    the given surface model, the crank estimator."""
    nets = networks if networks is not None else initial_networks(sc.networks, sc.seed, ORDER)
    model = ArmModel(sc.urdf, sc.model_error)
    center = np.asarray(sc.circle.center, dtype=float)
    surface_model = SurfaceEnvironmentModel(sc.surface_model.environment(), nets["ein"],
                                            sc.controller.contact_threshold, center)
    controller = ImpedanceController(model, sc.controller, sc.rates, sc.dt, nets["pcn"], nets["vcn"], nets["fcn"],
                                     surface_model, center, start_posture(model, sc))
    # (the networks are at their initial weights now: frozen copies give the metrics E_e without EIN learning)
    controller.initial_ein, controller.initial_ein_crank = copy_network(nets["ein"]), copy_network(nets["ein_crank"])
    crank = sc.true_crank  # (metrics and the approach only: the controller estimates it)
    return ControllerSide(
        controller=controller, estimator=CrankCenterEstimator(sc.estimation), circle=sc.circle,
        crank_handle=crank.handle(), program=sc.program, crank_model=sc.crank_model,
        x_switch=sc.surface.x_switch, y_surface=sc.surface.y_surface, ein_crank=nets["ein_crank"], varied_start=sc.varied_start,
        draws=np.random.default_rng((sc.seed, sc.varied_start.seed)),
        truth={"center": np.asarray(crank.center, dtype=float), "radius": crank.radius})


def build_learner(sc: Scenario, networks: dict[str, MLP] | None = None) -> Learner:
    """The learner's PCN, VCN and FCN learning (eqs. 14-20, 28-30)."""
    nets = networks if networks is not None else initial_networks(sc.networks, sc.seed, LEARNER_NETWORKS)
    return Learner(sc.rates, sc.dt, nets["pcn"], nets["vcn"], nets["fcn"], sc.learner)


def build_env_learner(sc: Scenario, networks: dict[str, MLP] | None = None) -> EnvironmentLearner:
    """env_id's EIN learning (eqs. 24-26, 49-51); the grasp (eqs. 52-53) is added when the crank starts."""
    nets = networks if networks is not None else initial_networks(sc.networks, sc.seed, ENV_NETWORKS)
    return EnvironmentLearner(sc.rates, nets["ein"], nets["ein_crank"])
