"""A cell across two hosts (`impedance_cell run --nodes`): two network namespaces joined by a veth pair
stand for two machines on one network. Host A runs the orchestrator with the simulator and the
controller; host B runs learner_node and env_id_node as `ros2 run` would, with the orchestrator's
parameters. Fast DDS is limited to UDPv4 and discovery to the subnet, so every sample and weight crosses
the veth link; the per-trial metrics must equal the in-process run's (support.TINY, on the graph's
schedule)."""

import json
import os
import signal
import subprocess
import sys

import pytest

import support
from impedance_learning.experiment import scenario as sc
from impedance_learning.cell.orchestrator import executable, node_args
from support import CELL_ONLY_TOPICS, expired_certificate, max_difference

pytestmark = pytest.mark.cell

NS_A, NS_B = f"ilA{os.getpid()}", f"ilB{os.getpid()}"
ADDR_A, ADDR_B = "10.77.0.1", "10.77.0.2"
# what crosses the link into host A is the learners' weights: tens of megabytes (measured: the plain run
# 28.2 MB, the secure one 28.7 MB); discovery alone is a few kilobytes
LINK_BYTES = 10_000_000


def _ip(*args):
    subprocess.run(["ip", *args], check=True, capture_output=True, text=True)


@pytest.fixture(scope="module")
def two_hosts():
    support.require("netns")
    _ip("netns", "add", NS_A)
    _ip("netns", "add", NS_B)
    try:
        _ip("link", "add", "vA", "netns", NS_A, "type", "veth", "peer", "name", "vB", "netns", NS_B)
        for ns, dev, addr in ((NS_A, "vA", ADDR_A), (NS_B, "vB", ADDR_B)):
            _ip("-n", ns, "addr", "add", f"{addr}/24", "dev", dev)
            _ip("-n", ns, "link", "set", "lo", "up")
            _ip("-n", ns, "link", "set", dev, "up")
            _ip("-n", ns, "route", "add", "224.0.0.0/4", "dev", dev)  # discovery's multicast
        yield
    finally:
        for ns in (NS_A, NS_B):
            subprocess.run(["ip", "netns", "del", ns], capture_output=True)


def host_env(**extra) -> dict:
    return dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="SUBNET", FASTDDS_BUILTIN_TRANSPORTS="UDPv4", **extra)


def rx_bytes(ns: str, dev: str) -> int:
    out = subprocess.run(["ip", "netns", "exec", ns, "cat", f"/sys/class/net/{dev}/statistics/rx_bytes"],
                         capture_output=True, text=True, check=True)
    return int(out.stdout)


def start_learners(tiny, checkpoints, env, logs):
    """learner_node and env_id_node on host B, as ros2 run starts them, their output in files (``logs``)."""
    s = sc.load(tiny["scenario_path"])
    procs = []
    for exe in ("learner_node", "env_id_node"):
        argv = executable(exe) + node_args(exe, support.on_the_graph_schedule(s)) + ["-p", f"checkpoint_dir:={checkpoints}"]
        with open(logs / f"{exe}.out", "w") as out, open(logs / f"{exe}.err", "w") as err:
            procs.append(subprocess.Popen(["ip", "netns", "exec", NS_B, *argv], env=env, stdout=out, stderr=err,
                                          start_new_session=True))
    return procs


def stop_learners(procs, logs) -> list[str]:
    """SIGINT to the learners still running; their exit codes must be 0 (else their stderr is the message)."""
    for proc in procs:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
    for proc in procs:
        proc.wait(timeout=support.CLI_TIMEOUT_S)
    return [(logs / f"{exe}.err").read_text()[-2000:] for exe in ("learner_node", "env_id_node")]


def test_learners_on_a_second_host_give_the_in_process_metrics(two_hosts, tmp_path, tiny_on_the_graph_schedule):
    tiny = tiny_on_the_graph_schedule
    before = rx_bytes(NS_A, "vA")
    learners = start_learners(tiny, tmp_path / "checkpoints", host_env(), tmp_path)
    try:
        run = subprocess.run(["ip", "netns", "exec", NS_A, *support.CLI, "run", "--scenario", tiny["scenario_path"],
                              "--nodes", "sim,controller", "--no-record", "--out", str(tmp_path / "run")],
                             env=host_env(), capture_output=True, text=True, timeout=support.CLI_TIMEOUT_S)
    finally:
        errors = stop_learners(learners, tmp_path)
    assert run.returncode == 0, run.stderr[-3000:]
    assert [p.returncode for p in learners] == [0, 0], errors
    graph = json.loads((tmp_path / "run" / "run.json").read_text())
    assert graph["nodes"] == ["sim", "controller"]
    crossed = rx_bytes(NS_A, "vA") - before  # the weights came over the link
    print(f"plain, two hosts: {graph['real_time_factor']:.2f}x real time, {crossed / 1e6:.1f} MB into host A")
    assert crossed > LINK_BYTES
    assert max_difference(tiny["trials"], graph["trials"]) <= 1e-9


def test_a_secure_cell_across_two_hosts_gives_the_in_process_metrics(two_hosts, tmp_path, tiny_on_the_graph_schedule):
    """The same cell in secure mode (`run --secure DIR --discovery A:PORT` on host A, the learners under
    ros2 run on host B with IMPEDANCE_CELL_KEYS and IMPEDANCE_CELL_DISCOVERY): every sample and weight
    crosses the link over TLS, the metrics equal the in-process run's; meanwhile outsiders without a
    certificate or with an expired one on host B, and one with another CA's on host A, see nothing of the
    cell and command nothing, while the operator on host B (the control) sees it stepping."""
    from impedance_learning.cell import keys

    tiny = tiny_on_the_graph_schedule
    keys.init(tmp_path / "keys")
    expired_certificate(tmp_path / "keys", "expired")
    keys.init(tmp_path / "other")
    discovery = f"{ADDR_A}:{47300 + int(os.environ['ROS_DOMAIN_ID'])}"
    env = host_env(IMPEDANCE_CELL_KEYS=str(tmp_path / "keys"), IMPEDANCE_CELL_DISCOVERY=discovery)
    before = rx_bytes(NS_A, "vA")
    run = subprocess.Popen(["ip", "netns", "exec", NS_A, *support.CLI, "run", "--scenario", tiny["scenario_path"],
                            "--nodes", "sim,controller", "--no-record", "--secure", str(tmp_path / "keys"),
                            "--discovery", discovery, "--out", str(tmp_path / "run")],
                           env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    learners = []
    try:
        learners = start_learners(tiny, tmp_path / "checkpoints", env, tmp_path)
        support.wait_for_line(run, "phase free_motion")
        on_a, on_b = ["ip", "netns", "exec", NS_A], ["ip", "netns", "exec", NS_B]
        operator, outsiders = support.peers_beside_an_operator(
            {"B, no certificate": ("no_certificate", tmp_path / "keys", on_b),
             "A, another CA": ("other_ca", tmp_path / "other", on_a),
             "B, expired": ("expired", tmp_path / "keys", on_b)}, tmp_path / "keys", env=env, prefix=on_b)
        code, _, err = support.finish(run)
    finally:
        if run.poll() is None:
            run.kill()
        errors = stop_learners(learners, tmp_path)
    assert code == 0, err[-3000:]
    assert [p.returncode for p in learners] == [0, 0], errors
    for where, got in outsiders.items():
        assert support.stepping_during(operator, got["window"]), (where, got["window"], operator["state_times"][:3])
        assert not CELL_ONLY_TOPICS & set(got["topics"]) and got["states"] == 0, (where, got)
        assert got["command_subscribers"] == 0, (where, got)
    graph = json.loads((tmp_path / "run" / "run.json").read_text())
    assert graph["secure"]["discovery"] == discovery
    crossed = rx_bytes(NS_A, "vA") - before
    print(f"secure, two hosts: {graph['real_time_factor']:.2f}x real time, {crossed / 1e6:.1f} MB into host A")
    assert crossed > LINK_BYTES
    assert max_difference(tiny["trials"], graph["trials"]) <= 1e-9


# -- a study's Dask cluster on three hosts (cell/cluster.py) -------------------------------------------------
# hosts A (scheduler and client), B and C (a worker each) on one switch: a bridge in a namespace of its own
NET, HOSTS = f"ilN{os.getpid()}", {"A": "10.78.0.1", "B": "10.78.0.2", "C": "10.78.0.3"}
# counts the frames on the switch's ports, and the UDP datagrams (IPv4, IPv6) among them, until SIGTERM
UDP_COUNTER = """
import signal, socket, sys
s = socket.socket(socket.AF_PACKET, socket.SOCK_RAW, socket.ntohs(3))
s.settimeout(0.2)
udp, frames, stop = 0, 0, []
signal.signal(signal.SIGTERM, lambda *a: stop.append(1))
print("counting", flush=True)
while not stop:
    try:
        frame = s.recv(65535)
    except (socket.timeout, InterruptedError):
        continue
    kind = frame[12:14]
    frames += 1
    udp += (kind == b"\\x08\\x00" and frame[23] == 17) or (kind == b"\\x86\\xdd" and frame[20] == 17)
print(udp, frames, flush=True)
"""


def _ns(name):
    return f"ils{name}{os.getpid()}"  # (not two_hosts' ilA, ilB: both fixtures live in the module)


@pytest.fixture(scope="module")
def three_hosts():
    support.require("netns")
    names = [NET] + [_ns(h) for h in HOSTS]
    for ns in names:
        _ip("netns", "add", ns)
    try:
        _ip("-n", NET, "link", "add", "br0", "type", "bridge")
        _ip("-n", NET, "link", "set", "br0", "up")
        for h, addr in HOSTS.items():
            _ip("link", "add", f"p{h}", "netns", NET, "type", "veth", "peer", "name", "eth0", "netns", _ns(h))
            _ip("-n", NET, "link", "set", f"p{h}", "master", "br0")
            _ip("-n", NET, "link", "set", f"p{h}", "up")
            _ip("-n", _ns(h), "addr", "add", f"{addr}/24", "dev", "eth0")
            _ip("-n", _ns(h), "link", "set", "lo", "up")
            _ip("-n", _ns(h), "link", "set", "eth0", "up")
        yield {h: ["ip", "netns", "exec", _ns(h)] for h in HOSTS}
    finally:
        for ns in names:
            subprocess.run(["ip", "netns", "del", ns], capture_output=True)


def test_a_study_across_three_hosts_equals_the_local_one_and_no_dds_crosses(three_hosts, tmp_path,
                                                                           tiny_on_the_graph_schedule):
    """The scheduler and the client on host A, a worker on each of B and C: a 4-seed sweep of the tiny scenario
    (in-process runs) gives the local sweep's table, every trial metric to 1e-12; a 2-seed graph sweep of the tiny
    scenario runs one cell on each worker's host, each in a domain there, with its metrics those of the
    in-process run on the graph's schedule and not one UDP datagram (DDS) on the switch."""
    from impedance_learning.cell.keys import init

    keys = tmp_path / "keys"
    init(keys)
    address = f"tls://{HOSTS['A']}:8786"
    tiny = tiny_on_the_graph_schedule["scenario_path"]
    local = support.cli("sweep", "--scenario", tiny, "--seeds", "1-4", "--out", tmp_path / "local")
    assert local.returncode == 0, local.stderr[-3000:]
    env = dict(os.environ)
    env.pop("ROS_DOMAIN_ID", None)
    procs = [support.start_logged(three_hosts["A"] + [*support.CLI, "scheduler", "--keys", keys, "--host", HOSTS["A"]],
                                  tmp_path / "scheduler.log", env)]
    counter = subprocess.Popen(["ip", "netns", "exec", NET, sys.executable, "-c", UDP_COUNTER], stdout=subprocess.PIPE,
                               text=True, start_new_session=True)
    try:
        support.wait_for_text(tmp_path / "scheduler.log", "Scheduler at", proc=procs[0])
        for h in "BC":
            procs.append(support.start_logged(three_hosts[h] + [*support.CLI, "worker", address, "--keys", keys,
                                                                "--runs", tmp_path / f"runs-{h}"],
                                              tmp_path / f"worker-{h}.log", env))
            support.wait_for_text(tmp_path / f"worker-{h}.log", "Registered to", proc=procs[-1])
        sweep_in_process = subprocess.run(three_hosts["A"] + [*support.CLI, "sweep", "--scenario", tiny, "--seeds",
                                                              "1-4", "--out", tmp_path / "cluster", "--scheduler",
                                                              address, "--keys", keys],
                                          env=env, capture_output=True, text=True, timeout=support.CLI_TIMEOUT_S)
        assert counter.stdout.readline().strip() == "counting"
        sweep_graph = subprocess.run(three_hosts["A"] + [*support.CLI, "sweep", "--scenario",
                                                         tiny_on_the_graph_schedule["scenario_path"], "--graph",
                                                         "--seeds", "1-2", "--out", tmp_path / "graph", "--scheduler",
                                                         address, "--keys", keys],
                                     env=env, capture_output=True, text=True, timeout=support.CLI_TIMEOUT_S)
    finally:
        counter.send_signal(signal.SIGTERM)
        udp, frames = map(int, counter.communicate(timeout=30)[0].split())
        for p in reversed(procs):
            support.stop(p)
    assert sweep_in_process.returncode == 0, sweep_in_process.stderr[-3000:]
    assert sweep_graph.returncode == 0, sweep_graph.stderr[-3000:]
    runs = {d: {s: json.loads((tmp_path / d / f"tiny-seed{s}" / "run.json").read_text())["trials"] for s in range(1, 5)}
            for d in ("local", "cluster")}
    assert max_difference(runs["cluster"], runs["local"]) <= 1e-12
    tables = [json.loads((tmp_path / d / "sweep.json").read_text())["trials"] for d in ("local", "cluster")]
    assert tables[0] == tables[1]
    hosts = {json.loads((tmp_path / "cluster" / f"tiny-seed{s}" / "location.json").read_text())["host"]
             for s in range(1, 5)}
    assert hosts == {HOSTS["B"], HOSTS["C"]}
    graph = {s: json.loads((tmp_path / "graph" / f"tiny-seed{s}" / "run.json").read_text()) for s in (1, 2)}
    where = {s: json.loads((tmp_path / "graph" / f"tiny-seed{s}" / "location.json").read_text())["host"] for s in (1, 2)}
    print(f"three hosts: graph runs on {where}, ROS domains {[g['ros_domain_id'] for g in graph.values()]}, "
          f"UDP datagrams on the switch during both sweeps: {udp} of {frames} frames")
    assert set(where.values()) == {HOSTS["B"], HOSTS["C"]}
    assert all(g["mode"] != "in-process" for g in graph.values())
    assert max_difference(tiny_on_the_graph_schedule["trials"], graph[1]["trials"]) <= 1e-9
    assert frames > 100 and udp == 0  # (the study's TLS over TCP crossed, DDS did not)
