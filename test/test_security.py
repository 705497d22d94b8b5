"""The cell is visible only on this host and in its own domain: outsiders neither see nor command it."""

import json
import os
import subprocess
import sys
import time

import pytest
from diagnostic_msgs.msg import DiagnosticArray

import support
from graph_probe import Probe
from support import sim_status, start_sim, stop

OUTSIDER = r"""
import json, sys, time
import rclpy
from sensor_msgs.msg import JointState
rclpy.init()
node = rclpy.create_node("outsider")
pub = node.create_publisher(JointState, "/joint_commands", 10)
seen = set()
end = time.monotonic() + 4.0
while time.monotonic() < end:  # look for the cell, and command step 0 all along
    seen |= {name for name, _ in node.get_topic_names_and_types()}
    pub.publish(JointState(name=["joint1", "joint2", "joint3", "joint4"], effort=[1.0, 1.0, 1.0, 1.0]))
    rclpy.spin_once(node, timeout_sec=0.05)
print(json.dumps({"topics": sorted(seen), "subscribers": pub.get_subscription_count()}))
node.destroy_node()
rclpy.try_shutdown()
"""


def outsider(env_changes: dict) -> dict:
    env = dict(os.environ)
    for k, v in env_changes.items():
        if v is None:
            env.pop(k, None)
        else:
            env[k] = v
    proc = subprocess.run([sys.executable, "-c", OUTSIDER], capture_output=True, text=True, timeout=60, env=env)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("case", ["other_domain", "default_settings", "insider"])
def test_an_outsider_neither_sees_nor_commands_the_simulator(case):
    """A node in another domain, or one started without the cell's settings (domain 0, discovery on the
    subnet), sees none of the simulator's topics, matches no subscriber, and its commands (answers to
    step 0) never step the lockstep simulator. The control case, an insider with the cell's settings,
    sees the topics and its command steps the simulator once."""
    domain = int(os.environ["ROS_DOMAIN_ID"])
    assert domain != 0 and os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    with support.reserved_domain() as other:  # (held: no other test's cell is in it)
        changes = {"other_domain": {"ROS_DOMAIN_ID": str(other)}, "insider": {},
                   "default_settings": {"ROS_DOMAIN_ID": None, "ROS_AUTOMATIC_DISCOVERY_RANGE": None}}[case]
        run_beside_an_outsider(case, changes)


def run_beside_an_outsider(case: str, changes: dict) -> None:
    proc = start_sim("diagnostics_period:=0.2")
    probe = Probe("security_probe")
    diags = []
    probe.node.create_subscription(DiagnosticArray, "/diagnostics", diags.append, 10)
    try:
        assert probe.wait_for(lambda: sim_status(diags)[0] is not None, timeout=30), "sim_node not seen in its domain"
        got = outsider(changes)
        n = len(diags)
        assert probe.wait_for(lambda: len(diags) > n + 1, timeout=10)  # a status after the outsider's commands
        _, kv = sim_status(diags)
    finally:
        # the sim first, then time for discovery to drop its endpoints and the outsider's: Fast DDS 2.14 can
        # deadlock destroying a participant while it processes an endpoint removal (seen once in CI)
        code, _, err = stop(proc)
        time.sleep(1.5)
        probe.close()
    assert code == 0, err
    if case == "insider":
        assert "/joint_states" in got["topics"] and got["subscribers"] == 1 and kv["steps"] == "1", (got, kv)
        return
    # (it sees its own /joint_commands publisher only)
    assert not {"/joint_states", "/clock", "/ft_sensor/wrench", "/ee_pose", "/sim/start"} & set(got["topics"]), got
    assert got["subscribers"] == 0 and kv["steps"] == "0", (got, kv)
