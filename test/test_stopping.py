"""impedance_learning/ros/process.py: stop signals taken by a thread of their own, and a stopping node's wait
for its readers' acknowledgments (what makes a bag end with the simulator's last state)."""

import contextlib
import signal
import subprocess
import sys
import textwrap
import time

import pytest
import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64

import support
from impedance_learning.ros.fastpath import FastPath
from impedance_learning.ros.process import finish, wait_for_acknowledgments

TOPIC = "/stopping_probe"
RELIABLE = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
BEST_EFFORT = QoSProfile(depth=1000, reliability=ReliabilityPolicy.BEST_EFFORT)

# A reader in its own process (so it can be paused with SIGSTOP), reliable or best effort (argv[1]): prints
# "ready", and after a line on its stdin, once nothing has arrived for 1 s, every value it received.
READER = textwrap.dedent(f"""
    import sys, threading, time
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Float64

    rclpy.init()
    node = rclpy.create_node("stopping_reader")
    got, last = [], [time.monotonic()]
    def take(m):
        got.append(int(m.data))
        last[0] = time.monotonic()
    node.create_subscription(Float64, "{TOPIC}", take,
                             QoSProfile(depth=1000, reliability=getattr(ReliabilityPolicy, sys.argv[1])))
    asked = threading.Event()
    threading.Thread(target=lambda: (sys.stdin.readline(), asked.set()), daemon=True).start()
    print("ready", flush=True)
    while not (asked.is_set() and time.monotonic() - last[0] > 1.0):
        rclpy.spin_once(node, timeout_sec=0.05)
    print(",".join(map(str, got)), flush=True)
    node.destroy_node()
    rclpy.try_shutdown()
""")


def start_reader(reliability: str = "RELIABLE"):
    proc = subprocess.Popen([sys.executable, "-c", READER, reliability], stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "ready", proc.stderr.read()
    return proc


def received(reader) -> list[int]:
    """What the reader received, once nothing more arrives."""
    reader.send_signal(signal.SIGCONT)
    out, err = reader.communicate("done\n", timeout=30)
    assert reader.returncode == 0, err
    line = out.strip().splitlines()[-1] if out.strip() else ""
    return [int(v) for v in line.split(",")] if line else []


@pytest.fixture
def writer():
    with support.own_context_node("stopping_writer") as node:
        yield node


def matched(pub, timeout=20.0) -> None:
    end = time.monotonic() + timeout
    while pub.get_subscription_count() < 1:
        assert time.monotonic() < end, "the reader was not matched"
        time.sleep(0.01)


@contextlib.contextmanager
def paused_reader(writer, qos):
    """A publisher of ``writer`` with ``qos`` and a matched reader process, paused for the with-block;
    yields (publisher, reader). The reader resumes afterwards, whatever happened."""
    reader = start_reader("RELIABLE" if qos is RELIABLE else "BEST_EFFORT")
    try:
        pub = writer.create_publisher(Float64, TOPIC, qos)
        matched(pub)
        reader.send_signal(signal.SIGSTOP)
        yield pub, reader
    finally:
        reader.send_signal(signal.SIGCONT)


def test_a_paused_reader_is_waited_for_until_the_timeout_and_acknowledges_once_resumed(writer):
    with paused_reader(writer, RELIABLE) as (pub, reader):
        for i in range(200):
            pub.publish(Float64(data=float(i)))
        t0 = time.monotonic()
        assert wait_for_acknowledgments([pub], timeout_s=0.5) == [TOPIC]
        took = time.monotonic() - t0
        assert took >= 0.45, took  # it waited the timeout (a lower bound: a slow machine waits longer)
        reader.send_signal(signal.SIGCONT)
        assert wait_for_acknowledgments([pub], timeout_s=10.0) == []
    assert received(reader) == list(range(200))


def test_a_second_signal_cuts_the_wait_short(writer):
    with paused_reader(writer, RELIABLE) as (pub, reader):
        pub.publish(Float64(data=0.0))
        t0 = time.monotonic()
        assert wait_for_acknowledgments([pub], timeout_s=300.0, cut_short=lambda: True) == [TOPIC]
        assert time.monotonic() - t0 < 150.0  # one 50 ms slice, not the 300 s (any machine, any phase)
    received(reader)


def test_best_effort_publishers_are_not_waited_for(writer):
    with paused_reader(writer, BEST_EFFORT) as (pub, reader):
        pub.publish(Float64(data=0.0))
        t0 = time.monotonic()
        assert wait_for_acknowledgments([pub], timeout_s=300.0) == []
        assert time.monotonic() - t0 < 150.0  # not waited for: far less than the 300 s
    received(reader)


def test_finish_stops_the_step_loop_first_then_names_what_is_unacknowledged(writer, monkeypatch):
    """finish: the step loop is stopped before the wait for acknowledgments begins, once; the topic the
    paused reader did not acknowledge is named."""
    from impedance_learning.ros import process

    events = []
    loop = FastPath(writer)
    loop.stop = lambda: events.append("loop stopped")
    real_wait = process.wait_for_acknowledgments

    def wait(*args, **kwargs):
        events.append("wait begins")
        return real_wait(*args, **kwargs)

    monkeypatch.setattr(process, "wait_for_acknowledgments", wait)
    with paused_reader(writer, RELIABLE) as (pub, reader):
        pub.publish(Float64(data=0.0))
        assert finish(writer, timeout_s=0.5) == [TOPIC]
        assert events == ["loop stopped", "wait begins"]
    received(reader)


def test_a_publisher_of_a_shut_down_context_has_nothing_to_wait_for():
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node("stopping_shut_down", context=ctx)
    pub = node.create_publisher(Float64, TOPIC, RELIABLE)
    rclpy.shutdown(context=ctx)
    try:
        assert wait_for_acknowledgments([pub], timeout_s=5.0) == []
    finally:
        node.destroy_node()


# StopSignals in a process of its own (it blocks the signals and installs handlers): the first signal
# requests the stop and wakes, the second hurries; both are taken by the watcher thread.
SIGNALS_CHILD = textwrap.dedent("""
    import os, signal, sys, threading, time
    from impedance_learning.ros.process import StopSignals

    woken = threading.Event()
    stop = StopSignals(woken.set)
    stop.start()
    blocked = {signal.SIGINT, signal.SIGTERM} <= signal.pthread_sigmask(signal.SIG_BLOCK, [])
    os.kill(os.getpid(), signal.SIGTERM)
    assert woken.wait(5.0)
    first = (stop.requested, stop.hurried)
    os.kill(os.getpid(), signal.SIGINT)
    end = time.monotonic() + 5.0
    while not stop.hurried and time.monotonic() < end:
        time.sleep(0.01)
    print(blocked, first, (stop.requested, stop.hurried), [signal.Signals(s).name for s in stop.received])
""")


def test_stop_signals_request_then_hurry_the_stop():
    out = subprocess.run([sys.executable, "-c", SIGNALS_CHILD], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "True (True, False) (True, True) ['SIGTERM', 'SIGINT']"


# The fallback: a thread started before the signals were blocked (as numpy's may be under ``python -m``)
# is the only one that can receive them; the Python-level handler then takes the stop in the main thread.
UNBLOCKED_CHILD = textwrap.dedent("""
    import os, signal, threading, time
    from impedance_learning.ros.process import StopSignals

    threading.Thread(target=lambda: time.sleep(60), daemon=True).start()  # SIGINT not blocked in it
    stop = StopSignals()
    stop.start()
    os.kill(os.getpid(), signal.SIGINT)
    end = time.monotonic() + 5.0
    while not stop.requested and time.monotonic() < end:
        time.sleep(0.01)
    print(stop.requested, [signal.Signals(s).name for s in stop.received])
""")


def test_a_signal_reaching_a_thread_that_never_blocked_it_is_taken_too():
    out = subprocess.run([sys.executable, "-c", UNBLOCKED_CHILD], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "True ['SIGINT']"


# A node process (run_node) with a reliable publisher (depth 1000): prints "matched" once it sees the reader,
# publishes BURST values in one go a second later and prints "published", then idles until stopped.
BURST = 800
WRITER = textwrap.dedent(f"""
    import sys, time
    from rclpy.node import Node
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Float64
    from impedance_learning.ros.process import run_node

    class Writer(Node):
        def __init__(self):
            super().__init__("stopping_writer_node")
            self.pub = self.create_publisher(Float64, "{TOPIC}",
                                             QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
            self.matched_at = None
            self.create_timer(0.01, self.tick)

        def tick(self):
            if self.matched_at is None and self.pub.get_subscription_count() > 0:
                self.matched_at = time.monotonic()
                print("matched", flush=True)
            if self.matched_at is not None and time.monotonic() - self.matched_at > 1.0:
                for i in range({BURST}):
                    self.pub.publish(Float64(data=float(i)))
                print("published", flush=True)
                self.matched_at = float("inf")

    sys.exit(run_node(Writer, "stopping_writer_node", args=[]))
""")


def test_a_stopped_node_delivers_everything_it_published_to_a_reader_that_fell_behind():
    """A burst of 800 messages to a paused reader (more than its transport queue holds: some are lost
    and must be resent), the reader resumed and the writer stopped at once: the writer waits until the
    reader has them all. Without that wait the reader missed some (and the bag the simulator's last
    241 ms, test_faults.py)."""
    reader = start_reader()
    writer = subprocess.Popen([sys.executable, "-c", WRITER], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              text=True)
    try:
        assert writer.stdout.readline().strip() == "matched", writer.stderr.read()
        time.sleep(0.5)  # the reader's side of the discovery done too
        reader.send_signal(signal.SIGSTOP)
        assert writer.stdout.readline().strip() == "published", writer.stderr.read()
        time.sleep(0.1)
        reader.send_signal(signal.SIGCONT)
        writer.send_signal(signal.SIGINT)
        _, err = writer.communicate(timeout=30)
    finally:
        reader.send_signal(signal.SIGCONT)
        if writer.poll() is None:
            writer.kill()
    assert writer.returncode == 0, err
    assert "shut down cleanly" in err and "Traceback" not in err, err
    assert received(reader) == list(range(BURST))
