"""A study's runs on a Dask distributed cluster: ``impedance_cell sweep|ablate --scheduler tls://HOST:PORT
--keys DIR``.

The engine is Dask's own: its scheduler (``dask scheduler``) and workers (``dask worker``), started by the
thin wrappers ``impedance_cell scheduler`` and ``impedance_cell worker`` (:func:`scheduler_argv`,
:func:`worker_argv`), which add only the cell's TLS and a worker's slots. TLS is Dask's, with the cell's
certificates (``impedance_cell keys init`` makes ``study-scheduler``, ``study-worker`` and ``study-client``):
Dask's contexts require and verify the peer's certificate on both sides against the cell's CA, so a worker
or a client without the cell's keys is refused at the handshake. A worker offers the resource ``cell`` =
its slots; each run is one task that takes one (``resources={"cell": 1}``).

A task (:func:`run_task`) runs ``impedance_cell run`` as a process on the worker's host
(:func:`impedance_learning.cell.sweep.run_one`) into a directory of that host (``IMPEDANCE_CELL_RUNS``,
which the wrapper sets from ``--runs``; default ``bags/studies`` under the worker's directory), and returns
its run.json and where the bag and logs are. The client writes the run directories (run.json,
location.json) and the tables a local study writes; bags and logs stay on the worker's disk until
``impedance_cell fetch`` brings them (:func:`fetch`).

Faults are Dask's to handle where it can: a worker that dies in the middle of a run (its run dies with it:
PR_SET_PDEATHSIG) has the task done again on another worker (up to Dask's ``allowed-failures``); each run is
one future, keyed by the study, so no run is counted twice. A run that fails is a row with its reason. Ctrl-C
on the client sets the study's cancel event (a ``distributed.Event``, asked by every running task each
second: its run is stopped, SIGTERM then SIGKILL) and cancels the futures.
"""

from __future__ import annotations

import asyncio
import hashlib
import io
import json
import os
import socket
import sys
import tarfile
import time
import uuid
from pathlib import Path

import impedance_learning
from impedance_learning.core.errors import ConfigError
from impedance_learning.ros.secure import CA_CERT, STUDY_CLIENT as CLIENT, STUDY_SCHEDULER as SCHEDULER, \
    STUDY_WORKER as WORKER, check_identity

from . import sweep

PROTOCOL = "tls://"
RESOURCE = "cell"  # a worker's slots; each run takes one
RUNS_VAR = "IMPEDANCE_CELL_RUNS"  # where a worker's runs go (impedance_cell worker --runs)
DEFAULT_RUNS = "bags/studies"
SCHEDULER_PORT = 8786  # Dask's default
CONNECT_TIMEOUT_S = 10.0
POLL_S = 0.5  # how often the client looks at its study's futures [s]
CANCEL_POLL_S = 1.0  # how often a running task asks whether its study was cancelled [s]


def fingerprint() -> str:
    """What a run computes with: the package's version and a hash of its Python sources and config files
    (a worker of another version, or another checkout, is refused)."""
    from impedance_learning.share import config_dir

    digest = hashlib.sha256()
    root = Path(impedance_learning.__file__).resolve().parent
    files = sorted(root.rglob("*.py")) + sorted(p for p in config_dir().rglob("*") if p.is_file())
    for f in files:
        digest.update(f.name.encode() + b"\0" + f.read_bytes())
    return f"{impedance_learning.__version__}+{digest.hexdigest()[:12]}"


def _tls_files(keys: str | os.PathLike, identity: str) -> dict[str, str]:
    """The CA, certificate and key of ``identity`` in the key directory, checked (ros/secure.py); ConfigError
    naming what is wrong, with the command that makes a missing identity."""
    try:
        files = check_identity(keys, identity)
    except ConfigError as exc:
        hint = f" (impedance_cell keys add {identity} --dir {keys})" if not (Path(keys) / f"{identity}.pem").exists() \
            and (Path(keys) / CA_CERT).exists() else ""
        raise ConfigError("--keys", f"{exc}{hint}") from None
    return {k: str(v) for k, v in files.items()}


def security(keys: str | os.PathLike, identity: str = CLIENT):
    """Dask's Security of a client with the cell's certificates: TLS required, the peer verified by the CA."""
    from distributed.security import Security

    f = _tls_files(keys, identity)
    return Security(tls_ca_file=f["ca"], tls_client_cert=f["cert"], tls_client_key=f["key"], require_encryption=True)


def _tls_args(keys: str | os.PathLike, identity: str) -> list[str]:
    f = _tls_files(keys, identity)
    return ["--protocol", "tls", "--tls-ca-file", f["ca"], "--tls-cert", f["cert"], "--tls-key", f["key"]]


def scheduler_argv(keys: str | os.PathLike, host: str = "", port: int = SCHEDULER_PORT) -> list[str]:
    """``dask scheduler`` on TLS with the cell's ``study-scheduler`` certificate (no dashboard)."""
    return [sys.executable, "-m", "dask", "scheduler", *_tls_args(keys, SCHEDULER), "--port", str(port),
            "--no-dashboard"] + (["--host", host] if host else [])


def worker_argv(address: str, keys: str | os.PathLike, slots: int = 1, name: str | None = None) -> list[str]:
    """``dask worker ADDRESS`` on TLS with the cell's ``study-worker`` certificate: one process, ``slots``
    threads and as many ``cell`` slots (each run is a process of its own: a thread only waits for it)."""
    check_address(address)
    if slots < 1:
        raise ConfigError("--slots", f"must be >= 1, got {slots}")
    return [sys.executable, "-m", "dask", "worker", address, *_tls_args(keys, WORKER), "--nworkers", "1",
            "--nthreads", str(slots), "--resources", f"{RESOURCE}={slots}", "--no-dashboard"] + \
        (["--name", name] if name else [])


def check_address(address: str) -> None:
    """ConfigError unless ``address`` is tls://HOST:PORT (a scheduler without TLS is refused)."""
    if not address.startswith(PROTOCOL):
        raise ConfigError("--scheduler", f"{address!r} is not a TLS address: the cell's studies run on tls://HOST:PORT "
                          "with the cell's keys (impedance_cell scheduler starts one)")
    host, _, port = address[len(PROTOCOL):].rpartition(":")
    if not host or not port.isdigit():
        raise ConfigError("--scheduler", f"give tls://HOST:PORT, got {address!r}")


async def _answers(address: str, sec, timeout: float) -> None:
    """Open and close one TLS comm to the scheduler at ``address`` (the error if none answers)."""
    from distributed.comm import connect as open_comm

    comm = await open_comm(address, timeout=timeout, **sec.get_connection_args("client"))
    await comm.close()


def connect(address: str, keys: str | None, timeout: float = CONNECT_TIMEOUT_S):
    """A Dask client of the scheduler at ``address`` with the cell's ``study-client`` certificate, and every
    worker checked to run this package's fingerprint; ConfigError naming the refusal (nothing is submitted)."""
    check_address(address)
    if not keys:
        raise ConfigError("--keys", "give the cell's key directory (impedance_cell keys init DIR) with --scheduler")
    sec = security(keys)
    from distributed import Client

    try:
        # a bare comm first: a Client whose start fails is left half-made, and its __del__ at exit waits 20 s
        # and prints a traceback
        asyncio.run(_answers(address, sec, timeout))
        client = Client(address, security=sec, timeout=timeout, set_as_default=False)
    except Exception as exc:  # (Dask raises OSError, TimeoutError, its CommClosedError, ssl's errors...)
        why = (str(exc).strip().splitlines() or [type(exc).__name__])[0][:200]
        raise ConfigError("--scheduler", f"no TLS scheduler of the cell's CA answered at {address} in {timeout:.0f} s "
                          f"({why})") from None
    try:
        mine = fingerprint()
        for worker, theirs in client.run(fingerprint).items():
            if theirs != mine:
                raise ConfigError("--scheduler", f"worker {worker} runs impedance_learning {theirs}, this client {mine}: "
                                  "nothing submitted")
    except BaseException:
        client.close()
        raise
    return client


def run_task(job: dict) -> dict:
    """On a worker: one run of a study (sweep.run_one) in IMPEDANCE_CELL_RUNS/<study>/<run>; its run.json and
    where it is. A worker whose package differs from the client's runs nothing (a failed row)."""
    from distributed import Event, get_worker

    worker = get_worker()
    host = _host(worker.address)
    base = Path(os.environ.get(RUNS_VAR, DEFAULT_RUNS)).resolve()
    run_dir = base / job["study"] / job["name"]
    where = {"host": host, "hostname": socket.gethostname(), "worker": worker.address, "path": str(run_dir)}
    if fingerprint() != job["fingerprint"]:
        return {"run": {"status": "failed", "seed": job["seed"], "error": f"worker {worker.address} runs "
                        f"impedance_learning {fingerprint()}, the client {job['fingerprint']}"}, **where}
    run_dir.mkdir(parents=True, exist_ok=True)
    scenario = run_dir / "scenario.yaml"
    scenario.write_text(job["scenario"])
    cancel = Event(job["cancel"])
    asked = [time.monotonic()]

    def stop() -> bool:
        if time.monotonic() - asked[0] < CANCEL_POLL_S:
            return False
        asked[0] = time.monotonic()
        try:
            return cancel.is_set()
        except Exception:  # the scheduler gone: Dask ends this worker, and the run with it
            return False

    run = sweep.run_one(scenario, job["seed"], run_dir, job["graph"], job["record"], stop=stop)
    return {"run": run, **where}


def run_jobs(jobs: list[tuple[str, Path, int]], out: Path, graph: bool, record: str, address: str,
             keys: str | None, progress: sweep.Progress) -> dict[tuple[str, int], dict]:
    """sweep.run_many on the cluster: every job a task; {(label, seed): run.json}, each run's run.json and
    location.json written under ``out`` as it comes back. Ctrl-C cancels the study's tasks and raises."""
    client = connect(address, keys)
    study = f"{time.strftime('%Y%m%dT%H%M%S')}-{uuid.uuid4().hex[:8]}"
    cancel = f"impedance-cell-cancel-{study}"
    mine = fingerprint()
    futures = {}
    try:
        for label, scenario, seed in jobs:
            name = sweep.run_name(label, seed)
            job = {"study": study, "name": name, "seed": seed, "graph": graph, "record": record, "cancel": cancel,
                   "fingerprint": mine, "scenario": Path(scenario).read_text()}
            future = client.submit(run_task, job, key=f"cell-run-{study}-{name}", resources={RESOURCE: 1},
                                   pure=False, retries=0)
            futures[future] = (label, seed, name)
        results: dict[tuple[str, int], dict] = {}
        counts = {"done": 0, "failed": 0}
        pending = set(futures)
        while pending:
            finished = {f for f in pending if f.done()}
            pending -= finished
            for future in finished:
                label, seed, name = futures[future]
                if future.status == "finished":
                    got = future.result()
                    run, where = got.pop("run"), got
                else:  # the task erred (a worker lost too often: KilledWorker) or was cancelled
                    exc = future.exception() if future.status == "error" else None
                    run = {"status": "failed", "seed": seed, "error": f"{type(exc).__name__}: {exc}"[:300]
                           if exc else future.status}
                    where = {"host": "-", "worker": "-", "path": "-"}
                run_dir = out / name
                run_dir.mkdir(parents=True, exist_ok=True)
                if "trials" in run:
                    (run_dir / "run.json").write_text(json.dumps(run, indent=2, default=float) + "\n")
                sweep.write_location(run_dir, where["host"], where["worker"], where["path"])
                results[(label, seed)] = run
                counts["done" if sweep.completed(run) else "failed"] += 1
                progress.update(counts["done"], _running(client, pending), counts["failed"],
                                line=sweep.run_line(label, seed, run) + f" on {where['host']}")
            if not finished:
                progress.update(counts["done"], _running(client, pending), counts["failed"])
                time.sleep(POLL_S)
        return results
    except KeyboardInterrupt:
        _cancel(client, cancel, list(futures))
        raise
    finally:
        client.close()


def _host(address: str) -> str:
    """The host of a worker's address (``tls://HOST:PORT``; another address as it is)."""
    return address[len(PROTOCOL):].rpartition(":")[0] if address.startswith(PROTOCOL) else address


def _busy(client, futures) -> int:
    """How many of ``futures`` a worker is running now."""
    keys = {f.key for f in futures}
    return sum(1 for ks in client.processing().values() for k in ks if k in keys)


def _running(client, pending) -> int:
    """How many of the study's pending tasks a worker is running now (0 if the scheduler does not say)."""
    try:
        return _busy(client, pending)
    except Exception:
        return 0


def _cancel(client, name: str, futures: list, timeout: float = sweep.STOP_GRACE_S + 10.0) -> None:
    """The study cancelled: its event set (each running task stops its run), then its futures, once no worker
    runs one of them any more (or after ``timeout``)."""
    from distributed import Event

    Event(name, client=client).set()
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and _busy(client, futures):
        time.sleep(0.5)
    client.cancel(futures, force=True)


def _pack(path: str) -> bytes:
    """On a worker: a run directory as a gzipped tar."""
    buffer = io.BytesIO()
    with tarfile.open(fileobj=buffer, mode="w:gz") as tar:
        tar.add(path, arcname=".")
    return buffer.getvalue()


def fetch(run_dir: Path, address: str, keys: str | None) -> list[str]:
    """``impedance_cell fetch RUN_DIR``: the run's bag and logs brought from the worker's host that has them
    (location.json) into RUN_DIR, next to its run.json. Returns the names written."""
    loc_file = Path(run_dir) / "location.json"
    if not loc_file.is_file():
        raise ConfigError("RUN_DIR", f"{loc_file} not found: not a run of a study")
    loc = json.loads(loc_file.read_text())
    client = connect(address, keys)
    try:
        workers = [w for w in client.scheduler_info()["workers"]
                   if w.startswith(PROTOCOL) and _host(w) == loc["host"]]
        if not workers:
            raise ConfigError("RUN_DIR", f"no worker of the cluster is on {loc['host']}, which has {loc['path']}")
        data = client.submit(_pack, loc["path"], workers=workers, allow_other_workers=False, pure=False).result()
    finally:
        client.close()
    with tarfile.open(fileobj=io.BytesIO(data), mode="r:gz") as tar:
        members = [m for m in tar.getmembers() if m.name not in (".", "./run.json", "./location.json")]
        tar.extractall(run_dir, members=members, filter="data")
        names = sorted({m.name[2:].split("/")[0] for m in members if m.name.startswith("./")})
    return names


def serve(role: str, argv: list[str], runs: str | None = None) -> int:
    """``impedance_cell scheduler|worker``: Dask's command in place of this process (the worker's runs into
    ``runs``)."""
    env = dict(os.environ)
    if runs:
        env[RUNS_VAR] = str(Path(runs).resolve())
    print(f"impedance_cell {role}: {' '.join(argv[1:])}", file=sys.stderr, flush=True)
    os.execve(argv[0], argv, env)
    return 0  # (not reached)
