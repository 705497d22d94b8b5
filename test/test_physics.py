"""Tests of sim_node.physics and sim_node.environments."""

from pathlib import Path

import numpy as np
import pytest

from impedance_learning.core.arm_model import ArmModel
from sim_node.environments import Crank, CrankConfig, SurfaceConfig, surface_force
from sim_node.physics import ArmSimulator, EnvironmentKind

URDF = Path(__file__).resolve().parents[1] / "config" / "arm.urdf"


class FrictionlessArm(ArmModel):
    """The URDF arm with its joint friction removed (for energy conservation)."""

    def __init__(self):
        super().__init__(URDF)
        self.friction = np.zeros(self.n_joints)


def test_energy_of_unactuated_undamped_arm_is_conserved():
    """Kinetic energy drifts by less than 0.5 % over 5 s at dt = 1 ms (semi-implicit Euler)."""
    arm = FrictionlessArm()
    sim = ArmSimulator(arm, np.array([0.3, 0.5, -0.4, 0.8]), 1e-3)
    sim.qdot[:] = [1.0, -0.5, 0.8, -1.2]
    E0 = arm.kinetic_energy(sim.q, sim.qdot)
    worst = 0.0
    for _ in range(5000):
        sim.step(np.zeros(4))
        worst = max(worst, abs(arm.kinetic_energy(sim.q, sim.qdot) - E0) / E0)
    assert worst < 5e-3


def test_torque_is_clipped_to_effort_limits():
    """A command above the URDF effort limit is applied clipped and counted."""
    arm = ArmModel(URDF)
    sim = ArmSimulator(arm, np.zeros(4))
    state = sim.step(np.array([1e4, 0.0, 0.0, -1e4]))
    assert state.tau[0] == arm.effort_limit[0] and state.tau[3] == -arm.effort_limit[3]
    assert sim.saturations == 1


def test_surface_pushes_up_only_when_penetrated():
    """Above the plane F_c = 0; below it F_cy > 0 and F_cx = 0 (eqs. 22, 35)."""
    cfg = SurfaceConfig()
    f, _ = surface_force(cfg, np.array([-0.15, cfg.y_surface + 1e-3]), np.zeros(2))
    assert np.all(f == 0)
    for x in (-0.15, -0.05):
        f, A = surface_force(cfg, np.array([x, cfg.y_surface - 1e-3]), np.zeros(2))
        assert f[1] > 0 and f[0] == 0 and A[1, 1] < 0


def test_surface_force_is_continuous_at_the_plane():
    """At 0.1 um penetration |F| < 1e-2 N: at rest on the linear side (eq. 22's B dy-dot jumps at impact,
    as a Kelvin-Voigt contact does), and even at 0.3 m/s approach on the nonlinear side (eq. 35)."""
    cfg = SurfaceConfig()
    f, _ = surface_force(cfg, np.array([-0.15, cfg.y_surface - 1e-7]), np.zeros(2))
    assert abs(f[1]) < 1e-2
    f, _ = surface_force(cfg, np.array([-0.05, cfg.y_surface - 1e-7]), np.array([0.0, -0.3]))
    assert abs(f[1]) < 1e-2


def test_surface_switches_model_at_x_switch():
    """At 1 mm penetration the linear side gives K dy = 10 N and the nonlinear side K_cy dy^2 = 1 N."""
    cfg = SurfaceConfig()
    lin, _ = surface_force(cfg, np.array([cfg.x_switch - 1e-6, cfg.y_surface - 1e-3]), np.zeros(2))
    nl, _ = surface_force(cfg, np.array([cfg.x_switch + 1e-6, cfg.y_surface - 1e-3]), np.zeros(2))
    assert lin[1] == pytest.approx(10.0, rel=1e-9) and nl[1] == pytest.approx(1.0, rel=1e-9)


def test_surface_never_pulls():
    """A fast withdrawal (large dy-dot < 0) gives zero, not negative, elastic-viscous force."""
    cfg = SurfaceConfig()
    f, _ = surface_force(cfg, np.array([-0.15, cfg.y_surface - 1e-4]), np.array([0.0, 1.0]))
    assert f[1] == 0.0


@pytest.mark.parametrize("dt, rel", [(1e-3, 4e-3), (1e-4, 4e-4)])
def test_crank_free_decay_follows_eq_46(dt, rel):
    """With no grasp force, phi-dot decays as exp(-B/I t): after 0.5 s within 4e-3 relative at the cell's
    step of 1 ms (3.5e-3 measured), within 4e-4 at 0.1 ms: the integration's error falls with the step,
    first order."""
    crank = Crank(CrankConfig())
    crank.phidot = 2.0
    for _ in range(round(0.5 / dt)):
        crank.step(np.zeros(2), dt)
    expected = 2.0 * np.exp(-0.5 / 0.133 * 0.5)
    assert crank.phidot == pytest.approx(expected, rel=rel)


def test_crank_handle_stays_on_circle_and_arm_is_held():
    """After grasping, the simulated end-point stays within 5 mm of the handle under zero torque."""
    arm = ArmModel(URDF)
    cfg = CrankConfig()
    handle = np.array(cfg.center) + cfg.radius * np.array([np.cos(cfg.phi0), np.sin(cfg.phi0)])
    q0 = arm.inverse_kinematics(handle, np.array([1.2, 0.6, 0.6, 0.6]))
    sim = ArmSimulator(arm, q0, crank=cfg)
    sim.set_environment(EnvironmentKind.CRANK)
    for _ in range(1000):
        sim.step(np.array([0.5, 0.0, 0.0, 0.0]))
    Xc, _ = sim.crank.handle()
    assert np.hypot(*(Xc - sim.end_point()[0])) < 5e-3
    assert abs(np.hypot(*(Xc - np.array(cfg.center))) - cfg.radius) < 1e-12


def test_a_step_that_would_go_non_finite_raises_and_leaves_the_state():
    """SimulationError, and q, q-dot, the step count and time exactly as before the step."""
    import numpy as np
    import pytest

    from impedance_learning.share import config_dir
    from impedance_learning.core.arm_model import ArmModel
    from impedance_learning.core.errors import SimulationError
    from sim_node.physics import ArmSimulator

    arm = ArmModel(config_dir() / "arm.urdf")
    sim = ArmSimulator(arm, np.array([1.2, 0.6, 0.6, 0.6]), 0.001)
    sim.step(np.ones(4))  # (moving: the next state's dynamics are computed anew)
    before = (sim.q.copy(), sim.qdot.copy(), sim.steps, sim.t)
    real = arm.dynamics
    arm.dynamics = lambda q, qdot: real(q, qdot)._replace(Minv=np.full((4, 4), np.nan))  # a diverged model
    with pytest.raises(SimulationError, match="non-finite"):
        sim.step(np.zeros(4))
    assert np.array_equal(sim.q, before[0]) and np.array_equal(sim.qdot, before[1])
    assert (sim.steps, sim.t) == before[2:]


def test_the_dynamics_are_computed_once_per_state_and_follow_every_change_of_it():
    """ArmSimulator.end_point equals ArmModel.tool_state at every state: after steps, in every environment,
    and after q or q-dot is changed in place (a reset); the arm's dynamics behind it are computed once per
    state; its arrays are read-only (they are shared)."""
    arm = ArmModel(URDF)
    sim = ArmSimulator(arm, np.array([0.3, 0.5, -0.4, 0.8]), 1e-3)
    calls = []
    orig, real = arm.tool_state, arm.dynamics
    arm.dynamics = lambda q, qd: (calls.append(1), real(q, qd))[1]

    def check():
        X, V = sim.end_point()
        Xt, Vt = orig(sim.q, sim.qdot)
        assert np.array_equal(X, Xt) and np.array_equal(V, Vt)
        assert not X.flags.writeable and not V.flags.writeable

    for kind in (EnvironmentKind.FREE, EnvironmentKind.SURFACE, EnvironmentKind.CRANK):
        sim.set_environment(kind)
        for _ in range(20):
            check()
            sim.step(np.array([0.2, -0.1, 0.05, 0.0]))
    n = len(calls)
    sim.end_point()
    sim.end_point()
    assert len(calls) == n + 1  # a second call at the same state computes nothing
    sim.qdot[:] = [0.1, 0.2, 0.3, 0.4]  # in place, as ~/reset does
    check()
    sim.q[0] += 0.01
    check()
