"""Integration tests of the recorder executable: a real process records a publisher of another process."""

import os
import signal
import subprocess
import sys

import pytest
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import String

from graph_probe import Probe

QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.RELIABLE,
                 durability=DurabilityPolicy.VOLATILE)
LATCHED = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)


def start_recorder(output):
    return subprocess.Popen([sys.executable, "-m", "impedance_learning.recorder_node", "--ros-args", "-p",
                             f"output:={output}"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True, env=dict(os.environ))


def read(bag):
    from rosbags.highlevel import AnyReader

    with AnyReader([bag]) as reader:
        return [(c.topic, reader.deserialize(raw, c.msgtype)) for c, _, raw in reader.messages()]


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
        probe.wait_for(lambda: False, timeout=1.0)  # let the last messages arrive
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=20)
    finally:
        probe.close()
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
