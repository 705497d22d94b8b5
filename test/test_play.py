"""Tests of impedance_cell play: a bag republished to a subscriber in another process."""

from pathlib import Path

import pytest
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message, serialize_message
from std_msgs.msg import String

import support
from graph_probe import Probe
from impedance_learning.bag.writer import BagWriter, qos_dict
from impedance_learning.bag.reader import BagReadError, qos_from_offered, read_bag

N = 300


def chatter_bag(directory):
    with BagWriter(directory) as w:
        w.add_topic("/chatter", "std_msgs/msg/String", [qos_dict("reliable", "volatile", 1000)])
        w.add_topic("/latched", "std_msgs/msg/String", [qos_dict("reliable", "transient_local", 1)])
        w.write("/latched", serialize_message(String(data="hello")), 0)
        for k in range(N):  # 1 kHz for 0.3 s
            w.write("/chatter", serialize_message(String(data=f"m{k}")), k * 1_000_000)
    return directory


def play_cli(*args):
    return support.cli("play", *args)


def test_a_subscriber_in_another_process_receives_every_message_in_order(tmp_path):
    bag = chatter_bag(tmp_path / "chatter")
    probe = Probe("play_probe")
    got = []
    try:
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)
        probe.node.create_subscription(String, "/chatter", lambda m: got.append(m.data), qos)
        proc = play_cli(bag, "--topics", "/chatter", "--wait-for-subscribers", "60")  # discovery can take seconds
        assert proc.returncode == 0, proc.stderr
        assert probe.wait_for(lambda: len(got) == N, timeout=10), (len(got), got[:3], got[-3:])
    finally:
        probe.close()
    assert got == [f"m{k}" for k in range(N)]


def test_the_recorded_qos_is_offered_again(tmp_path):
    info, messages = read_bag(chatter_bag(tmp_path / "chatter"))
    assert qos_from_offered(info["/latched"][1]).durability == DurabilityPolicy.TRANSIENT_LOCAL
    assert [t for _, t, _ in messages][:2] == ["/latched", "/chatter"]  # log-time order


def test_a_bad_bag_is_refused_with_exit_code_2(tmp_path):
    (tmp_path / "junk.mcap").write_bytes(b"\x89MCAP0\r\n" + b"\x00" * 100)
    proc = play_cli(tmp_path / "junk.mcap")
    assert proc.returncode == 2 and "Traceback" not in proc.stderr and "junk.mcap" in proc.stderr
    proc = play_cli(tmp_path / "nothing")
    assert proc.returncode == 2 and "metadata.yaml" in proc.stderr


def test_unknown_topics_are_refused(tmp_path):
    bag = chatter_bag(tmp_path / "chatter")
    try:
        read_bag(bag, ["/nope"])
    except BagReadError as exc:
        assert "/nope" in str(exc)
    else:
        raise AssertionError("no BagReadError")


def test_clock_publishes_the_playback_time_instead_of_the_recorded_clock(tmp_path):
    """--clock: /clock comes from the player (best effort), rising over the bag's span; a recorded
    /clock is not replayed."""
    from rosgraph_msgs.msg import Clock

    from impedance_learning.ros import wire
    from impedance_learning.ros.qos import CLOCK_QOS

    with BagWriter(tmp_path / "c") as w:
        w.add_topic("/clock", "rosgraph_msgs/msg/Clock", [qos_dict("best_effort", "volatile", 1)])
        w.add_topic("/chatter", "std_msgs/msg/String", [qos_dict("reliable", "volatile", 1000)])
        for k in range(50):  # a recorded /clock that jumps by 1000 s: must not be replayed
            w.write("/clock", wire.clock_wire(1000 * 10**9 + k * 10_000_000), k * 10_000_000)
            w.write("/chatter", serialize_message(String(data=f"m{k}")), k * 10_000_000)
    probe = Probe("clock_probe")
    stamps = []
    try:
        probe.node.create_subscription(Clock, "/clock", lambda m: stamps.append(m.clock.sec * 10**9 + m.clock.nanosec),
                                       CLOCK_QOS)
        probe.node.create_subscription(String, "/chatter", lambda m: None, 10)
        proc = play_cli(tmp_path / "c", "--clock", "100", "--wait-for-subscribers", "60")
        assert proc.returncode == 0, proc.stderr
    finally:
        probe.close()
    assert len(stamps) >= 10, stamps
    assert stamps == sorted(stamps) and max(stamps) <= 0.5e9 and all(s < 1000 * 10**9 for s in stamps)


@pytest.mark.alone  # (best effort at 2x: a probe whose Python falls behind on a busy machine loses messages)
def test_the_reference_bag_is_played_whole_and_in_order():
    """The committed reference bag: a subscriber in another process receives every /controller/trials
    message and every /ft_sensor/wrench message (one per step) in stamp order, at 2x."""
    from geometry_msgs.msg import WrenchStamped

    from impedance_learning.ros.wire import wrench_from_wire
    from impedance_learning.ros.qos import LATCHED_QOS, STATE_PUB_QOS

    bag = Path(__file__).parent / "data" / "reference"
    info, recorded = read_bag(bag, ["/ft_sensor/wrench", "/controller/trials"])
    n_wrench = sum(1 for _, t, _ in recorded if t == "/ft_sensor/wrench")
    n_trials = sum(1 for _, t, _ in recorded if t == "/controller/trials")
    probe = Probe("reference_probe")
    stamps, trials = [], []
    try:
        # CDR bytes, and a queue for the whole bag: in a slow phase of the VM (a CI run) the probe got 19,543 of
        # the 20,939 messages with a queue of 1000, presumably overwritten while its Python fell behind; that
        # is the probe's limit, not the player's
        whole = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=n_wrench + 100,
                           reliability=STATE_PUB_QOS.reliability, durability=STATE_PUB_QOS.durability)
        probe.node.create_subscription(WrenchStamped, "/ft_sensor/wrench", stamps.append, whole, raw=True)
        probe.node.create_subscription(String, "/controller/trials", lambda m: trials.append(m.data), LATCHED_QOS)
        proc = play_cli(bag, "--topics", "/ft_sensor/wrench", "/controller/trials", "--rate", "2",
                        "--wait-for-subscribers", "60")
        assert proc.returncode == 0, proc.stderr
        assert probe.wait_for(lambda: len(stamps) == n_wrench and len(trials) == n_trials, timeout=60), \
            (len(stamps), n_wrench, len(trials), n_trials)
    finally:
        probe.close()
    stamps = [wrench_from_wire(d)[0] for d in stamps]
    assert n_wrench > 20_000 and stamps == sorted(stamps) and len(set(stamps)) == n_wrench
    assert trials == [deserialize_message(d, String).data for _, t, d in recorded if t == "/controller/trials"]
