"""Integration tests of the recorder executable: a real process records a publisher of another process."""

import signal
import time

import pytest
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import String

import support
from graph_probe import Probe

QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.RELIABLE,
                 durability=DurabilityPolicy.VOLATILE)
LATCHED = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)


def start_recorder(output, *params):
    return support.start_node("impedance_learning.nodes.recorder", f"output:={output}", "diagnostics_period:=0.05",
                              *params)


def acknowledged(*publishers, timeout: float = 30.0) -> bool:
    """Whether every matched reader of the (reliable) publishers acknowledged all they sent: in the
    recorder's queue, which it takes whole before it finishes the bag."""
    from rclpy.duration import Duration

    return all(p.wait_for_all_acked(Duration(seconds=timeout)) for p in publishers)


def read(bag):
    return [(topic, m) for topic, _, m in support.bag_log(bag)]


def recorder_status(probe):
    """A list the recorder's newest /diagnostics key-values are kept in (last element)."""
    got = []
    probe.node.create_subscription(DiagnosticArray, "/diagnostics", lambda m: got.extend(
        {v.key: v.value for v in st.values} for st in m.status if st.name == "recorder: bag"), 10)
    return got


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_the_bag_is_finished_on_sigint_and_sigterm(tmp_path, sig):
    """Every message published while recording is in the bag, latched ones included, and the bag is
    readable by rosbags after the recorder is stopped by ``sig`` (exit code 0)."""
    bag = tmp_path / "rec"
    probe = Probe("recorder_probe")
    try:
        latched = probe.node.create_publisher(String, "/latched", LATCHED)
        latched.publish(String(data="before the recorder started"))
        pub = probe.node.create_publisher(String, "/chatter", QOS)
        proc = start_recorder(bag)
        assert probe.wait_for(lambda: pub.get_subscription_count() == 1 and latched.get_subscription_count() == 1,
                              timeout=30), proc.stderr.read() if proc.poll() is not None else "not subscribed"
        for k in range(200):
            pub.publish(String(data=f"m{k}"))
        assert acknowledged(pub, latched)  # every message is in the recorder's queues
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=20)
    finally:
        probe.close()
        support.stop(proc)
    assert proc.returncode == 0, err
    got = read(bag)
    assert [m.data for t, m in got if t == "/chatter"] == [f"m{k}" for k in range(200)]
    assert [m.data for t, m in got if t == "/latched"] == ["before the recorder started"]


def test_an_existing_bag_is_refused_at_start_up(tmp_path):
    """output pointing at a directory that holds a bag: exit code 2 naming the parameter, nothing written."""
    (tmp_path / "rec").mkdir()
    (tmp_path / "rec" / "metadata.yaml").write_text("x")
    proc = start_recorder(tmp_path / "rec")
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 2 and "output" in err and "already holds a bag" in err
    assert sorted(p.name for p in (tmp_path / "rec").iterdir()) == ["metadata.yaml"]


def test_messages_taken_together_are_written_in_the_order_they_arrived(tmp_path):
    """The recorder takes its queues every take_period and writes what it took by reception time, across
    topics: with /clock k ms published before message k on another topic, several pairs to a take, message k
    has log time k ms (the last /clock before it; all but the few that DDS delivered after a later /clock),
    and each topic keeps its order."""
    from rosgraph_msgs.msg import Clock

    from impedance_learning.ros import conversions
    from impedance_learning.ros.qos import CLOCK_QOS

    bag = tmp_path / "rec"
    probe = Probe("recorder_order_probe")
    status = recorder_status(probe)
    try:
        clock = probe.node.create_publisher(Clock, "/clock", CLOCK_QOS)
        pub = probe.node.create_publisher(String, "/chatter", QOS)
        proc = start_recorder(bag)
        assert probe.wait_for(lambda: pub.get_subscription_count() == 1 and clock.get_subscription_count() == 1,
                              timeout=30), proc.stderr.read() if proc.poll() is not None else "not subscribed"
        # the counts above are the writers' side; each reader matches its writer on its own, and a /clock
        # that reaches the recorder before its /clock reader has matched is lost (CI saw chatter 1 and 2
        # logged at 0). The recorder does not report its matches, so warm up: a /clock at j us and a chatter
        # "w" every 10 ms until its status shows a /clock recorded (its sim time moved: the /clock reader
        # has matched) and the chatter reader acknowledged what was sent (it has matched too)
        j = 0
        while not (status and float(status[-1]["sim_time_s"]) > 0 and acknowledged(pub, timeout=0.01)):
            j += 1
            assert j < 3000, status[-1:]
            clock.publish(conversions.clock_msg(j * 1_000))
            pub.publish(String(data="w"))
            time.sleep(0.01)
        for k in range(1, 301):
            clock.publish(conversions.clock_msg(k * 1_000_000))
            pub.publish(String(data=str(k)))
            time.sleep(0.0005)  # (paced: about ten pairs per 5 ms take)
        assert acknowledged(pub)  # every chatter is in the recorder's queue (each /clock came before its pair)
        assert probe.wait_for(lambda: round(float(status[-1]["sim_time_s"]) * 1e3) == 300, timeout=30), status[-1:]
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=20)
    finally:
        probe.close()
        support.stop(proc)
    assert proc.returncode == 0, err
    got = support.bag_log(bag)
    chatter = [(t, int(m.data)) for topic, t, m in got if topic == "/chatter" and m.data != "w"]
    assert [k for _, k in chatter] == list(range(1, 301))
    # DDS orders the samples of one writer, not those of two: a chatter the writer had to resend (a lost
    # datagram, repaired after the next heartbeat) arrives after later /clock samples and is logged at a
    # later clock (once 37 at 38 ms). A recorder that logged by take, not by arrival, would log about nine
    # in ten of them at another time; so: at most 2 % off, and none by more than a take's 5 ms
    off = [(t, k) for t, k in chatter if t != k * 1_000_000]
    assert len(off) <= 6 and all(abs(t - k * 1_000_000) <= 5_000_000 for t, k in off), off[:10]


def test_a_bad_profile_is_refused_at_start_up(tmp_path):
    """profile:=none (a run without a recorder) or an unknown one: exit code 2 naming the parameter and the
    profiles it takes, no bag directory made."""
    for bad in ("none", "bogus"):
        proc = start_recorder(tmp_path / bad, f"profile:={bad}")
        _, err = proc.communicate(timeout=30)
        assert proc.returncode == 2 and f"profile: must be one of ['lean', 'all'], got '{bad}'" in err, err
        assert not (tmp_path / bad).exists()


@pytest.mark.parametrize("profile", ["lean", "all"])
def test_the_recorder_subscribes_to_the_topics_of_its_profile_only(tmp_path, profile):
    """Beside the recorder: /learner/weights (a stream lean leaves out), /controller/trials (a cell topic
    of both profiles) and /chatter (not of the cell). lean never subscribes to the stream (its status counts
    the topic as left out), all does; both record the other two; metadata.yaml names the profile."""
    import yaml
    from std_msgs.msg import Float64MultiArray

    from impedance_learning.ros.qos import LATCHED_QOS, STREAM_QOS

    bag = tmp_path / "rec"
    probe = Probe("recorder_profile_probe")
    status = recorder_status(probe)
    try:
        weights = probe.node.create_publisher(Float64MultiArray, "/learner/weights", STREAM_QOS)
        trials = probe.node.create_publisher(String, "/controller/trials", LATCHED_QOS)
        chatter = probe.node.create_publisher(String, "/chatter", QOS)
        proc = start_recorder(bag, f"profile:={profile}")
        subscribed = (trials, chatter) + ((weights,) if profile == "all" else ())
        assert probe.wait_for(lambda: all(p.get_subscription_count() == 1 for p in subscribed), timeout=30), \
            proc.stderr.read() if proc.poll() is not None else "not subscribed"
        if profile == "lean":  # it has seen the stream and left it out
            assert probe.wait_for(lambda: status and int(status[-1]["topics_left_out"]) == 1, timeout=30), status[-1:]
            assert weights.get_subscription_count() == 0
        weights.publish(Float64MultiArray(data=[1.0]))
        trials.publish(String(data="{}"))
        chatter.publish(String(data="c"))
        assert acknowledged(*subscribed)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=20)
    finally:
        probe.close()
        support.stop(proc)
    assert proc.returncode == 0, err
    topics = {topic for topic, _ in read(bag)}
    assert {"/controller/trials", "/chatter"} <= topics and ("/learner/weights" in topics) == (profile == "all")
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["custom_data"] == {"impedance_cell.record_profile": profile}


def test_a_failed_write_loses_that_message_only(tmp_path):
    """A write the bag refuses (OSError, BagError) is counted in write_errors and turns the status to ERROR;
    the other messages taken with it are written, and none is written twice."""
    import rclpy

    from impedance_learning.ros import wire
    from impedance_learning.nodes.recorder import RecorderNode

    ctx_args = ["recorder_test", "--ros-args", "-p", f"output:={tmp_path / 'rec'}"]
    rclpy.init(args=ctx_args)
    node = None
    try:
        node = RecorderNode()
        node.bag.add_topic("/a", "std_msgs/msg/String", [])
        node.bag.add_topic("/clock", "rosgraph_msgs/msg/Clock", [])
        node.recorded.update({"/a": 0, "/clock": 0})
        written = []
        real_write = node.bag.write

        def write(topic, data, log_time_ns):
            if data == b"bad":
                raise OSError("disk full")
            written.append((topic, data, log_time_ns))
            real_write(topic, data, log_time_ns)

        node.bag.write = write
        clock = wire.clock_wire(5_000_000)
        node._taken += [(30, 0, "/a", b"late"), (10, 1, "/clock", clock), (20, 2, "/a", b"bad"), (25, 3, "/a", b"ok")]
        assert node.write_taken() == node.take_period_ns
        assert written == [("/clock", clock, 5_000_000), ("/a", b"ok", 5_000_000), ("/a", b"late", 5_000_000)]
        assert node.counters["write_errors"] == 1 and node.counters["messages"] == 3
        assert "disk full" in node.diagnostics.error and node._taken == []
        node.write_taken()
        assert len(written) == 3
    finally:
        if node is not None:
            node.bag.write = real_write
            node.destroy_node()
        rclpy.try_shutdown()
