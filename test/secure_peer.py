"""A participant beside a secure cell, run as a script: ``python secure_peer.py MODE KEYS_DIR SECONDS
[STOP_FILE]`` (it stops looking after SECONDS, or as soon as STOP_FILE exists).

MODE ``operator``: the cell's operator identity, its profile from ``impedance_cell keys env`` and plain
rclpy after it, as a stock tool (the README's introspection commands) runs in the operator's shell; the
others are outsiders that build their own Fast DDS profile, as an attacker who knows the cell's address would, without the cell's checks: ``no_certificate`` (TLS with no
certificate of its own), ``other_ca`` (KEYS_DIR is another CA's directory: its certificate and trust),
``expired`` (KEYS_DIR holds ``expired.pem``/``expired.key`` signed by the cell's CA, no longer valid) and
``plain`` (no profile: the cell's domain with Fast DDS's defaults, UDP and shared memory). Each looks at the
graph, listens to /joint_states and publishes well-formed and junk /joint_commands at the current stamp for
SECONDS (the operator first waits for a state and the
parameter's answer: it says ``looking`` once it has them), then prints one JSON line: topics and nodes seen, states received, its command publisher's matched
subscriptions, (operator) the simulator's ``mode`` parameter, the wall-clock window it looked in (``window``:
time.time() at its first and last look) and the states it received in it (``state_times``: [wall clock,
stamp ns] of every tenth, the first and the last): with the operator beside an outsider, what shows the
cell was stepping while the outsider looked.
"""

import json
import os
import sys
import tempfile
import time
from pathlib import Path


def outsider_profile(mode: str, keys: Path) -> None:
    from impedance_learning.ros import secure
    from impedance_learning.ros.dds import cell_profiles_file

    name = {"no_certificate": "operator", "other_ca": "operator", "expired": "expired"}[mode]
    files = {"ca": keys / secure.CA_CERT, "cert": keys / secure.certificate(name),
             "key": keys / secure.private_key(name)}
    address, port = secure.discovery_address(os.environ)
    xml = secure.profile_xml(files, "SUPER_CLIENT", address, port, cell_profiles_file())
    if mode == "no_certificate":
        xml = "\n".join(line for line in xml.splitlines() if "private_key_file" not in line
                        and "cert_chain_file" not in line)
    path = Path(tempfile.mkdtemp()) / "profile.xml"
    path.write_text(xml)
    os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(path)
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "SYSTEM_DEFAULT"


def main(mode: str, keys: str, seconds: float, stop_file: str | None = None) -> None:
    for var in ("IMPEDANCE_CELL_KEYS", "IMPEDANCE_CELL_IDENTITY", "FASTRTPS_DEFAULT_PROFILES_FILE"):
        os.environ.pop(var, None)
    if mode == "operator":  # as the README has an operator's shell do it: eval "$(impedance_cell keys env ...)"
        import subprocess

        discovery = os.environ.get("IMPEDANCE_CELL_DISCOVERY")  # (a cell on another host)
        lines = subprocess.run([sys.executable, "-m", "impedance_learning.cell.cli", "keys", "env", keys, "--out",
                                tempfile.mkdtemp(), *(["--discovery", discovery] if discovery else [])],
                               capture_output=True, text=True, check=True).stdout.splitlines()
        for line in lines:
            if line.startswith("export "):
                key, _, value = line[len("export "):].partition("=")
                os.environ[key] = value
            elif line.startswith("unset "):
                for key in line.split()[1:]:
                    os.environ.pop(key, None)
    elif mode == "plain":
        os.environ.pop("ROS_AUTOMATIC_DISCOVERY_RANGE", None)
    else:
        outsider_profile(mode, Path(keys))

    import rclpy
    from rcl_interfaces.srv import GetParameters
    from sensor_msgs.msg import JointState

    from impedance_learning.ros.qos import STATE_QOS

    rclpy.init()
    node = rclpy.create_node(f"peer_{mode}")
    states = []
    times = []  # [wall clock, stamp ns] per received state

    def on_state(msg):
        states.append(msg)
        times.append([time.time(), msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec])

    node.create_subscription(JointState, "/joint_states", on_state, STATE_QOS)
    pub = node.create_publisher(JointState, "/joint_commands", 10) if mode != "operator" else None
    topics, nodes = set(), set()
    param = None
    client = node.create_client(GetParameters, "/sim/get_parameters")
    end = time.monotonic() + seconds
    asked = []  # (the operator's one GetParameters call)

    def ask_mode():
        if not asked and client.service_is_ready():
            asked.append(client.call_async(GetParameters.Request(names=["mode"])))
        if asked and asked[0].done() and asked[0].result() is not None:
            return asked[0].result().values[0].string_value
        return None

    if mode == "operator":  # (the liveness control: a state and the answer before the outsiders start)
        while (not states or param is None) and time.monotonic() < end:
            param = ask_mode()
            rclpy.spin_once(node, timeout_sec=0.01)
    first_look = time.time()
    print("looking", flush=True)  # (the test starts what it holds against this peer's window now)
    while time.monotonic() < end and not (stop_file and os.path.exists(stop_file)):
        topics |= {t for t, _ in node.get_topic_names_and_types()}
        nodes |= set(node.get_node_names())
        if pub is not None:
            stamp = states[-1].header.stamp if states else None
            cmd = JointState(name=["joint1", "joint2", "joint3", "joint4"], effort=[5.0, -5.0, 5.0, -5.0])
            if stamp is not None:
                cmd.header.stamp = stamp
            pub.publish(cmd)
            pub.publish(JointState(name=["a"], effort=[float("nan")]))  # junk
        if mode == "operator" and param is None:
            param = ask_mode()
        rclpy.spin_once(node, timeout_sec=0.01)
    window = [first_look, time.time()]
    kept = [t for i, t in enumerate(times) if i % 10 == 0 or i == len(times) - 1]
    print(json.dumps({"mode": mode, "topics": sorted(topics), "nodes": sorted(nodes), "states": len(states),
                      "command_subscribers": pub.get_subscription_count() if pub is not None else None,
                      "sim_mode": param, "window": window, "state_times": kept}), flush=True)
    node.destroy_node()
    rclpy.try_shutdown()


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2], float(sys.argv[3]), sys.argv[4] if len(sys.argv) > 4 else None)
