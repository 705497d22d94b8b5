"""ros/wire.py: the CDR bytes the step loop writes are what rclpy reads, and the bytes rclpy (or any other
node) writes parse to the same values; malformed bytes are an InputError with a reason."""

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped, WrenchStamped
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

import ros_reference as ref
from impedance_learning.core.errors import InputError
from impedance_learning.ros import conversions, wire

NAMES = ["joint1", "joint2", "joint3", "joint4"]
# malformed commands and the reason each must be refused with (rosidl messages and CDR bytes alike)
BAD_COMMANDS = [
    (lambda c: setattr(c, "effort", [1.0, 2.0]), "entries"),
    (lambda c: setattr(c, "effort", [1.0, float("nan"), 0.0, 0.0]), "not finite"),
    (lambda c: setattr(c, "name", ["joint1", "joint2", "joint3", "elbow"]), "unknown joint"),
    (lambda c: setattr(c, "effort", []), "no effort"),
]


WIRE = wire.JointStateWire(NAMES)
Q = np.array([0.1, -0.2, 0.3, 1e-9])
STAMP = 123_456_789_012


@pytest.mark.parametrize("arrays", [(Q, Q * 2, Q * 3), ((), (), Q), (Q, (), ()), (Q[:2], Q, ())])
def test_joint_state_wire_is_what_rclpy_reads(arrays):
    """Bytes written by JointStateWire deserialize with rclpy to the same stamp, names and values."""
    msg = deserialize_message(WIRE.encode(STAMP, *arrays), JointState)
    assert conversions.time_ns(msg.header.stamp) == STAMP and list(msg.name) == NAMES and msg.header.frame_id == ""
    for field, values in zip(("position", "velocity", "effort"), arrays):
        assert list(getattr(msg, field)) == [float(v) for v in values]


def test_joint_state_wire_reads_rclpy_bytes_exactly():
    """rclpy's serialization of a state, in the model's order or another, parses to the exact values."""
    data = serialize_message(conversions.joint_state_msg(STAMP, NAMES, Q, Q * 2, Q * 3))
    ns, q, qd, tau = wire.joint_state_from_wire(WIRE, data)
    assert ns == STAMP and np.array_equal(q, Q) and np.array_equal(qd, Q * 2) and np.array_equal(tau, Q * 3)
    other = conversions.joint_state_msg(STAMP, list(reversed(NAMES)), Q[::-1], Q[::-1], Q[::-1])
    other.header.frame_id = "base"
    ns, q, _, _ = wire.joint_state_from_wire(WIRE, serialize_message(other))
    assert np.array_equal(q, Q)


def test_joint_command_wire_roundtrip():
    """A command (effort only) written by the controller is read back exactly by the simulator."""
    ns, tau = wire.joint_command_from_wire(WIRE, WIRE.encode(STAMP, (), (), Q))
    assert ns == STAMP and np.array_equal(tau, Q)
    ns, tau = wire.joint_command_from_wire(WIRE, serialize_message(ref.joint_command_msg(STAMP, NAMES, Q)))
    assert np.array_equal(tau, Q)


@pytest.mark.parametrize("mutate, text", BAD_COMMANDS)
def test_joint_command_wire_rejects_bad_commands(mutate, text):
    """Malformed commands raise InputError from the bytes too, with the same reasons."""
    cmd = ref.joint_command_msg(STAMP, NAMES, Q)
    mutate(cmd)
    with pytest.raises(InputError, match=text):
        wire.joint_command_from_wire(WIRE, serialize_message(cmd))


@pytest.mark.parametrize("cut", [0, 3, 20, 60, -1])
def test_wire_rejects_truncated_bytes(cut):
    """Truncated or empty bytes are an InputError, never an IndexError or struct.error."""
    data = WIRE.encode(STAMP, Q, Q, Q)
    with pytest.raises(InputError):
        wire.joint_state_from_wire(WIRE, data[:cut])
    with pytest.raises(InputError):
        wire.wrench_from_wire(wire.wrench_wire(STAMP, Q[:2])[:cut] if cut else b"")


def test_wrench_and_clock_wire_match_rclpy():
    """wrench_wire / clock_wire deserialize to wrench_msg / clock_msg; rclpy's wrench bytes parse back."""
    F = np.array([1.5, -2.5])
    assert deserialize_message(wire.wrench_wire(STAMP, F), WrenchStamped) == conversions.wrench_msg(STAMP, F)
    assert deserialize_message(wire.clock_wire(STAMP), Clock) == conversions.clock_msg(STAMP)
    ns, G = wire.wrench_from_wire(serialize_message(conversions.wrench_msg(STAMP, F)))
    assert ns == STAMP and np.array_equal(G, F)
    other = conversions.wrench_msg(STAMP, F, frame="tool0")
    assert np.array_equal(wire.wrench_from_wire(serialize_message(other))[1], F)


def test_wrench_wire_rejects_nan():
    with pytest.raises(InputError, match="not finite"):
        wire.wrench_from_wire(wire.wrench_wire(STAMP, np.array([np.nan, 0.0])))


def test_pose_xy_from_wire_reads_rclpy_bytes_and_refuses_junk():
    """The simulator's X_d / virtual X_d come as CDR bytes: (x, y) exactly; None for NaN, junk or a cut."""
    data = serialize_message(ref.pose_msg(STAMP, np.array([0.125, -0.5]), yaw=0.3))
    assert np.array_equal(wire.pose_xy_from_wire(data), [0.125, -0.5])
    assert wire.pose_xy_from_wire(serialize_message(ref.pose_msg(STAMP, np.array([np.nan, 0.0])))) is None
    assert wire.pose_xy_from_wire(data[:30]) is None
    assert wire.pose_xy_from_wire(b"junk") is None
    assert deserialize_message(data, PoseStamped).pose.position.x == 0.125


@pytest.mark.parametrize("yaw", [0.0, 0.7, -2.5])
def test_pose_wire_decodes_to_pose_msg(yaw):
    """pose_wire's bytes decode to pose_msg's message (stamp, frame, position, orientation exactly)."""
    ns, X = 12_345_678_901, np.array([-0.123456789, 0.987654321])
    assert deserialize_message(wire.pose_wire(ns, X, yaw), PoseStamped) == ref.pose_msg(ns, X, yaw)


def test_impedance_wire_decodes_to_impedance_msg():
    """impedance_wire's bytes decode to impedance_msg's message (layout labels, sizes, the 12 values)."""
    rng = np.random.default_rng(5)
    O = [rng.standard_normal((2, 2)) for _ in range(3)]
    assert deserialize_message(wire.impedance_wire(*O), Float64MultiArray) == ref.impedance_msg(*O)


def test_impedance_layout_labels_the_three_matrices():
    """12 values M^-1 K, M^-1 B, M^-1 row-major; the first dimension's label names the three matrices."""
    Op, Ov, Of = np.arange(4.0).reshape(2, 2), np.arange(4.0, 8).reshape(2, 2), np.arange(8.0, 12).reshape(2, 2)
    msg = deserialize_message(wire.impedance_wire(Op, Ov, Of), Float64MultiArray)
    assert msg.layout.dim[0].label == "M^-1 K,M^-1 B,M^-1" and list(msg.data) == list(np.arange(12.0))
