"""Worker processes, one per CPU, pinned and at the top SCHED_FIFO priority: what the latency probe and the
emulated slowdown run (latency.py, slowdown.py). The module imports no rclpy."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys

TOP_PRIORITY = 99
READY = "ready"  # a worker's first line once a stop signal would reach its handler


def pin_and_raise(cpu: int, priority: int = TOP_PRIORITY) -> str:
    """Pin the calling process to ``cpu`` and put it under SCHED_FIFO ``priority``; the policy it got, as
    text (the default policy, and why, where FIFO is refused). OSError if it cannot be pinned."""
    os.sched_setaffinity(0, {cpu})
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (OSError, AttributeError) as exc:
        return f"default policy ({exc})"
    return f"SCHED_FIFO {priority}"


def stop_on_signals() -> list:
    """A list that SIGINT or SIGTERM makes non-empty (how PerCpuProcesses.stop ends a worker)."""
    stop: list = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.append(True))
    return stop


def worker_main(cpu: int, work) -> int:
    """The body of a PerCpuProcesses worker: pin to ``cpu`` under SCHED_FIFO 99 (or say why not), run
    ``work(stop)`` (``stop`` becomes non-empty on SIGINT or SIGTERM) and print the figures it returns as a
    JSON line, with ``cpu`` and ``policy``; or an ``error`` line, exit code 1, if it cannot be pinned. Once
    its stop signals are handled it prints ``ready`` (what PerCpuProcesses.start waits for)."""
    stop = stop_on_signals()
    try:
        policy = pin_and_raise(cpu)
    except OSError as exc:
        print(json.dumps({"cpu": cpu, "error": f"cannot pin to CPU {cpu}: {exc}"}))
        return 1
    print(READY, flush=True)
    figures = work(stop)
    print(json.dumps(dict(figures, cpu=cpu, policy=policy)))
    return 0


class PerCpuProcesses:
    """One worker process per CPU of ``cpus`` (default: every CPU this process may use), ``python -m
    module --cpu N --seconds S [args]``, started and stopped around a run; each prints its figures as a
    JSON line when SIGINT ends it (or its time is up)."""

    module = ""  # a subclass names its module

    def __init__(self, cpus=None, seconds: float = 3600.0, args: tuple = ()):
        self.cpus = sorted(cpus if cpus is not None else os.sched_getaffinity(0))
        self.seconds = seconds
        self.args = tuple(args)
        self._procs: list[subprocess.Popen] = []
        self._first: list[str] = []

    def start(self):
        """Start the workers, and return once each handles its stop signals (a stop right after the start
        would otherwise end a worker still importing, with no figures) or has ended."""
        for cpu in self.cpus:
            self._procs.append(subprocess.Popen(
                [sys.executable, "-m", self.module, "--cpu", str(cpu), "--seconds", str(self.seconds),
                 *self.args], stdout=subprocess.PIPE, text=True))
        self._first = [proc.stdout.readline() for proc in self._procs]  # READY, or its error line
        return self

    def running(self) -> bool:
        return any(proc.poll() is None for proc in self._procs)

    def stop(self) -> list[dict]:
        """Stop the workers; each CPU's figures (with ``cpu``, or ``error`` where it gave none)."""
        out = []
        for proc in self._procs:
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
        for cpu, proc, first in zip(self.cpus, self._procs, self._first):
            try:
                text, _ = proc.communicate(timeout=10)
                out.append(json.loads((first + text).strip().splitlines()[-1]))
            except (subprocess.TimeoutExpired, ValueError, IndexError) as exc:
                proc.kill()
                out.append({"cpu": cpu, "error": f"{self.module} gave no figures: {exc}"})
        self._procs, self._first = [], []
        return out
