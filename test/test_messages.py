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

# malformed commands and the reason each must be refused with (rosidl messages and CDR bytes alike)
BAD_COMMANDS = [
    (lambda c: setattr(c, "effort", [1.0, 2.0]), "entries"),
    (lambda c: setattr(c, "effort", [1.0, float("nan"), 0.0, 0.0]), "not finite"),
    (lambda c: setattr(c, "name", ["joint1", "joint2", "joint3", "elbow"]), "unknown joint"),
    (lambda c: setattr(c, "effort", []), "no effort"),
]


@pytest.mark.parametrize("mutate, text", BAD_COMMANDS)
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
    """Samples packed into a message and unpacked drive the learners to exactly the same weights, and
    carry X and X-dot exactly."""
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
        assert np.array_equal(u.X, s.X) and np.array_equal(u.Xdot, s.Xdot)  # the crank estimator's inputs
        for (lrn, env), smp in zip(learners, (s, u)):
            lrn.learn(smp)
            env.learn(smp)
    for k in nets[0]:
        assert np.array_equal(nets[0][k].params, nets[1][k].params), k
    assert np.array_equal(learners[0][1].grasp.params, learners[1][1].grasp.params)


def test_rows_built_once_per_sample_encode_to_the_same_bytes_as_samples_wire():
    """The controller builds each step's row once (sample_row) for both learners; sample_rows_wire of
    those rows is byte for byte samples_wire of the samples, on every kind of sample of the smoke scenario
    (free motion, contact, push, brake, crank), learning or not."""
    from impedance_learning.cell import scenario as sc
    from impedance_learning.cell.experiment import Cell
    from impedance_learning.cell.program import scenario_program

    cell = Cell(sc.load("smoke"))
    samples = []
    orig = cell.env_learner.learn
    cell.env_learner.learn = lambda s: (samples.append(s), orig(s))[1]
    cell.drive(scenario_program(cell.side, sc.load("smoke").phases))
    assert {s.mode.value for s in samples} >= {"track", "contact", "crank"}
    flags = [k % 3 != 0 for k in range(len(samples))]
    for first in range(0, len(samples), 997):  # batches across the whole run
        batch, fl = samples[first:first + 10], flags[first:first + 10]
        rows = [m.sample_row(s, f) for s, f in zip(batch, fl)]
        assert m.sample_rows_wire(first, rows) == m.samples_wire(first, batch, fl)
    assert m.sample_rows_wire(5, []) == m.samples_wire(5, [], [])


# -- the CDR wire format of the per-step topics ------------------------------------------------------------
from rclpy.serialization import deserialize_message, serialize_message  # noqa: E402
from geometry_msgs.msg import WrenchStamped  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402

WIRE = m.JointStateWire(NAMES)
Q = np.array([0.1, -0.2, 0.3, 1e-9])
STAMP = 123_456_789_012


@pytest.mark.parametrize("arrays", [(Q, Q * 2, Q * 3), ((), (), Q), (Q, (), ()), (Q[:2], Q, ())])
def test_joint_state_wire_is_what_rclpy_reads(arrays):
    """Bytes written by JointStateWire deserialize with rclpy to the same stamp, names and values."""
    msg = deserialize_message(WIRE.encode(STAMP, *arrays), JointState)
    assert m.time_ns(msg.header.stamp) == STAMP and list(msg.name) == NAMES and msg.header.frame_id == ""
    for field, values in zip(("position", "velocity", "effort"), arrays):
        assert list(getattr(msg, field)) == [float(v) for v in values]


def test_joint_state_wire_reads_rclpy_bytes_exactly():
    """rclpy's serialization of a state, in the model's order or another, parses to the exact values."""
    data = serialize_message(m.joint_state_msg(STAMP, NAMES, Q, Q * 2, Q * 3))
    ns, q, qd, tau = m.joint_state_from_wire(WIRE, data)
    assert ns == STAMP and np.array_equal(q, Q) and np.array_equal(qd, Q * 2) and np.array_equal(tau, Q * 3)
    other = m.joint_state_msg(STAMP, list(reversed(NAMES)), Q[::-1], Q[::-1], Q[::-1])
    other.header.frame_id = "base"
    ns, q, _, _ = m.joint_state_from_wire(WIRE, serialize_message(other))
    assert np.array_equal(q, Q)


def test_joint_command_wire_roundtrip():
    """A command (effort only) written by the controller is read back exactly by the simulator."""
    ns, tau = m.joint_command_from_wire(WIRE, WIRE.encode(STAMP, (), (), Q))
    assert ns == STAMP and np.array_equal(tau, Q)
    ns, tau = m.joint_command_from_wire(WIRE, serialize_message(m.joint_command_msg(STAMP, NAMES, Q)))
    assert np.array_equal(tau, Q)


@pytest.mark.parametrize("mutate, text", BAD_COMMANDS)
def test_joint_command_wire_rejects_bad_commands(mutate, text):
    """Malformed commands raise InputError from the bytes too, with the same reasons."""
    cmd = m.joint_command_msg(STAMP, NAMES, Q)
    mutate(cmd)
    with pytest.raises(InputError, match=text):
        m.joint_command_from_wire(WIRE, serialize_message(cmd))


@pytest.mark.parametrize("cut", [0, 3, 20, 60, -1])
def test_wire_rejects_truncated_bytes(cut):
    """Truncated or empty bytes are an InputError, never an IndexError or struct.error."""
    data = WIRE.encode(STAMP, Q, Q, Q)
    with pytest.raises(InputError):
        m.joint_state_from_wire(WIRE, data[:cut])
    with pytest.raises(InputError):
        m.wrench_from_wire(m.wrench_wire(STAMP, Q[:2])[:cut] if cut else b"")


def test_wrench_and_clock_wire_match_rclpy():
    """wrench_wire / clock_wire deserialize to wrench_msg / clock_msg; rclpy's wrench bytes parse back."""
    F = np.array([1.5, -2.5])
    assert deserialize_message(m.wrench_wire(STAMP, F), WrenchStamped) == m.wrench_msg(STAMP, F)
    assert deserialize_message(m.clock_wire(STAMP), Clock) == m.clock_msg(STAMP)
    ns, G = m.wrench_from_wire(serialize_message(m.wrench_msg(STAMP, F)))
    assert ns == STAMP and np.array_equal(G, F)
    other = m.wrench_msg(STAMP, F, frame="tool0")
    assert np.array_equal(m.wrench_from_wire(serialize_message(other))[1], F)


def test_wrench_wire_rejects_nan():
    with pytest.raises(InputError, match="not finite"):
        m.wrench_from_wire(m.wrench_wire(STAMP, np.array([np.nan, 0.0])))


def test_pose_xy_from_wire_reads_rclpy_bytes_and_refuses_junk():
    """The simulator's X_d / virtual X_d come as CDR bytes: (x, y) exactly; None for NaN, junk or a cut."""
    from geometry_msgs.msg import PoseStamped

    data = serialize_message(m.pose_msg(STAMP, np.array([0.125, -0.5]), yaw=0.3))
    assert np.array_equal(m.pose_xy_from_wire(data), [0.125, -0.5])
    assert m.pose_xy_from_wire(serialize_message(m.pose_msg(STAMP, np.array([np.nan, 0.0])))) is None
    assert m.pose_xy_from_wire(data[:30]) is None
    assert m.pose_xy_from_wire(b"junk") is None
    assert deserialize_message(data, PoseStamped).pose.position.x == 0.125


def _marker_sim(kind: str):
    """A simulator in environment ``kind``."""
    from impedance_learning.cell.scenario import config_dir
    from impedance_learning.core.arm_model import ArmModel
    from sim_node.physics import ArmSimulator

    sim = ArmSimulator(ArmModel(config_dir() / "arm.urdf"), np.array([1.2, 0.6, 0.6, 0.6]), 1e-3)
    sim.set_environment(kind)
    return sim


@pytest.mark.parametrize("kind", ["free", "surface", "crank"])
def test_marker_wire_decodes_to_the_simulator_markers(kind):
    """MarkerWire's bytes decode to what serialising simulator_markers(...) decodes to (every field equal)
    for the first message of a layout and for later ones with other states, stamps and references, with
    and without X_d / X_v."""
    from visualization_msgs.msg import MarkerArray

    sim = _marker_sim(kind)
    wire = m.MarkerWire()
    rng = np.random.default_rng(3)
    for i in range(6):
        sim.q = np.array([1.2, 0.6, 0.6, 0.6]) + 0.3 * rng.standard_normal(4)
        X_d = None if i == 3 else rng.uniform(-0.3, 0.3, 2)
        X_v = None if i in (3, 4) else rng.uniform(-0.3, 0.3, 2)
        ns = int(rng.integers(0, 10**12))
        got = deserialize_message(wire.simulator(ns, sim, X_d, X_v), MarkerArray)
        assert got == deserialize_message(serialize_message(m.simulator_markers(ns, sim, X_d, X_v)), MarkerArray)


def test_marker_wire_uses_its_template_after_the_first_message():
    """After a layout's first message the template is kept (not the serialising fallback), one per layout."""
    sim = _marker_sim("crank")
    wire = m.MarkerWire()
    for ns in (1, 2, 3):
        wire.simulator(ns, sim, np.zeros(2), None)
    assert len(wire._layouts) == 1 and all(v is not None for v in wire._layouts.values())
    wire.simulator(4, sim, np.zeros(2), np.zeros(2))
    assert len(wire._layouts) == 2 and all(v is not None for v in wire._layouts.values())


@pytest.mark.parametrize("yaw", [0.0, 0.7, -2.5])
def test_pose_wire_decodes_to_pose_msg(yaw):
    """pose_wire's bytes decode to pose_msg's message (stamp, frame, position, orientation exactly)."""
    from geometry_msgs.msg import PoseStamped

    ns, X = 12_345_678_901, np.array([-0.123456789, 0.987654321])
    assert deserialize_message(m.pose_wire(ns, X, yaw), PoseStamped) == m.pose_msg(ns, X, yaw)


def test_impedance_wire_decodes_to_impedance_msg():
    """impedance_wire's bytes decode to impedance_msg's message (layout labels, sizes, the 12 values)."""
    from std_msgs.msg import Float64MultiArray

    rng = np.random.default_rng(5)
    O = [rng.standard_normal((2, 2)) for _ in range(3)]
    assert deserialize_message(m.impedance_wire(*O), Float64MultiArray) == m.impedance_msg(*O)
