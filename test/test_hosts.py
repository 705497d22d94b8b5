"""A cell across two hosts (`impedance_cell run --nodes`): two network namespaces joined by a veth pair
stand for two machines on one network. Host A runs the orchestrator with the simulator and the
controller; host B runs learner_node and env_id_node as `ros2 run` would, with the orchestrator's
parameters. Fast DDS is limited to UDPv4 and discovery to the subnet, so every sample and weight crosses
the veth link; the per-trial metrics must equal the in-process run's."""

import dataclasses
import json
import os
import shutil
import signal
import subprocess
import sys

import pytest

from impedance_learning.core.schedule import GRAPH_SCHEDULE
from impedance_learning.experiment import scenario as sc
from impedance_learning.experiment.runner import run_scenario
from impedance_learning.cell.orchestrator import executable, node_args

from graph_probe import max_difference

NS_A, NS_B = f"ilA{os.getpid()}", f"ilB{os.getpid()}"
ADDR_A, ADDR_B = "10.77.0.1", "10.77.0.2"


def _ip(*args):
    subprocess.run(["ip", *args], check=True, capture_output=True, text=True)


def _can_make_namespaces() -> str:
    if shutil.which("ip") is None:
        return "no ip command (iproute2)"
    probe = f"ilP{os.getpid()}"
    made = subprocess.run(["ip", "netns", "add", probe], capture_output=True, text=True)
    if made.returncode:
        return f"cannot create network namespaces: {made.stderr.strip()}"
    subprocess.run(["ip", "netns", "del", probe], capture_output=True)
    return ""


@pytest.fixture(scope="module")
def two_hosts():
    why = _can_make_namespaces()
    if why:
        pytest.skip(why)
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


def host_env() -> dict:
    return dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="SUBNET", FASTDDS_BUILTIN_TRANSPORTS="UDPv4")


def rx_bytes(ns: str, dev: str) -> int:
    out = subprocess.run(["ip", "netns", "exec", ns, "cat", f"/sys/class/net/{dev}/statistics/rx_bytes"],
                         capture_output=True, text=True, check=True)
    return int(out.stdout)


def test_learners_on_a_second_host_give_the_in_process_metrics(two_hosts, tmp_path):
    smoke = sc.load("smoke").replace("schedule", **dataclasses.asdict(GRAPH_SCHEDULE))  # the graph's
    learners = []
    for exe in ("learner_node", "env_id_node"):
        argv = executable(exe) + node_args(exe, smoke) + ["-p", f"checkpoint_dir:={tmp_path / 'checkpoints'}"]
        learners.append(subprocess.Popen(["ip", "netns", "exec", NS_B, *argv], env=host_env(),
                                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                         start_new_session=True))
    try:
        run = subprocess.run(["ip", "netns", "exec", NS_A, sys.executable, "-m", "impedance_learning.cell.cli", "run",
                              "--scenario", "smoke", "--nodes", "sim,controller", "--no-record",
                              "--out", str(tmp_path / "run")],
                             env=host_env(), capture_output=True, text=True, timeout=600)
    finally:
        for proc in learners:
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
        outputs = [proc.communicate(timeout=20) for proc in learners]
    assert run.returncode == 0, run.stderr[-3000:]
    assert [p.returncode for p in learners] == [0, 0], [err[-2000:] for _, err in outputs]
    graph = json.loads((tmp_path / "run" / "run.json").read_text())
    assert graph["nodes"] == ["sim", "controller"]
    # the weights came over the link: far more than discovery's few kilobytes reached host A
    assert rx_bytes(NS_A, "vA") > 10_000_000
    in_process = run_scenario(smoke, progress=lambda line: None, share=False)
    assert max_difference(in_process["trials"], graph["trials"]) <= 1e-9
    print(f"plain, two hosts: {graph['real_time_factor']:.2f}x real time")


def test_a_secure_cell_across_two_hosts_gives_the_in_process_metrics(two_hosts, tmp_path):
    """The same cell in secure mode (`run --secure DIR --discovery A:PORT` on host A, the learners under
    ros2 run on host B with IMPEDANCE_CELL_KEYS and IMPEDANCE_CELL_DISCOVERY): every sample and weight
    crosses the link over TLS, the metrics equal the in-process run's; meanwhile outsiders without a
    certificate or with an expired one on host B, and one with another CA's on host A, see nothing of the
    cell and command nothing."""
    from impedance_learning.cell import keys

    from test_secure import CELL_ONLY_TOPICS, expired, peer

    keys.init(tmp_path / "keys")
    expired(tmp_path / "keys", "expired")
    keys.init(tmp_path / "other")
    discovery = f"{ADDR_A}:{47300 + int(os.environ['ROS_DOMAIN_ID'])}"
    env = dict(host_env(), IMPEDANCE_CELL_KEYS=str(tmp_path / "keys"), IMPEDANCE_CELL_DISCOVERY=discovery)
    smoke = sc.load("smoke").replace("schedule", **dataclasses.asdict(GRAPH_SCHEDULE))
    run = subprocess.Popen(["ip", "netns", "exec", NS_A, sys.executable, "-m", "impedance_learning.cell.cli", "run",
                            "--scenario", "smoke", "--nodes", "sim,controller", "--no-record", "--secure",
                            str(tmp_path / "keys"), "--discovery", discovery, "--out", str(tmp_path / "run")],
                           env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    learners = []
    outsiders = {}
    try:
        for exe in ("learner_node", "env_id_node"):
            argv = executable(exe) + node_args(exe, smoke) + ["-p", f"checkpoint_dir:={tmp_path / 'checkpoints'}"]
            learners.append(subprocess.Popen(["ip", "netns", "exec", NS_B, *argv], env=env,
                                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                             start_new_session=True))
        for line in run.stdout:
            if "phase free_motion" in line:
                break
        outsiders["B, no certificate"] = peer("no_certificate", tmp_path / "keys", prefix=["ip", "netns", "exec", NS_B],
                                              env=env)
        outsiders["A, another CA"] = peer("other_ca", tmp_path / "other", prefix=["ip", "netns", "exec", NS_A], env=env)
        outsiders["B, expired"] = peer("expired", tmp_path / "keys", prefix=["ip", "netns", "exec", NS_B], env=env)
        _, err = run.communicate(timeout=900)
    finally:
        if run.poll() is None:
            run.kill()
        for proc in learners:
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
        outputs = [proc.communicate(timeout=20) for proc in learners]
    assert run.returncode == 0, err[-3000:]
    assert [p.returncode for p in learners] == [0, 0], [e[-2000:] for _, e in outputs]
    for where, got in outsiders.items():
        assert not CELL_ONLY_TOPICS & set(got["topics"]) and got["states"] == 0, (where, got)
        assert got["command_subscribers"] == 0, (where, got)
    graph = json.loads((tmp_path / "run" / "run.json").read_text())
    assert graph["secure"]["discovery"] == discovery
    assert rx_bytes(NS_A, "vA") > 10_000_000
    in_process = run_scenario(smoke, progress=lambda line: None, share=False)
    assert max_difference(in_process["trials"], graph["trials"]) <= 1e-9
    print(f"secure, two hosts: {graph['real_time_factor']:.2f}x real time")
