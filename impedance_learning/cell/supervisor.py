"""Run several node processes without ``ros2 launch``: start, watch, and stop them the way launch does.

Each process is started in its own session (``start_new_session=True``), so it leads its own
process group and has no controlling terminal. A Ctrl-C typed at the terminal therefore reaches
only the orchestrator, never the nodes directly. The orchestrator is expected to catch
``KeyboardInterrupt`` and call :meth:`Supervisor.stop` (leaving the ``with`` block does this),
which forwards SIGINT to every process group, as a terminal would, then escalates to SIGTERM and
SIGKILL for groups that do not exit within their grace periods (the same order launch uses)::

    lock = None
    try:
        domain, lock = pick_domain_id()
        env = ros_env(domain)
        with Supervisor(run_dir / "logs") as sup:
            sup.start(ProcessSpec("sim", ["ros2", "run", "impedance_learning", "sim_node"], env=env))
            ...
            while (exited := sup.wait_any(timeout=1.0)) is None:
                ...
            name, rc = exited
            print(f"{name} {describe_exit(rc)}")
    except KeyboardInterrupt:
        pass                      # the with block has already stopped the processes
    finally:
        if lock is not None:
            release_domain(lock)

Signalling the whole group matters because ``ros2 run`` is itself a Python process that starts
the node as its child and, on SIGINT, keeps waiting for that child (which got the same signal)
to finish. Group members that outlive their leader are killed
with SIGKILL at the end of :meth:`Supervisor.stop`, so a stopped Supervisor leaves nothing behind.

No orphans: each process gets this one's pid in ``IMPEDANCE_CELL_PARENT_PID``; a node of the cell then
asks the kernel for a SIGTERM when this process dies, SIGKILL included (ros/process.py
``stop_with_parent``), and stops as on SIGINT.

Stdlib only; POSIX only (process groups, ``fcntl.flock``); the parent watch is Linux's ``prctl``.
"""

from __future__ import annotations

import os
import signal
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path

from impedance_learning.ros.domains import pick_domain_id, release_domain, ros_env  # noqa: F401 (re-exported)
from impedance_learning.ros.process import PARENT_VAR

__all__ = ["ProcessSpec", "Supervisor", "describe_exit", "pick_domain_id", "release_domain", "ros_env"]

_PERIOD = 0.01  # seconds between checks while waiting for processes to exit


@dataclass(frozen=True)
class ProcessSpec:
    """A process to run: ``argv`` is executed as is (no shell).

    ``env`` is the complete environment of the process (``None``: inherit the orchestrator's);
    ``cwd`` its working directory (``None``: the orchestrator's); ``cpus`` the CPUs it may run on
    (``None``: the orchestrator's set), applied as soon as it is started, before it starts threads.
    """

    name: str
    argv: list[str]
    env: dict[str, str] | None = None
    cwd: str | None = None
    cpus: tuple[int, ...] | None = None


def set_affinity(pid: int, cpus) -> None:
    """Restrict every thread of process ``pid`` to ``cpus`` (threads it starts later inherit it)."""
    try:
        tids = [int(t) for t in os.listdir(f"/proc/{pid}/task")]
    except OSError:
        tids = [pid]
    for tid in tids:
        try:
            os.sched_setaffinity(tid, set(cpus))
        except OSError:  # the thread or process is already gone
            pass


def describe_exit(returncode: int | None) -> str:
    """Describe a ``Popen.returncode`` in words: clean exit, exit code, or the killing signal."""
    if returncode is None:
        return "still running"
    if returncode == 0:
        return "exited cleanly"
    if returncode > 0:
        return f"exited with code {returncode}"
    try:
        return f"killed by {signal.Signals(-returncode).name}"
    except ValueError:
        return f"killed by signal {-returncode}"


class Supervisor:
    """Start processes, each in its own process group, log their output, report exits, stop them.

    The combined stdout and stderr of a process named ``n`` go to ``<log_dir>/n.log``.
    Not thread-safe: use one Supervisor from one thread.
    """

    def __init__(self, log_dir: str | os.PathLike):
        self.log_dir = Path(log_dir)
        self._procs: dict[str, subprocess.Popen] = {}
        self._specs: dict[str, ProcessSpec] = {}
        self._reported: set[str] = set()

    # -- context manager -------------------------------------------------------------------

    def __enter__(self) -> Supervisor:
        return self

    def __exit__(self, exc_type, exc, tb) -> bool:
        self.stop()
        return False

    # -- starting and watching -------------------------------------------------------------

    @property
    def names(self) -> list[str]:
        """The names of all processes started, in start order."""
        return list(self._procs)

    def log_path(self, name: str) -> Path:
        """The log file of process ``name``."""
        return self.log_dir / f"{name}.log"

    def pid(self, name: str) -> int:
        """The pid of process ``name`` (also the id of its process group)."""
        return self._procs[name].pid

    def start(self, spec: ProcessSpec) -> subprocess.Popen:
        """Start ``spec`` in a new session, its output appended to its log file; return the Popen."""
        if spec.name in self._procs:
            raise ValueError(f"a process named {spec.name!r} was already started")
        if not spec.name or "/" in spec.name or spec.name in {".", ".."}:
            raise ValueError(f"process name {spec.name!r} cannot name a log file")
        self.log_dir.mkdir(parents=True, exist_ok=True)
        # the nodes stop when this process dies, however it dies (ros/process.py stop_with_parent)
        env = {**(os.environ if spec.env is None else spec.env), PARENT_VAR: str(os.getpid())}
        with open(self.log_path(spec.name), "ab") as log:  # the child keeps its own copy of the fd
            proc = subprocess.Popen(
                list(spec.argv), stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT,
                env=env, cwd=spec.cwd, start_new_session=True)
        self._procs[spec.name] = proc
        self._specs[spec.name] = spec
        if spec.cpus:
            set_affinity(proc.pid, spec.cpus)
        return proc

    def restart(self, name: str, why: str, grace: float = 2.0) -> subprocess.Popen:
        """Stop process ``name`` (its group: SIGINT, then SIGTERM and SIGKILL ``grace`` s apart), reap it and
        start its spec again; a line saying ``why`` goes into its log between the two lives. Its first exit is
        not reported by :meth:`poll`."""
        proc = self._procs[name]
        self._stop_group([proc], grace, grace)
        proc.poll()  # reap
        with open(self.log_path(name), "a") as log:
            log.write(f"--- restarted by its supervisor: {why} ---\n")
        del self._procs[name]
        self._reported.discard(name)
        return self.start(self._specs[name])

    def returncode(self, name: str) -> int | None:
        """The return code of process ``name``, ``None`` while it runs (``KeyError`` if unknown)."""
        return _returncode(self._procs[name])

    def alive(self, name: str) -> bool:
        """Whether process ``name`` is still running (``KeyError`` if unknown)."""
        return self.returncode(name) is None

    def poll(self) -> list[tuple[str, int]]:
        """Return ``(name, returncode)`` for each process that exited since the last report."""
        exited = []
        for name, proc in self._procs.items():
            if name not in self._reported and (rc := _returncode(proc)) is not None:
                self._reported.add(name)
                exited.append((name, rc))
        return exited

    def wait_any(self, timeout: float | None) -> tuple[str, int] | None:
        """Block until a process exits (or one exited unreported); return ``(name, rc)``.

        Returns ``None`` after ``timeout`` seconds (``None``: no limit) or at once when every
        process has already been reported. Exits returned here are not returned by :meth:`poll`.
        """
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            for name, proc in self._procs.items():
                if name not in self._reported and (rc := _returncode(proc)) is not None:
                    self._reported.add(name)
                    return name, rc
            if all(name in self._reported for name in self._procs):
                return None
            if deadline is None:
                time.sleep(_PERIOD)
            elif (left := deadline - time.monotonic()) <= 0:
                return None
            else:
                time.sleep(min(_PERIOD, left))

    # -- stopping --------------------------------------------------------------------------

    def stop(self, grace_int: float = 5.0, grace_term: float = 5.0, last: tuple[str, ...] = ()) -> dict[str, int | None]:
        """Stop every running process; return ``{name: returncode}`` for all processes started.

        The processes named in ``last`` (a recorder) are stopped only after all the others have exited.

        SIGINT goes to the process group of each running process (each signal followed by SIGCONT, so that
        a stopped process handles it); those still running after
        ``grace_int`` seconds get SIGTERM, those still running ``grace_term`` seconds later get
        SIGKILL. The grace periods run concurrently for all processes. Then every group still
        holding members whose leader has exited (orphaned helpers) is killed with SIGKILL, and the
        leaders are reaped. A ``KeyboardInterrupt`` while waiting cuts the current grace period
        short; stop() still finishes, then re-raises it. Calling stop() again (or after all the
        processes exited) only returns the codes. A process that cannot be reaped even after
        SIGKILL is reported as ``None``.
        """
        interrupted = False
        first = [p for n, p in self._procs.items() if n not in last]
        for group in ((first, [p for n, p in self._procs.items() if n in last]) if last else (first,)):
            interrupted |= self._stop_group(group, grace_int, grace_term)
        for proc in self._procs.values():
            if proc.returncode is None and _returncode(proc) is not None:
                # The exited leader is an unreaped zombie, so its pid (the group id) cannot have
                # been reused: the group holds only the leader's leftovers, if any.
                _signal_group(proc, signal.SIGKILL)
                proc.poll()  # reap
        if interrupted:
            raise KeyboardInterrupt
        return {name: _returncode(proc) for name, proc in self._procs.items()}

    def _stop_group(self, procs: list, grace_int: float, grace_term: float) -> bool:
        """SIGINT, SIGTERM, SIGKILL to ``procs`` with the grace periods; True if interrupted."""
        interrupted = False
        running = [p for p in procs if _returncode(p) is None]
        for sig, grace in ((signal.SIGINT, grace_int), (signal.SIGTERM, grace_term), (signal.SIGKILL, 5.0)):
            if not running:
                break
            for proc in running:
                _signal_group(proc, sig)
                _signal_group(proc, signal.SIGCONT)  # a stopped process (SIGSTOP, a stall) gets to handle it
            deadline = time.monotonic() + grace
            try:
                while running and (left := deadline - time.monotonic()) > 0:
                    time.sleep(min(_PERIOD, left))
                    running = [p for p in running if _returncode(p) is None]
            except KeyboardInterrupt:
                interrupted = True
            running = [p for p in running if _returncode(p) is None]
        return interrupted


def _returncode(proc: subprocess.Popen) -> int | None:
    """The return code of ``proc`` (``Popen.returncode`` convention), ``None`` while it runs.

    Does not reap the process: until stop() reaps it, an exited leader stays a zombie, which keeps
    its pid, the id of its process group, from being reused, so its group can be signalled safely.
    """
    if proc.returncode is not None:
        return proc.returncode
    try:
        info = os.waitid(os.P_PID, proc.pid, os.WEXITED | os.WNOHANG | os.WNOWAIT)
    except ChildProcessError:  # reaped behind our back (e.g. Popen.poll on the returned object)
        return proc.poll()
    if info is None:
        return None
    if info.si_code == os.CLD_EXITED:
        return info.si_status
    return -info.si_status  # CLD_KILLED or CLD_DUMPED


def _signal_group(proc: subprocess.Popen, sig: int) -> None:
    """Send ``sig`` to the process group led by ``proc`` (its pid is the group id)."""
    if proc.returncode is not None:  # reaped: its pid may belong to someone else by now
        return
    try:
        os.killpg(proc.pid, sig)
    except (ProcessLookupError, PermissionError):
        pass


# -- ROS domains: ros/domains.py (pick_domain_id, release_domain, ros_env) ----------------------------
