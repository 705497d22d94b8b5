"""ros/secure.py: a key directory's identity checked before Fast DDS is given it; the secure cell."""

import json
import os
import shutil
import subprocess
import sys

import pytest

import support
from impedance_learning.cell import keys
from impedance_learning.core.errors import ConfigError
from impedance_learning.ros.secure import check_identity
from support import CELL_ONLY_TOPICS, expired_certificate, max_difference

pytestmark = pytest.mark.cell


@pytest.fixture(scope="module")
def dirs(tmp_path_factory):
    root = tmp_path_factory.mktemp("secure")
    keys.init(root / "cell")
    keys.init(root / "other")
    return root / "cell", root / "other"


def test_the_interfaces_page_names_every_variable_of_a_node_process():
    """docs/interfaces.md lists the variables ros/secure.py and ros/process.py read."""
    from impedance_learning.ros import process, secure

    text = (support.REPO / "docs" / "interfaces.md").read_text()
    for var in (secure.KEYS_VAR, secure.IDENTITY_VAR, secure.DISCOVERY_VAR, process.PARENT_VAR):
        assert f"| `{var}` |" in text, var
    assert "47300 + `ROS_DOMAIN_ID`" in text and secure.DISCOVERY_PORT_BASE == 47300


def test_a_good_identity_passes(dirs):
    files = check_identity(dirs[0], "sim")
    assert {k: p.name for k, p in files.items()} == {"ca": "ca.pem", "cert": "sim.pem", "key": "sim.key"}


@pytest.mark.parametrize("case, file, words", [
    ("missing", "nobody.pem", "cannot be read"),
    ("unreadable", "sim.key", "not a PEM file"),
    ("wrong_key", "controller.key", "not the private key of controller.pem"),
    ("other_ca", "stranger.pem", "unable to get local issuer certificate"),
    ("expired", "old.pem", "certificate has expired"),
])
def test_a_bad_identity_is_refused_naming_its_file(dirs, tmp_path, case, file, words):
    """A missing certificate, a key that is not PEM, a key of another certificate, a certificate of another
    CA, an expired one: ConfigError naming the file and what is wrong with it."""
    d = tmp_path / "k"
    shutil.copytree(dirs[0], d)
    name = {"missing": "nobody", "unreadable": "sim", "wrong_key": "controller", "other_ca": "stranger",
            "expired": "old"}[case]
    if case == "unreadable":
        (d / "sim.key").write_text("garbage\n")
    elif case == "wrong_key":
        shutil.copy(d / "sim.key", d / "controller.key")
    elif case == "other_ca":
        shutil.copy(dirs[1] / "sim.pem", d / "stranger.pem")
        shutil.copy(dirs[1] / "sim.key", d / "stranger.key")
    elif case == "expired":
        expired_certificate(d, "old")
    with pytest.raises(ConfigError) as err:
        check_identity(d, name)
    assert str(err.value).startswith(str(d / file)) and words in str(err.value), str(err.value)


# -- the secure cell, on this host ------------------------------------------------------------------------

OUTSIDERS = ("no_certificate", "other_ca", "expired", "plain")


@pytest.fixture(scope="module")
def secure_run(dirs, tmp_path_factory, tiny_on_the_graph_schedule):
    """``impedance_cell run --scenario tiny --secure DIR`` (the recorder on; support.TINY) in a domain of
    its own; while it runs: each node's sockets, then four outsiders (no certificate, another CA's, an
    expired one of the cell's CA, plain Fast DDS defaults) that look and publish well-formed and junk
    commands for 4 s together, and the operator's introspection all the while (the liveness control)."""
    support.require("node")  # (the Foxglove client reading the secure cell through the view)
    cell, other = dirs
    expired_certificate(cell, "expired")
    out = tmp_path_factory.mktemp("secure_run") / "run"
    with support.reserved_domain() as domain:
        env = support.domain_env(domain)
        proc = support.start_cli("run", "--scenario", tiny_on_the_graph_schedule["scenario_path"], "--secure", cell,
                                 "--out", out, env=env)
        view_port = support.free_port()
        view = support.start_cli("view", "--secure", cell, "--port", str(view_port), "--wait", "60", env=env)
        peers, sockets, viewed = {}, {}, {}
        try:
            support.wait_for_line(proc, "phase free_motion")
            sockets = {cmd: support.udp_and_shm(pid) for pid, cmd in support.children(proc.pid).items()}
            sockets["view"] = support.udp_and_shm(view.pid)
            client = subprocess.Popen(["node", "client.mjs", f"ws://127.0.0.1:{view_port}", "/joint_states", "20"],
                                      cwd=support.FOXGLOVE_CLIENT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                      text=True)
            outsiders = {mode: (mode, other if mode == "other_ca" else cell, ()) for mode in OUTSIDERS}
            operator, peers = support.peers_beside_an_operator(outsiders, cell, env=env)
            viewed = dict(zip(("out", "err"), client.communicate(timeout=120)), code=client.returncode)
            code, _, err = support.finish(proc)
        finally:
            if proc.poll() is None:
                proc.kill()
            view_code, _, view_err = support.stop(view)
    assert code == 0, err[-3000:]
    return {"run": json.loads((out / "run.json").read_text()), "out": out, "peers": peers, "operator": operator,
            "sockets": sockets, "viewed": viewed, "view": (view_code, view_err)}


def test_a_secure_cell_gives_the_in_process_metrics(secure_run, tiny_on_the_graph_schedule):
    """Every node, the recorder and the discovery server exit 0; every trial's metrics equal the
    in-process run's on the graph's schedule (to 1e-9); run.json says secure, TCPv4+TLS."""
    run = secure_run["run"]
    assert run["exit_codes"] == {n: 0 for n in ("discovery", "sim", "controller", "learner", "env_id", "recorder")}
    assert run["secure"]["transport"] == "TCPv4+TLS"
    assert max_difference(tiny_on_the_graph_schedule["trials"], run["trials"]) <= 1e-9
    print(f"secure tiny: {run['real_time_factor']:.2f}x real time; nodes restarted at start-up (their participant "
          f"out of the graph for 20 s): {run['secure']['restarted'] or 'none'}")


def test_no_participant_of_the_secure_cell_uses_udp_or_shared_memory(secure_run):
    """During the run, no process of the cell (nodes, recorder, discovery server, the Foxglove view) holds a
    UDP socket or a Fast DDS shared-memory segment: TCP is the only transport."""
    sockets = secure_run["sockets"]
    assert len(sockets) == 7, sockets
    assert {cmd: held for cmd, held in sockets.items() if held} == {}


def test_the_view_is_one_more_certified_participant_and_serves_the_secure_cell_on_localhost(secure_run):
    """impedance_cell view --secure DIR joins as the identity 'view' (TLS, no UDP: the test above) and serves
    the cell on 127.0.0.1: Foxglove's own client decodes /joint_states from it; the view exits 0."""
    viewed = secure_run["viewed"]
    assert viewed["code"] == 0, viewed["err"]
    states = [json.loads(line) for line in viewed["out"].splitlines()]
    assert len(states) == 20 and all(len(s["message"]["position"]) == 4 for s in states)
    assert secure_run["view"][0] == 0, secure_run["view"][1][-2000:]


def test_the_operators_certificate_lets_introspection_work(secure_run):
    """The operator identity (SUPER_CLIENT) sees every node and topic, receives /joint_states and reads
    the simulator's parameters: what ros2 topic list/echo and param get do."""
    op = secure_run["operator"]
    assert {"sim", "controller", "learner", "env_id", "recorder"} <= set(op["nodes"])
    assert CELL_ONLY_TOPICS <= set(op["topics"]) and op["states"] > 0 and op["sim_mode"] == "lockstep"


@pytest.mark.parametrize("mode", OUTSIDERS)
def test_an_outsider_neither_sees_nor_commands_the_secure_cell(secure_run, mode):
    """An outsider in the cell's domain pointed at its discovery server, with no certificate, one of
    another CA, an expired one of the cell's CA, or Fast DDS's defaults: no node or topic of the cell
    seen, no state received, its commands (well-formed at the current stamp, and junk) matched by no
    subscriber; the simulator counted none of them and saw no second commander. The control: the
    operator received states of an advancing sim time before, during and after the outsider's look."""
    got = secure_run["peers"][mode]
    seen = secure_run["operator"]["state_times"]
    assert support.stepping_during(secure_run["operator"], got["window"]), \
        (got["window"], "operator's states from", seen[:1], "to", seen[-1:], "of", len(seen))
    assert not CELL_ONLY_TOPICS & set(got["topics"]) and got["nodes"] == [f"peer_{mode}"], got
    assert got["states"] == 0 and got["command_subscribers"] == 0, got
    sim = next(d["values"] for n, d in secure_run["run"]["diagnostics"].items() if n.startswith("sim"))
    assert (sim["rejected_commands"], sim["refused_commands"], sim["command_conflicts"]) == ("0", "0", "0")


def test_no_secret_goes_into_a_log_the_bag_or_run_json(secure_run, dirs):
    """No private key (its PEM block or its base64 body) in any file the run wrote."""
    keys = [p.read_text() for p in dirs[0].glob("*.key")]
    bodies = [line for k in keys for line in k.splitlines() if line and not line.startswith("-----")]
    for f in secure_run["out"].rglob("*"):
        if f.is_file():
            data = f.read_bytes()
            assert b"PRIVATE KEY" not in data and not any(b.encode() in data for b in bodies), f


@pytest.mark.parametrize("case", ["missing", "malformed", "wrong_key"])
def test_a_node_given_a_bad_key_exits_2_naming_the_file(dirs, tmp_path, case):
    """sim_node in secure mode with its key missing, not PEM, or another certificate's: exit code 2 and
    one line on stderr naming the file."""
    d = tmp_path / "k"
    shutil.copytree(dirs[0], d)
    if case == "missing":
        (d / "sim.key").unlink()
    elif case == "malformed":
        (d / "sim.key").write_text("not a key\n")
    else:
        shutil.copy(d / "controller.key", d / "sim.key")
    exe = os.path.join(sys.prefix, "lib", "impedance_learning", "sim_node")
    import subprocess

    out = subprocess.run([exe], capture_output=True, text=True, timeout=support.CLI_TIMEOUT_S,
                         env=dict(os.environ, IMPEDANCE_CELL_KEYS=str(d)))
    assert out.returncode == 2, out.stderr
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"sim_node: secure mode: {d / 'sim.key'}: "), out.stderr


@pytest.mark.parametrize("args, words", [(["--in-process"], "not with --in-process"),
                                         (["--realtime"], "lockstep only"),
                                         (["--discovery", "localhost"], "IPv4ADDRESS:PORT")])
def test_a_secure_run_that_cannot_hold_is_refused_before_it_starts(dirs, args, words):
    """run --secure with --in-process, with --realtime (docs/performance.md: it did not hold), or with a
    malformed --discovery: exit code 2, one line saying why, nothing started."""
    out = support.cli("run", "--scenario", "smoke", "--secure", dirs[0], "--out", "/nonexistent/never", *args)
    assert out.returncode == 2 and words in out.stderr and len(out.stderr.strip().splitlines()) == 1, out.stderr
