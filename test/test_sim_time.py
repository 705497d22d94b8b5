"""Sim time of the learners and the recorder without a second /clock reader (impedance_learning/sim_time.py):
real node processes, probed through the graph and their /diagnostics stamps."""

import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64MultiArray

from graph_probe import Probe
from impedance_learning.ros import conversions, streams, wire
from impedance_learning.ros.qos import CLOCK_QOS, STREAM_QOS

DT_NS = 1_000_000  # the smoke scenario's step


def start(module_args, extra):
    return subprocess.Popen([sys.executable, "-m", *module_args, "--ros-args", "-p", "use_sim_time:=true",
                             "-p", "diagnostics_period:=0.1", *extra], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True, env=dict(os.environ))


def stop(proc):
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=20)
    assert proc.returncode == 0, err


def clock_readers(probe):
    """Node names of the /clock subscriptions the graph shows (as ros2 topic info -v)."""
    return [i.node_name for i in probe.node.get_subscriptions_info_by_topic("/clock")]


def diagnostics_stamps(probe, status_name):
    stamps = []
    probe.node.create_subscription(DiagnosticArray, "/diagnostics", lambda m: stamps.extend(
        conversions.time_ns(m.header.stamp) for s in m.status if s.name == status_name), 10)
    return stamps


def zero_samples(first: int, n: int) -> bytes:
    """n parseable (all-zero, tracking-mode) samples of steps first .. first + n - 1."""
    size = streams.SAMPLE_SIZE
    return wire.multiarray_wire([(f"steps@{first}", n, n * size), ("field", size, size)], np.zeros(n * size))


@pytest.mark.parametrize("from_samples", [False, True])
def test_a_learner_takes_sim_time_from_clock_or_from_its_samples(from_samples):
    """Without sim_time_from_samples (ros2 run's default) the learner subscribes to /clock and follows it;
    with it (impedance_cell run) it has no /clock subscription and its sim time is the last sample's step
    times dt."""
    probe = Probe("sim_time_probe")
    proc = start(["impedance_learning.nodes.learner"], ["-p", f"sim_time_from_samples:={str(from_samples).lower()}"])
    try:
        stamps = diagnostics_stamps(probe, "learner: PCN, VCN, FCN")
        samples = probe.node.create_publisher(Float64MultiArray, "/controller/samples", STREAM_QOS)
        clock = probe.node.create_publisher(Clock, "/clock", CLOCK_QOS)
        assert probe.wait_for(lambda: samples.get_subscription_count() == 1 and stamps, timeout=30), \
            proc.stderr.read() if proc.poll() is not None else "learner not up"
        # (the learner made and dropped rclpy's /clock subscription before it made its samples one; a
        # participant announces its subscriptions in order, so once the samples reader has matched, the
        # graph holds the /clock one's fate)
        want_readers = [] if from_samples else ["learner"]
        assert probe.wait_for(lambda: clock_readers(probe) == want_readers, timeout=10), clock_readers(probe)
        clock.publish(conversions.clock_msg(5_000_000_000))
        samples.publish(zero_samples(0, 10))
        want = 9 * DT_NS if from_samples else 5_000_000_000
        assert probe.wait_for(lambda: stamps and stamps[-1] == want, timeout=10), stamps[-5:]
    finally:
        probe.close()
        stop(proc)


def test_the_recorder_follows_the_clock_it_records_with_one_subscription(tmp_path):
    """With use_sim_time the recorder has one /clock subscription (the one it records) and its node clock,
    seen in its /diagnostics stamps, follows the recorded /clock."""
    probe = Probe("recorder_clock_probe")
    proc = start(["impedance_learning.nodes.recorder"], ["-p", f"output:={tmp_path / 'bag'}"])
    try:
        stamps = diagnostics_stamps(probe, "recorder: bag")
        clock = probe.node.create_publisher(Clock, "/clock", CLOCK_QOS)
        assert probe.wait_for(lambda: clock.get_subscription_count() >= 1 and stamps, timeout=30), \
            proc.stderr.read() if proc.poll() is not None else "recorder not up"
        # (its rclpy /clock subscription was dropped before it made the recording one, which has matched:
        # announced in order, the graph holds both)
        assert probe.wait_for(lambda: clock_readers(probe) == ["recorder"], timeout=10), clock_readers(probe)
        for k in range(1, 40):
            clock.publish(conversions.clock_msg(7_000_000_000 + k * DT_NS))
            time.sleep(0.002)  # (paced as a cell's /clock comes, 500 Hz: not a wait for anything)
        # the node clock moves in steps of 10 ms of sim time: the last one set is within 10 ms of the last /clock
        assert probe.wait_for(lambda: stamps and 7_029_000_000 <= stamps[-1] <= 7_039_000_000, timeout=10), stamps[-5:]
    finally:
        probe.close()
        stop(proc)
