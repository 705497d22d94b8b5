"""Tests of impedance_learning.core.arm_model."""

from pathlib import Path

import numpy as np
import pytest

from impedance_learning.core.arm_model import ArmModel, ModelErrorConfig
from impedance_learning.core.errors import ModelError
from oracles import PinocchioArm

URDF = Path(__file__).resolve().parents[1] / "config" / "arm.urdf"
Q = np.array([0.57, 0.68, 1.07, 1.05])
QD = np.array([0.3, -0.2, 0.4, 0.1])


def test_urdf_is_the_papers_arm():
    """Four joints, 0.2 m links (reach 0.8 m from the base at (0.1, -0.4)), 1.57 kg each."""
    arm = ArmModel(URDF)
    assert arm.n_joints == 4
    X = arm.position(np.zeros(4))
    assert np.allclose(X, [0.1 + 0.8, -0.4], atol=1e-12)
    assert arm.link[:, 3].tolist() == pytest.approx([1.57] * 4)


def test_mass_matrix_is_symmetric_positive_definite():
    """M(theta) from dynamics() is symmetric and positive definite, and Minv is its inverse (1e-10)."""
    dyn = ArmModel(URDF).dynamics(Q, QD)
    assert np.allclose(dyn.M, dyn.M.T, atol=1e-12) and np.all(np.linalg.eigvalsh(dyn.M) > 0)
    assert np.allclose(dyn.Minv @ dyn.M, np.eye(4), atol=1e-10)


def test_dynamics_agrees_with_separate_calls():
    """dynamics() returns the same kinematics, M and h as kinematics(), mass_matrix(), nonlinear_terms()."""
    arm = ArmModel(URDF)
    dyn = arm.dynamics(Q, QD)
    kin = arm.kinematics(Q, QD)
    for a, b in zip(dyn.kin, kin):
        assert np.allclose(a, b, atol=1e-12)
    assert np.allclose(dyn.M, arm.mass_matrix(Q), atol=1e-12)
    assert np.allclose(dyn.h, arm.nonlinear_terms(Q, QD), atol=1e-12)


def test_jdot_qdot_matches_finite_differences():
    """J-dot theta-dot equals (J(theta + eps theta-dot) - J(theta)) theta-dot / eps (1e-5 rel)."""
    arm = ArmModel(URDF)
    eps = 1e-7
    fd = (arm.tool_jacobian(Q + eps * QD) - arm.tool_jacobian(Q)) @ QD / eps
    assert np.allclose(arm.kinematics(Q, QD).Jdot_qdot, fd, rtol=1e-5, atol=1e-9)


def test_model_error_scales_inertia_and_drops_friction():
    """mass_scale multiplies M; friction_known=False removes the URDF joint friction from h."""
    truth = ArmModel(URDF)
    wrong = ArmModel(URDF, ModelErrorConfig(mass_scale=1.2, friction_known=False))
    assert np.allclose(wrong.mass_matrix(Q), 1.2 * truth.mass_matrix(Q), atol=1e-12)
    assert np.all(truth.friction > 0) and np.all(wrong.friction == 0)


def test_inverse_kinematics_reaches_target():
    """IK from a nearby guess places the tool within 1e-9 m of the target."""
    arm = ArmModel(URDF)
    q = arm.inverse_kinematics(np.array([0.0, 0.0]), np.array([1.2, 0.6, 0.6, 0.6]))
    assert np.allclose(arm.position(q), [0.0, 0.0], atol=1e-9)


def test_missing_urdf_is_a_model_error(tmp_path):
    """A missing file raises ModelError naming it."""
    with pytest.raises(ModelError, match="not found"):
        ArmModel(tmp_path / "nope.urdf")


def test_joint_positions_start_at_the_base_and_end_at_the_tool():
    """joint_positions: n joint origins then the tool point; the last equals position(q) to 1e-12."""
    import numpy as np

    from impedance_learning.share import config_dir
    from impedance_learning.core.arm_model import ArmModel

    arm = ArmModel(config_dir() / "arm.urdf")
    q = np.array([1.2, 0.6, 0.6, 0.6])
    pts = arm.joint_positions(q)
    assert pts.shape == (arm.n_joints + 1, 2)
    assert np.allclose(pts[-1], arm.position(q), atol=1e-12, rtol=0)
    assert np.allclose(pts[0], arm.joint_positions(np.zeros(4))[0], atol=1e-12)  # the base does not move


@pytest.mark.parametrize("error", [None, ModelErrorConfig(mass_scale=1.2, friction_known=False)])
def test_the_dynamics_equal_pinocchios_to_rounding(error):
    """kernels.planar_dynamics against Pinocchio's algorithms (test/oracles.py): X, X-dot, J, J-dot
    theta-dot, M, h to 1e-13 and M^-1 to 1e-12 (relative to the largest entry) at 100 random states,
    with and without a model error."""
    exact, arm = PinocchioArm(URDF, error), ArmModel(URDF, error)
    rng = np.random.default_rng(3)
    for _ in range(100):
        q, qd = rng.uniform(-3.0, 3.0, 4), rng.uniform(-5.0, 5.0, 4)
        a, b = exact.dynamics(q, qd), arm.dynamics(q, qd)
        pairs = [*zip(a.kin, b.kin), (a.M, b.M), (a.h, b.h)]
        for x, y in pairs:
            assert np.max(np.abs(x - y)) <= 1e-13 * max(1.0, np.max(np.abs(x)))
        assert np.max(np.abs(a.Minv - b.Minv)) <= 1e-12 * np.max(np.abs(a.Minv))


def test_forward_dynamics_equal_the_articulated_body_algorithm():
    """theta-ddot = M^-1 (tau - h) equals Pinocchio's ABA to 1e-11 (relative to its largest entry) at 100
    random states and torques."""
    exact, arm = PinocchioArm(URDF), ArmModel(URDF)
    rng = np.random.default_rng(4)
    for _ in range(100):
        q, qd, tau = rng.uniform(-3.0, 3.0, 4), rng.uniform(-5.0, 5.0, 4), rng.uniform(-20.0, 20.0, 4)
        a, b = exact.forward_dynamics(q, qd, tau), arm.forward_dynamics(q, qd, tau)
        assert np.max(np.abs(a - b)) <= 1e-11 * np.max(np.abs(a))


def test_joint_positions_equal_pinocchios():
    """Every joint origin and the tool point equal Pinocchio's forward kinematics to 1e-14 m."""
    exact, arm = PinocchioArm(URDF), ArmModel(URDF)
    for q in np.random.default_rng(5).uniform(-3.0, 3.0, (20, 4)):
        assert np.max(np.abs(exact.joint_positions(q) - arm.joint_positions(q))) <= 1e-14


def test_an_arm_that_is_not_planar_is_refused_naming_the_joint(tmp_path):
    """A joint about x: ModelError at construction, naming the joint and the need."""
    urdf = tmp_path / "bent.urdf"
    urdf.write_text(URDF.read_text().replace('<axis xyz="0 0 1"/>', '<axis xyz="1 0 0"/>', 1))
    with pytest.raises(ModelError, match=r"revolute about z .*not: joint1 \(revolute about 1 0 0\)"):
        ArmModel(urdf)


def test_a_wrong_state_length_is_refused():
    """Three joint positions for a four-joint arm: ModelError, not a read past the array."""
    with pytest.raises(ModelError, match="expected 4"):
        ArmModel(URDF).dynamics(Q[:3], QD[:3])

