"""impedance_learning/dds.py: the cell's Fast DDS settings, and what the profile file changes in a real
publisher process (the wake-ups of Fast DDS's event thread per sample sent to a reliable reader)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import pytest

from graph_probe import Probe
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import String

from impedance_learning.ros import dds
from impedance_learning.share import config_dir

N_SAMPLES = 1000

# Publishes N_SAMPLES reliable samples at about 1 kHz once a reader has matched, and prints how many times
# its Fast DDS event thread (dds.ev.*) was woken meanwhile (voluntary context switches, from /proc).
PUBLISHER = textwrap.dedent(f"""
    import json, os, time
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import String

    def event_thread_wakes():
        total = 0
        for tid in os.listdir("/proc/self/task"):
            if open(f"/proc/self/task/{{tid}}/comm").read().startswith("dds.ev"):
                for line in open(f"/proc/self/task/{{tid}}/status"):
                    if line.startswith("voluntary_ctxt_switches"):
                        total += int(line.split()[1])
        return total

    rclpy.init()
    node = rclpy.create_node("dds_profile_publisher")
    pub = node.create_publisher(String, "dds_profile_probe",
                                QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
    deadline = time.monotonic() + 20
    while pub.get_subscription_count() < 1 and time.monotonic() < deadline:
        time.sleep(0.01)
    time.sleep(0.5)  # discovery traffic settles
    before = event_thread_wakes()
    for i in range({N_SAMPLES}):
        pub.publish(String(data=str(i)))
        time.sleep(0.001)
    print(json.dumps({{"wakes": event_thread_wakes() - before, "matched": pub.get_subscription_count()}}))
    node.destroy_node()
    rclpy.try_shutdown()
""")


def _event_thread_wakes(env: dict[str, str]) -> dict:
    """Run PUBLISHER with ``env`` against a reliable reader in this process; its printed result."""
    probe = Probe("dds_profile_reader")
    got = []
    probe.node.create_subscription(String, "dds_profile_probe", lambda m: got.append(m.data),
                                   QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
    try:
        out = subprocess.run([sys.executable, "-c", PUBLISHER], env=env, capture_output=True, text=True,
                             timeout=60)
        assert out.returncode == 0, out.stderr
        result = json.loads(out.stdout.strip().splitlines()[-1])
        assert probe.wait_for(lambda: len(got) >= N_SAMPLES, timeout=10), f"received {len(got)}"
    finally:
        probe.close()
    assert result["matched"] == 1, result
    return result


@pytest.mark.alone
def test_cell_profile_cuts_the_event_thread_wakeups_per_sample():
    """With Fast DDS's defaults the writer's event thread wakes at least once per sample sent to a reliable
    reader in another process; with config/fastdds_profiles.xml, less than 0.4 times per sample."""
    base = {k: v for k, v in os.environ.items() if k not in (dds.PROFILES_VAR, "FASTDDS_DEFAULT_PROFILES_FILE")}
    default = _event_thread_wakes(base)
    tuned = _event_thread_wakes(dict(base, **{dds.PROFILES_VAR: str(config_dir() / dds.PROFILES_FILE)}))
    assert default["wakes"] >= 0.9 * N_SAMPLES, default
    assert tuned["wakes"] <= 0.4 * N_SAMPLES, tuned


def test_prefer_cell_profiles_points_at_the_package_file(tmp_path, monkeypatch):
    """Unset, the variable is set to config/fastdds_profiles.xml, which exists."""
    monkeypatch.chdir(tmp_path)
    env: dict[str, str] = {}
    path = dds.prefer_cell_profiles(env)
    assert env == {dds.PROFILES_VAR: str(config_dir() / "fastdds_profiles.xml")}
    assert path == env[dds.PROFILES_VAR] and os.path.isfile(path)


def test_prefer_cell_profiles_keeps_the_users_choice(tmp_path, monkeypatch):
    """A profiles file the user set (either variable), or a DEFAULT_FASTRTPS_PROFILES.xml in the working
    directory, is kept and the environment is left unchanged."""
    monkeypatch.chdir(tmp_path)
    for var in (dds.PROFILES_VAR, "FASTDDS_DEFAULT_PROFILES_FILE"):
        env = {var: "/etc/mine.xml"}
        assert dds.prefer_cell_profiles(env) == "/etc/mine.xml"
        assert env == {var: "/etc/mine.xml"}
    (tmp_path / dds.CWD_PROFILES_FILE).write_text("<dds/>")
    env = {}
    assert dds.prefer_cell_profiles(env) == str(tmp_path / dds.CWD_PROFILES_FILE)
    assert env == {}


def test_prefer_cell_dds_settings_sets_both_and_keeps_a_set_mode(tmp_path, monkeypatch):
    """Both variables are set when unset; a publication mode the user chose is kept."""
    monkeypatch.chdir(tmp_path)
    env = {dds.PUBLICATION_MODE_VAR: "ASYNCHRONOUS"}
    dds.prefer_cell_dds_settings(env)
    assert env == {dds.PUBLICATION_MODE_VAR: "ASYNCHRONOUS",
                   dds.PROFILES_VAR: str(config_dir() / dds.PROFILES_FILE)}
