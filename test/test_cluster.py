"""cell/cluster.py: a study's runs as tasks of a Dask cluster on TLS with the cell's keys (one host here; the
cluster across hosts is test_hosts.py's). A scheduler and two workers of one slot each, started with
``impedance_cell scheduler`` and ``impedance_cell worker``, serve the module; a worker that must die or be
refused is started by its test."""

import json
import os
import shutil
import signal
import sys
import time

import pytest

import support
from impedance_learning.cell import cluster, sweep
from impedance_learning.cell.keys import init
from impedance_learning.core.errors import ConfigError

pytestmark = pytest.mark.cell

SEEDS = "1-2"


@pytest.fixture(scope="module")
def keys(tmp_path_factory):
    d = tmp_path_factory.mktemp("keys")
    init(d / "cell")
    init(d / "other")  # another CA: its holders must be refused
    return d / "cell", d / "other"


def start_worker(address, key_dir, runs, log, slots=1, env=None, cwd=None):
    return support.start_logged([*support.CLI, "worker", address, "--keys", key_dir, "--slots", slots, "--runs", runs],
                                log, env, cwd)


def workers_of(address, key_dir) -> list[str]:
    client = cluster.connect(address, str(key_dir))
    try:
        return list(client.scheduler_info()["workers"])
    finally:
        client.close()


@pytest.fixture(scope="module")
def cell_cluster(keys, tmp_path_factory):
    """(address, work directory, [worker runs directories]) of a scheduler and two one-slot workers."""
    d = tmp_path_factory.mktemp("cluster")
    port = support.free_port()
    address = f"tls://127.0.0.1:{port}"
    procs = [support.start_logged([*support.CLI, "scheduler", "--keys", keys[0], "--host", "127.0.0.1", "--port", port],
                                  d / "scheduler.log")]
    try:
        support.wait_for_text(d / "scheduler.log", "Scheduler at", proc=procs[0])
        runs = [d / "runs-a", d / "runs-b"]
        for i, r in enumerate(runs):
            procs.append(start_worker(address, keys[0], r, d / f"worker-{i}.log"))
        for i in range(2):
            support.wait_for_text(d / f"worker-{i}.log", "Registered to", proc=procs[1 + i])
        yield address, d, runs
    finally:
        for p in reversed(procs):
            support.stop(p)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    return support.scenario_file(tmp_path_factory.mktemp("tiny"), support.TINY)


@pytest.fixture(scope="module")
def studies(cell_cluster, keys, tiny, tmp_path_factory):
    """The tiny scenario swept over two seeds locally, and on the cluster by two clients at once."""
    address, _, _ = cell_cluster
    d = tmp_path_factory.mktemp("studies")
    local = support.cli("sweep", "--scenario", tiny, "--seeds", SEEDS, "--out", d / "local")
    assert local.returncode == 0, local.stderr[-3000:]
    clients = [support.start_cli("sweep", "--scenario", tiny, "--seeds", SEEDS, "--out", d / f"cluster{i}",
                                 "--scheduler", address, "--keys", keys[0]) for i in range(2)]
    for proc in clients:
        code, out, err = support.finish(proc)
        assert code == 0, err[-3000:]
    return d


def _trials(directory):
    return {s: json.loads((directory / f"tiny-seed{s}" / "run.json").read_text())["trials"] for s in (1, 2)}


def test_a_study_on_the_cluster_equals_the_local_one_for_each_of_two_clients(studies):
    """Each client of the cluster gets every run of its own back, trial metrics equal to the local sweep's
    (to 1e-12: the same computation), and the same table."""
    local = _trials(studies / "local")
    for i in range(2):
        got = _trials(studies / f"cluster{i}")
        assert support.max_difference(got, local) <= 1e-12
        a, b = (json.loads((studies / n / "sweep.json").read_text()) for n in ("local", f"cluster{i}"))
        assert a["trials"] == b["trials"] and b["completed"] == [1, 2] and b["not_completed"] == {}


def test_the_runs_of_two_clients_stay_apart_on_the_workers(studies):
    """Each client's runs are in a study directory of their own on the workers (<runs>/<study>/<run>): four
    runs, four paths, one study name per client."""
    paths = {i: [json.loads((studies / f"cluster{i}" / f"tiny-seed{s}" / "location.json").read_text())["path"]
                 for s in (1, 2)] for i in range(2)}
    studies_of = {i: {os.path.basename(os.path.dirname(p)) for p in ps} for i, ps in paths.items()}
    assert len({p for ps in paths.values() for p in ps}) == 4
    assert len(studies_of[0]) == len(studies_of[1]) == 1 and studies_of[0] != studies_of[1]


def test_bags_stay_on_the_worker_until_fetched(studies, cell_cluster, keys):
    """A study run's directory on the client holds run.json and location.json only; fetch brings the bag."""
    address, _, _ = cell_cluster
    run_dir = studies / "cluster0" / "tiny-seed1"
    assert sorted(p.name for p in run_dir.iterdir()) == ["location.json", "run.json"]
    assert (studies / "cluster0" / "sweep.md").read_text().count("Bags and logs: ") == 1
    proc = support.cli("fetch", run_dir, "--scheduler", address, "--keys", keys[0])
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert {"metadata.yaml", "tiny-seed1_0.mcap", "run.log"} <= {p.name for p in run_dir.iterdir()}
    assert json.loads((run_dir / "run.json").read_text())["trials"] == _trials(studies / "cluster0")[1]


def test_a_failed_run_is_a_row_with_its_reason_and_the_others_complete(cell_cluster, keys, tiny, tmp_path):
    """A scenario that does not load fails its run alone: its row says why (the option it names)."""
    address, _, _ = cell_cluster
    bad = tmp_path / "bad.yaml"
    bad.write_text(support.TINY.replace("name: tiny", "name: bad") + "controller: {onset_hold: -1.0}\n")
    got = sweep.run_many([("tiny", tiny, 1), ("bad", bad, 1)], tmp_path / "out", scheduler=address, keys=str(keys[0]),
                         progress=sweep.Progress(2, stream=open(os.devnull, "w")))
    assert sweep.completed(got[("tiny", 1)])
    assert got[("bad", 1)]["status"] == "failed" and "onset_hold" in sweep.outcome(got[("bad", 1)])


@pytest.mark.parametrize("which", ["tcp", "unreachable", "plain", "foreign client"])
def test_a_scheduler_that_cannot_be_used_is_one_line_and_exit_2(which, cell_cluster, keys, tiny, tmp_path):
    """A non-TLS address, nothing listening, a scheduler without TLS, keys of another CA: one line naming
    --scheduler, exit 2, no run directory written."""
    address, _, _ = cell_cluster
    key_dir, plain = keys[0], None
    if which == "tcp":
        address = address.replace("tls://", "tcp://")
    elif which == "unreachable":
        address = f"tls://127.0.0.1:{support.free_port()}"
    elif which == "plain":
        port = support.free_port()
        plain = support.start_logged([sys.executable, "-m", "dask", "scheduler", "--host", "127.0.0.1", "--port", port,
                                      "--no-dashboard"], tmp_path / "plain.log")
        support.wait_for_text(tmp_path / "plain.log", "Scheduler at", proc=plain)
        address = f"tls://127.0.0.1:{port}"
    else:
        key_dir = keys[1]
    try:
        proc = support.cli("sweep", "--scenario", tiny, "--seeds", "1", "--out", tmp_path / "out", "--scheduler",
                           address, "--keys", key_dir)
    finally:
        if plain is not None:
            support.stop(plain)
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1 and lines[0].startswith("impedance_cell sweep: --scheduler: "), \
        proc.stderr[-2000:]
    assert not (tmp_path / "out" / "tiny-seed1").exists()


def test_a_worker_without_the_cells_keys_is_refused(cell_cluster, keys, tmp_path):
    """A worker with the certificate of another CA never joins: the TLS handshake fails."""
    address, _, _ = cell_cluster
    proc = start_worker(address, keys[1], tmp_path / "runs", tmp_path / "worker.log")
    try:
        time.sleep(8.0)
        assert len(workers_of(address, keys[0])) == 2
    finally:
        support.kill_session(proc)
    log = (tmp_path / "worker.log").read_text()
    assert "Registered to" not in log and ("SSL" in log or "certificate" in log or "Timed out" in log), log[-2000:]


def test_a_worker_of_another_version_is_refused_before_anything_is_submitted(cell_cluster, keys, tiny, tmp_path):
    """A worker that imports a package of another version: the client names it, exit 2, nothing submitted."""
    address, _, _ = cell_cluster
    copy = tmp_path / "src"
    shutil.copytree(support.REPO / "impedance_learning", copy / "impedance_learning",
                    ignore=shutil.ignore_patterns("__pycache__"))
    init_py = copy / "impedance_learning" / "__init__.py"
    init_py.write_text(init_py.read_text().replace('__version__ = "', '__version__ = "9.9.9-'))
    shutil.copytree(support.REPO / "config", copy / "config")
    env = dict(os.environ, PYTHONPATH=str(copy))  # (and not the tree's: python -m puts the cwd first)
    proc = start_worker(address, keys[0], tmp_path / "runs", tmp_path / "worker.log", env=env, cwd=copy)
    try:
        support.wait_for_text(tmp_path / "worker.log", "Registered to", proc=proc)
        out = support.cli("sweep", "--scenario", tiny, "--seeds", "1", "--out", tmp_path / "out", "--scheduler",
                          address, "--keys", keys[0])
    finally:
        support.kill_session(proc)
    assert out.returncode == 2 and "9.9.9-" in out.stderr and "nothing submitted" in out.stderr, out.stderr[-2000:]
    assert not (tmp_path / "runs").exists() and not (tmp_path / "out" / "tiny-seed1").exists()


def _started_runs(runs_dir):
    return list(runs_dir.glob("*/*/run.log")) if runs_dir.is_dir() else []


def test_a_worker_killed_in_a_run_loses_nothing(cell_cluster, keys, tmp_path):
    """kill -9 of a worker (its whole session) while it runs: its run is done again on another worker, the
    table has every seed once, and no run of the dead worker is left running."""
    address, _, _ = cell_cluster
    victim_runs = tmp_path / "victim-runs"
    victim = start_worker(address, keys[0], victim_runs, tmp_path / "victim.log")
    support.wait_for_text(tmp_path / "victim.log", "Registered to", proc=victim)
    client = support.start_cli("sweep", "--scenario", "smoke", "--seeds", "1-3", "--out", tmp_path / "out",
                               "--scheduler", address, "--keys", keys[0])
    try:
        end = time.monotonic() + 120.0
        while not _started_runs(victim_runs) and time.monotonic() < end and client.poll() is None:
            time.sleep(0.2)
        assert _started_runs(victim_runs), "no run started on the victim worker"
        time.sleep(1.0)
        support.kill_session(victim)
        code, out, err = support.finish(client)
    finally:
        support.kill_session(victim)
    assert code == 0, err[-3000:]
    table = json.loads((tmp_path / "out" / "sweep.json").read_text())
    assert table["completed"] == [1, 2, 3] and table["trials"][0]["runs"] == 3
    time.sleep(2.0)
    assert support.processes_with(str(victim_runs)) == {}


def test_ctrl_c_of_the_client_stops_every_run_on_every_worker(cell_cluster, keys, tmp_path):
    """SIGINT of a client while its runs run: exit 130, and no run of its study is left on any worker."""
    address, _, runs = cell_cluster
    before = {p for r in runs for p in _started_runs(r)}
    client = support.start_cli("sweep", "--scenario", "smoke", "--seeds", "1-4", "--out", tmp_path / "out",
                               "--scheduler", address, "--keys", keys[0])
    end = time.monotonic() + 120.0
    while time.monotonic() < end and len({p for r in runs for p in _started_runs(r)} - before) < 2:
        time.sleep(0.2)
    mine = {p.parent for r in runs for p in _started_runs(r)} - {p.parent for p in before}
    assert len(mine) == 2, mine
    client.send_signal(signal.SIGINT)
    code, _, err = support.finish(client)
    assert code == 130 and "interrupted" in err, err[-3000:]
    for run_dir in mine:
        assert support.processes_with(str(run_dir)) == {}, run_dir


class Lines:
    """A stream that keeps what is written to it, one write per item of ``lines``."""

    def __init__(self, lines):
        self.lines = lines

    def write(self, text):
        self.lines.append(text)

    def flush(self):
        pass


def test_progress_counts_the_runs_and_estimates_the_time_left():
    """Done, running, failed, queued, and the time left from the mean time per finished run."""
    now = [0.0]
    lines = []

    p = sweep.Progress(10, stream=Lines(lines), tty=False, clock=lambda: now[0])
    p.update(0, 2, 0)
    now[0] = 60.0
    p.update(1, 2, 1, line="x, seed 1: completed")
    assert lines == ["0/10 done, 2 running, 0 failed, 8 queued\n",
                     "x, seed 1: completed (1/10 done, 2 running, 1 failed, 6 queued, about 4 min 00 s left)\n"]


def test_progress_on_a_terminal_is_a_bar_redrawn_in_place():
    lines = []

    p = sweep.Progress(2, stream=Lines(lines), tty=True, clock=lambda: 0.0)
    p.update(1, 1, 0)
    p.update(2, 0, 0)
    assert lines[0].startswith("\r\x1b[K[##########..........] 1/2 done") and lines[-1].endswith("\n")


def test_a_worker_needs_tls_and_a_slot():
    with pytest.raises(ConfigError, match="--scheduler"):
        cluster.worker_argv("tcp://127.0.0.1:8786", "keys")
    with pytest.raises(ConfigError, match="--keys"):
        cluster.worker_argv("tls://127.0.0.1:8786", "/nonexistent")
