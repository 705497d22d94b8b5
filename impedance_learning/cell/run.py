"""Run directories: run a scenario and write ``run.json``."""

from __future__ import annotations

import dataclasses
import datetime as _dt
import json
import platform
import sys
from pathlib import Path

import numpy as np

import impedance_learning
from impedance_learning.core.errors import ConfigError, RunStopped
from impedance_learning.core.schedule import GRAPH_SCHEDULE, REALTIME_SCHEDULE
from impedance_learning.experiment import scenario as scenarios
from impedance_learning.experiment.program import baseline_program
from impedance_learning.experiment.runner import InProcessCell, run_scenario
from impedance_learning.ros.interfaces import DEFAULT_RECORD_PROFILE, NO_BAG, RECORD_PROFILES


def versions() -> dict:
    """The versions of what computed the run, and the BLAS kernels it ran (impedance_learning/portable.py)."""
    import numba

    from impedance_learning.portable import blas_core

    return {"impedance_learning": impedance_learning.__version__, "python": platform.python_version(),
            "numpy": np.__version__, "numba": numba.__version__, "blas_core": blas_core()}


def default_out(name: str) -> Path:
    stamp = _dt.datetime.now(_dt.timezone.utc).strftime("%Y%m%dT%H%M%SZ")
    return Path("bags") / f"{name}-{stamp}"


def _check_options(graph: bool, nodes, secure, discovery, realtime: bool, params_dir, record: str) -> None:
    """ConfigError naming the option, before anything runs."""
    if record not in RECORD_PROFILES:
        raise ConfigError("--record", f"must be one of {', '.join(RECORD_PROFILES)}, got {record!r}")
    if graph:
        from .orchestrator import cell_nodes, recording_nodes

        known = [*cell_nodes(), *recording_nodes()]
        for n in nodes or []:
            if n not in known:
                raise ConfigError("--nodes", f"unknown node {n!r} (known: {', '.join(known)})")
        if record == NO_BAG and set(nodes or ()) & set(recording_nodes()):
            raise ConfigError("--record", f"{NO_BAG} records nothing, but --nodes names the recorder")
    if secure is not None or discovery is not None:
        from impedance_learning.ros.secure import DISCOVERY_VAR, ORCHESTRATOR, check_identity, discovery_address

        if not graph:
            raise ConfigError("--secure", "secures the node graph: not with --in-process")
        if secure is None:
            raise ConfigError("--discovery", "is the secure mode's discovery server: give --secure DIR too")
        if realtime:  # measured: docs/performance.md "Secure mode's cost"
            raise ConfigError("--secure", "runs in lockstep only: in real time over TLS 14.9 % of smoke's commands "
                                          "came late and the arm made its safe stop (docs/performance.md)")
        check_identity(secure, ORCHESTRATOR)
        if discovery is not None:
            try:
                discovery_address({DISCOVERY_VAR: discovery})
            except ConfigError as exc:
                raise ConfigError("--discovery", str(exc).split(": ", 1)[-1]) from None
    if params_dir is not None and not Path(params_dir).is_dir():
        raise ConfigError("--params-dir", f"{params_dir} is not a directory")


def _write_failed(summary: dict, sc, out_dir: Path, what: str, time_format: str) -> Path:
    """run.json of a run that did not complete, and the line that says where it stopped."""
    summary["versions"] = versions()
    summary["scenario_values"] = sc.values
    path = out_dir / "run.json"
    path.write_text(json.dumps(summary, indent=2, default=float) + "\n")
    w = summary["where"]
    print(f"impedance_cell run: {what} (phase {w['phase']}, {w['trials_done']} trials done, sim time "
          f"{w['sim_time_s']:{time_format}} s); wrote {path}", file=sys.stderr)
    return path


def _on_the_graph(sc, out_dir: Path, nodes, printer, **options) -> tuple[dict, int | None]:
    """The run's summary on the node graph (the baseline trial in-process), and an exit code if it failed."""
    from .orchestrator import GraphError, run_graph

    base: list = []
    cell = InProcessCell(sc)  # before learning: in-process, the same start (it learns nothing)
    cell.drive(baseline_program(cell.side), lambda done: base.append(done.metrics))
    failure = None
    try:
        summary = run_graph(sc, out_dir, nodes, printer, **options)
    except GraphError as exc:
        if exc.summary is None:
            raise
        failure, summary = exc, exc.summary
    summary["trials"] = base + summary["trials"]
    summary.update(scenario=sc.name, scenario_file=sc.source, seed=sc.seed)
    if failure is None:
        return summary, None
    _write_failed(summary, sc, out_dir, f"{failure.status}: {failure}", ".1f")  # the bag was finished
    return summary, 130 if failure.status == "interrupted" else failure.exit_code


def _in_process(sc, out_dir: Path, record: str, printer) -> tuple[dict, int | None]:
    """The run's summary in this process, and an exit code if it diverged."""
    from impedance_learning.bag.inprocess import recorder_for

    recorder = None if record == NO_BAG else recorder_for(out_dir, sc, record)
    try:
        summary = run_scenario(sc, progress=printer, recorder=recorder)
    except RunStopped as exc:  # diverged, or no crank estimate: run.json says where; the bag was finished
        summary = dict(exc.summary, mode="in-process", record_profile=record)
        summary.pop("_records", None)
        _write_failed(summary, sc, out_dir, f"{summary['status'].replace('_', ' ')}: {exc}", ".3f")
        return summary, 1
    summary.pop("_records", None)
    summary.update(mode="in-process", record_profile=record, status="completed", error=None, where=None)
    return summary, None


def run_command(scenario_name: str, out: str | None, seed: int | None, quiet: bool = False, graph: bool = False,
                nodes: list[str] | None = None, schedule: dict | None = None, affinity: str = "auto",
                realtime: bool = False, record: str = DEFAULT_RECORD_PROFILE, params_dir: str | None = None,
                loop_priority: int | None = None, secure: str | None = None, discovery: str | None = None,
                stall_timeout: float | None = None) -> int:
    """Run a scenario in-process or on the graph (``stall_timeout``: the graph's stall watch, default
    orchestrator.STALL_TIMEOUT_S). ``schedule`` overrides entries of the schedule (batch, delay,
    env_batch, env_delay): in-process the scenario's, on the graph GRAPH_SCHEDULE, in real time REALTIME_SCHEDULE
    (core/schedule.py).
    ``record``: the bag's recording profile (ros/interfaces.py, RECORD_PROFILES; ``none``: no bag, on the
    graph no recorder), in run.json's ``record_profile``."""
    sc = scenarios.load(scenario_name, seed)  # raises ConfigError before anything runs
    if loop_priority is not None and not 0 <= loop_priority <= 98:  # (the simulator's is one more)
        raise ConfigError("--loop-priority", f"must be in [0, 98], got {loop_priority}")
    if stall_timeout is not None and not stall_timeout > 0:
        raise ConfigError("--stall-timeout", f"must be > 0 s, got {stall_timeout}")
    schedule = dict(schedule or {})
    for key, value in schedule.items():
        if value < 1:
            raise ConfigError(f"--{key.replace('_', '-')}", f"must be >= 1, got {value}")
    if graph:  # the graph's own schedule, unless told otherwise
        schedule = {**dataclasses.asdict(REALTIME_SCHEDULE if realtime else GRAPH_SCHEDULE), **schedule}
    if schedule:
        sc = sc.replace("schedule", **schedule)
    _check_options(graph, nodes, secure, discovery, realtime, params_dir, record)
    out_dir = Path(out) if out else default_out(sc.name)
    out_dir.mkdir(parents=True, exist_ok=True)
    printer = (lambda line: None) if quiet else (lambda line: print(line, flush=True))
    if graph:
        summary, failed = _on_the_graph(sc, out_dir, nodes, printer, affinity=affinity,
                                        mode="realtime" if realtime else "lockstep", params_dir=params_dir,
                                        loop_priority=loop_priority, secure=secure, discovery=discovery,
                                        record=record, **({} if stall_timeout is None else
                                                          {"stall_timeout": stall_timeout}))
    else:
        summary, failed = _in_process(sc, out_dir, record, printer)
    if failed is not None:
        return failed
    summary["versions"] = versions()
    summary["scenario_values"] = sc.values
    path = out_dir / "run.json"
    path.write_text(json.dumps(summary, indent=2, default=float) + "\n")
    for c in summary.get("command_conflicts") or ():
        print(f"impedance_cell run: stalled at sim time {c['sim_time_s']:.1f} s: {c['message']}", file=sys.stderr)
    stepping = summary.get("stepping_wall_time_s")
    detail = f", {stepping:.1f} s of it stepping" if stepping else ""
    print(f"wrote {path} (sim {summary['sim_time_s']:.1f} s in {summary['wall_time_s']:.1f} s wall{detail}, "
          f"{summary['real_time_factor']:.2f}x real time)", file=sys.stderr)
    return 0
