"""Tests of impedance_learning.messages (the only message <-> numpy conversion module)."""

import numpy as np
import pytest

from impedance_learning import messages as m
from impedance_learning.core.errors import InputError

NAMES = ["joint1", "joint2", "joint3", "joint4"]


def test_time_roundtrip_is_exact():
    """Integer nanoseconds survive Time conversion exactly, across the second boundary."""
    for ns in (0, 1_000_000, 999_999_999, 1_000_000_000, 123_456_789_012):
        assert m.time_ns(m.time_msg(ns)) == ns


def test_joint_state_roundtrip_and_reordering():
    """A JointState with joints in another order is read back in the model's order."""
    msg = m.joint_state_msg(5_000_000, NAMES, np.arange(4.0), np.arange(4.0) + 10, np.arange(4.0) + 20)
    msg.name = list(reversed(msg.name))
    msg.position, msg.velocity, msg.effort = (list(reversed(x)) for x in (msg.position, msg.velocity, msg.effort))
    ns, q, qd, tau = m.joint_state_from_msg(msg, NAMES)
    assert ns == 5_000_000 and np.array_equal(q, np.arange(4.0)) and np.array_equal(tau, np.arange(4.0) + 20)


@pytest.mark.parametrize("mutate, text", [
    (lambda c: setattr(c, "effort", [1.0, 2.0]), "entries"),
    (lambda c: setattr(c, "effort", [1.0, float("nan"), 0.0, 0.0]), "not finite"),
    (lambda c: setattr(c, "name", ["joint1", "joint2", "joint3", "elbow"]), "unknown joint"),
    (lambda c: setattr(c, "effort", []), "no effort"),
])
def test_bad_commands_are_refused(mutate, text):
    """Wrong lengths, NaN, unknown names and empty effort raise InputError with a reason."""
    cmd = m.joint_command_msg(0, NAMES, np.zeros(4))
    mutate(cmd)
    with pytest.raises(InputError, match=text):
        m.joint_command_from_msg(cmd, NAMES)


def test_wrench_and_pose_roundtrip():
    """Force (x, y) and position (x, y) round-trip; frames are 'world'; yaw is a unit quaternion about z."""
    ns, F = m.wrench_from_msg(m.wrench_msg(7, np.array([1.5, -2.0])))
    assert ns == 7 and np.array_equal(F, [1.5, -2.0])
    pose = m.pose_msg(7, np.array([0.1, -0.2]), yaw=0.5)
    assert pose.header.frame_id == "world"
    assert pose.pose.orientation.z ** 2 + pose.pose.orientation.w ** 2 == pytest.approx(1.0)
    assert np.array_equal(m.pose_from_msg(pose)[1], [0.1, -0.2])


def test_impedance_layout_and_roundtrip():
    """12 values M^-1 K, M^-1 B, M^-1 row-major; the layout labels the three matrices."""
    Op, Ov, Of = np.arange(4.0).reshape(2, 2), np.arange(4.0, 8).reshape(2, 2), np.arange(8.0, 12).reshape(2, 2)
    msg = m.impedance_msg(Op, Ov, Of)
    assert msg.layout.dim[0].label == "M^-1 K,M^-1 B,M^-1" and list(msg.data) == list(np.arange(12.0))
    for a, b in zip(m.impedance_from_msg(msg), (Op, Ov, Of)):
        assert np.array_equal(a, b)


def test_weights_carry_network_and_version():
    """A weight update names its network and version; a bad label is refused."""
    name, version, data = m.weights_from_msg(m.weights_msg("fcn", 42, np.ones(5)))
    assert (name, version) == ("fcn", 42) and np.array_equal(data, np.ones(5))
    bad = m.weights_msg("fcn", 1, np.ones(5))
    bad.layout.dim[0].label = "fcn"
    with pytest.raises(InputError):
        m.weights_from_msg(bad)


def test_samples_roundtrip_feeds_learners_identically():
    """Samples packed into a message and unpacked drive the learners to exactly the same weights."""
    from impedance_learning.cell import scenario as sc
    from impedance_learning.cell.experiment import Cell, copy_network
    from impedance_learning.cell.program import scenario_program
    from impedance_learning.core.learner import EnvironmentLearner, Learner

    cell = Cell(sc.load("smoke"))
    samples = []
    orig = cell.env_learner.learn
    cell.env_learner.learn = lambda s: (samples.append(s), orig(s))[1]
    cell.drive(scenario_program(cell.side, sc.load("smoke").phases))
    assert any(s.force_active and s.mode.value == "contact" for s in samples)
    assert any(s.force_active and s.mode.value == "crank" for s in samples)
    nets = [{k: copy_network(cell.nets[k]) for k in ("pcn", "vcn", "fcn", "ein", "ein_crank")} for _ in range(2)]
    learners = [(Learner(cell.rates, cell.dt, n["pcn"], n["vcn"], n["fcn"]),
                 EnvironmentLearner(cell.rates, n["ein"], n["ein_crank"])) for n in nets]
    from impedance_learning.core.crank import GraspModel
    for _, env in learners:
        env.grasp = GraspModel(np.diag([0.0, 1e4]), np.diag([0.0, 20.0]))
    _, unpacked = m.samples_from_msg(m.samples_msg(3, samples, [True] * len(samples)))
    for s, (u, learn) in zip(samples, unpacked):
        assert learn and u.step == s.step
        for (lrn, env), smp in zip(learners, (s, u)):
            lrn.learn(smp)
            env.learn(smp)
    for k in nets[0]:
        assert np.array_equal(nets[0][k].params, nets[1][k].params), k
    assert np.array_equal(learners[0][1].grasp.params, learners[1][1].grasp.params)
