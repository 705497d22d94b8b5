"""The rclpy ping-pong reference measurement: a real echo process, probed from a separate rclpy context."""

import os
import signal
import subprocess
import sys
from pathlib import Path

from graph_probe import Probe
from impedance_learning.bench import pingpong


def _pingpong_children() -> list[int]:
    """Pids of this process's children that run the pingpong module."""
    found = []
    me = os.getpid()
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            status = (entry / "status").read_text()
            cmdline = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        ppid = next((int(line.split()[1]) for line in status.splitlines() if line.startswith("PPid:")), None)
        if ppid == me and "impedance_learning.bench.pingpong" in cmdline:
            found.append(int(entry.name))
    return found


def test_measure_returns_ordered_round_trip_statistics():
    """200 recorded round trips: positive, ordered percentiles, a bound of 1e6/median, peak RSS of both sides."""
    r = pingpong.measure(n=200, warmup=20)
    assert r["round_trips"] == 200
    assert 0 < r["median_us"] <= r["p90_us"] <= r["p99_us"] <= r["max_us"], r
    assert abs(r["steps_per_s_bound"] - 1e6 / r["median_us"]) < 1e-6 * r["steps_per_s_bound"]
    assert r["echo_peak_rss_mb"] > 0 and r["self_peak_rss_mb"] > 0, r
    assert _pingpong_children() == [], "measure() left its echo process running"
    assert "over 200 round trips" in pingpong.summary(r)


def test_echo_exits_zero_on_sigint():
    """The echo process, once its subscription is visible on the graph, stops with exit code 0 on SIGINT."""
    env = dict(os.environ)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    proc = subprocess.Popen([sys.executable, "-m", "impedance_learning.bench.pingpong", "echo"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True, env=env)
    probe = Probe("pingpong_probe")
    try:
        assert probe.wait_for(lambda: probe.node.count_subscribers("/" + pingpong.PING_TOPIC) >= 1
                              or proc.poll() is not None, timeout=20), "echo subscription never appeared"
        assert proc.poll() is None, f"echo exited early with {proc.returncode}"
        assert probe.wait_for(lambda: pingpong.ECHO_NODE in probe.node.get_node_names(), timeout=10)
        proc.send_signal(signal.SIGINT)
        try:
            _, err = proc.communicate(timeout=10)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            _, err = proc.communicate()
            raise AssertionError(f"echo did not stop within 10 s of SIGINT: {err}")
        assert proc.returncode == 0, err
    finally:
        probe.close()
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.communicate()
