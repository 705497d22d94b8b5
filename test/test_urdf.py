"""Tests of impedance_learning.core.urdf: the planar arm read from its URDF."""

from pathlib import Path

import numpy as np
import pytest

from impedance_learning.core.arm_model import ArmModel
from impedance_learning.core.errors import ModelError
from impedance_learning.core.urdf import read_planar_arm
from oracles import PinocchioArm

URDF = Path(__file__).resolve().parents[1] / "config" / "arm.urdf"


def test_the_papers_arm_is_read_as_four_rods():
    """joint1 placed at the base (0.1, -0.4), each next joint 0.2 m on; 1.57 kg, centre of mass at 0.1 m,
    I_zz 5.233333e-3; the tool 0.2 m past joint4; damping 0.02, effort 100 N m."""
    arm = read_planar_arm(URDF)
    assert arm.joint_names == ["joint1", "joint2", "joint3", "joint4"]
    assert arm.link.tolist() == [[0.1, -0.4, 0.0, 1.57, 0.1, 0.0, 5.233333e-3]] + [[0.2, 0.0, 0.0, 1.57, 0.1, 0.0,
                                                                                      5.233333e-3]] * 3
    assert arm.tool.tolist() == [0.2, 0.0] and arm.friction.tolist() == [0.02] * 4
    assert arm.effort_limit.tolist() == [100.0] * 4


def test_links_fixed_to_a_body_are_merged_as_pinocchio_merges_them(tmp_path):
    """A 0.3 kg tool link fixed 0.05 m past the last link and a base placed by a rotation about z: the
    dynamics equal Pinocchio's reading of the same URDF to 1e-13 (its parser is the oracle of core/urdf.py)."""
    text = URDF.read_text()
    text = text.replace('<origin xyz="0.1 -0.4 0" rpy="0 0 0"/>', '<origin xyz="0.1 -0.4 0" rpy="0 0 0.3"/>', 1)
    text = text.replace('<link name="tool"/>', '<link name="tool"><inertial><origin xyz="0.05 0.01 0" rpy="0 0 0.2"/>'
                        '<mass value="0.3"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="2e-4"/>'
                        '</inertial></link>')
    urdf = tmp_path / "tooled.urdf"
    urdf.write_text(text)
    exact, arm = PinocchioArm(urdf), ArmModel(urdf)
    assert arm.link[3, 3] == pytest.approx(1.87)
    for q, qd in np.random.default_rng(6).uniform(-3.0, 3.0, (20, 2, 4)):
        a, b = exact.dynamics(q, qd), arm.dynamics(q, qd)
        for x, y in [*zip(a.kin, b.kin), (a.M, b.M), (a.h, b.h)]:
            assert np.max(np.abs(x - y)) <= 1e-13 * max(1.0, np.max(np.abs(x)))


@pytest.mark.parametrize("edit, words", [
    (lambda u: u.replace("<robot", "<robo", 1).replace("</robot>", "</robo>"), "not <robot>"),
    (lambda u: u.replace("</robot>", ""), "cannot load URDF"),
    (lambda u: u.replace('<link name="tool"/>', '<link name="tip"/>').replace('link="tool"', 'link="tip"'),
     "no frame named 'tool'"),
    (lambda u: u.replace("</robot>", '<link name="spare"/><joint name="extra" type="fixed"><parent link="link2"/>'
                         '<child link="spare"/></joint></robot>'), "not on it: extra"),
])
def test_a_urdf_that_is_not_one_planar_chain_is_refused_saying_why(tmp_path, edit, words):
    """Not a robot, not XML, no tool link, a branch: ModelError saying which."""
    urdf = tmp_path / "bad.urdf"
    urdf.write_text(edit(URDF.read_text()))
    with pytest.raises(ModelError, match=words):
        ArmModel(urdf)


def test_the_frames_posed_by_the_joint_angles_put_the_tool_where_forward_kinematics_does():
    """frame_poses (the view's /tf): the transforms, composed from world to tool, put the tool where the arm model's forward
    kinematics does (1e-12 m)."""
    from impedance_learning.core.urdf import frame_poses, frame_tree
    from impedance_learning.share import config_dir

    frames = frame_tree((config_dir() / "arm.urdf").read_text())
    q = {"joint1": 0.3, "joint2": -0.7, "joint3": 1.1, "joint4": 0.4}
    T = np.eye(4)
    for _, t, r in frame_poses(frames, q):
        x, y, z, w = r
        R = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                      [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                      [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
        step = np.eye(4)
        step[:3, :3], step[:3, 3] = R, t
        T = T @ step
    from impedance_learning.core.arm_model import ArmModel

    expected = ArmModel(config_dir() / "arm.urdf").position(np.array(list(q.values())))
    assert frames[-1].child == "tool"
    assert np.abs(T[:2, 3] - expected).max() < 1e-12
