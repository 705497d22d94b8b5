"""bench/discovery.py: the newcomer probe sees what is published, on the node that publishes it, and
says what it did not see; the cell's Fast DDS profile announces its participants often."""

import os
import subprocess
import sys
import xml.etree.ElementTree as ET

from impedance_learning.bench import discovery
from impedance_learning.ros import dds, interfaces
from impedance_learning.share import config_dir

PUBLISHER = """
import sys, time
import rclpy
from rclpy.node import Node
from std_msgs.msg import String
rclpy.init()
node = Node(sys.argv[1])
pubs = [node.create_publisher(String, t, 10) for t in sys.argv[2:]]
print("up", flush=True)
time.sleep(60)
"""


def test_every_publisher_of_the_interface_table_is_expected_of_its_node():
    expected = discovery.expected_publishers()
    for t in interfaces.TOPICS:
        if t.publisher in discovery.NODES:
            assert t.name in expected[t.publisher], t.name
    assert all("/diagnostics" in topics for topics in expected.values())
    assert set(expected) == set(discovery.NODES)


def test_a_newcomer_sees_what_a_node_publishes_and_names_what_it_does_not():
    proc = subprocess.Popen([sys.executable, "-c", PUBLISHER, "probe_target", "/probe_a", "/probe_b"],
                            stdout=subprocess.PIPE, text=True, env=dict(os.environ))
    try:
        assert proc.stdout.readline().strip() == "up"
        seen, missing = discovery.join(timeout=20.0, expected={"probe_target": {"/probe_a", "/probe_b"}})
        assert seen is not None and missing == {}
        # long enough for a newcomer to see /probe_a under the suite's load (1 s was not, once in CI)
        seen, missing = discovery.join(timeout=10.0, expected={"probe_target": {"/probe_a", "/probe_c"}})
        assert seen is None and missing == {"probe_target": {"/probe_c"}}
    finally:
        proc.kill()
        proc.wait()


def test_the_cell_profile_announces_each_participant_four_times_a_second():
    """leaseAnnouncement of the default participant profile at most 0.25 s (Fast DDS's default: 3 s)."""
    root = ET.parse(config_dir() / dds.PROFILES_FILE).getroot()
    ns = {"d": "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"}
    part = [p for p in root.iterfind(".//d:participant", ns) if p.get("is_default_profile") == "true"]
    assert len(part) == 1
    period = part[0].find(".//d:discovery_config/d:leaseAnnouncement", ns)
    seconds = int(period.find("d:sec", ns).text) + 1e-9 * int(period.find("d:nanosec", ns).text)
    assert seconds <= 0.25


def test_the_probe_gives_its_run_and_its_newcomers_one_domain():
    """Without ROS_DOMAIN_ID the probe reserves a domain and the run's environment carries it with LOCALHOST
    discovery (the newcomers join with the same two variables); with one set, that one, nothing reserved.
    (Before this, a probe started from a shell without ROS_DOMAIN_ID joined domain 0 while the run picked its
    own, and saw nothing.)"""
    from impedance_learning.ros.domains import release_domain

    env, lock = discovery.newcomer_domain({"PATH": os.environ.get("PATH", "")})
    try:
        assert lock is not None and 1 <= int(env["ROS_DOMAIN_ID"]) < 101
        assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    finally:
        release_domain(lock)
    env, lock = discovery.newcomer_domain({"ROS_DOMAIN_ID": "42"})
    assert lock is None and env["ROS_DOMAIN_ID"] == "42"


def test_the_description_counts_joins_from_init_and_from_the_nodes_creation():
    """describe(): both counts, each of all the joins, and the run's exit code."""
    r = {"joins": 4, "within_0_5_s": 2, "within_0_5_s_of_creation": 3, "median_s": 0.45, "max_s": 1.2,
         "missing": [], "run_exit_code": 0}
    text = discovery.describe(r)
    assert "2 of 4 (counted from rclpy.init)" in text and "node creation" in text and "3 of 4" in text
    assert "median 450 ms, slowest 1200 ms" in text and "(run exit code 0)" in text
