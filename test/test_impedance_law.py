"""Tests of impedance_learning.core.impedance_law against the simulator: the torque of eq. 4, computed from
the controller's model, applied by the simulator (its own integrator and ABA dynamics, sim_node/physics.py)
for one step, gives the end-point acceleration of eq. 5. The joint acceleration is read off the
simulator's step, qddot = (qdot(k+1) - qdot(k)) / dt, exact to rounding."""

from pathlib import Path

import numpy as np
import pytest

from impedance_learning.core.arm_model import ArmModel
from impedance_learning.core.errors import SingularityError
from impedance_learning.core import impedance_law
from impedance_learning.core.impedance_law import operational_space_torque, null_space_posture, rotation
from sim_node.environments import CrankConfig
from sim_node.physics import ArmSimulator

import oracles

URDF = Path(__file__).resolve().parents[1] / "config" / "arm.urdf"


def impedance_force(O_p, O_v, O_f, dX, dXdot, Xd_ddot, force_error, R=None):
    """impedance_law.impedance_force as an array; None: no force loop, the world frame."""
    return np.array(impedance_law.impedance_force(O_p, O_v, np.zeros((2, 2)) if O_f is None else O_f, dX, dXdot,
                                                  Xd_ddot, np.zeros(2) if force_error is None else force_error,
                                                  np.eye(2) if R is None else R))


def passive_gain(O, fallback):
    """impedance_law.passive_gain as (the matrix rendered, "" / "shifted" / "fallback")."""
    out, kept = np.empty((2, 2)), np.array(fallback, dtype=float)
    what = impedance_law.passive_gain(np.asarray(O, dtype=float), kept, out)
    assert np.array_equal(kept, out)  # the rendered matrix is the next fallback
    return out, ("", "shifted", "fallback")[what]
Q0 = np.array([0.57, 0.68, 1.07, 1.05])


DT = 1e-3


def simulated_end_point_acceleration(sim: ArmSimulator, model: ArmModel, tau: np.ndarray) -> np.ndarray:
    """X-ddot = J qddot + J-dot qdot at the simulator's state, with qddot from one step of the simulator."""
    q, qd = sim.q.copy(), sim.qdot.copy()
    sim.step(tau)
    qddot = (sim.qdot - qd) / DT
    kin = model.kinematics(q, qd)
    return kin.J @ qddot + kin.Jdot_qdot


def end_point_acceleration(tau_null_fn, F_act):
    """Eq. 4 from an exact model of the arm, applied by the simulator to a moving arm."""
    model = ArmModel(URDF)
    sim = ArmSimulator(ArmModel(URDF), Q0.copy(), DT)
    sim.qdot[:] = [0.3, -0.2, 0.4, 0.1]
    q, qd = sim.q.copy(), sim.qdot.copy()
    kin = model.kinematics(q, qd)
    M, h = model.mass_matrix(q), model.nonlinear_terms(q, qd)
    tau = operational_space_torque(M, h, kin.J, kin.Jdot_qdot, F_act, np.zeros(2), tau_null_fn(q, qd, h))
    return simulated_end_point_acceleration(sim, model, tau)


def test_exact_model_gives_xddot_equal_f_act():
    """With M-hat = M, h-hat = h, eq. 4 yields X-ddot = F_act (eq. 5) to 1e-9."""
    F_act = np.array([0.7, -1.3])
    a = end_point_acceleration(lambda q, qd, h: None, F_act)
    assert np.allclose(a, F_act, atol=1e-9)


def test_null_space_term_leaves_end_point_dynamics_unchanged():
    """Adding a large null-space torque does not change X-ddot (1e-9)."""
    F_act = np.array([0.7, -1.3])
    a = end_point_acceleration(
        lambda q, qd, h: null_space_posture(q, qd, Q0 + 0.5, h, 50.0, 10.0) + np.array([5.0, -3.0, 2.0, 7.0]),
        F_act)
    assert np.allclose(a, F_act, atol=1e-9)


def test_exact_model_cancels_contact_force():
    """The -J^T F_c term of eq. 4 cancels the environment's force: held by the simulator's crank grasp
    (a spring-damper to a handle 5 cm away, F_c of tens of N), X-ddot = F_act with F_c measured."""
    model = ArmModel(URDF)
    X = model.position(Q0)
    handle = X + np.array([0.03, 0.04])
    crank = CrankConfig(center=tuple(handle - [0.2, 0.0]), radius=0.2, phi0_deg=0.0, K_grasp=800.0, B_grasp=5.0)
    sim = ArmSimulator(ArmModel(URDF), Q0.copy(), DT, crank=crank)
    sim.set_environment("crank")
    q, qd = sim.q.copy(), sim.qdot.copy()
    F_c = sim.crank.force(*sim.end_point())  # what the force sensor reads during the step
    assert np.linalg.norm(F_c) > 30.0
    F_act = np.array([0.2, 0.1])
    kin = model.kinematics(q, qd)
    tau = operational_space_torque(model.mass_matrix(q), model.nonlinear_terms(q, qd), kin.J, kin.Jdot_qdot,
                                   F_act, F_c)
    assert np.allclose(simulated_end_point_acceleration(sim, model, tau), F_act, atol=1e-9)
    assert np.array_equal(sim.state().F_c, F_c)


def test_impedance_force_signs():
    """Positive gains drive X towards X_d (dX = X_d - X); a force above F_d accelerates away (eq. 8)."""
    I = np.eye(2)
    F = impedance_force(10 * I, 0 * I, None, np.array([0.01, 0.0]), np.zeros(2), np.zeros(2), None)
    assert F[0] > 0
    F = impedance_force(0 * I, 0 * I, 0.5 * I, np.zeros(2), np.zeros(2), np.zeros(2), np.array([0.0, -2.0]))
    assert F[1] == pytest.approx(1.0)


def test_rotated_law_equals_world_law_for_isotropic_gains():
    """With gains k I the rotation of eq. 44 changes nothing (1e-12)."""
    I = np.eye(2)
    args = (3 * I, 2 * I, None, np.array([0.01, -0.02]), np.array([0.1, 0.0]), np.array([0.0, 1.0]), None)
    assert np.allclose(impedance_force(*args), impedance_force(*args, R=rotation(0.7)), atol=1e-12)


def test_singular_posture_raises():
    """A stretched arm (all joints 0) is singular for the x-y task: SingularityError."""
    model = ArmModel(URDF)
    q = np.zeros(4)
    kin = model.kinematics(q, np.zeros(4))
    with pytest.raises(SingularityError):
        operational_space_torque(model.mass_matrix(q), np.zeros(4), kin.J, kin.Jdot_qdot, np.zeros(2),
                                 np.zeros(2))


def test_passive_gain_keeps_a_passive_matrix():
    """A gain whose symmetric part is positive semi-definite is rendered unchanged, even if asymmetric."""
    O = np.array([[7.24, -1.02], [-1.14, 14.24]])
    out, what = passive_gain(O, np.zeros((2, 2)))
    assert what == "" and np.array_equal(out, O)


def test_passive_gain_shifts_an_active_matrix_by_its_smallest_eigenvalue():
    """A symmetric part with eigenvalue -0.3: shifted by 0.3 I, so x^T O x >= 0 for every x (to 1e-12),
    and its smallest eigenvalue is then 0."""
    rng = np.random.default_rng(0)
    O = np.array([[0.2, 0.9], [0.1, 0.4]])  # symmetric part [[0.2, 0.5], [0.5, 0.4]]: eigenvalues -0.21, 0.81
    out, what = passive_gain(O, np.zeros((2, 2)))
    sym = 0.5 * (out + out.T)
    assert what == "shifted"
    assert np.linalg.eigvalsh(sym)[0] == pytest.approx(0.0, abs=1e-12)
    x = rng.normal(size=(1000, 2))
    assert np.all(np.einsum("ni,ij,nj->n", x, out, x) >= -1e-12)
    assert np.allclose(out - O, (out[0, 0] - O[0, 0]) * np.eye(2))  # a pure shift


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_passive_gain_falls_back_on_a_non_finite_matrix(bad):
    """NaN or inf anywhere: the fallback (the last rendered gain) is returned."""
    fallback = np.diag([3.0, 4.0])
    out, what = passive_gain(np.array([[1.0, bad], [0.0, 1.0]]), fallback)
    assert what == "fallback" and np.array_equal(out, fallback)


def test_the_compiled_pieces_equal_the_oracles():
    """passive_gain and impedance_force (compiled) against test/oracles.py's numpy readings of the same
    equations, on 200 random gain matrices, errors and rotations (1e-12 of the scale), the world frame and
    the task frame, with and without a force loop."""
    rng = np.random.default_rng(11)
    for k in range(200):
        O = rng.normal(size=(2, 2)) * 10
        got, what = passive_gain(O, np.eye(2))
        want, what_o = oracles.passive_gain(O, np.eye(2))
        assert what == what_o and np.allclose(got, want, rtol=0, atol=1e-12 * np.abs(O).max())
        O_p, O_v, O_f = (rng.normal(size=(2, 2)) * 50 for _ in range(3))
        dX, dXd, Xdd, eps = (rng.normal(size=2) for _ in range(4))
        R = None if k % 2 else rotation(rng.uniform(0, 2 * np.pi))
        fe = None if k % 3 == 0 else eps
        got = impedance_force(O_p, O_v, O_f, dX, dXd, Xdd, fe, R)
        want = oracles.impedance_force(O_p, O_v, O_f, dX, dXd, Xdd, fe, R)
        assert np.allclose(got, want, rtol=1e-12, atol=1e-12 * np.abs(want).max())
