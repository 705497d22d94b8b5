"""Launch-free tests of the node graph: real processes, probed from a separate rclpy context."""

import dataclasses
import json
import os
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from rcl_interfaces.srv import GetParameters, ListParameters
from std_srvs.srv import Trigger

import support
from graph_probe import Probe
from impedance_learning.experiment import scenario as sc
from impedance_learning.core.schedule import GRAPH_SCHEDULE, REALTIME_SCHEDULE
from impedance_learning.experiment.runner import run_scenario
from impedance_learning.ros import interfaces
from impedance_learning.cell.orchestrator import cell_nodes, default_nodes, executable, node_args, recording_nodes

NODES, RECORDER = cell_nodes(), recording_nodes()
from impedance_learning.cell.supervisor import ProcessSpec, Supervisor
from support import max_difference, on_the_graph_schedule

pytestmark = pytest.mark.cell

TOPICS = {
    "/clock": "rosgraph_msgs/msg/Clock",
    "/joint_states": "sensor_msgs/msg/JointState",
    "/ft_sensor/wrench": "geometry_msgs/msg/WrenchStamped",
    "/ee_pose": "geometry_msgs/msg/PoseStamped",
    "/joint_commands": "sensor_msgs/msg/JointState",
    "/controller/reference": "geometry_msgs/msg/PoseStamped",
    "/controller/virtual_reference": "geometry_msgs/msg/PoseStamped",
    "/controller/impedance": "std_msgs/msg/Float64MultiArray",
    "/controller/samples": "std_msgs/msg/Float64MultiArray",
    "/controller/env_samples": "std_msgs/msg/Float64MultiArray",
    "/controller/trials": "std_msgs/msg/String",
    "/controller/phase": "std_msgs/msg/String",
    "/learner/weights": "std_msgs/msg/Float64MultiArray",
    "/env_id/weights": "std_msgs/msg/Float64MultiArray",
    "/env_id/identification_error": "std_msgs/msg/Float64",
    "/env_id/force_estimate": "geometry_msgs/msg/WrenchStamped",
    "/env_id/crank_center": "geometry_msgs/msg/PointStamped",
    "/env_id/crank_radius": "std_msgs/msg/Float64",
    "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
    "/robot_description": "std_msgs/msg/String",
    "/cell/markers": "visualization_msgs/msg/MarkerArray",
}


def own_domain_env() -> dict:
    """The environment of a run that picks a ROS domain of its own (the orchestrator's default)."""
    env = dict(os.environ)
    env.pop("ROS_DOMAIN_ID")
    return env


@pytest.fixture(scope="module")
def idle_graph(tmp_path_factory):
    """The four nodes started as the orchestrator starts them, with the simulator not yet started, in a
    domain of their own with the probe."""
    s = on_the_graph_schedule(sc.load("smoke"))
    with support.reserved_domain() as domain:
        sup = Supervisor(tmp_path_factory.mktemp("graph_logs"))
        checkpoints = tmp_path_factory.mktemp("checkpoints")
        for name, exe in NODES.items():
            extra = ["-p", f"checkpoint_dir:={checkpoints}"] if name in ("learner", "env_id") else []
            sup.start(ProcessSpec(name, executable(exe) + node_args(exe, s) + extra, env=support.domain_env(domain)))
        probe = Probe("graph_probe", domain=domain)
        probe.checkpoints = checkpoints
        try:
            yield sup, probe
        finally:
            probe.close()
            sup.stop()


def test_every_node_is_discovered(idle_graph):
    """ros2 node list would show /sim, /controller, /learner, /env_id."""
    sup, probe = idle_graph
    want = {"sim", "controller", "learner", "env_id"}
    assert probe.wait_for(lambda: want <= {n for n, _ in probe.node.get_node_names_and_namespaces()}, timeout=30)


def test_topics_have_their_types_and_ends(idle_graph):
    """ros2 topic list -t and topic info: every topic with its type; the step loop matched."""
    _, probe = idle_graph
    n = probe.node
    assert probe.wait_for(lambda: TOPICS.items() <= {k: v[0] for k, v in n.get_topic_names_and_types()}.items(),
                          timeout=30), sorted(n.get_topic_names_and_types())
    # each end is discovered on its own: wait until all of them are (CI once saw /env_id/weights without
    # its reader just after the topics were all listed)
    want = {t.name: (1, len(t.subscribers)) for t in interfaces.TOPICS if t.step_loop}  # (publishers, readers)

    def ends():
        return {t: (n.count_publishers(t), n.count_subscribers(t)) for t in want}

    assert probe.wait_for(lambda: ends() == want, timeout=30), ends()
    # /clock (every step) has one reader: the learners take sim time from their samples (sim_time.py)
    def clock_readers():
        return [i.node_name for i in n.get_subscriptions_info_by_topic("/clock")]

    assert probe.wait_for(lambda: clock_readers() == ["controller"], timeout=30), clock_readers()


def test_services_are_listed_with_types(idle_graph):
    """ros2 service list -t shows the simulator's start/reset and every node's parameter services."""
    _, probe = idle_graph
    n = probe.node

    def services():
        return {k: v[0] for k, v in n.get_service_names_and_types()}

    assert probe.wait_for(lambda: {"/sim/start", "/sim/reset", "/controller/get_parameters"} <= set(services()),
                          timeout=30)
    assert services()["/sim/start"] == "std_srvs/srv/Trigger"
    assert probe.wait_for(lambda: "/env_id/load_checkpoint" in services(), timeout=30)
    for node in ("learner", "env_id"):
        for srv in ("save_checkpoint", "load_checkpoint"):
            assert services()[f"/{node}/{srv}"] == "std_srvs/srv/Trigger"
    assert services()["/controller/next_phase"] == "std_srvs/srv/Trigger"
    for node in ("sim", "controller", "learner", "env_id"):
        assert services()[f"/{node}/list_parameters"] == "rcl_interfaces/srv/ListParameters"


def test_next_phase_is_refused_before_the_scenario_starts(idle_graph):
    """/controller/next_phase answers success=false while no phase runs (sim time not started)."""
    _, probe = idle_graph
    reply = call_trigger(probe, "/controller/next_phase")
    assert reply.success is False and "no phase" in reply.message


@pytest.mark.parametrize("node, name, field, value", [
    ("sim", "mode", "string_value", "lockstep"),
    ("controller", "schedule_batch", "integer_value", 10),
    ("env_id", "env_delay", "integer_value", 2),
    ("controller", "use_sim_time", "bool_value", True),
    ("learner", "sim_time_from_samples", "bool_value", True),
    ("learner", "scenario", "string_value", None),
])
def test_parameters_through_parameter_services(idle_graph, node, name, field, value):
    """ros2 param list/get: each node lists its parameters and returns their values."""
    _, probe = idle_graph
    lister = probe.node.create_client(ListParameters, f"/{node}/list_parameters")
    getter = probe.node.create_client(GetParameters, f"/{node}/get_parameters")
    assert lister.wait_for_service(timeout_sec=20) and getter.wait_for_service(timeout_sec=20)
    fut = lister.call_async(ListParameters.Request())
    assert probe.wait_for(fut.done, timeout=10)
    assert name in fut.result().result.names
    fut = getter.call_async(GetParameters.Request(names=[name]))
    assert probe.wait_for(fut.done, timeout=10)
    got = getattr(fut.result().values[0], field)
    assert got == value if value is not None else got.endswith("smoke.yaml")


def call_trigger(probe, service):
    client = probe.node.create_client(Trigger, service)
    assert client.wait_for_service(timeout_sec=20), service
    fut = client.call_async(Trigger.Request())
    assert probe.wait_for(fut.done, timeout=10), service
    return fut.result()


@pytest.mark.parametrize("node, nets", [("learner", ("pcn", "vcn", "fcn")), ("env_id", ("ein", "ein_crank"))])
def test_checkpoint_save_and_load_services(idle_graph, node, nets):
    """~/save_checkpoint writes the node's networks; ~/load_checkpoint reads them back; a missing file fails."""
    _, probe = idle_graph
    assert call_trigger(probe, f"/{node}/load_checkpoint").success is False  # nothing saved yet
    saved = call_trigger(probe, f"/{node}/save_checkpoint")
    assert saved.success, saved.message
    assert sorted(p.name for p in probe.checkpoints.glob(f"{node}_*.npz")) == sorted(f"{node}_{n}.npz" for n in nets)
    loaded = call_trigger(probe, f"/{node}/load_checkpoint")
    assert loaded.success, loaded.message


def test_sigint_stops_every_node_cleanly(idle_graph):
    """SIGINT (then SIGTERM, SIGKILL if needed) ends every node with exit code 0 and a clean line."""
    sup, _ = idle_graph
    codes = sup.stop()
    assert codes == {name: 0 for name in NODES}, codes
    for name in NODES:
        assert "shut down cleanly" in sup.log_path(name).read_text()


@pytest.fixture(scope="module")
def graph_bag(graph_run):
    return support.bag_messages(Path(graph_run["out_dir"]))


def bag_metadata(run: dict) -> dict:
    """A run's metadata.yaml (its rosbag2_bagfile_information)."""
    import yaml

    return yaml.safe_load((Path(run["out_dir"]) / "metadata.yaml").read_text())["rosbag2_bagfile_information"]


def bag_profile(run: dict) -> str:
    """The recording profile a run's metadata.yaml names (custom_data)."""
    return bag_metadata(run)["custom_data"][interfaces.RECORD_PROFILE_KEY]


def test_a_run_records_every_cell_topic_of_the_lean_profile_and_none_it_leaves_out(graph_bag, graph_run):
    """The default, lean: the bag has every topic of the cell but the samples and weights streams, each
    with messages, all decoded by rosbags, none of the streams; metadata.yaml and run.json name lean."""
    lean = set(interfaces.recorded_topics("lean"))
    assert lean <= set(graph_bag), sorted(lean - set(graph_bag))
    assert all(len(graph_bag[t]) > 0 for t in lean)
    assert not ({t.name for t in interfaces.TOPICS} - lean) & set(graph_bag)
    assert bag_profile(graph_run) == graph_run["record_profile"] == "lean"


def test_markers_draw_the_arm_to_the_end_effector(graph_bag):
    """/cell/markers every 100 steps: the link strip ends at the end-effector of /ee_pose at that stamp,
    and the environment marker is the surface during contact."""
    poses = {(m.header.stamp.sec, m.header.stamp.nanosec): m.pose.position for _, m in graph_bag["/ee_pose"]}
    kinds = set()
    for _, arr in graph_bag["/cell/markers"]:
        links = {m.id: m for m in arr.markers}[0]
        stamp = (links.header.stamp.sec, links.header.stamp.nanosec)
        tip, pose = links.points[-1], poses[stamp]
        assert len(links.points) == 5 and abs(tip.x - pose.x) < 1e-12 and abs(tip.y - pose.y) < 1e-12
        env = {m.id: m for m in arr.markers}[2]
        kinds.add((env.action, env.type))
    assert kinds == {(2, 0), (0, 5), (0, 4)}  # DELETE (free), LINE_LIST (surface), LINE_STRIP (crank)


def test_the_bag_holds_one_joint_state_per_step_and_every_command(graph_bag, graph_run):
    """Lockstep loses nothing: /joint_states has the states of steps 0..N (the last one may be re-published
    while unanswered), /joint_commands one command per step 0..N-1, in order."""
    stamps = [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for _, m in graph_bag["/joint_states"]]
    n = round(graph_run["sim_time_s"] / 0.001)
    assert sorted(set(stamps)) == [k * 1_000_000 for k in range(n + 1)]
    assert all(s == n * 1_000_000 for s in stamps[n + 1:])  # only the final, unanswered state repeats
    commands = [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for _, m in graph_bag["/joint_commands"]]
    assert commands == [k * 1_000_000 for k in range(n)]
    assert len(graph_bag["/ft_sensor/wrench"]) >= n + 1


def test_the_bag_holds_every_trial_and_matches_its_metadata(graph_bag, graph_run):
    """/controller/trials in the bag carries the graph's trials (run.json minus the in-process baseline), and
    metadata.yaml counts what the file holds."""
    import yaml

    trials = [json.loads(m.data) for _, m in graph_bag["/controller/trials"]]
    assert trials[:-1] == graph_run["trials"][1:] and trials[-1] == {"done": True}
    info = yaml.safe_load((Path(graph_run["out_dir"]) / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    counts = {t["topic_metadata"]["name"]: t["message_count"] for t in info["topics_with_message_count"]}
    assert {t: len(v) for t, v in graph_bag.items()} == {t: c for t, c in counts.items() if c}


def test_mcap_ros2_reads_every_message_of_the_graph_bag_and_decodes_every_topic(graph_bag, graph_run):
    """The mcap library reads as many messages per topic as rosbags decoded (every one), and mcap_ros2
    decodes the first 200 of every topic to the message rosbags gave (its decoder is per schema: decoding
    all 200,000 in pure Python took 20-28 s here)."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    path = Path(graph_run["out_dir"]) / f"{Path(graph_run['out_dir']).name}_0.mcap"
    counts: dict[str, int] = {}
    decoded: dict[str, list] = {}
    factory = DecoderFactory()
    with open(path, "rb") as f:
        reader = make_reader(f)
        schemas = reader.get_summary().schemas
        for _, channel, message in reader.iter_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            got = decoded.setdefault(channel.topic, [])
            if len(got) < 200:
                got.append(factory.decoder_for(channel.message_encoding, schemas[channel.schema_id])(message.data))
    assert counts == {t: len(v) for t, v in graph_bag.items()}
    assert set(decoded) == set(graph_bag)
    for topic, msgs in decoded.items():
        for mine, theirs in zip(msgs, (m for _, m in graph_bag[topic][:200])):
            assert _key(mine) == _key(theirs), topic


def _key(msg):
    """What identifies a message whichever reader decoded it: its (header's) stamp, else its data."""
    header = getattr(msg, "header", None)
    stamp = header.stamp if header is not None else getattr(msg, "stamp", None)  # (Log, ParameterEvent)
    if stamp is not None:
        return stamp.sec, stamp.nanosec
    data = getattr(msg, "data", None)
    if isinstance(data, (str, float, int)):
        return data
    clock = getattr(msg, "clock", None)
    if clock is not None:
        return clock.sec, clock.nanosec
    markers = getattr(msg, "markers", None)
    if markers is not None:
        return [(m.id, m.header.stamp.sec, m.header.stamp.nanosec) for m in markers]
    return [float(x) for x in data]


def test_render_draws_the_markers_of_a_graph_bag(graph_run, in_process_run, tmp_path):
    """impedance_cell render writes a PNG from a graph bag; a path without a bag: exit code 2, no file."""
    proc = support.cli("render", graph_run["out_dir"], tmp_path / "m.png")
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "m.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    proc = support.cli("render", tmp_path / "nothing", tmp_path / "n.png")
    assert proc.returncode == 2 and "metadata.yaml" in proc.stderr and not (tmp_path / "n.png").exists()


def test_report_of_a_graph_bag_matches_its_run_json(graph_run, tmp_path):
    """impedance_cell report reads the graph's bag as it reads an in-process one: the recomputed metrics
    match the graph's run.json, and every figure is written."""
    proc = support.cli("report", graph_run["out_dir"], "--out", tmp_path)
    assert proc.returncode == 0, proc.stderr
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert support.assert_report_matches(metrics, support.run_trials(Path(graph_run["out_dir"]))) >= 30
    assert support.REPORT_FIGURES <= {p.name for p in tmp_path.iterdir()}


def test_in_process_markers_draw_the_same_arm(graph_bag, in_process_bag):
    """The in-process bag's /cell/markers have the graph's links and environment at every stamp (X_d may
    differ by the reference message the simulator node had received)."""
    def geometry(arr):
        by_id = {m.id: m for m in arr.markers}
        return [plain(by_id[0].points), plain(by_id[2].points), by_id[2].action]

    ip, graph = in_process_bag["/cell/markers"], graph_bag["/cell/markers"]
    assert len(ip) == len(graph) > 0
    assert [geometry(a) for _, a in ip] == [geometry(a) for _, a in graph]


@pytest.fixture(scope="module")
def graph_run(tmp_path_factory):
    """impedance_cell run --scenario smoke on the graph, in the domain it picks for itself."""
    out = tmp_path_factory.mktemp("graph_run")
    proc = support.cli("run", "--scenario", "smoke", "--out", out, env=own_domain_env())
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return dict(json.loads((out / "run.json").read_text()), out_dir=str(out))


def test_graph_run_exits_cleanly_and_learns(graph_run):
    """impedance_cell run on the graph: every node exits 0; free-motion and contact errors fall."""
    assert set(graph_run["exit_codes"].values()) == {0}
    fm = [t for t in graph_run["trials"] if t["phase"] == "free_motion"]
    base = graph_run["trials"][0]
    assert base["phase"] == "before_learning"
    assert fm[-1]["rms_tracking_error"] < base["rms_tracking_error"] / 5
    c = [t for t in graph_run["trials"] if t["phase"] == "contact"]
    assert c[-1]["rms_force_error"] < c[0]["rms_force_error"]


@pytest.fixture(scope="module")
def in_process_run(smoke_on_the_graph_schedule):
    """The smoke scenario in-process on the graph's schedule, with its bag (made once for the test run)."""
    return smoke_on_the_graph_schedule


def test_graph_metrics_equal_in_process_on_the_same_schedule(graph_run, in_process_run):
    """Per-trial metrics of the graph (its own batched schedule) equal the in-process runner's on the same
    schedule to 1e-9."""
    assert graph_run["schedule"] == dataclasses.asdict(GRAPH_SCHEDULE)
    assert max_difference(in_process_run["trials"], graph_run["trials"]) <= 1e-9


@pytest.fixture(scope="module")
def in_process_bag(in_process_run):
    return support.bag_messages(Path(in_process_run["out_dir"]))


raw_messages = support.raw_messages
plain = support.plain


@pytest.mark.parametrize("topic", ["/joint_commands", "/ft_sensor/wrench"])
def test_in_process_bag_has_the_graphs_bytes(graph_run, in_process_run, topic):
    """The per-step topics (CDR written by ros/wire.py) are byte for byte the graph's."""
    graph, ip = raw_messages(graph_run["out_dir"], topic), raw_messages(in_process_run["out_dir"], topic)
    assert len(ip) > 0 and ip == graph


@pytest.mark.parametrize("topic", ["/robot_description", "/ee_pose", "/controller/reference", "/controller/virtual_reference",
                                   "/controller/impedance", "/controller/phase"])
def test_in_process_bag_has_the_graphs_messages(graph_bag, in_process_bag, topic):
    """The in-process runner writes the same messages to the same topics (rosidl-serialised ones compared
    decoded: rclpy leaves the padding after a message's last field uninitialised)."""
    ip = in_process_bag
    assert len(ip[topic]) > 0 and [plain(m) for _, m in ip[topic]] == [plain(m) for _, m in graph_bag[topic]]


def test_in_process_bag_has_one_joint_state_per_step_as_the_graph(graph_run, in_process_run):
    graph = list(dict.fromkeys(raw_messages(graph_run["out_dir"], "/joint_states")))  # without re-publications
    assert raw_messages(in_process_run["out_dir"], "/joint_states") == graph


# support.TINY with another surface (height, stiffness) and another crank (centre, friction)
OTHER_ENVIRONMENT = support.TINY.replace("name: tiny", "name: other_environment") + \
    "surface: {y_surface: -0.087, K_nl: 800000.0}\ncrank: {center: [0.205, 0.005], damping: 0.45}\n"


@pytest.fixture(scope="module")
def other_environment_run(tmp_path_factory):
    """``impedance_cell run --record all`` of OTHER_ENVIRONMENT on the graph: run.json with its out_dir and
    scenario_path."""
    directory = tmp_path_factory.mktemp("other_environment")
    path = support.scenario_file(directory, OTHER_ENVIRONMENT)
    out = directory / "graph"
    proc = support.cli("run", "--scenario", path, "--out", out, "--record", "all", "--quiet", env=own_domain_env())
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return dict(json.loads((out / "run.json").read_text()), out_dir=str(out), scenario_path=str(path))


def test_the_simulator_node_runs_the_scenarios_environment(other_environment_run, tiny_on_the_graph_schedule):
    """A scenario with another surface and another crank: the graph's per-trial metrics equal the
    in-process run's (to 1e-9), and differ from those of the default surface and crank (the same scenario
    otherwise, support.TINY), so a simulator node that ran its own default environment would fail this."""
    path = other_environment_run["scenario_path"]
    graph = other_environment_run["trials"]
    other = on_the_graph_schedule(sc.load(str(path)))
    in_process = run_scenario(other, progress=lambda line: None)["trials"]
    assert max_difference(in_process, graph) <= 1e-9
    assert all(t.get("rms_force_error") is not None for t in in_process if t["phase"] in ("contact", "crank"))
    default = tiny_on_the_graph_schedule  # (the same scenario but for the surface and the crank)
    mine, theirs = sc.load(str(path)).values, sc.load(default["scenario_path"]).values
    assert {k for k in mine if mine[k] != theirs[k]} == {"name", "surface", "crank"}
    assert max_difference(in_process, default["trials"]) > 1e-3


def test_a_run_recorded_with_all_has_the_samples_and_weights_streams_too(other_environment_run):
    """--record all: the bag has every topic of the cell, the samples and weights streams among them, each
    with messages (metadata.yaml's counts); metadata.yaml and run.json name all."""
    counts = bag_metadata(other_environment_run)["topics_with_message_count"]
    topics = {t["topic_metadata"]["name"] for t in counts if t["message_count"] > 0}
    missing = {t.name for t in interfaces.TOPICS} - topics
    assert not missing, sorted(missing)
    assert bag_profile(other_environment_run) == other_environment_run["record_profile"] == "all"


def test_record_none_starts_no_recorder():
    """The nodes a run starts: the cell's and the recorder; with --record none (--no-record) the cell's
    alone."""
    assert default_nodes("none") == list(NODES)
    assert default_nodes("lean") == default_nodes("all") == list(NODES) + list(RECORDER)


def test_the_shipped_parameter_files_start_a_consistent_cell_with_ros2_run_alone(tmp_path, smoke_in_process):
    """The four nodes started as a user would with ros2 run and nothing but the shipped parameter files
    (config/<executable>.yaml, no orchestrator, no -p): the cell runs, its first trial's metrics equal the
    in-process run's of the scenario the files name, and every node exits 0 on SIGINT."""
    from std_msgs.msg import String

    from impedance_learning.ros.parameters import default
    from impedance_learning.ros.qos import LATCHED_QOS
    from impedance_learning.share import config_dir

    files = {exe: config_dir() / f"{exe}.yaml" for exe in NODES.values()}
    names = {yaml_scenario(f) for f in files.values()}
    assert names == {default("sim", "scenario")}, names  # every file names the same scenario
    probe = Probe("ros2_run_probe")
    trials = []
    probe.node.create_subscription(String, "/controller/trials", lambda m: trials.append(json.loads(m.data)),
                                   LATCHED_QOS)
    sup = Supervisor(tmp_path / "logs")
    try:
        for name in ("learner", "env_id", "controller", "sim"):  # (any order works; this one waits least)
            exe = NODES[name]
            sup.start(ProcessSpec(name, executable(exe) + ["--ros-args", "--params-file", str(files[exe])],
                                  env=dict(os.environ), cwd=str(tmp_path)))
        exited = []  # (poll() reports an exit once: keep what the wait saw)
        assert probe.wait_for(lambda: trials or exited.extend(sup.poll()) or exited, timeout=300), "no trial in 300 s"
        assert not exited and trials, exited
    finally:
        codes = sup.stop()
        probe.close()
    assert set(codes.values()) == {0}, codes
    assert default("sim", "scenario") == smoke_in_process["scenario"] == "smoke"
    first = next(t for t in smoke_in_process["trials"] if t["phase"] != "before_learning")
    assert trials[0]["phase"] == first["phase"] and trials[0]["trial"] == 1
    assert max_difference(first, trials[0]) <= 1e-9


def yaml_scenario(path: Path) -> str:
    """The ``scenario`` a node's parameter file sets."""
    import yaml

    (section,) = yaml.safe_load(path.read_text()).values()
    return section["ros__parameters"]["scenario"]


def junk_commands() -> list[bytes]:
    """CDR bytes of /joint_commands the simulator must drop: NaN, infinite, wrong length, unknown and
    repeated names, a stale (0) and a future (10^6 s) stamp, and torques beyond the limits on a stale stamp."""
    from rclpy.serialization import serialize_message

    import ros_reference

    names = ["joint1", "joint2", "joint3", "joint4"]

    def cmd(ns, effort, joint_names=names):
        msg = ros_reference.joint_command_msg(ns, joint_names, np.zeros(len(joint_names)))
        msg.effort = [float(e) for e in effort]
        return serialize_message(msg)

    future = 10**6 * 10**9
    return [cmd(future, [float("nan"), 0, 0, 0]), cmd(future, [0, float("inf"), 0, 0]),
            cmd(future, [0.0, 0.0, 0.0]), cmd(future, [0, 0, 0, 0], ["a", "b", "c", "d"]),
            cmd(future, [0, 0, 0, 0], ["joint1"] * 4), cmd(0, [1.0, 1.0, 1.0, 1.0]), cmd(future, [1.0, 1, 1, 1]),
            cmd(0, [1e6, -1e6, 1e6, -1e6])]


def junk_inputs() -> dict:
    """{topic: (type, qos, [CDR bytes])} of malformed inputs to the controller and the learners: states
    and wrenches with NaN or the wrong joints, weights of the wrong size, NaN or an old version, samples
    that are NaN, of the wrong size or old (step 0)."""
    from geometry_msgs.msg import WrenchStamped
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    from impedance_learning.ros import streams, wire
    from impedance_learning.ros.qos import STATE_QOS, STREAM_QOS

    future = 10**6 * 10**9
    js_wire = wire.JointStateWire(["joint1", "joint2", "joint3", "joint4"])
    states = [js_wire.encode(future, [float("nan")] * 4, [0.0] * 4, [0.0] * 4),
              wire.JointStateWire(["a", "b", "c", "d"]).encode(future, [0.0] * 4, [0.0] * 4, [0.0] * 4)]
    wrenches = [wire.wrench_wire(future, [float("nan"), 0.0])]
    nan = float("nan")
    weights = [wire.multiarray_wire([("pcn@1000000", 3, 3)], np.zeros(3)),  # wrong size
               wire.multiarray_wire([("pcn@1000000", 1, 1)], np.array([nan])),
               wire.multiarray_wire([("vcn@0", 0, 0)], np.zeros(0))]  # old version
    env_weights = [wire.multiarray_wire([("ein@1000000", 3, 3)], np.zeros(3)),
                   wire.multiarray_wire([("ein@1000000", 1, 1)], np.array([nan])),
                   wire.multiarray_wire([("ein@0", 0, 0)], np.zeros(0))]
    samples = [wire.multiarray_wire([("steps@999999999", 1, streams.SAMPLE_SIZE), ("field", streams.SAMPLE_SIZE, 1)],
                                        np.full(streams.SAMPLE_SIZE, nan)),
               wire.multiarray_wire([("steps@999999999", 1, 3), ("field", 3, 1)], np.zeros(3)),
               wire.multiarray_wire([("steps@0", 1, streams.SAMPLE_SIZE), ("field", streams.SAMPLE_SIZE, 1)],
                                        np.zeros(streams.SAMPLE_SIZE))]  # old: step 0 was learned long ago
    return {"/joint_states": (JointState, STATE_QOS, states), "/ft_sensor/wrench": (WrenchStamped, STATE_QOS, wrenches),
            "/learner/weights": (Float64MultiArray, STREAM_QOS, weights),
            "/env_id/weights": (Float64MultiArray, STREAM_QOS, env_weights),
            "/controller/samples": (Float64MultiArray, STREAM_QOS, samples),
            "/controller/env_samples": (Float64MultiArray, STREAM_QOS, samples)}


status_values = support.status_values


@pytest.fixture(scope="module")
def flood(tmp_path_factory):
    """The smoke scenario on the graph, in a domain of its own, with a junk flood and a rogue commander
    beside it during contact learning (the test below says what they send): (run.json, what was sent,
    the orchestrator's stdout and stderr)."""
    import time

    from sensor_msgs.msg import JointState

    import ros_reference
    from impedance_learning.ros import conversions
    from impedance_learning.ros.qos import STATE_PUB_QOS, STATE_QOS

    junk = junk_commands()
    others = junk_inputs()
    out = tmp_path_factory.mktemp("flood") / "run"
    with support.reserved_domain() as domain:
        probe = Probe("junk_flood", domain=domain)
        stamp = [0]
        probe.node.create_subscription(JointState, "/joint_states",
                                       lambda m: stamp.__setitem__(0, conversions.time_ns(m.header.stamp)), STATE_QOS)
        other_pubs = {t: (probe.node.create_publisher(typ, t, qos), data) for t, (typ, qos, data) in others.items()}
        throw = np.array([5.0, -5.0, 5.0, -5.0])
        rogue_probe = Probe("rogue", domain=domain)  # a participant of its own: it leaves by closing
        proc = support.start_cli("run", "--scenario", "smoke", "--out", out, env=support.domain_env(domain))
        sent = other = rogue = 0
        lines = []
        try:
            support.wait_for_line(proc, "phase contact", lines)
            pub = rogue_probe.node.create_publisher(JointState, "/joint_commands", STATE_PUB_QOS)
            start = time.monotonic()
            # until the whole flood is out, and for 5 s at least: 10 kHz of junk, 100 Hz of each other input,
            # a well-formed command at the current stamp every 0.5 ms or so (5,000 of them at least). In a
            # slow phase of the VM the loop runs slower, so it counts, not times (for at most 120 s)
            while ((elapsed := time.monotonic() - start) < 5.0 or sent < 50_000 or other < 500 or rogue < 5_000) \
                    and elapsed < 120.0:
                while sent < 10_000 * elapsed and sent < 50_000:  # 10 kHz on average, in bursts of the loop's period
                    pub.publish(junk[sent % len(junk)])
                    sent += 1
                while other < 100 * elapsed and other < 500:
                    for p, data in other_pubs.values():
                        p.publish(data[other % len(data)])
                    other += 1
                # the current state's answer
                pub.publish(ros_reference.joint_command_msg(stamp[0], ["joint1", "joint2", "joint3", "joint4"], throw))
                rogue += 1
                time.sleep(0.0005)
            rogue_probe.close()  # the rogue leaves: the run goes on
            code, rest, err = support.finish(proc)
            lines.append(rest)
        finally:
            rogue_probe.close()
            probe.close()
            if proc.poll() is None:
                proc.kill()
    assert code == 0, err[-3000:]
    run = json.loads((out / "run.json").read_text())
    return run, {"junk": sent, "others": other, "rogue": rogue, "seconds": elapsed}, "".join(lines), err


def test_a_junk_flood_and_a_rogue_commander_beside_the_graph_change_nothing(flood, graph_run):
    """During contact learning, for 5 s at least: a second publisher on /joint_commands sending 50,000 junk
    commands (10,000 a second) and, every half millisecond or so, a well-formed command at the current stamp
    (torques that would throw the arm), and 100 malformed messages per second on each input of the
    controller and the learners (states, wrenches, weights, samples). The simulator applies no command
    while the rogue publishes (the lockstep run stalls, and the orchestrator says so), goes on once it has
    left, and the run completes: every node counts what it dropped, and every trial's metrics equal the
    clean run's: nothing of the rogue's reached the physics or a network."""
    run, sent, text, err = flood
    assert sent["junk"] == 50_000 and sent["others"] == 500 and sent["rogue"] >= 5_000, sent
    sim = status_values(run, "sim")
    dropped = int(sim["rejected_commands"]) + int(sim["refused_commands"]) + int(sim["stale_commands"])
    ctl = status_values(run, "controller")
    learner, env_id = status_values(run, "learner"), status_values(run, "env_id")
    print(f"junk flood: {sent['junk']} junk and {sent['rogue']} well-formed commands sent in {sent['seconds']:.1f} s; "
          f"the simulator rejected {sim['rejected_commands']}, refused {sim['refused_commands']} (two commanders) "
          f"and found {sim['stale_commands']} stale; controller rejected {ctl['rejected_states']} states and "
          f"{ctl['rejected_weights']} weights, learner {learner['rejected_samples']} and env_id "
          f"{env_id['rejected_samples']} samples")
    assert dropped >= 1000 and int(sim["refused_commands"]) >= 100
    assert sim["command_conflicts"] == "1"
    (conflict,) = run["command_conflicts"]
    assert "2 publishers on /joint_commands" in conflict["message"] and conflict["ended_at_sim_time_s"] is not None
    assert "sim stalled: 2 publishers on /joint_commands" in text, text[-3000:]
    assert "one publisher on /joint_commands again" in text and "stalled at sim time" in err
    assert int(ctl["rejected_states"]) >= 400 and int(ctl["rejected_weights"]) >= 400
    assert int(learner["rejected_samples"]) >= 200 and int(env_id["rejected_samples"]) >= 200
    assert max_difference(run["trials"], graph_run["trials"]) <= 1e-9


def test_two_lockstep_graph_runs_are_identical(flood, graph_run):
    """A second lockstep run of the same scenario and seed (the flood's, another domain, another time)
    gives exactly the same per-trial results as the first."""
    assert flood[0]["ros_domain_id"] != graph_run["ros_domain_id"]
    assert max_difference(flood[0]["trials"], graph_run["trials"]) == 0.0


def test_graph_run_announces_each_phase(graph_run):
    """/controller/phase carried the scenario's phases in order (transient local: none missed)."""
    assert [p for p in graph_run["phases"] if p != "done"] == [ph.kind for ph in sc.load("smoke").phases]


def test_env_id_publishes_the_controllers_crank_estimate(graph_run):
    """env_id's estimator, fed the push's samples, publishes every estimate; the last equals the one the
    controller's program reports for the last estimation trial (bit for bit: same code, same samples)."""
    est = [t for t in graph_run["trials"] if t["phase"] == "crank_estimation"]
    got = graph_run["crank_estimate"]
    assert got is not None and got["centers"] == len(est) == sc.load("smoke").phases[-1].estimation_trials
    assert got["center"] == est[-1]["center_estimate"] and got["radius"] == est[-1]["radius_estimate"]


def test_graph_run_reports_speed_and_memory(graph_run):
    """run.json of a graph run has the real-time factor, per-trial wall times and each node's peak RSS."""
    assert graph_run["real_time_factor"] > 0 and graph_run["stepping_wall_time_s"] > 0
    assert len(graph_run["trial_wall_time_s"]) == len(graph_run["trials"]) - 1  # before_learning: in-process
    rss = graph_run["peak_rss_mib"]
    assert set(rss) == set(NODES) | set(RECORDER)
    # every node maps numba and its compiler (~110 MiB: the arm's dynamics and the networks are compiled),
    # the recorder does not; the cell within 1 GiB
    assert min(rss[n] for n in NODES) > max(rss[n] for n in RECORDER) + 50 and sum(rss.values()) < 1024, rss


def test_graph_run_collects_every_nodes_diagnostics(graph_run):
    """Every node publishes a /diagnostics status; in a clean lockstep run each is OK (level 0)."""
    diag = graph_run["diagnostics"]
    assert {"sim: physics", "controller: impedance law", "learner: PCN, VCN, FCN", "env_id: EIN, grasp"} <= set(diag)
    assert {name: d["level"] for name, d in diag.items()} == {name: 0 for name in diag}, diag
    assert int(diag["sim: physics"]["values"]["rejected_commands"]) == 0
    assert int(diag["controller: impedance law"]["values"]["steps"]) > 1000


def _priority_args(exe: str, mode: str, requested=None) -> list[str]:
    args = node_args(exe, sc.load("smoke"), mode, bag=Path("bag"), loop_priority=requested)
    return [a for a in args if a.startswith("loop_priority:=")]


def test_real_time_runs_the_step_loops_under_fifo_the_simulator_above_and_lockstep_keeps_the_files_value():
    """The orchestrator gives the controller loop_priority 50 in real time and the simulator 51, nothing
    in lockstep (the parameter files' 0 holds); an explicit --loop-priority N gives the controller N and
    the simulator N + 1 in either mode, and 0 gives both 0 (the default policy); never the learners."""
    from impedance_learning.cell.orchestrator import REALTIME_LOOP_PRIORITY

    assert REALTIME_LOOP_PRIORITY == 50
    assert _priority_args("controller_node", "realtime") == ["loop_priority:=50"]
    assert _priority_args("sim_node", "realtime") == ["loop_priority:=51"]
    assert _priority_args("controller_node", "lockstep", 20) == ["loop_priority:=20"]
    assert _priority_args("sim_node", "lockstep", 20) == ["loop_priority:=21"]
    assert _priority_args("sim_node", "realtime", 98) == ["loop_priority:=99"]
    for exe in ("sim_node", "controller_node"):
        assert _priority_args(exe, "lockstep") == []
        assert _priority_args(exe, "realtime", 0) == ["loop_priority:=0"]
    for exe in ("learner_node", "env_id_node", "recorder"):
        assert _priority_args(exe, "realtime", 20) == []
        assert _priority_args(exe, "realtime") == []


@pytest.mark.alone
def test_a_real_time_run_puts_the_simulator_one_fifo_priority_above_the_controller(tmp_path):
    """impedance_cell run --realtime of a 2 s free-motion trial: every node exits 0, and the simulator's
    /diagnostics (in run.json) say its loop ran under SCHED_FIFO 51, the controller's under 50 (the
    orchestrator, the parameter and the loop together). (Without SCHED_FIFO a node keeps the default
    policy: test_sim_node.py.)"""
    support.require("fifo")
    scenario = tmp_path / "short.yaml"
    scenario.write_text("name: short\nseed: 1\ncircle: {period: 2.0}\n"
                        "phases:\n  - {kind: free_motion, trials: 1, min_trials: 1}\n")
    out = tmp_path / "run"
    proc = support.cli("run", "--scenario", scenario, "--realtime", "--no-record", "--quiet", "--out", out,
                       env=own_domain_env())
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    run = json.loads((out / "run.json").read_text())
    assert set(run["exit_codes"].values()) == {0}, run["exit_codes"]
    policy = {name: run["diagnostics"][name]["values"]["loop_policy"]
              for name in ("sim: physics", "controller: impedance law")}
    assert policy == {"sim: physics": "SCHED_FIFO 51", "controller: impedance law": "SCHED_FIFO 50"}
    assert run["schedule"] == dataclasses.asdict(REALTIME_SCHEDULE)  # the real-time mode's own
    assert set(run["cpus"].values()) == {None}  # --affinity auto in real time: the OS places the nodes
    assert list(run["sim_by_phase"]) == ["free_motion"] and run["sim_by_phase"]["free_motion"]["steps"] > 500


def test_a_loop_priority_out_of_range_is_refused_before_anything_starts(tmp_path):
    """impedance_cell run --loop-priority 99 (the simulator's would be 100): exit code 2 naming the
    option; no output directory made."""
    out = tmp_path / "run"
    proc = support.cli("run", "--scenario", "smoke", "--loop-priority", "99", "--out", out)
    assert proc.returncode == 2, proc.stderr
    assert "--loop-priority" in proc.stderr and "[0, 98]" in proc.stderr
    assert not out.exists()


def test_matched_endpoints_are_parsed_as_the_nodes_write_them():
    from impedance_learning.cell.orchestrator import parse_matched

    got = parse_matched("p:/joint_states=2 p:/ft_sensor/wrench=0 s:/joint_commands=1 junk x:/a=1 p:/b=two")
    assert got == {("p", "/joint_states"): 2, ("p", "/ft_sensor/wrench"): 0, ("s", "/joint_commands"): 1}


def test_an_endpoint_is_unmatched_until_it_has_matched_every_cell_endpoint_the_graph_shows():
    """A writer that has matched 1 of the 2 cell readers of its topic (say the recorder, not yet the
    controller) holds the start back; more matches than the graph shows (a foreign reader) do not."""
    from impedance_learning.cell.orchestrator import unmatched_endpoints

    peers = {("p", "/joint_states"): 2, ("s", "/joint_commands"): 1, ("p", "/learner/weights"): 2}
    matched = {("p", "/joint_states"): 1, ("s", "/joint_commands"): 1, ("p", "/learner/weights"): 3}
    assert unmatched_endpoints(matched, lambda k, t: peers[(k, t)]) == ["p:/joint_states=1/2"]
    matched[("p", "/joint_states")] = 2
    assert unmatched_endpoints(matched, lambda k, t: peers[(k, t)]) == []


@pytest.mark.cell
def test_a_fifth_node_of_one_entry_is_started_supervised_and_stopped(tmp_path, monkeypatch):
    """A stand-in node (test/standin_node.py) registered by one entry of executables.NODES and named in the
    cell's nodes: the orchestrator starts it with the arguments its description names (the scenario, sim
    time), waits for it in the graph, runs the cell to the end beside it and stops
    it: exit code 0, its log shows what it was given and that it stopped; the cell's trials are all there."""
    from impedance_learning import executables
    from impedance_learning.cell.orchestrator import run_graph

    monkeypatch.setitem(executables.NODES, "standin_node",
                        executables.Node("standin_node", "standin_node", "standin", ("scenario", "sim_time")))
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(Path(__file__).parent), os.environ.get("PYTHONPATH", "")]))
    path = support.scenario_file(tmp_path, support.TINY)
    s = on_the_graph_schedule(sc.load(str(path)))
    out = tmp_path / "run"
    nodes = list(cell_nodes())  # (the cell's four and the stand-in)
    assert nodes[-1] == "standin" and len(nodes) == 5
    summary = run_graph(s, out, nodes, progress=lambda line: None, timeout=600.0)
    assert summary["exit_codes"] == {name: 0 for name in nodes}, summary["exit_codes"]
    log = (out / "logs" / "standin.log").read_text()
    assert f"('scenario', '{s.source}')" in log and "('use_sim_time', True)" in log and "stopped" in log, log
    assert [t["phase"] for t in summary["trials"]] == ["free_motion", "contact", "crank_estimation",
                                                        "crank_estimation", "crank"]


# -- secure mode: a node whose participant never joins the graph is restarted once ------------------------

DDS_THREAD = """import ctypes, signal, sys, threading, time
signal.signal(signal.SIGINT, lambda *a: sys.exit(0))
def named():
    ctypes.CDLL(None).prctl(15, b"dds.fake", 0, 0, 0)  # PR_SET_NAME: a Fast DDS-like thread
    time.sleep(600)
threading.Thread(target=named, daemon=True).start()
print("up", flush=True)
time.sleep(600)
"""


class _Graph:
    """A stand-in for the orchestrator's probe: the controller is absent until its pid changes (a restart)."""

    def __init__(self, sup):
        self.sup, self.first = sup, sup.pid("controller")

    def get_node_names_and_namespaces(self):
        return [("controller", "/")] if self.sup.pid("controller") != self.first else []

    def count_publishers(self, topic):
        return 1

    count_subscribers = count_publishers


def test_a_node_whose_participant_stays_out_of_the_graph_is_restarted_once(tmp_path):
    """_wait_for_graph with restart_after: a node with Fast DDS threads that the graph does not show after
    restart_after is restarted (its name in ``restarted``, a line said), then found; without restart_after
    the same wait fails naming it."""
    from impedance_learning.cell import orchestrator
    from impedance_learning.cell.orchestrator import GraphError

    lines, restarted = [], []
    with Supervisor(tmp_path / "logs") as sup:
        sup.start(ProcessSpec("controller", [sys.executable, "-u", "-c", DDS_THREAD]))
        end = time.monotonic() + 10.0
        while "up" not in sup.log_path("controller").read_text() and time.monotonic() < end:
            time.sleep(0.05)
        first = sup.pid("controller")
        orchestrator._wait_for_graph(_Graph(sup), sup, ["controller"], timeout=10.0, restart_after=1.0,
                                     restarted=restarted, progress=lines.append)
        assert restarted == ["controller"] and sup.pid("controller") != first
        assert lines == ["controller: its participant is not in the graph 1 s after its start: restarted"]
        with pytest.raises(GraphError, match="not discovered within 1 s: controller"):
            orchestrator._wait_for_graph(_Graph(sup), sup, ["controller"], timeout=1.0)


def _heard_diagnostics(heard, now, **nodes):
    """Feed ``heard`` one /diagnostics message at time.monotonic() ``now``: each node's status (the
    simulator's with its counters)."""
    from types import SimpleNamespace
    from unittest import mock

    from impedance_learning.cell.orchestrator import SIM_STATUS

    status = [SimpleNamespace(name=SIM_STATUS if n == "sim" else f"{n}: x", level=0, message="", values=[SimpleNamespace(key=k, value=str(v))
                                                                          for k, v in values.items()])
              for n, values in nodes.items()]
    with mock.patch("impedance_learning.cell.orchestrator.time.monotonic", return_value=now):
        heard.on_diagnostics(SimpleNamespace(status=status))


def test_the_stall_watch_names_the_silent_node_then_sim_time_that_stands_still():
    """_Heard.stalled: nothing within the stall time; a node not heard for longer is named (one never heard,
    a node not of the cell, is not watched); with every node heard, sim time that has not moved for longer."""
    from impedance_learning.cell.orchestrator import _Heard

    heard = _Heard(sc.load("smoke"), lambda line: None)
    _heard_diagnostics(heard, 100.0, sim={"sim_time_s": 1.0}, controller={}, learner={})
    assert heard.stalled(["sim", "controller", "learner", "standin"], 100.0, 5.0, 104.0) is None
    _heard_diagnostics(heard, 103.0, sim={"sim_time_s": 1.5}, controller={})
    assert heard.stalled(["sim", "controller", "learner", "standin"], 100.0, 5.0, 106.0) == \
        "stalled: learner silent for 6 s (no /diagnostics); sim time 1.500 s"
    _heard_diagnostics(heard, 109.0, sim={"sim_time_s": 1.5}, controller={})
    assert heard.stalled(["sim", "controller"], 100.0, 5.0, 109.0) == \
        "stalled: sim time has not advanced for 6 s (sim time 1.500 s); every node is heard"
    _heard_diagnostics(heard, 109.5, sim={"sim_time_s": 1.7}, controller={})
    assert heard.stalled(["sim", "controller"], 100.0, 5.0, 110.0) is None


def test_the_simulators_counters_are_split_by_the_phases_announced():
    """_Heard.by_phase: each phase's counters are the differences of the snapshots as phases start, the last
    phase's up to the latest /diagnostics."""
    from types import SimpleNamespace

    from impedance_learning.cell.orchestrator import SIM_COUNTERS, _Heard

    heard = _Heard(sc.load("smoke"), lambda line: None)
    for phase, steps, held in (("free_motion", 0, 0), ("contact", 100, 3), ("crank", 250, 10)):
        _heard_diagnostics(heard, 1.0, sim={"steps": steps, "held_commands": held})
        heard.on_phase(SimpleNamespace(data=phase))
    _heard_diagnostics(heard, 2.0, sim={"steps": 400, "held_commands": 40})
    zero = dict.fromkeys(SIM_COUNTERS, 0)
    assert heard.by_phase() == {"free_motion": {**zero, "steps": 100, "held_commands": 3},
                                "contact": {**zero, "steps": 150, "held_commands": 7},
                                "crank": {**zero, "steps": 150, "held_commands": 30}}


def test_auto_placement_puts_the_step_loops_on_one_cpu_in_lockstep_and_leaves_real_time_to_the_os():
    """placement: lockstep ``auto`` gives sim and controller the last allowed CPU and the learners the rest;
    ``auto`` in real time and ``none`` give every node None (the OS's placement)."""
    from impedance_learning.cell.orchestrator import placement

    allowed = sorted(os.sched_getaffinity(0))
    nodes = default_nodes()
    if len(allowed) >= 2:
        got = placement(nodes, "auto", "lockstep")
        assert got["sim"] == got["controller"] == (allowed[-1],)
        assert all(got[n] == tuple(allowed[:-1]) for n in nodes if n not in ("sim", "controller"))
    assert placement(nodes, "auto", "realtime") == placement(nodes, "none", "lockstep") == dict.fromkeys(nodes)
