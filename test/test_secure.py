"""ros/secure.py: a key directory's identity checked before Fast DDS is given it."""

import shutil
import subprocess

import pytest

from impedance_learning.cell import keys
from impedance_learning.core.errors import ConfigError
from impedance_learning.ros.secure import check_identity


@pytest.fixture(scope="module")
def dirs(tmp_path_factory):
    root = tmp_path_factory.mktemp("secure")
    keys.init(root / "cell")
    keys.init(root / "other")
    return root / "cell", root / "other"


def expired(directory, name):
    """NAME.pem in ``directory`` signed by its CA, with its validity over a day ago (openssl -days -1)."""
    subprocess.run(["openssl", "req", "-new", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes",
                    "-keyout", f"{name}.key", "-out", f"{name}.csr", "-subj", f"/CN={name}"], cwd=directory, check=True,
                   capture_output=True)
    subprocess.run(["openssl", "x509", "-req", "-in", f"{name}.csr", "-CA", "ca.pem", "-CAkey", "ca.key",
                    "-set_serial", "9", "-days", "-1", "-out", f"{name}.pem"], cwd=directory, check=True,
                   capture_output=True)


def test_the_interfaces_page_names_every_variable_of_a_node_process():
    """docs/interfaces.md lists the variables ros/secure.py and ros/process.py read."""
    from pathlib import Path

    from impedance_learning.ros import process, secure

    text = (Path(__file__).resolve().parents[1] / "docs" / "interfaces.md").read_text()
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
        expired(d, "old")
    with pytest.raises(ConfigError) as err:
        check_identity(d, name)
    assert str(err.value).startswith(str(d / file)) and words in str(err.value), str(err.value)


# -- the secure cell, on this host ------------------------------------------------------------------------

import json  # noqa: E402
import os  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402

from graph_probe import max_difference  # noqa: E402

PEER = str(Path(__file__).with_name("secure_peer.py"))
CELL_ONLY_TOPICS = {"/clock", "/ft_sensor/wrench", "/diagnostics", "/controller/phase", "/learner/weights",
                    "/ee_pose", "/cell/markers"}


def peer(mode: str, keys, seconds: float = 4.0, prefix=(), env=None) -> dict:
    out = subprocess.run([*prefix, sys.executable, PEER, mode, str(keys), str(seconds)], capture_output=True,
                         text=True, timeout=120, env=env or dict(os.environ))
    assert out.returncode == 0, out.stderr[-3000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


def udp_and_shm(pid: int) -> list[str]:
    """The UDP sockets and Fast DDS shared-memory segments process ``pid`` holds."""
    inodes = set()
    for table in ("udp", "udp6"):
        with open(f"/proc/{pid}/net/{table}") as f:
            inodes |= {line.split()[9] for line in list(f)[1:]}
    held = []
    for fd in os.listdir(f"/proc/{pid}/fd"):
        try:
            target = os.readlink(f"/proc/{pid}/fd/{fd}")
        except OSError:
            continue
        if target.startswith("socket:[") and target[8:-1] in inodes:
            held.append(f"udp {target}")
    with open(f"/proc/{pid}/maps") as f:
        held += sorted({line.split()[-1] for line in f if "fastrtps" in line and "/dev/shm" in line})
    return held


def children(parent: int) -> dict[int, str]:
    """{pid: command} of ``parent``'s child processes."""
    out = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                if int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1]) == parent:
                    out[int(entry.name)] = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode()
            except (OSError, IndexError, ValueError):
                pass
    return out


@pytest.fixture(scope="module")
def secure_run(dirs, tmp_path_factory):
    """``impedance_cell run --scenario smoke --secure DIR`` (the recorder on); while it runs: the operator's
    introspection, four outsiders (no certificate, another CA's, an expired one of the cell's CA, plain
    Fast DDS defaults) that look and publish well-formed and junk commands, and each node's sockets."""
    cell, other = dirs
    expired(cell, "expired")
    out = tmp_path_factory.mktemp("secure_run") / "run"
    proc = subprocess.Popen([sys.executable, "-m", "impedance_learning.cell.cli", "run", "--scenario", "smoke",
                             "--secure", str(cell), "--out", str(out)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    peers, sockets = {}, {}
    try:
        for line in proc.stdout:
            if "phase free_motion" in line:
                break
        sockets = {cmd: udp_and_shm(pid) for pid, cmd in children(proc.pid).items()}
        for mode, directory in (("operator", cell), ("no_certificate", cell), ("other_ca", other),
                                ("expired", cell), ("plain", cell)):
            peers[mode] = peer(mode, directory)
        rest, err = proc.communicate(timeout=900)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err[-3000:]
    return {"run": json.loads((out / "run.json").read_text()), "out": out, "peers": peers, "sockets": sockets}


def test_a_secure_cell_gives_the_in_process_metrics(secure_run):
    """Every node, the recorder and the discovery server exit 0; every trial's metrics equal the
    in-process run's on the graph's schedule (to 1e-9); run.json says secure, TCPv4+TLS."""
    import dataclasses

    from impedance_learning.core.schedule import GRAPH_SCHEDULE
    from impedance_learning.experiment import scenario as sc
    from impedance_learning.experiment.runner import run_scenario

    run = secure_run["run"]
    assert run["exit_codes"] == {n: 0 for n in ("discovery", "sim", "controller", "learner", "env_id", "recorder")}
    assert run["secure"]["transport"] == "TCPv4+TLS"
    smoke = sc.load("smoke").replace("schedule", **dataclasses.asdict(GRAPH_SCHEDULE))
    in_process = run_scenario(smoke, progress=lambda line: None, share=False)
    assert max_difference(in_process["trials"], run["trials"]) <= 1e-9
    print(f"secure smoke: {run['real_time_factor']:.2f}x real time")


def test_no_participant_of_the_secure_cell_uses_udp_or_shared_memory(secure_run):
    """During the run, no process of the cell (nodes, recorder, discovery server) holds a UDP socket or a
    Fast DDS shared-memory segment: TCP is the only transport."""
    sockets = secure_run["sockets"]
    assert len(sockets) == 6, sockets
    assert {cmd: held for cmd, held in sockets.items() if held} == {}


def test_the_operators_certificate_lets_introspection_work(secure_run):
    """The operator identity (SUPER_CLIENT) sees every node and topic, receives /joint_states and reads
    the simulator's parameters: what ros2 topic list/echo and param get do."""
    op = secure_run["peers"]["operator"]
    assert {"sim", "controller", "learner", "env_id", "recorder"} <= set(op["nodes"])
    assert CELL_ONLY_TOPICS <= set(op["topics"]) and op["states"] > 0 and op["sim_mode"] == "lockstep"


@pytest.mark.parametrize("mode", ["no_certificate", "other_ca", "expired", "plain"])
def test_an_outsider_neither_sees_nor_commands_the_secure_cell(secure_run, mode):
    """An outsider in the cell's domain pointed at its discovery server, with no certificate, one of
    another CA, an expired one of the cell's CA, or Fast DDS's defaults: no node or topic of the cell
    seen, no state received, its commands (well-formed at the current stamp, and junk) matched by no
    subscriber; the simulator counted none of them and saw no second commander."""
    got = secure_run["peers"][mode]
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
    out = subprocess.run([exe], capture_output=True, text=True, timeout=60,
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
    out = subprocess.run([sys.executable, "-m", "impedance_learning.cell.cli", "run", "--scenario", "smoke",
                          "--secure", str(dirs[0]), "--out", "/nonexistent/never", *args],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and words in out.stderr and len(out.stderr.strip().splitlines()) == 1, out.stderr
