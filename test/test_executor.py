"""Tests of impedance_learning.executor (StepExecutor) and impedance_learning.fastpath (FastPath).

Each test runs nodes in its own rclpy Context, in this process; the executor spins in a thread.
"""

import contextlib
import threading
import time

import pytest
import rclpy

import support
from rcl_interfaces.srv import GetParameters
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from impedance_learning.ros import conversions, wire
from impedance_learning.ros.executor import StepExecutor
from impedance_learning.ros.fastpath import FastPath
from impedance_learning.ros.qos import CLOCK_QOS, STATE_QOS, STREAM_QOS

TIMEOUT_S = 10.0


@pytest.fixture
def context():
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    yield ctx
    rclpy.try_shutdown(context=ctx)


@contextlib.contextmanager
def spinning(context, *nodes, loop=None):
    """A StepExecutor spinning ``nodes`` in a thread (and ``loop`` started) for the with-block; then both
    stop, the spin thread must end, and the nodes are destroyed."""
    executor = StepExecutor(context=context)
    for node in nodes:
        executor.add_node(node)
    thread = threading.Thread(target=executor.spin, daemon=True)
    thread.start()
    if loop is not None:
        loop.start()
    try:
        yield executor
    finally:
        if loop is not None:
            loop.stop()
        executor.shutdown()
        thread.join(timeout=TIMEOUT_S)
        for node in nodes:
            node.destroy_node()
    assert not thread.is_alive()


def wait_until(predicate, timeout=TIMEOUT_S):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(0.01)
    return False


def test_step_executor_runs_timers_subscriptions_services_and_clients(context):
    """Every kind of entity a node of the cell uses gets its callback, and a client's future completes."""
    node = rclpy.create_node("exec_test", context=context)
    got, ticks = [], []
    node.create_timer(0.01, lambda: ticks.append(1))
    node.create_subscription(JointState, "exec_test/in", got.append, STATE_QOS)
    node.create_service(Trigger, "exec_test/trigger", lambda req, res: setattr(res, "success", True) or res)
    client = node.create_client(Trigger, "exec_test/trigger")
    pub = node.create_publisher(JointState, "exec_test/in", STATE_QOS)
    with spinning(context, node):
        assert wait_until(lambda: len(ticks) >= 3), "timer did not fire"
        assert wait_until(lambda: pub.get_subscription_count() == 1)
        for i in range(5):
            pub.publish(conversions.joint_state_msg(i, ["a"], [0.0], [0.0], [0.0]))
        assert wait_until(lambda: len(got) == 5), f"received {len(got)} of 5"
        assert [conversions.time_ns(m.header.stamp) for m in got] == list(range(5))
        assert client.wait_for_service(timeout_sec=TIMEOUT_S)
        future = client.call_async(Trigger.Request())
        assert wait_until(future.done) and future.result().success


def test_step_executor_serves_parameter_services(context):
    """The parameter services (what `ros2 param get` calls) answer under StepExecutor."""
    node = rclpy.create_node("exec_params", context=context)
    node.declare_parameter("answer", 42)
    asker = rclpy.create_node("exec_asker", context=context)
    client = asker.create_client(GetParameters, "/exec_params/get_parameters")
    with spinning(context, node, asker):
        assert client.wait_for_service(timeout_sec=TIMEOUT_S)
        future = client.call_async(GetParameters.Request(names=["answer"]))
        assert wait_until(future.done)
        assert future.result().values[0].integer_value == 42


def test_step_executor_sees_entities_created_while_spinning(context):
    """A subscription created after spin started is waited on (the wait set is rebuilt)."""
    node = rclpy.create_node("exec_late", context=context)
    got, ticks = [], []
    node.create_timer(0.01, lambda: ticks.append(1))
    with spinning(context, node):
        assert wait_until(lambda: len(ticks) >= 2)  # it spins, on a wait set built without the subscription
        node.create_subscription(JointState, "exec_late/in", got.append, STATE_QOS)
        pub = node.create_publisher(JointState, "exec_late/in", STATE_QOS)
        assert wait_until(lambda: pub.get_subscription_count() == 1)
        pub.publish(JointState())
        assert wait_until(lambda: len(got) == 1)


def test_fast_path_takes_its_subscriptions_away_from_the_executor(context):
    """Messages on a FastPath subscription reach its callback from the loop thread, never the executor's."""
    node = rclpy.create_node("fast_test", context=context)
    loop = FastPath(node)
    threads = []
    loop.create_subscription(JointState, "fast_test/in", lambda m: threads.append(threading.get_ident()),
                             STREAM_QOS)  # deep queue: no message is lost while the loop is busy
    pub = node.create_publisher(JointState, "fast_test/in", STREAM_QOS)
    with spinning(context, node, loop=loop):
        assert wait_until(lambda: pub.get_subscription_count() == 1)
        for _ in range(20):
            pub.publish(JointState())
        assert wait_until(lambda: len(threads) == 20), f"received {len(threads)} of 20"
        assert set(threads) == {loop._thread.ident}


def test_fast_path_raw_subscription_gets_cdr_bytes(context):
    """raw=True hands the callback the serialized message, which ros/wire.py parses."""
    node = rclpy.create_node("fast_raw", context=context)
    loop = FastPath(node)
    got = []
    loop.create_subscription(JointState, "fast_raw/in", got.append, STATE_QOS, raw=True)
    pub = node.create_publisher(JointState, "fast_raw/in", STATE_QOS)
    js_wire = wire.JointStateWire(["a", "b"])
    with spinning(context, node, loop=loop):
        assert wait_until(lambda: pub.get_subscription_count() == 1)
        pub.publish(js_wire.encode(7_000_000, (), (), [1.0, 2.0]))
        assert wait_until(lambda: len(got) == 1)
        ns, tau = wire.joint_command_from_wire(js_wire, got[0])
        assert isinstance(got[0], bytes) and ns == 7_000_000 and list(tau) == [1.0, 2.0]


def test_fast_path_keeps_sim_time_of_a_use_sim_time_node(context):
    """With use_sim_time the node's clock follows /clock although the loop polls the clock subscription."""
    node = rclpy.create_node("fast_clock", context=context,
                             parameter_overrides=[rclpy.parameter.Parameter("use_sim_time", value=True)])
    loop = FastPath(node, clock_poll_s=0.005)
    other = rclpy.create_node("clock_source", context=context)
    pub = other.create_publisher(Clock, "/clock", CLOCK_QOS)
    with spinning(context, node, other, loop=loop):
        assert wait_until(lambda: pub.get_subscription_count() == 1)
        for k in range(1, 50):
            pub.publish(conversions.clock_msg(k * 1_000_000))
            time.sleep(0.002)
        assert wait_until(lambda: node.get_clock().now().nanoseconds == 49_000_000), node.get_clock().now()
        assert node._time_source._clock_sub.callback_group is loop.group


def test_a_passive_subscription_is_taken_first_when_another_wakes_the_loop(context):
    """passive=True: the wake-up caused by a waited-on topic hands over the passive message first (the
    wrench before its joint state, in the controller)."""
    node = rclpy.create_node("fast_passive", context=context)
    loop = FastPath(node)
    order = []
    loop.create_subscription(JointState, "fast_passive/side", lambda m: order.append("side"), STATE_QOS,
                             passive=True)
    loop.create_subscription(JointState, "fast_passive/main", lambda m: order.append("main"), STATE_QOS)
    side = node.create_publisher(JointState, "fast_passive/side", STATE_QOS)
    main = node.create_publisher(JointState, "fast_passive/main", STATE_QOS)
    wakes = []
    loop.on_idle = lambda now_ns: wakes.append(now_ns) or 1_000_000
    with spinning(context, node, loop=loop):
        assert wait_until(lambda: side.get_subscription_count() == 1 and main.get_subscription_count() == 1)
        assert wait_until(lambda: len(wakes) >= 2)  # the loop's first wake-ups (start, wait-set build) are over
        side.publish(JointState())
        main.publish(JointState())
        assert wait_until(lambda: "main" in order), order
        assert order == ["side", "main"]


def test_a_passive_message_waits_for_a_wake_up(context):
    """A passive subscription is not in the wait set: with a long idle timeout its message stays queued
    until something else wakes the loop."""
    node = rclpy.create_node("fast_passive_idle", context=context)
    loop = FastPath(node)
    wakes = []
    loop.on_idle = lambda now_ns: wakes.append(now_ns) or 5_000_000_000  # wait up to 5 s between wake-ups
    got = []
    loop.create_subscription(JointState, "fast_passive_idle/side", got.append, STATE_QOS, passive=True)
    loop.create_subscription(JointState, "fast_passive_idle/main", got.append, STATE_QOS)
    side = node.create_publisher(JointState, "fast_passive_idle/side", STATE_QOS)
    main = node.create_publisher(JointState, "fast_passive_idle/main", STATE_QOS)
    with spinning(context, node, loop=loop):
        assert wait_until(lambda: side.get_subscription_count() == 1 and main.get_subscription_count() == 1)
        main.publish(JointState())  # a wake-up, after which the loop waits 5 s
        assert wait_until(lambda: len(got) == 1)
        woken = len(wakes)
        side.publish(JointState())
        time.sleep(0.5)  # (the window in which a wake-up by the passive message would show: none must)
        assert len(got) == 1 and len(wakes) == woken, "a passive message woke the loop"
        main.publish(JointState())
        assert wait_until(lambda: len(got) == 3)
        assert len(wakes) == woken + 1  # both taken at the one wake-up the waited-on topic caused


@contextlib.contextmanager
def ten_queued_on_a_rationed_subscription(context, name: str):
    """A loop with one rationed subscription, ten messages published on it, and the first one taken (armed
    at creation without a grant: one message, and no second within 0.3 s); yields (loop, got)."""
    node = rclpy.create_node(name, context=context)
    loop = FastPath(node, drain=True)
    got = []
    loop.create_subscription(JointState, f"{name}/weights", got.append, STREAM_QOS, rationed=True)
    pub = node.create_publisher(JointState, f"{name}/weights", STREAM_QOS)
    with spinning(context, node, loop=loop):
        assert wait_until(lambda: pub.get_subscription_count() == 1)
        for _ in range(10):
            pub.publish(JointState())
        assert wait_until(lambda: len(got) == 1)
        time.sleep(0.3)  # (the window in which a second message would be taken: none must)
        assert len(got) == 1
        yield loop, got


def test_a_rationed_subscription_gives_one_message_per_new_step(context):
    """rationed=True: of ten queued messages the loop takes one, and one more after each new_step."""
    with ten_queued_on_a_rationed_subscription(context, "fast_rationed") as (loop, got):
        for n in (2, 3):
            with loop.lock:
                loop.new_step()
            loop._wake.trigger()
            assert wait_until(lambda: len(got) == n)
            time.sleep(0.1)
            assert len(got) == n


def test_a_rationed_subscription_gives_more_while_the_granted_time_lasts(context):
    """new_step(until): of ten queued messages, all are taken while the time granted lasts."""
    with ten_queued_on_a_rationed_subscription(context, "fast_rationed_time") as (loop, got):
        with loop.lock:
            loop.new_step(time.monotonic_ns() + 5_000_000_000)
        loop._wake.trigger()
        assert wait_until(lambda: len(got) == 10)


def test_a_rationed_message_is_taken_after_on_idle(context):
    """A rationed message and a waited-on one of the same wake-up: on_idle (the controller's answer) runs
    before the rationed callback."""
    node = rclpy.create_node("fast_rationed_order", context=context)
    loop = FastPath(node, drain=True)
    order = []
    loop.create_subscription(JointState, "fast_rationed_order/weights", lambda m: order.append("weights"),
                             STREAM_QOS, rationed=True)
    loop.create_subscription(JointState, "fast_rationed_order/main", lambda m: order.append("main"), STATE_QOS)
    weights = node.create_publisher(JointState, "fast_rationed_order/weights", STREAM_QOS)
    main = node.create_publisher(JointState, "fast_rationed_order/main", STATE_QOS)
    loop.on_idle = lambda now_ns: (order.append("idle") if "main" in order and "idle" not in order
                                   else None) or 5_000_000_000
    assert wait_until(lambda: weights.get_subscription_count() == 1 and main.get_subscription_count() == 1)
    weights.publish(JointState())  # both queued before the loop starts: its first wake-up finds both
    main.publish(JointState())
    time.sleep(0.2)
    with spinning(context, node, loop=loop):
        assert wait_until(lambda: "weights" in order), order
        assert order.index("main") < order.index("idle") < order.index("weights"), order


def test_a_raw_publisher_sends_the_cdr_bytes(context):
    """FastPath.raw_publisher publishes CDR bytes as Publisher.publish does, from the loop's thread and
    from others; with an rclpy without publish_raw it is Publisher.publish itself."""
    node = rclpy.create_node("fast_rawpub", context=context)
    loop = FastPath(node)
    got = []
    loop.create_subscription(JointState, "fast_rawpub/in", got.append, STREAM_QOS, raw=True)
    pub = node.create_publisher(JointState, "fast_rawpub/in", STREAM_QOS)
    publish = loop.raw_publisher(pub)
    assert publish != pub.publish
    js_wire = wire.JointStateWire(["a", "b"])
    data = [js_wire.encode(k * 1_000_000, (), (), [float(k), 2.0]) for k in range(5)]
    loop.on_idle = lambda now_ns: (data and got and publish(data.pop(0))) or 1_000_000  # from the loop thread
    with spinning(context, node, loop=loop):
        assert wait_until(lambda: pub.get_subscription_count() == 1)
        publish(js_wire.encode(99, (), (), [0.0, 0.0]))  # from this thread
        assert wait_until(lambda: len(got) == 6), len(got)
    assert wire.joint_command_from_wire(js_wire, got[0])[0] == 99
    assert [wire.joint_command_from_wire(js_wire, g)[0] for g in got[1:]] == [k * 1_000_000 for k in range(5)]

    class OtherPublisher:
        def publish(self, msg):
            pass

    other = OtherPublisher()
    assert FastPath.raw_publisher(loop, other) == other.publish


def test_a_polled_subscription_is_dispatched_by_no_thread_and_gives_its_newest_message(context):
    """create_polled_subscription: neither the loop nor the executor takes its messages (its callback would
    raise, and be counted); take_newest returns the newest queued message, then None."""
    from impedance_learning.ros.fastpath import take_newest

    node = rclpy.create_node("fast_polled", context=context)
    loop = FastPath(node)
    sub = loop.create_polled_subscription(JointState, "fast_polled/in", STREAM_QOS, raw=True)
    woke, wakes = [], []
    loop.on_idle = lambda now_ns: wakes.append(now_ns) or 1_000_000  # a wake-up every millisecond
    loop.create_subscription(JointState, "fast_polled/other", woke.append, STATE_QOS)  # wakes the loop
    pub = node.create_publisher(JointState, "fast_polled/in", STREAM_QOS)
    other = node.create_publisher(JointState, "fast_polled/other", STATE_QOS)
    js_wire = wire.JointStateWire(["a"])
    with spinning(context, node, loop=loop):
        assert wait_until(lambda: pub.get_subscription_count() == 1 and other.get_subscription_count() == 1)
        for k in range(3):
            pub.publish(js_wire.encode(k, (), (), [1.0]))
        other.publish(JointState())
        assert wait_until(lambda: woke)
        n = len(wakes)
        assert wait_until(lambda: len(wakes) >= n + 20)  # twenty loop turns with the messages queued
        assert loop.errors == 0
        newest = take_newest(sub)
        assert newest is not None and wire.joint_command_from_wire(js_wire, newest)[0] == 2
        assert take_newest(sub) is None


def test_with_info_the_callback_gets_the_reception_time(context):
    """with_info=True: the callback gets (message, info), info["received_timestamp"] on the system clock,
    between the publish and the callback."""
    node = rclpy.create_node("fast_info", context=context)
    loop = FastPath(node)
    got = []
    loop.create_subscription(JointState, "fast_info/in", lambda m, info: got.append((time.time_ns(), info)),
                             STATE_QOS, raw=True, with_info=True)
    pub = node.create_publisher(JointState, "fast_info/in", STATE_QOS)
    with spinning(context, node, loop=loop):
        assert wait_until(lambda: pub.get_subscription_count() == 1)
        before = time.time_ns()
        pub.publish(JointState())
        assert wait_until(lambda: got)
    called, info = got[0]
    assert before <= info["received_timestamp"] <= called


def test_the_loop_thread_has_an_os_thread_name(context):
    """top -H and /proc show the loop thread as <node>-loop."""
    node = rclpy.create_node("fast_named", context=context)
    loop = FastPath(node)
    with spinning(context, node, loop=loop):
        assert wait_until(lambda: loop._thread.native_id is not None)
        from pathlib import Path

        comm = Path(f"/proc/self/task/{loop._thread.native_id}/comm")
        assert wait_until(lambda: comm.read_text().strip() == "fast_named-loop"), comm.read_text()


def test_loops_of_gives_a_nodes_loops_and_keeps_no_node_alive(context):
    import gc
    import weakref

    from impedance_learning.ros.fastpath import loops_of

    node, other = rclpy.create_node("fast_a", context=context), rclpy.create_node("fast_b", context=context)
    loops = [FastPath(node), FastPath(node)]
    other_loop = FastPath(other)
    assert set(map(id, loops_of(node))) == set(map(id, loops)) and loops_of(other) == [other_loop]
    gone = weakref.ref(node)
    node.destroy_node()
    del node, loops
    gc.collect()
    assert gone() is None
    other.destroy_node()


_POLICIES_SCRIPT = """
import json, os, sys, time
args = json.loads(sys.argv[1])
if args["refuse_fifo"]:  # as a kernel without permission would (EPERM): before anything calls it
    real = os.sched_setscheduler
    def refuse(pid, policy, param):
        if policy == os.SCHED_FIFO:
            raise PermissionError(1, "Operation not permitted")
        return real(pid, policy, param)
    os.sched_setscheduler = refuse
import rclpy
from impedance_learning.ros.fastpath import FastPath
rclpy.init()
node = rclpy.create_node("batch_probe")
loop = FastPath(node, batch_dds=args["batch"], priority=args["priority"])
loop.start()
deadline = time.monotonic() + 5.0  # the loop thread sets its own policy when it starts
while args["priority"] > 0 and not args["refuse_fifo"] and loop.loop_policy == "SCHED_OTHER" and time.monotonic() < deadline:
    time.sleep(0.01)
time.sleep(0.2)
out = {"batched": loop.dds_threads_batched, "fifo": loop.dds_threads_fifo, "loop_policy": loop.loop_policy,
       "threads": []}
for tid in os.listdir("/proc/self/task"):
    with open(f"/proc/self/task/{tid}/comm") as f:
        out["threads"].append([f.read().strip(), os.sched_getscheduler(int(tid)),
                               os.sched_getparam(int(tid)).sched_priority])
loop.stop()
node.destroy_node()
rclpy.try_shutdown()
print(json.dumps(out))
"""


def _thread_policies(batch: bool, priority: int = 0, refuse_fifo: bool = False) -> dict:
    """{"batched": n, "fifo": n, "loop_policy": str, "threads": [[name, policy, priority], ...]} of a fresh
    process whose FastPath started with ``batch_dds`` and ``priority`` (its own process: the policies would
    stay on this test process's threads); ``refuse_fifo`` makes SCHED_FIFO fail as without permission."""
    import json
    import subprocess
    import sys

    args = json.dumps({"batch": batch, "priority": priority, "refuse_fifo": refuse_fifo})
    done = subprocess.run([sys.executable, "-c", _POLICIES_SCRIPT, args], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    out = json.loads(done.stdout.strip().splitlines()[-1])
    out["stderr"] = done.stderr
    return out


def test_batch_dds_puts_every_fast_dds_thread_and_no_other_under_sched_batch():
    import os

    got = _thread_policies(batch=True)
    dds = [p for name, p, _ in got["threads"] if name.startswith("dds.")]
    others = [p for name, p, _ in got["threads"] if not name.startswith("dds.")]
    assert len(dds) >= 3, got  # at least the event, a shared-memory and a UDP receive thread
    assert got["batched"] == len(dds)
    assert set(dds) == {os.SCHED_BATCH}
    assert others and set(others) == {os.SCHED_OTHER}


def test_without_batch_dds_the_fast_dds_threads_keep_the_default_policy():
    import os

    got = _thread_policies(batch=False)
    assert got["batched"] == 0
    assert {p for _, p, _ in got["threads"]} == {os.SCHED_OTHER}


def test_loop_priority_puts_the_loop_thread_and_every_fast_dds_thread_and_no_other_under_sched_fifo():
    import os

    support.require("fifo")
    got = _thread_policies(batch=True, priority=37)
    fifo = {name: prio for name, p, prio in got["threads"] if p == os.SCHED_FIFO}
    dds = [name for name, _, _ in got["threads"] if name.startswith("dds.")]
    assert len(dds) >= 3, got
    assert set(fifo) == set(dds) | {"batch_prob-loop"}, got  # the loop thread by its OS name
    assert set(fifo.values()) == {37}
    assert got["fifo"] == len(dds) and got["batched"] == 0  # FIFO replaces SCHED_BATCH
    assert got["loop_policy"] == "SCHED_FIFO 37"
    others = {p for name, p, _ in got["threads"] if name not in fifo}
    assert others == {os.SCHED_OTHER}


def test_a_refused_loop_priority_warns_and_falls_back_to_the_default_policy_and_batch():
    import os

    got = _thread_policies(batch=True, priority=50, refuse_fifo=True)
    assert got["loop_policy"] == "SCHED_OTHER" and got["fifo"] == 0
    assert not [t for t in got["threads"] if t[1] == os.SCHED_FIFO]
    dds = {p for name, p, _ in got["threads"] if name.startswith("dds.")}
    assert dds == {os.SCHED_BATCH} and got["batched"] >= 3
    assert "loop_priority: cannot put the Fast DDS threads under SCHED_FIFO 50" in got["stderr"]
