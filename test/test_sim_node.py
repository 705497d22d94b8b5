"""Integration tests of the sim_node executable: a real process, probed from a separate rclpy context."""

import os
import shutil
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.srv import GetParameters
from sensor_msgs.msg import JointState

import ros_reference
import support
from graph_probe import Probe
from impedance_learning.ros import conversions
from impedance_learning.ros.qos import STATE_PUB_QOS, STATE_QOS
from support import sim_status, start_sim, stop

NAMES = ["joint1", "joint2", "joint3", "joint4"]


@pytest.fixture(scope="module")
def sim():
    """A lockstep sim_node and a probe commanding it, in the module's domain (the tests that use it one
    after the other)."""
    proc = start_sim("diagnostics_period:=0.1")
    probe = Probe("sim_probe")
    states, diags = [], []
    lock = threading.Lock()

    def on_state(msg):
        with lock:
            states.append(msg)

    probe.node.create_subscription(JointState, "/joint_states", on_state, STATE_QOS)
    probe.node.create_subscription(DiagnosticArray, "/diagnostics", diags.append, 10)
    cmd_pub = probe.node.create_publisher(JointState, "/joint_commands", STATE_QOS)
    assert probe.wait_for(lambda: cmd_pub.get_subscription_count() == 1 and states, timeout=20), \
        "sim_node did not come up"
    probe.domain = int(os.environ["ROS_DOMAIN_ID"])
    yield proc, probe, states, diags, cmd_pub
    probe.close()
    if proc.poll() is None:
        stop(proc)


def test_graph_shows_topics_with_types(sim):
    """Topic names and types are what ros2 topic list -t would show, with one publisher each."""
    _, probe, *_ = sim
    expected = {"/clock": "rosgraph_msgs/msg/Clock", "/joint_states": "sensor_msgs/msg/JointState",
                "/ft_sensor/wrench": "geometry_msgs/msg/WrenchStamped", "/ee_pose": "geometry_msgs/msg/PoseStamped",
                "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray"}
    assert probe.wait_for(lambda: expected.items() <= {
        n: t[0] for n, t in probe.node.get_topic_names_and_types()}.items(), timeout=10)
    for name in expected:
        assert probe.node.count_publishers(name) == 1
    # (a node's name reaches the graph apart from its topics: in a slow phase of the VM seconds later)
    assert probe.wait_for(lambda: ("sim", "/") in probe.node.get_node_names_and_namespaces(), timeout=30)


def test_the_simulator_process_maps_the_compiled_dynamics_and_not_pinocchio(sim):
    """The arm's dynamics are the compiled kernels.planar_dynamics (numba is in the simulator's process);
    Pinocchio, the tests' oracle, is not (about 50 MiB a process)."""
    proc, probe, states, *_ = sim
    assert probe.wait_for(lambda: states, timeout=20)
    with open(f"/proc/{proc.pid}/maps") as f:
        maps = f.read()
    assert "llvmlite" in maps and "pinocchio" not in maps


def test_parameters_answer_through_parameter_services(sim):
    """/sim/get_parameters returns mode = lockstep and scenario = smoke (what ros2 param get uses)."""
    _, probe, *_ = sim
    client = probe.node.create_client(GetParameters, "/sim/get_parameters")
    assert client.wait_for_service(timeout_sec=10)
    future = client.call_async(GetParameters.Request(names=["mode", "scenario"]))
    assert probe.wait_for(future.done, timeout=10)
    values = future.result().values
    assert values[0].string_value == "lockstep" and values[1].string_value == "smoke"


def test_lockstep_advances_only_on_the_matching_command(sim):
    """A command stamped with the current state advances sim time by one step; a stale one does not (the
    simulator counts it stale, and the state stays)."""
    _, probe, states, diags, cmd_pub = sim
    last = conversions.time_ns(states[-1].header.stamp)
    n = len(states)
    cmd_pub.publish(ros_reference.joint_command_msg(last, NAMES, np.zeros(4)))
    assert probe.wait_for(lambda: len(states) > n and conversions.time_ns(states[-1].header.stamp) == last + 1_000_000)
    stale = int(sim_status(diags)[1].get("stale_commands", 0))
    cmd_pub.publish(ros_reference.joint_command_msg(last, NAMES, np.zeros(4)))  # answers an old state
    assert probe.wait_for(lambda: int(sim_status(diags)[1].get("stale_commands", 0)) == stale + 1, timeout=10)
    assert conversions.time_ns(states[-1].header.stamp) == last + 1_000_000
    assert int(sim_status(diags)[1]["steps"]) == last // 1_000_000 + 1


def test_bad_commands_are_counted_and_dropped(sim):
    """NaN and unknown-joint commands do not step the sim and show up in /diagnostics."""
    _, probe, states, diags, cmd_pub = sim
    now = conversions.time_ns(states[-1].header.stamp)
    bad = ros_reference.joint_command_msg(now, NAMES, np.zeros(4))
    bad.effort = [0.0, float("nan"), 0.0, 0.0]
    cmd_pub.publish(bad)
    other = ros_reference.joint_command_msg(now, ["a", "b", "c", "d"], np.zeros(4))
    cmd_pub.publish(other)

    def rejected():
        for d in diags[-3:]:
            kv = {v.key: v.value for v in d.status[0].values}
            if int(kv["rejected_commands"]) >= 2:
                return True
        return False

    assert probe.wait_for(rejected, timeout=5)
    assert conversions.time_ns(states[-1].header.stamp) == now
    assert all(np.all(np.isfinite(s.position)) for s in states)


def test_a_second_commander_is_refused_until_it_leaves(sim):
    """Two publishers on /joint_commands: a well-formed command at the current stamp does not step the
    lockstep simulator; /diagnostics says ERROR naming both nodes, command_conflicts = 1, the refused
    command counted. Once the second publisher is gone, a command at the current stamp steps it again."""
    _, probe, states, diags, cmd_pub = sim
    rogue = Probe("rogue", domain=probe.domain)  # a participant of its own, as a rogue is: it leaves by closing
    second = rogue.node.create_publisher(JointState, "/joint_commands", STATE_QOS)  # (nothing destroyed in a spin)
    try:
        assert probe.wait_for(lambda: second.get_subscription_count() == 1, timeout=10)
        now = conversions.time_ns(states[-1].header.stamp)
        for pub in (cmd_pub, second):  # the rightful command and the rogue's, both well formed
            pub.publish(ros_reference.joint_command_msg(now, NAMES, np.zeros(4)))

        def refused():
            st, kv = sim_status(diags)
            return st is not None and kv.get("refused_commands") == "2"

        assert probe.wait_for(refused, timeout=10)
        # (both names, once the simulator's graph knows the rogue's node: it names them as they come)
        assert probe.wait_for(lambda: "(rogue, sim_probe)" in sim_status(diags)[0].message, timeout=10), \
            sim_status(diags)[0].message
        st, kv = sim_status(diags)
        assert st.level == b"\x02" and "2 publishers on /joint_commands" in st.message, st.message
        assert "no command applied" in st.message
        assert kv["command_conflicts"] == "1" and kv["extra_command_publishers"] == "1"
        assert conversions.time_ns(states[-1].header.stamp) == now  # no step
    finally:
        rogue.close()
    assert probe.wait_for(lambda: cmd_pub.get_subscription_count() == 1, timeout=10)

    def again():
        st, kv = sim_status(diags)
        return st is not None and kv.get("extra_command_publishers") == "0"

    assert probe.wait_for(again, timeout=10)
    cmd_pub.publish(ros_reference.joint_command_msg(now, NAMES, np.zeros(4)))
    assert probe.wait_for(lambda: conversions.time_ns(states[-1].header.stamp) == now + 1_000_000, timeout=10)
    assert probe.wait_for(lambda: sim_status(diags)[0].level != b"\x02", timeout=10)
    assert sim_status(diags)[1]["command_conflicts"] == "1"


def test_sigint_exits_cleanly(sim):
    """SIGINT ends the node with exit code 0 and a clean shutdown line. (The last test of this simulator:
    its command publisher goes with it, else the later tests' simulators would see two commanders.)"""
    proc, probe, *_ = sim
    probe.close()
    code, _, err = stop(proc)
    assert code == 0, err
    assert "shut down cleanly" in err


@pytest.mark.parametrize("param, name", [("command_timeout:=100.0", "command_timeout"),
                                         ("scenario:=no_such_scenario", "scenario")])
def test_bad_parameter_stops_start_up_naming_it(param, name):
    """A parameter out of range, or a scenario that does not exist: exit code 2 and the message names it."""
    proc = start_sim(param)
    try:
        proc.wait(timeout=30)
    finally:
        code, _, err = stop(proc)
    assert code == 2 and name in err, err


def watch(proc_params, topic_types):
    """Start a sim with ``proc_params`` and a probe subscribed to {topic: (type, qos)}; returns
    (proc, probe, {topic: [messages]})."""
    proc = start_sim(*proc_params)
    probe = Probe("fault_probe")
    got = {t: [] for t in topic_types}
    for t, (typ, qos) in topic_types.items():
        probe.node.create_subscription(typ, t, got[t].append, qos)
    return proc, probe, got


def consecutive(states, i) -> bool:
    """States i - 1 and i are one step apart (1 ms)."""
    return conversions.time_ns(states[i].header.stamp) - conversions.time_ns(states[i - 1].header.stamp) == 1_000_000


def first_safe_stop(states, tau):
    """(index of the last state carrying the commanded ``tau``, index of the first later state whose torque
    is the safe stop's -2 qdot of the state one step before it), None where there is none."""
    commanded = [i for i, s in enumerate(states) if np.allclose(s.effort, tau)]
    if not commanded:
        return None, None
    last = commanded[-1]
    stopped = next((i for i in range(last + 1, len(states)) if consecutive(states, i)
                    and np.allclose(states[i].effort, -2.0 * np.asarray(states[i - 1].velocity), atol=1e-9)), None)
    return last, stopped


def test_lockstep_reports_a_missing_command_after_lockstep_timeout():
    """No controller: sim time stays at 0, and after lockstep_timeout /diagnostics carries an ERROR naming
    the missing command, command_timeouts = 1 (once per stall); the node still exits 0 on SIGINT."""
    proc, probe, got = watch(["lockstep_timeout:=0.3", "republish_period:=0.1", "diagnostics_period:=0.1"],
                             {"/diagnostics": (DiagnosticArray, 10)})
    try:
        def timed_out():
            st, kv = sim_status(got["/diagnostics"])
            return st is not None and kv.get("command_timeouts") == "1"

        assert probe.wait_for(timed_out, timeout=30)
        n = len(got["/diagnostics"])  # five more statuses (0.5 s, past another lockstep_timeout): still one
        assert probe.wait_for(lambda: len(got["/diagnostics"]) >= n + 5, timeout=30)
        st, kv = sim_status(got["/diagnostics"])
        assert st.level == b"\x02" and "lockstep_timeout" in st.message, st.message
        assert kv["command_timeouts"] == "1" and float(kv["sim_time_s"]) == 0.0 and kv["steps"] == "0"
    finally:
        probe.close()
        code, _, err = stop(proc)
    assert code == 0, err


@pytest.mark.alone
def test_realtime_safe_stop_within_10_ms_of_sim_time_after_the_command_timeout():
    """Real time: commands stop; the simulator applies zero torque plus joint damping (-d qdot) from a step
    at most command_timeout + 10 ms of sim time after the last command it applied, and reports it."""
    proc, probe, got = watch(["mode:=realtime", "command_timeout:=0.05", "safe_stop_damping:=2.0",
                              "diagnostics_period:=0.1"],
                             {"/joint_states": (JointState, STATE_PUB_QOS), "/diagnostics": (DiagnosticArray, 10)})
    tau = np.array([0.3, -0.2, 0.1, 0.05])
    try:
        pub = probe.node.create_publisher(JointState, "/joint_commands", STATE_QOS)
        assert probe.wait_for(lambda: pub.get_subscription_count() == 1 and got["/joint_states"], timeout=30)
        assert probe.wait_for(lambda: conversions.time_ns(got["/joint_states"][-1].header.stamp) > 300_000_000,
                              timeout=30)

        def command_for(seconds: float, until=lambda: False) -> None:
            """~1 kHz of the same torque, answering the newest state."""
            end = time.monotonic() + seconds
            while time.monotonic() < end and not until():
                now = conversions.time_ns(got["/joint_states"][-1].header.stamp)
                pub.publish(ros_reference.joint_command_msg(now, NAMES, tau))
                time.sleep(0.001)

        # first until a state carries the torque, so the simulator's reader has matched this publisher; then
        # the stale pair, with nothing behind it for 20 ms. (A CI run counted neither of them when they were
        # sent first: lost before the reader had discovered the writer, or overwritten in its queue of 10
        # during a stall; which one was not seen.)
        command_for(10.0, until=lambda: np.allclose(got["/joint_states"][-1].effort, tau))
        now = conversions.time_ns(got["/joint_states"][-1].header.stamp)
        for ns in (now - 200_000_000, now + 10**12):  # older than command_timeout, and a future stamp: dropped
            pub.publish(ros_reference.joint_command_msg(ns, NAMES, tau))
        time.sleep(0.02)
        command_for(0.3)
        assert probe.wait_for(lambda: int(sim_status(got["/diagnostics"])[1].get("safe_stop_steps", 0)) > 50,
                              timeout=10)
        # the probe may still be behind on /joint_states: wait until it has seen the first safe-stop state
        assert probe.wait_for(lambda: first_safe_stop(list(got["/joint_states"]), tau)[1] is not None, timeout=20)
        # (a stall of this loop can trip a short safe stop while commanding; the last one holds)
        assert probe.wait_for(lambda: sim_status(got["/diagnostics"])[0].level == b"\x02", timeout=10)
    finally:
        probe.close()
        code, _, err = stop(proc)
    assert code == 0, err
    states = list(got["/joint_states"])
    last, stopped = first_safe_stop(states, tau)
    assert last is not None, "no state carried the commanded torque"
    assert stopped is not None, "no safe-stop torque after the last command"
    gap = conversions.time_ns(states[stopped].header.stamp) - conversions.time_ns(states[last].header.stamp)
    assert gap <= (0.05 + 0.010) * 1e9, gap * 1e-6
    assert np.all(np.isfinite([s.position for s in states]))
    st, kv = sim_status(got["/diagnostics"])
    assert st.level == b"\x02" and "safe stop" in st.message
    assert int(kv["stale_commands"]) >= 2


@pytest.mark.alone
def test_realtime_makes_its_safe_stop_while_two_commanders_publish():
    """Real time: with a second publisher on /joint_commands, the simulator applies neither: it makes its
    safe stop (-d qdot) although fresh well-formed commands keep coming within command_timeout, and says
    ERROR; once the second publisher is gone the commanded torque is applied again. The commands hold the
    arm near its start (a PD law, so that however long discovery takes the arm never leaves the workspace
    and trips the latched safe stop, as a constant torque once did)."""
    proc, probe, got = watch(["mode:=realtime", "command_timeout:=1.0", "safe_stop_damping:=2.0",
                              "diagnostics_period:=0.1"],
                             {"/joint_states": (JointState, STATE_PUB_QOS), "/diagnostics": (DiagnosticArray, 10)})
    bias = np.array([0.3, -0.2, 0.1, 0.05])  # [N m]: at rest the command is about this, the safe stop 0
    sent = set()  # every torque sent, exactly as sent
    pubs = []
    rogue = Probe("rogue")  # the second commander: a participant of its own, it leaves by closing
    try:
        pubs.append(probe.node.create_publisher(JointState, "/joint_commands", STATE_QOS))
        assert probe.wait_for(lambda: pubs[0].get_subscription_count() == 1 and got["/joint_states"], timeout=30)
        q0 = np.asarray(got["/joint_states"][-1].position)

        def command_until(done, seconds: float = 20.0) -> bool:
            """~1 kHz of tau = bias + 5 (q0 - q) - qdot from every publisher, answering the newest state,
            until ``done()``."""
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                if done():
                    return True
                state = got["/joint_states"][-1]
                tau = bias + 5.0 * (q0 - np.asarray(state.position)) - np.asarray(state.velocity)
                sent.add(tuple(tau.tolist()))
                for pub in pubs:
                    pub.publish(ros_reference.joint_command_msg(conversions.time_ns(state.header.stamp), NAMES, tau))
                time.sleep(0.001)
            return done()

        def carries_tau():
            return tuple(got["/joint_states"][-1].effort) in sent

        def safe_stopped():
            states = list(got["/joint_states"][-3:])
            return all(np.allclose(b.effort, -2.0 * np.asarray(a.velocity), atol=1e-9) and consecutive([a, b], 1)
                       and tuple(b.effort) not in sent for a, b in zip(states, states[1:]))

        assert command_until(carries_tau)
        pubs.append(rogue.node.create_publisher(JointState, "/joint_commands", STATE_QOS))
        assert command_until(safe_stopped), "the simulator obeyed a command with two commanders"
        def says_refused():  # (a status of the moment the conflict was seen may predate the first refusal)
            st, kv = sim_status(got["/diagnostics"])
            return ("publishers on /joint_commands" in getattr(st, "message", "")
                    and int(kv.get("refused_commands", 0)) > 0)

        assert command_until(says_refused)
        st, kv = sim_status(got["/diagnostics"])
        assert st.level == b"\x02" and kv["command_conflicts"] == "1" and int(kv["refused_commands"]) > 0
        pubs.pop()
        rogue.close()
        assert command_until(carries_tau), ("the commanded torque was not applied again; the simulator's last "
                                            f"status: {sim_status(got['/diagnostics'])[1]}")
        assert sim_status(got["/diagnostics"])[1]["safety_trips"] == "0"
    finally:
        try:
            rogue.close()
            probe.close()
        finally:
            code, _, err = stop(proc)
    assert code == 0, err
    assert "2 publishers on /joint_commands" in err and "one publisher on /joint_commands again" in err


@pytest.mark.parametrize("case", ["divergence", "workspace"])
def test_the_workspace_and_divergence_check_trips_a_latched_safe_stop(case):
    """Lockstep: commands that spin the arm past max_joint_velocity, or a workspace that excludes the
    start, trip the safe stop: from then on every step applies -d qdot whatever is commanded, and
    /diagnostics is ERROR naming the reason, safety_trips = 1; ~/reset clears it."""
    from std_srvs.srv import Trigger

    params = (["max_joint_velocity:=1.0"] if case == "divergence" else ["workspace:=[0.5, 0.6, 0.5, 0.6]"])
    proc, probe, got = watch(params + ["diagnostics_period:=0.1", "safe_stop_damping:=2.0"],
                             {"/joint_states": (JointState, STATE_PUB_QOS), "/diagnostics": (DiagnosticArray, 10)})
    tau = np.array([5.0, -5.0, 5.0, -5.0])  # spins the free arm up within a few hundred steps
    try:
        pub = probe.node.create_publisher(JointState, "/joint_commands", STATE_QOS)
        assert probe.wait_for(lambda: pub.get_subscription_count() == 1 and got["/joint_states"], timeout=30)
        answered = set()
        end = time.monotonic() + 20
        while time.monotonic() < end and len(answered) < 1500:  # answer each state, lockstep
            last = got["/joint_states"][-1]
            ns = conversions.time_ns(last.header.stamp)
            if ns not in answered:
                answered.add(ns)
                pub.publish(ros_reference.joint_command_msg(ns, NAMES, tau))
            time.sleep(0.0002)
        assert probe.wait_for(lambda: sim_status(got["/diagnostics"])[1].get("safety_trips") == "1", timeout=10)
        assert probe.wait_for(lambda: int(sim_status(got["/diagnostics"])[1]["safe_stop_steps"]) >= 100, timeout=30)
        st, kv = sim_status(got["/diagnostics"])
        client = probe.node.create_client(Trigger, "/sim/reset")
        assert client.wait_for_service(timeout_sec=10)
        future = client.call_async(Trigger.Request())
        assert probe.wait_for(future.done, timeout=10)
        cleared = probe.wait_for(lambda: sim_status(got["/diagnostics"])[0].level != b"\x02", timeout=10)
    finally:
        probe.close()
        code, _, err = stop(proc)
    assert code == 0, err
    assert st.level == b"\x02" and "safe stop" in st.message
    assert ("max_joint_velocity" if case == "divergence" else "workspace") in st.message
    states = list(got["/joint_states"])
    tripped = [i for i in range(1, len(states)) if consecutive(states, i)
               and np.allclose(states[i].effort, -2.0 * np.asarray(states[i - 1].velocity), atol=1e-9)
               and not np.allclose(states[i].effort, tau)]
    assert tripped and int(kv["safe_stop_steps"]) >= 100
    after = states[tripped[0]:]
    assert all(not np.allclose(s.effort, tau) for s in after)  # the commanded torque never again
    assert np.all(np.isfinite([s.position for s in states]))
    assert cleared


@pytest.mark.alone
def test_loop_priority_runs_the_real_time_step_loop_under_sched_fifo_and_says_so_in_diagnostics():
    """mode realtime with loop_priority 40: /diagnostics says the loop runs under SCHED_FIFO 40, and the
    process's threads show it (the loop thread by its OS name, and the Fast DDS threads)."""
    support.require("fifo")
    proc, probe, got = watch(["mode:=realtime", "loop_priority:=40", "diagnostics_period:=0.1"],
                             {"/diagnostics": (DiagnosticArray, 10)})
    try:
        assert probe.wait_for(lambda: sim_status(got["/diagnostics"])[1].get("loop_policy") == "SCHED_FIFO 40",
                              timeout=30), sim_status(got["/diagnostics"])[1]
        values = sim_status(got["/diagnostics"])[1]
        fifo = {}
        for tid in os.listdir(f"/proc/{proc.pid}/task"):
            with open(f"/proc/{proc.pid}/task/{tid}/comm") as f:
                name = f.read().strip()
            if os.sched_getscheduler(int(tid)) == os.SCHED_FIFO:
                fifo[name] = os.sched_getparam(int(tid)).sched_priority
    finally:
        probe.close()
        code, _, err = stop(proc)
    assert code == 0, err
    assert fifo.get("sim-loop") == 40, fifo
    dds = [n for n in fifo if n.startswith("dds.")]
    assert len(dds) == int(values["dds_threads_fifo"]) >= 3 and set(fifo.values()) == {40}
    assert values["dds_threads_batched"] == "0"


def test_diagnostics_report_how_many_peers_each_step_loop_endpoint_has_matched():
    """matched_endpoints counts rmw's matches: the probe's reader of /joint_states and its writer of
    /joint_commands appear there once they have matched (what the orchestrator waits for)."""
    from impedance_learning.cell.orchestrator import parse_matched

    proc, probe, got = watch(["diagnostics_period:=0.1"], {"/diagnostics": (DiagnosticArray, 10),
                                                           "/joint_states": (JointState, STATE_PUB_QOS)})
    try:
        pub = probe.node.create_publisher(JointState, "/joint_commands", STATE_QOS)

        def matched():
            return parse_matched(sim_status(got["/diagnostics"])[1].get("matched_endpoints", ""))

        # (exactly: the test's domain is its own, no earlier test's endpoint lingers in it)
        assert probe.wait_for(lambda: matched().get(("p", "/joint_states"), 0) >= 1
                              and matched().get(("s", "/joint_commands"), 0) >= 1, timeout=30), matched()
        assert matched() == {("p", "/joint_states"): 1, ("p", "/ft_sensor/wrench"): 0, ("s", "/joint_commands"): 1}
    finally:
        probe.close()
        code, _, err = stop(proc)
    assert code == 0, err


def test_without_the_right_to_sched_fifo_the_loop_keeps_the_default_policy_and_says_so():
    """mode realtime with loop_priority 40 in a process that may not use SCHED_FIFO (root without
    CAP_SYS_NICE, by setpriv): the node warns naming the parameter, its loop runs under the default policy
    and /diagnostics says SCHED_OTHER; it steps and exits 0."""
    if shutil.which("setpriv") is None or subprocess.run(
            ["setpriv", "--inh-caps=-sys_nice", "--bounding-set=-sys_nice", "true"], capture_output=True).returncode:
        pytest.skip("setpriv cannot drop CAP_SYS_NICE here")
    no_fifo = ["setpriv", "--inh-caps=-sys_nice", "--bounding-set=-sys_nice"]
    code = "import os; os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(50))"
    assert subprocess.run([*no_fifo, sys.executable, "-c", code], capture_output=True).returncode
    proc = subprocess.Popen([*no_fifo, sys.executable, "-m", "impedance_learning.nodes.sim", "--ros-args", "-p",
                             "mode:=realtime", "-p", "loop_priority:=40", "-p", "diagnostics_period:=0.1"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    probe = Probe("no_fifo_probe")
    diags = []
    probe.node.create_subscription(DiagnosticArray, "/diagnostics", diags.append, 10)
    try:
        assert probe.wait_for(lambda: float(sim_status(diags)[1].get("sim_time_s", 0)) > 0.1, timeout=30)
        values = sim_status(diags)[1]
    finally:
        probe.close()
        code, _, err = stop(proc)
    assert code == 0, err
    assert values["loop_policy"] == "SCHED_OTHER", values
    assert "loop_priority: cannot put the Fast DDS threads under SCHED_FIFO 40" in err, err[-2000:]
