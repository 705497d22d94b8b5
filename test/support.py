"""The suite's helpers, one per job; test modules import these, never each other.

- the command line: :func:`cli`, :func:`start_cli`, :func:`finish`, :func:`wait_for_line`, with one timeout
  policy (:data:`CLI_TIMEOUT_S`, the longest run of the suite with room to spare: a hang fails, a slow
  phase of the VM does not);
- processes, read from /proc: :func:`children`, :func:`child_pid`, :func:`running`, :func:`gone`,
  :func:`started_by`, :func:`udp_and_shm`, :func:`blocked_signals`;
- bags, read by rosbags and mcap (the outside readers): :func:`bag_log`, :func:`bag_messages`,
  :func:`bag_joint_states`, :func:`raw_messages`, :func:`plain`;
- the graph's learning schedule in-process: :func:`on_the_graph_schedule`; small scenarios;
- runs shared by every test (and every xdist worker) that needs the same one: :func:`shared`;
- ROS domains reserved through ros/domains.py: :func:`reserved_domain`, :func:`domain_env`;
- capabilities (SCHED_FIFO, network namespaces) expected in CI, hoped for elsewhere: :func:`require`;
- run summaries and diagnostics: :func:`max_difference`, :func:`status_values`, :func:`sim_status`.
"""

from __future__ import annotations

import contextlib
import dataclasses
import fcntl
import os
import pickle
import shutil
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
CLI = [sys.executable, "-m", "impedance_learning.cell.cli"]
CLI_TIMEOUT_S = 900.0
# the variable every process the tests start inherits (conftest.py sets it): how the leak check finds them
RUN_TOKEN_VAR = "IMPEDANCE_TEST_RUN"
# capabilities CI expects (.ci/run sets it): a test that needs one of them fails without it instead of skipping
REQUIRE_VAR = "IMPEDANCE_TEST_REQUIRE"


# -- the command line -------------------------------------------------------------------------------------

def cli(*args, env: dict | None = None, cwd=None) -> subprocess.CompletedProcess:
    """``impedance_cell ARGS`` run to its end (text output captured)."""
    return subprocess.run([*CLI, *map(str, args)], capture_output=True, text=True, timeout=CLI_TIMEOUT_S,
                          env=env, cwd=cwd)


def start_cli(*args, env: dict | None = None) -> subprocess.Popen:
    """``impedance_cell ARGS`` started, stdout and stderr piped (text)."""
    return subprocess.Popen([*CLI, *map(str, args)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=env)


def finish(proc: subprocess.Popen) -> tuple[int, str, str]:
    """(exit code, stdout, stderr) of a started command, waited for."""
    out, err = proc.communicate(timeout=CLI_TIMEOUT_S)
    return proc.returncode, out, err


def wait_for_line(proc: subprocess.Popen, text: str, seen: list | None = None) -> None:
    """Read the command's stdout until a line holds ``text`` (the lines read go to ``seen``)."""
    seen = [] if seen is None else seen
    end = time.monotonic() + CLI_TIMEOUT_S
    while time.monotonic() < end:
        line = proc.stdout.readline()
        if not line:
            break
        seen.append(line)
        if text in line:
            return
    raise AssertionError(f"no line with {text!r}: {''.join(seen)[-2000:]}")


def start_node(module: str, *params: str, env: dict | None = None, **popen) -> subprocess.Popen:
    """``python -m MODULE --ros-args -p P ...`` in a session of its own (stdout and stderr piped, text)."""
    args = [sys.executable, "-m", module, "--ros-args"]
    for p in params:
        args += ["-p", p]
    return subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
                            env=env if env is not None else dict(os.environ), **popen)


def start_sim(*params: str, env: dict | None = None, **popen) -> subprocess.Popen:
    """sim_node with the given parameters (``name:=value``)."""
    return start_node("impedance_learning.nodes.sim", *params, env=env, **popen)


def stop(proc: subprocess.Popen, timeout: float = 20.0) -> tuple[int, str, str]:
    """SIGINT, then (exit code, stdout, stderr); SIGKILL to its session if it has not ended in ``timeout``."""
    import signal

    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        out, err = proc.communicate()
    return proc.returncode, out, err


# -- processes ----------------------------------------------------------------------------------------------

def _stat_fields(pid: int) -> list[str]:
    return (Path("/proc") / str(pid) / "stat").read_text().rsplit(")", 1)[1].split()


def children(parent: int) -> dict[int, str]:
    """{pid: command line} of ``parent``'s child processes."""
    out = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                if int(_stat_fields(int(entry.name))[1]) == parent:
                    out[int(entry.name)] = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode().strip()
            except (OSError, IndexError, ValueError):
                pass
    return out


def child_pid(parent: int, exe: str) -> int:
    """The pid of ``parent``'s child running the executable named ``exe``."""
    for pid, cmd in children(parent).items():
        if any(Path(part).name == exe for part in cmd.split()):
            return pid
    raise AssertionError(f"no child {exe} of {parent}")


def running(pid: int) -> bool:
    """Whether process ``pid`` exists and is not a zombie."""
    try:
        return _stat_fields(pid)[0] != "Z"
    except (OSError, IndexError):
        return False


def gone(pid: int, timeout: float = 5.0) -> bool:
    """Whether ``pid`` stops running within ``timeout`` (an orphan nobody reaps counts as gone)."""
    end = time.monotonic() + timeout
    while running(pid):
        if time.monotonic() >= end:
            return False
        time.sleep(0.01)
    return True


def started_by(token: str) -> dict[int, str]:
    """{pid: command line} of the running processes whose environment carries RUN_TOKEN_VAR=token (what
    the tests of this process started, and what those started), this process left out."""
    needle = f"{RUN_TOKEN_VAR}={token}".encode() + b"\0"
    out = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit() or int(entry.name) == os.getpid():
            continue
        try:
            if needle in (entry / "environ").read_bytes() + b"\0" and running(int(entry.name)):
                out[int(entry.name)] = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode().strip()
        except OSError:
            continue
    return out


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


def _signal_set(pid: int, field: str) -> set[int]:
    """The signal numbers of mask ``field`` (SigBlk, SigIgn) of /proc/PID/status."""
    for line in (Path("/proc") / str(pid) / "status").read_text().splitlines():
        if line.startswith(f"{field}:"):
            mask = int(line.split()[1], 16)
            return {n for n in range(1, 65) if mask >> (n - 1) & 1}
    return set()


def blocked_signals(pid: int) -> set[int]:
    """The signals process ``pid`` (its main thread) holds blocked (/proc/PID/status, SigBlk)."""
    return _signal_set(pid, "SigBlk")


def ignored_signals(pid: int) -> set[int]:
    """The signals process ``pid`` ignores (/proc/PID/status, SigIgn): what its children inherit as ignored."""
    return _signal_set(pid, "SigIgn")


def maps(pid: int) -> str:
    """What process ``pid`` has mapped (/proc/PID/maps)."""
    return (Path("/proc") / str(pid) / "maps").read_text()


# -- bags ---------------------------------------------------------------------------------------------------

def bag_log(path) -> list[tuple[str, int, object]]:
    """Every message of a bag (its directory, or an .mcap file alone), decoded by rosbags, in the reader's
    order (log time): [(topic, log time ns, message)]."""
    from rosbags.highlevel import AnyReader

    with AnyReader([Path(path)]) as reader:
        return [(conn.topic, t, reader.deserialize(raw, conn.msgtype)) for conn, t, raw in reader.messages()]


def bag_messages(directory: Path) -> dict[str, list]:
    """Every message of the bag, decoded by rosbags: {topic: [(log time, msg)]}."""
    out: dict[str, list] = {}
    for topic, t, msg in bag_log(directory):
        out.setdefault(topic, []).append((t, msg))
    return out


def bag_joint_states(directory: Path):
    """(stamps [s], positions, velocities) of every /joint_states in the bag, read by rosbags (which decodes
    every message of every topic on the way)."""
    import numpy as np

    stamps, q, qdot = [], [], []
    for _, msg in bag_messages(directory).get("/joint_states", []):
        stamps.append(msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec)
        q.append(msg.position)
        qdot.append(msg.velocity)
    return np.array(stamps), np.array(q), np.array(qdot)


def raw_messages(directory, topic: str) -> list[bytes]:
    """The serialized messages of ``topic`` in the bag's .mcap file, in order (the mcap library)."""
    from mcap.reader import make_reader

    path = Path(directory) / f"{Path(directory).name}_0.mcap"
    with open(path, "rb") as f:
        return [m.data for _, _, m in make_reader(f).iter_messages(topics=[topic])]


def plain(value):
    """A rosbags message as nested Python values (numpy arrays as lists), for comparisons."""
    if hasattr(value, "__dataclass_fields__"):
        return {k: plain(getattr(value, k)) for k in value.__dataclass_fields__}
    if hasattr(value, "tolist"):
        return value.tolist()
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    return value


# -- reports ------------------------------------------------------------------------------------------------

# the paper's figures, as impedance_cell report writes them
REPORT_FIGURES = {"fig07_free_motion_trajectories.png", "fig08_impedance_free_motion.png",
                  "fig09_identification_error_contact.png", "fig10_force_contact.png", "fig11_inertia_contact.png",
                  "fig12_virtual_trajectories.png", "fig15_crank_estimation.png",
                  "fig16_identification_error_crank.png", "fig17_force_crank.png", "fig18_inertia_crank.png"}
# relative tolerances of the metrics a report recomputes from a bag against run.json (the controller's
# per-step logs): the tracking errors are sampled every 10th step from the bag, the rest use every step
REPORT_REL_TOL = {"rms_tracking_error": 0.02, "max_tracking_error": 0.02, "peak_force": 1e-9, "contact_time": 1e-9,
                  "rms_force_error": 1e-9, "rms_force_error_masked": 0.01}


def run_trials(directory: Path) -> dict:
    """{(phase, trial): trial} of a run directory's run.json."""
    import json

    run = json.loads((Path(directory) / "run.json").read_text())
    return {(t["phase"], t["trial"]): t for t in run["trials"]}


def assert_report_matches(metrics: dict, expected: dict) -> int:
    """Every metric a report (metrics.json) recomputed against run.json's trials (within REPORT_REL_TOL);
    returns how many were compared."""
    from impedance_learning.bag.report import RECOMPUTED

    assert {(t["phase"], t["trial"]) for t in metrics["trials"]} == set(expected) - {("before_learning", 0)}
    checked = 0
    for t in metrics["trials"]:
        want = expected[(t["phase"], t["trial"])]
        for key in RECOMPUTED:
            if t["phase"] == "crank_estimation" and key.endswith("tracking_error"):
                assert t[key] is None  # a push has no reference
                continue
            if want[key] is None:
                assert t[key] is None, (t["phase"], t["trial"], key)
                continue
            assert t[key] == pytest.approx(want[key], rel=REPORT_REL_TOL[key], abs=1e-12), (t["phase"], t["trial"], key)
            checked += 1
    return checked


# -- scenarios and schedules --------------------------------------------------------------------------------

def on_the_graph_schedule(s):
    """The scenario with the schedule the graph runs by default (impedance_cell run without --in-process)."""
    from impedance_learning.core.schedule import GRAPH_SCHEDULE

    return s.replace("schedule", **dataclasses.asdict(GRAPH_SCHEDULE))


# every task in little sim time (13.7 s; smoke is 34.3 s): a free-motion trial on a 2 s circle, a contact
# trial, two crank estimates and a 4 s crank trial. For the properties that need each stream and phase of
# the cell, not learning that converges.
TINY = """name: tiny
seed: 1
circle: {period: 2.0}
program: {crank_period: 4.0}
phases:
  - {kind: free_motion, trials: 1, min_trials: 1}
  - {kind: contact, trials: 1}
  - {kind: crank, trials: 1, estimation_trials: 2}
"""


def scenario_file(directory: Path, text: str) -> Path:
    """A scenario file holding ``text``, named after its scenario, in ``directory``."""
    name = text.split("\n", 1)[0].split(":", 1)[1].strip()
    path = Path(directory) / f"{name}.yaml"
    path.write_text(text)
    return path


# -- runs shared between tests ------------------------------------------------------------------------------

@contextlib.contextmanager
def _locked(path: Path) -> Iterator[None]:
    with open(path, "a") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def shared_root(tmp_path_factory) -> Path:
    """A directory every xdist worker of this test run shares (this session's own without xdist)."""
    run = os.environ.get("PYTEST_XDIST_TESTRUNUID")
    base = tmp_path_factory.getbasetemp()
    root = base.parent / f"shared-{run}" if run else base / "shared"
    root.mkdir(parents=True, exist_ok=True)
    return root


def shared(tmp_path_factory, name: str, compute):
    """``compute(directory)``'s result, computed once per test run whichever test (or worker) asks first;
    the others wait for it and load it. ``directory`` holds what the computation writes (a bag)."""
    root = shared_root(tmp_path_factory)
    with _locked(root / f"{name}.lock"):
        done = root / f"{name}.pickle"
        if done.is_file():
            return pickle.loads(done.read_bytes())
        directory = root / name
        shutil.rmtree(directory, ignore_errors=True)
        directory.mkdir()
        result = compute(directory)
        done.write_bytes(pickle.dumps(result))
        return result


def in_process_trials(scenario, share=None, recorder_dir: Path | None = None) -> dict:
    """run_scenario's summary (without its trial logs), its bag in ``recorder_dir`` if given."""
    from impedance_learning.bag.inprocess import recorder_for
    from impedance_learning.experiment.runner import run_scenario

    recorder = recorder_for(recorder_dir, scenario) if recorder_dir is not None else None
    summary = run_scenario(scenario, progress=lambda line: None, share=share, recorder=recorder)
    summary.pop("_records", None)
    return summary


@contextlib.contextmanager
def own_context_node(name: str):
    """An rclpy node in a context of its own (ROS_DOMAIN_ID's domain), spun by nobody: the caller takes
    what it needs; destroyed and its context shut down after the with-block."""
    import rclpy

    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node(name, context=ctx)
    try:
        yield node
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)


# -- ROS domains --------------------------------------------------------------------------------------------

@contextlib.contextmanager
def reserved_domain() -> Iterator[int]:
    """A ROS_DOMAIN_ID no other test, run or worker on this machine holds, for the with-block
    (ros/domains.py: the least recently used free one)."""
    from impedance_learning.ros.domains import pick_domain_id, release_domain

    domain, handle = pick_domain_id()
    try:
        yield domain
    finally:
        release_domain(handle)


@contextlib.contextmanager
def default_domain(domain: int) -> Iterator[int]:
    """ROS_DOMAIN_ID=domain in this process's environment for the with-block (what a Probe and a started
    process take when given nothing else), the previous value restored after."""
    old = os.environ.get("ROS_DOMAIN_ID")
    os.environ["ROS_DOMAIN_ID"] = str(domain)
    try:
        yield domain
    finally:
        if old is None:
            os.environ.pop("ROS_DOMAIN_ID", None)
        else:
            os.environ["ROS_DOMAIN_ID"] = old


def domain_env(domain: int, **extra: str) -> dict[str, str]:
    """This process's environment with ROS_DOMAIN_ID=domain (and ``extra``)."""
    return dict(os.environ, ROS_DOMAIN_ID=str(domain), **extra)


# -- capabilities -------------------------------------------------------------------------------------------

def fifo_permitted() -> bool:
    """Whether this machine lets a process put a thread under SCHED_FIFO (root, CAP_SYS_NICE, ulimit -r)."""
    code = "import os; os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(50))"
    return subprocess.run([sys.executable, "-c", code], capture_output=True).returncode == 0


def netns_missing() -> str:
    """Why network namespaces cannot be made here ("" if they can)."""
    if shutil.which("ip") is None:
        return "no ip command (iproute2)"
    probe = f"ilP{os.getpid()}"
    made = subprocess.run(["ip", "netns", "add", probe], capture_output=True, text=True)
    if made.returncode:
        return f"cannot create network namespaces: {made.stderr.strip()}"
    subprocess.run(["ip", "netns", "del", probe], capture_output=True)
    return ""


FOXGLOVE_CLIENT = Path(__file__).resolve().parent / "foxglove_client"


def foxglove_client_missing() -> str:
    """Why test/foxglove_client (Foxglove's own protocol client, from npm) cannot run here, or ""; installs
    its packages (package-lock.json) on first use."""
    if shutil.which("node") is None or shutil.which("npm") is None:
        return "no Node.js (node, npm) on this machine"
    if not (FOXGLOVE_CLIENT / "node_modules" / "@foxglove" / "ws-protocol").is_dir():
        done = subprocess.run(["npm", "ci", "--no-audit", "--no-fund"], cwd=FOXGLOVE_CLIENT, capture_output=True,
                              text=True, timeout=600)
        if done.returncode:
            return f"npm ci failed: {(done.stderr.strip().splitlines() or ['?'])[-1]}"
    return ""


CAPABILITIES = {
    "fifo": lambda: "" if fifo_permitted() else "this machine does not permit SCHED_FIFO (needs root, "
                                                 "CAP_SYS_NICE or ulimit -r)",
    "netns": netns_missing,
    "node": foxglove_client_missing,
}


def required() -> set[str]:
    """The capabilities this run expects (REQUIRE_VAR, comma- or space-separated)."""
    return set(os.environ.get(REQUIRE_VAR, "").replace(",", " ").split())


def require(capability: str) -> None:
    """Go on if the machine has ``capability``; else fail where the run expects it (CI), skip elsewhere."""
    why = CAPABILITIES[capability]()
    if not why:
        return
    if capability in required():
        pytest.fail(f"{REQUIRE_VAR} expects {capability}, but {why}")
    pytest.skip(why)


# -- secure mode --------------------------------------------------------------------------------------------

SECURE_PEER = str(Path(__file__).with_name("secure_peer.py"))
# topics only the cell has (an outsider sees its own /joint_commands and /joint_states ends)
CELL_ONLY_TOPICS = {"/clock", "/ft_sensor/wrench", "/diagnostics", "/controller/phase", "/learner/weights",
                    "/ee_pose", "/cell/markers"}


def expired_certificate(directory: Path, name: str) -> None:
    """NAME.pem in ``directory`` signed by its CA, with its validity over a day ago (openssl -days -1)."""
    subprocess.run(["openssl", "req", "-new", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes",
                    "-keyout", f"{name}.key", "-out", f"{name}.csr", "-subj", f"/CN={name}"], cwd=directory, check=True,
                   capture_output=True)
    subprocess.run(["openssl", "x509", "-req", "-in", f"{name}.csr", "-CA", "ca.pem", "-CAkey", "ca.key",
                    "-set_serial", "9", "-days", "-1", "-out", f"{name}.pem"], cwd=directory, check=True,
                   capture_output=True)


def start_peer(mode: str, keys, seconds: float = 4.0, prefix=(), env=None, stop_file=None) -> subprocess.Popen:
    """test/secure_peer.py MODE KEYS SECONDS [STOP_FILE] started (``prefix``: e.g. ip netns exec NS)."""
    return subprocess.Popen([*prefix, sys.executable, SECURE_PEER, mode, str(keys), str(seconds),
                             *([str(stop_file)] if stop_file else [])],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env or dict(os.environ))


def peer_result(proc: subprocess.Popen) -> dict:
    """What a started peer printed (its one JSON line), once it has exited 0."""
    import json

    out, err = proc.communicate(timeout=CLI_TIMEOUT_S)
    assert proc.returncode == 0, err[-3000:]
    return json.loads(out.strip().splitlines()[-1])


def peers_beside_an_operator(outsiders: dict, keys, env=None, prefix=()) -> tuple[dict, dict]:
    """The outsiders {name: (mode, keys directory, prefix)} looking at the cell for 4 s together, while the
    cell's operator (the liveness control: its identity sees the cell) looks from before they start until
    a second after the last has ended; (operator's result, {name: outsider's result})."""
    import tempfile

    stop_file = Path(tempfile.mkdtemp()) / "stop"
    operator = start_peer("operator", keys, CLI_TIMEOUT_S, prefix=prefix, env=env, stop_file=stop_file)
    try:
        assert operator.stdout.readline().strip() == "looking", operator.stderr.read()[-3000:] if operator.poll() else ""
        started = {name: start_peer(mode, d, 4.0, prefix=p, env=env) for name, (mode, d, p) in outsiders.items()}
        got = {name: peer_result(proc) for name, proc in started.items()}
        time.sleep(1.0)  # (the operator goes on a second past the last window: its "after")
    finally:
        stop_file.write_text("")
    return peer_result(operator), got


def stepping_during(operator: dict, window: list[float]) -> bool:
    """Whether the operator received states of at least two sim-time steps during ``window`` (wall clock),
    the later one at a later stamp: the cell was stepping all the while the outsider looked."""
    inside = [stamp for wall, stamp in operator["state_times"] if window[0] <= wall <= window[1]]
    before = [stamp for wall, stamp in operator["state_times"] if wall <= window[0]]
    after = [stamp for wall, stamp in operator["state_times"] if wall >= window[1]]
    return len(inside) >= 2 and inside[-1] > inside[0] and bool(before) and bool(after)


# -- run summaries and diagnostics --------------------------------------------------------------------------

def max_difference(a, b) -> float:
    """The largest difference between two run summaries' numbers (nested dicts and lists of the same
    shape; strings, booleans and None must be equal)."""
    if isinstance(a, dict):
        assert set(a) == set(b), sorted(set(a) ^ set(b))
        return max([max_difference(a[k], b[k]) for k in a] or [0.0])
    if isinstance(a, list):
        assert len(a) == len(b), (len(a), len(b))
        return max([max_difference(x, y) for x, y in zip(a, b)] or [0.0])
    if isinstance(a, bool) or a is None or isinstance(a, str):
        assert a == b, (a, b)
        return 0.0
    return abs(float(a) - float(b))


def status_values(run: dict, prefix: str) -> dict:
    """The key-values of the /diagnostics status in run.json whose name starts with ``prefix``."""
    return next(d["values"] for name, d in run["diagnostics"].items() if name.startswith(prefix))


def sim_status(diags: list):
    """(the simulator's newest status, its key-values) among received DiagnosticArrays; (None, {})."""
    for d in reversed(diags):
        for st in d.status:
            if st.name == "sim: physics":
                return st, {v.key: v.value for v in st.values}
    return None, {}


# -- the layers (test_layers.py, test_docs.py) ---------------------------------------------------------
OURS = ("impedance_learning", "sim_node")

# (module prefix, room, layer): a module belongs to the room of its longest matching prefix; a module may
# import its own room's and lower layers' modules
ROOMS = [
    ("impedance_learning", "base", 0),  # the package's __init__ (its version)
    ("impedance_learning.core", "base", 0),  # the method
    ("impedance_learning.share", "base", 0),  # where the package's data files are
    ("impedance_learning.executables", "base", 0),  # the executables, listed once
    ("impedance_learning.portable", "base", 0),  # the numeric kernels, the same on every CPU
    ("sim_node", "physics", 1),  # the simulator: physics, environments, safety, deadlines
    ("impedance_learning.experiment", "experiment", 2),
    ("impedance_learning.ros", "ros", 3),
    ("impedance_learning.bag", "bag", 4),
    ("impedance_learning.nodes", "nodes", 5),
    ("impedance_learning.bench", "bench", 6),
    ("impedance_learning.cell", "cell", 7),
]


def room_of(module: str) -> tuple[str, int]:
    """(room, layer) of a module of the package."""
    best = max((p for p in ROOMS if module == p[0] or module.startswith(p[0] + ".")), key=lambda p: len(p[0]))
    return best[1], best[2]


def module_name(path: Path) -> str:
    parts = list(path.relative_to(REPO).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def sources() -> list[Path]:
    return sorted(p for top in OURS for p in (REPO / top).rglob("*.py") if "__pycache__" not in p.parts)


# -- a study's Dask cluster (cell/cluster.py) ---------------------------------------------------------------

def free_port() -> int:
    """A TCP port free on this host now."""
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start_logged(argv: list, log: Path, env: dict | None = None, cwd=None) -> subprocess.Popen:
    """``argv`` in a session of its own, its stdout and stderr into the file ``log``."""
    with open(log, "w") as f:
        return subprocess.Popen([str(a) for a in argv], stdout=f, stderr=subprocess.STDOUT, start_new_session=True,
                                env=env if env is not None else dict(os.environ), cwd=cwd)


def wait_for_text(path: Path, text: str, timeout: float = 60.0, proc: subprocess.Popen | None = None) -> None:
    """Until the file holds ``text`` (AssertionError with its tail after ``timeout``, or if ``proc`` ended)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if path.is_file() and text in path.read_text(errors="replace"):
            return
        if proc is not None and proc.poll() is not None:
            break
        time.sleep(0.2)
    raise AssertionError(f"no {text!r} in {path}: {path.read_text(errors='replace')[-2000:] if path.is_file() else ''}")


def kill_session(proc: subprocess.Popen) -> None:
    """SIGKILL to the process's session (it and everything it started), and wait for it."""
    import signal

    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    proc.wait()


def processes_with(text: str) -> dict[int, str]:
    """{pid: command line} of every process whose command line holds ``text``."""
    out = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                line = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode().strip()
            except OSError:
                continue
            if text in line:
                out[int(entry.name)] = line
    return out
