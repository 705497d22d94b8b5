"""The launch-free orchestrator: run a scenario on the node graph (sim, controller, learner, env_id).

Each node runs as its own process, started from the same executable ``ros2 run`` would start
(``<prefix>/lib/impedance_learning/<exe>``) with ``--ros-args --params-file config/<exe>.yaml``, the
scenario's name and the run's overrides. The run gets its own ROS_DOMAIN_ID (unless one is set) and LOCALHOST discovery.
Sim time starts only once every node is discovered and every step-loop endpoint has matched its peers.
Stop: SIGINT, then SIGTERM, then SIGKILL per process group (supervisor.py).
"""

from __future__ import annotations

import json
import os
import sys
import threading
import time
from pathlib import Path

from impedance_learning import executables
from impedance_learning.core.errors import ConfigError, ImpedanceError
from impedance_learning.experiment import scenario as scenarios
from impedance_learning.ros.interfaces import DEFAULT_RECORD_PROFILE, NO_BAG, TOPICS, recorded_topics
from impedance_learning.ros.parameters import SCHEDULE_KEYS
from impedance_learning.share import config_dir

from .supervisor import ProcessSpec, Supervisor, describe_exit, pick_domain_id, release_domain, ros_env


def cell_nodes() -> dict[str, str]:
    """node name -> executable of the cell's nodes (impedance_learning/executables.py, as it is now)."""
    return {n.name: n.executable for n in executables.NODES.values() if not n.records}


def recording_nodes() -> dict[str, str]:
    """The same of the nodes that record the cell, started with it unless --record none."""
    return {n.name: n.executable for n in executables.NODES.values() if n.records}


def default_nodes(record: str = DEFAULT_RECORD_PROFILE) -> list[str]:
    """The nodes a run starts when not told which: the cell's, and the recorders unless recording profile
    ``record`` is ``none``."""
    return list(cell_nodes()) + ([] if record == NO_BAG else list(recording_nodes()))


# CPU placement (``--affinity auto``): the lockstep exchange runs sim <-> controller (the nodes described
# with ``step_loop``), one waking the other every step; on one CPU that hand-over needs no cross-CPU wake-up
# (measured here: 1.47x real time against 1.06x with the two on different CPUs, docs/method.md "Speed"). The
# learners get the other CPUs.
# Real time: the step loops (and their Fast DDS threads) under SCHED_FIFO unless told otherwise
# (fastpath.py; docs/method.md "Real-time priority"): the controller's at this priority (ros2_control's
# default thread_priority), the simulator's one above it (SIM_PRIORITY_ABOVE_CONTROLLER): the emulated
# plant keeps its clock however long the controller computes, as a real arm would.
REALTIME_LOOP_PRIORITY = 50
SIM_PRIORITY_ABOVE_CONTROLLER = 1


def placement(nodes: list[str], affinity: str = "auto", mode: str = "lockstep") -> dict[str, tuple[int, ...] | None]:
    """CPUs of each node: ``auto`` in lockstep puts the step loop's nodes (sim and controller) on the last
    allowed CPU and the others on the rest (everything anywhere if only one CPU is allowed); ``auto`` in real
    time, and ``none``, leave placement to the OS. Real time: measured in alternated runs of ``paper``
    (docs/performance.md, "Real time that holds the paper"), the two loops on one CPU held 2.4 % of the
    commands and tracked the crank 53 % worse than lockstep, the OS's placement 0.45 % and within 2 %."""
    if affinity not in ("auto", "none"):
        raise ConfigError("--affinity", f"must be auto or none, got {affinity!r}")
    allowed = sorted(os.sched_getaffinity(0))
    if affinity == "none" or mode == "realtime" or len(allowed) < 2:
        return {n: None for n in nodes}
    loop, rest = (allowed[-1],), tuple(allowed[:-1])
    described = executables.by_name()
    return {n: loop if described[n].step_loop else rest for n in nodes}


STATUS_PERIOD_S = 10.0  # a progress line at least this often [s wall]
# The stall watch (both modes, once sim time runs): a node of the run whose /diagnostics (1 s period, a
# wall-clock timer of its own) have not been heard for this long (each node of the cell publishes them; a
# node never heard is not watched), or sim time that has not advanced for this long, stops the cell (exit
# code 1, the bag finished) [s wall]; ``run --stall-timeout``
STALL_TIMEOUT_S = 20.0


def _cpu_time_s(pid: int | None) -> float | None:
    """User plus system CPU time of a running process, all its threads [s]; None once it is gone."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError, TypeError):
        return None


def _peak_rss_mib(pid: int) -> float | None:
    """Peak resident set size (VmHWM) of a running process [MiB]; None once it is gone."""
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


class GraphError(ImpedanceError):
    """A node died or did not come up. ``summary`` holds the run summary up to the failure (status
    ``failed``), once the nodes are stopped."""

    status = "failed"
    summary: dict | None = None
    exit_code = 1  # of the orchestrator: 2 when a node refused its configuration at start-up


class RunInterrupted(GraphError):
    """SIGINT or SIGTERM reached the orchestrator; the nodes were stopped and the bag finished."""

    status = "interrupted"


def executable(exe: str) -> list[str]:
    """argv prefix for ``exe``: the ros2-run executable in the ament prefix, else ``python -m module``."""
    try:
        from ament_index_python.packages import get_package_prefix

        path = Path(get_package_prefix("impedance_learning")) / "lib" / "impedance_learning" / exe
        if os.access(path, os.X_OK):
            return [str(path)]
    except Exception:  # not installed in an ament prefix
        pass
    return [sys.executable, "-m", executables.NODES[exe].module]


def loop_priority_for(exe: str, mode: str, requested: int | None) -> int | None:
    """The ``loop_priority`` to give ``exe``: None (the parameter files' value) for the nodes outside the step
    loop, and for the loop's in lockstep unless one is requested. The controller gets the priority
    requested, else REALTIME_LOOP_PRIORITY in real time; the simulator its ``priority_above_controller``
    more (0 stays 0 for both: the default policy). The simulator's deadlines are the emulated arm's clock: it
    preempts the controller, never the other way round, so a controller short of CPU time shows as held
    commands (its own missed deadlines), not as a plant that slows down (docs/method.md "Real-time
    priority")."""
    node = executables.NODES[exe]
    if not node.step_loop:
        return None
    priority = requested if requested is not None else (REALTIME_LOOP_PRIORITY if mode == "realtime" else None)
    if priority:
        return priority + node.priority_above_controller
    return priority


# What the orchestrator can give a node, in the order it gives them: each node's description
# (executables.Node.arguments) names those it takes. ``a``: the node's executable, the scenario, the mode, the
# run directory, the parameter files' directory, the loop priority of loop_priority_for and the recording
# profile.
ARGUMENTS = {
    "params_file": lambda a: ["--params-file", str(Path(a["params_dir"] or config_dir()) / f"{a['exe']}.yaml")],
    "loop_priority": lambda a: [] if a["priority"] is None else ["-p", f"loop_priority:={int(a['priority'])}"],
    "output": lambda a: ["-p", f"output:={Path(a['run_dir']).resolve()}"],  # the recorder's bag
    "record_profile": lambda a: ["-p", f"profile:={a['record']}"],  # the topics it records
    "scenario": lambda a: ["-p", f"scenario:={a['sc'].source}"],  # every node of the cell reads the same one
    "mode": lambda a: ["-p", f"mode:={a['mode']}", "-p", "autostart:=false"],
    "seed": lambda a: ["-p", f"seed:={a['sc'].seed}"],
    "sim_time": lambda a: ["-p", "use_sim_time:=true"],
    "schedule": lambda a: [x for name, key in SCHEDULE_KEYS.items()  # the same for controller, learner, env_id
                           for x in ("-p", f"{name}:={int(getattr(a['sc'].schedule, key))}")],
    # no /clock reader beside the step loop (docs/performance.md)
    "sim_time_from_samples": lambda a: ["-p", "sim_time_from_samples:=true"],
    # real time: the loop never waits for weights
    "wait_for_weights": lambda a: ["-p", f"wait_for_weights:={'true' if a['mode'] == 'lockstep' else 'false'}"],
    "checkpoint_dir": lambda a: ["-p", f"checkpoint_dir:={(Path(a['run_dir']) / 'checkpoints').resolve()}"],
}


def node_args(exe: str, sc: scenarios.Scenario, mode: str = "lockstep", bag: Path | None = None,
              params_dir: Path | None = None, loop_priority: int | None = None,
              record: str = DEFAULT_RECORD_PROFILE) -> list[str]:
    """The ``--ros-args`` of ``exe``: the ARGUMENTS its description names, in ARGUMENTS' order. ``bag``: the
    run directory (the recorder's bag, the learners' checkpoints); ``record``: the recording profile."""
    given = set(executables.NODES[exe].arguments)
    a = {"exe": exe, "sc": sc, "mode": mode, "run_dir": bag if bag is not None else Path("."),
         "params_dir": params_dir, "priority": loop_priority_for(exe, mode, loop_priority), "record": record}
    return ["--ros-args"] + [x for name, make in ARGUMENTS.items() if name in given for x in make(a)]


class _Heard:
    """What the orchestrator's probe hears of a run: the trials (and the wall time each took), the nodes' last
    /diagnostics, the phases announced, env_id's last crank estimate, and sim time from the simulator's
    status (without /clock at 1 kHz)."""

    def __init__(self, sc: scenarios.Scenario, progress):
        from impedance_learning.experiment.table import format_row

        self.format_row, self.progress = format_row, progress
        self.trials: list[dict] = []
        self.trial_walls: list[float] = []
        self.diagnostics: dict[str, dict] = {}
        self.phases: list[str] = []
        self.sim_at_phase: list[dict] = []  # the simulator's counters (SIM_COUNTERS) as each phase started
        self.crank: dict = {}
        self.finished = threading.Event()
        self.sim_time = 0.0
        self.stepping0: float | None = None
        self._last_wall: float | None = None
        self.heard_at: dict[str, float] = {}  # node -> time.monotonic() of its last /diagnostics
        self.sim_advanced_at = time.monotonic()  # when sim_time last moved
        self.planned = {ph.kind: ph.trials for ph in sc.phases}
        self.planned.update({"crank_estimation": ph.estimation_trials for ph in sc.phases if ph.kind == "crank"})

    def subscribe(self, probe) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import PointStamped
        from std_msgs.msg import Float64, String

        from impedance_learning.ros.qos import LATCHED_QOS

        probe.create_subscription(String, "/controller/trials", self.on_trial, LATCHED_QOS)
        probe.create_subscription(DiagnosticArray, "/diagnostics", self.on_diagnostics, 10)
        probe.create_subscription(String, "/controller/phase", self.on_phase, LATCHED_QOS)
        probe.create_subscription(PointStamped, "/env_id/crank_center", lambda m: self.crank.update(
            center=[m.point.x, m.point.y], centers=self.crank.get("centers", 0) + 1), LATCHED_QOS)
        probe.create_subscription(Float64, "/env_id/crank_radius", lambda m: self.crank.update(radius=m.data),
                                  LATCHED_QOS)

    def on_trial(self, msg) -> None:
        m = json.loads(msg.data)
        if m.get("done"):
            self.finished.set()
            return
        now = time.perf_counter()
        wall = now - (self._last_wall or self.stepping0 or now)
        self._last_wall = now
        self.trials.append(m)
        self.trial_walls.append(wall)
        # trials that end together (the crank estimations) have no wall time of their own
        rtf = f"{(m['t_end'] - m['t_start']) / wall:5.2f}x" if wall > 0.05 else "    -"
        total = self.planned.get(m["phase"])
        self.progress(f"{self.format_row(m)} {m['trial']:>3}/{total if total else '-':<3} {rtf}")

    def on_diagnostics(self, msg) -> None:
        now = time.monotonic()
        for st in msg.status:
            self.heard_at[st.name.split(":")[0]] = now  # (each node's status is named "<node>: ...")
            self.diagnostics[st.name] = {"level": int.from_bytes(st.level, "little") if isinstance(st.level, bytes)
                                         else int(st.level), "message": st.message,
                                         "values": {kv.key: kv.value for kv in st.values}}
            if st.name == SIM_STATUS:
                sim_time = float(self.diagnostics[st.name]["values"].get("sim_time_s", self.sim_time))
                if sim_time != self.sim_time:
                    self.sim_time, self.sim_advanced_at = sim_time, now

    def stalled(self, nodes: list[str], since: float, stall_s: float, now: float) -> str | None:
        """Why the run is stalled, if it is: the nodes of ``nodes`` not heard for more than ``stall_s`` (counted
        from ``since``, the start of sim time, at the earliest; a node never heard on /diagnostics, one not
        of the cell, is not watched), else sim time that has not advanced for that long; None while neither
        holds."""
        silent = sorted(((now - max(self.heard_at[n], since), n) for n in nodes if n in self.heard_at), reverse=True)
        silent = [(s, n) for s, n in silent if s > stall_s]
        where = f"sim time {self.sim_time:.3f} s"
        if silent:
            return "stalled: " + ", ".join(f"{n} silent for {s:.0f} s (no /diagnostics)" for s, n in silent) + f"; {where}"
        still = now - max(self.sim_advanced_at, since)
        if still > stall_s:
            return f"stalled: sim time has not advanced for {still:.0f} s ({where}); every node is heard"
        return None

    def on_phase(self, msg) -> None:
        self.phases.append(msg.data)
        values = self.diagnostics.get(SIM_STATUS, {}).get("values", {})
        self.sim_at_phase.append({k: int(values.get(k, 0) or 0) for k in SIM_COUNTERS})
        if msg.data != "done":
            self.progress(f"phase {msg.data}")

    def by_phase(self) -> dict[str, dict]:
        """The simulator's counters (SIM_COUNTERS) over each phase: the differences of the snapshots taken
        as each phase started (and as the run ended: ``done``), at the 1 s resolution of the simulator's
        /diagnostics (a phase's first and last second may count in its neighbour)."""
        values = self.diagnostics.get(SIM_STATUS, {}).get("values", {})
        final = {k: int(values.get(k, 0) or 0) for k in SIM_COUNTERS}
        marks = list(zip(self.phases, self.sim_at_phase))
        out: dict[str, dict] = {}
        for i, (phase, start) in enumerate(marks):
            if phase == "done":
                break
            end = marks[i + 1][1] if i + 1 < len(marks) else final
            out[phase] = {k: end[k] - start[k] for k in SIM_COUNTERS}
        return out

    def where(self) -> dict:
        trials = self.trials
        return {"phase": next((p for p in reversed(self.phases) if p != "done"), None), "trials_done": len(trials),
                "last_trial": ({k: trials[-1][k] for k in ("phase", "trial")} if trials else None),
                "sim_time_s": self.sim_time}


def _graph_environment(secure: Path | None, discovery: str | None) -> tuple[dict, str, object, dict | None]:
    """The nodes' environment in the run's ROS domain (this process's probe joins it, with the nodes' Fast
    DDS settings, dds.py), the domain, its reservation, and in secure mode the TLS settings (ros/secure.py)."""
    from impedance_learning.ros import secure as secure_mode
    from impedance_learning.ros.dds import prefer_cell_dds_settings, prefer_secure_settings

    lock = None
    domain = os.environ.get("ROS_DOMAIN_ID")
    if domain is None:
        domain, lock = pick_domain_id()
    env = ros_env(int(domain))
    os.environ.update({k: env[k] for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE") if k in env})
    prefer_cell_dds_settings()
    secured = None
    if secure is not None:  # the nodes', the server's and this probe's variables (ros/secure.py)
        env[secure_mode.KEYS_VAR] = str(Path(secure).resolve())
        env.pop(secure_mode.IDENTITY_VAR, None)
        if discovery:
            env[secure_mode.DISCOVERY_VAR] = discovery
        try:
            address, port = secure_mode.discovery_address(env)
            env[secure_mode.DISCOVERY_VAR] = f"{address}:{port}"
            for key in (secure_mode.KEYS_VAR, secure_mode.DISCOVERY_VAR):
                os.environ[key] = env[key]
            os.environ.pop(secure_mode.IDENTITY_VAR, None)
            secured = dict(prefer_secure_settings(secure_mode.ORCHESTRATOR, "SUPER_CLIENT"), address=address,
                           port=port, keys=env[secure_mode.KEYS_VAR])
        except ConfigError:  # (run.py checked both before: a file changed since)
            release_domain(lock)
            raise
    return env, domain, lock, secured


def _start(sup: Supervisor, nodes: list[str], cpus: dict, env: dict, secured: dict | None, sc, mode: str,
           out_dir: Path, params_dir, loop_priority, record: str) -> None:
    """The discovery server (secure mode), then the nodes."""
    if secured is not None:
        sup.start(ProcessSpec(DISCOVERY, [sys.executable, "-m", "impedance_learning.cell.discovery_server"], env=env))
        _wait_for_server(sup, secured["address"], secured["port"])
    described = executables.by_name()
    for name in nodes:
        exe = described[name].executable
        argv = executable(exe) + node_args(exe, sc, mode, bag=out_dir, params_dir=params_dir,
                                           loop_priority=loop_priority, record=record)
        sup.start(ProcessSpec(name, argv, env=env, cpus=cpus[name]))


def _start_sim_time(probe, sup: Supervisor, nodes: list[str], heard: _Heard, secured: dict | None = None,
                    progress=print, record: str = DEFAULT_RECORD_PROFILE) -> None:
    """Once every node is discovered and matched: sim time starts (each described ``start_service``). In
    secure mode a node not in the graph SECURE_RESTART_S after the start is restarted once (_wait_for_graph)."""
    from std_srvs.srv import Trigger

    if secured is None:
        _wait_for_graph(probe, sup, nodes, record=record)
    else:
        _wait_for_graph(probe, sup, nodes, restart_after=SECURE_RESTART_S, restarted=secured.setdefault("restarted", []),
                        progress=progress, record=record)
    _wait_for_matching(probe, sup, nodes, heard.diagnostics)
    described = executables.by_name()
    for name in nodes:  # sim time starts: the simulator's ~/start (executables.Node.start_service)
        service = described[name].start_service
        if service:
            client = probe.create_client(Trigger, service)
            if not client.wait_for_service(timeout_sec=20.0):
                raise GraphError(f"{name}: {service} service not available")
            client.call_async(Trigger.Request())


def _until_done(sup: Supervisor, nodes: list[str], heard: _Heard, timeout: float, progress, mode: str,
                peak_rss: dict, conflicts: list, stall_timeout: float = STALL_TIMEOUT_S) -> None:
    """Until the controller says done; GraphError when a node dies, a loop diverges or trips its safety
    stop, the run stalls (_Heard.stalled, after ``stall_timeout``) or ``timeout`` passes. Meanwhile each
    node's peak RSS and a status line every STATUS_PERIOD_S."""
    start = time.monotonic()
    end = start + timeout
    next_status = time.monotonic() + STATUS_PERIOD_S
    while not heard.finished.is_set():
        for name in nodes:
            rss = _peak_rss_mib(sup.pid(name))
            if rss is not None:
                peak_rss[name] = max(peak_rss.get(name, 0.0), rss)
        if time.monotonic() > next_status:  # a live line between trials (long crank trials)
            elapsed = time.perf_counter() - heard.stepping0
            progress(f"  ... sim time {heard.sim_time:.1f} s after {elapsed:.0f} s wall "
                     f"({heard.sim_time / elapsed:.2f}x real time overall)")
            next_status = time.monotonic() + STATUS_PERIOD_S
        dead = sup.poll()
        if dead:
            name, rc = dead[0]
            raise GraphError(f"{name} {describe_exit(rc)} (see {sup.log_path(name)})")
        failed = [(n, d["message"]) for n, d in list(heard.diagnostics.items())
                  if int(d["values"].get("failed_steps", 0) or 0) > 0
                  or int(d["values"].get("safety_trips", 0) or 0) > 0]
        if failed:  # a diverged loop or a safe stop: stop instead of waiting for the timeout
            raise GraphError("; ".join(f"{n}: {msg}" for n, msg in failed))
        _watch_commanders(heard.diagnostics.get(SIM_STATUS), conflicts, progress, mode)
        stalled = heard.stalled(nodes, start, stall_timeout, time.monotonic())
        if stalled:
            raise GraphError(stalled)
        if time.monotonic() > end:
            raise GraphError("timed out")
        heard.finished.wait(0.2)


def _summary(sc, heard: _Heard, failure, nodes, codes, wall0, stepping_wall, domain, secured, cpus, peak_rss,
             stepping_cpu, mode, conflicts, record) -> dict:
    """The run summary (run.json's content) of a graph run, completed or not. ``record_profile``: the
    recorder's, ``none`` where the run started none."""
    sim_time = max((t["t_end"] for t in heard.trials), default=0.0)
    recording = any(n in recording_nodes() for n in nodes)
    return {"status": failure.status if failure else "completed", "error": str(failure) if failure else None,
               "where": None if failure is None else heard.where(), "nodes": nodes, "exit_codes": codes,
               "record_profile": record if recording else NO_BAG,
               "wall_time_s": time.perf_counter() - wall0, "sim_time_s": sim_time,
               "stepping_wall_time_s": stepping_wall,
               "real_time_factor": sim_time / stepping_wall if stepping_wall else None,
               "schedule": sc.values["schedule"], "ros_domain_id": int(domain),
               "secure": None if secured is None else {"keys": secured["keys"], "discovery": secured["discovery"],
                                                       "transport": "TCPv4+TLS",
                                                       "restarted": secured.get("restarted", [])},
               "cpus": {n: (list(c) if c else None) for n, c in cpus.items()},
               "peak_rss_mib": peak_rss, "stepping_cpu_time_s": stepping_cpu, "trial_wall_time_s": heard.trial_walls,
               "mode": "graph" if mode == "lockstep" else "graph-realtime", "command_conflicts": conflicts,
               "diagnostics": heard.diagnostics, "phases": heard.phases, "sim_by_phase": heard.by_phase(),
               "crank_estimate": heard.crank or None,
               "trials": heard.trials}


def run_graph(sc: scenarios.Scenario, out_dir: Path, nodes: list[str] | None = None, progress=print,
              timeout: float = 3600.0, affinity: str = "auto", mode: str = "lockstep",
              params_dir: Path | None = None, loop_priority: int | None = None, secure: Path | None = None,
              discovery: str | None = None, record: str = DEFAULT_RECORD_PROFILE,
              stall_timeout: float = STALL_TIMEOUT_S) -> dict:
    """Run ``sc`` on the node graph; returns the run summary. Raises GraphError naming a failed node, or
    the silent one of a stalled run (``stall_timeout``, STALL_TIMEOUT_S).
    ``nodes``: default :func:`default_nodes`; the recorder records the topics of recording profile
    ``record`` (ros/interfaces.py). ``loop_priority``: see
    :func:`loop_priority_for`. ``secure``: a key directory (``keys init``): every participant on TLS
    (ros/secure.py), discovery through a server this run starts at ``discovery`` (ADDRESS:PORT; default
    127.0.0.1 and the domain's port)."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from impedance_learning.experiment.table import format_header

    nodes = default_nodes(record) if nodes is None else nodes
    cpus = placement(nodes, affinity, mode)
    env, domain, lock, secured = _graph_environment(secure, discovery)
    heard = _Heard(sc, progress)
    peak_rss: dict[str, float] = {}
    conflicts: list[dict] = []  # the simulator's refusals of a second commander (_watch_commanders)
    stepping_cpu: dict[str, float] = {}  # CPU time of each node while sim time ran [s]
    wall0 = time.perf_counter()
    sup = Supervisor(out_dir / "logs")
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    probe = rclpy.create_node("impedance_cell", context=ctx)
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(probe)
    spin = threading.Thread(target=lambda: _spin(executor), daemon=True)
    codes: dict = {}
    stepping_wall = None
    failure: GraphError | None = None
    try:
        _start(sup, nodes, cpus, env, secured, sc, mode, out_dir, params_dir, loop_priority, record)
        heard.subscribe(probe)
        spin.start()
        progress(f"graph: ROS_DOMAIN_ID={domain}, nodes {', '.join(nodes)} (logs in {out_dir / 'logs'})")
        _start_sim_time(probe, sup, nodes, heard, secured, progress, record)
        cpu0 = {name: _cpu_time_s(sup.pid(name)) for name in nodes}
        heard.stepping0 = time.perf_counter()
        progress(f"{format_header()}   k/N    rtf")
        _until_done(sup, nodes, heard, timeout, progress, mode, peak_rss, conflicts, stall_timeout)
        stepping_wall = time.perf_counter() - heard.stepping0
        for name in nodes:
            now = _cpu_time_s(sup.pid(name))
            if now is not None and cpu0.get(name) is not None:
                stepping_cpu[name] = now - cpu0[name]
    except GraphError as exc:
        failure = exc
    except KeyboardInterrupt:
        failure = RunInterrupted("interrupted by SIGINT or SIGTERM")
    finally:
        try:
            codes = sup.stop(last=tuple(recording_nodes()) + (DISCOVERY,))  # the recorder last: it writes what is queued
        except KeyboardInterrupt:  # a second Ctrl-C: stop() still finished the escalation
            codes = sup.stop()
            failure = failure or RunInterrupted("interrupted by SIGINT or SIGTERM")
        # the probe's spin thread must have left rclpy before the node and the context go: a daemon thread
        # still inside the executor at interpreter exit aborts the process (std::terminate, exit code -6)
        executor.shutdown(timeout_sec=1.0)
        if spin.is_alive():
            spin.join(timeout=5.0)
        probe.destroy_node()
        rclpy.try_shutdown(context=ctx)
        release_domain(lock)
    summary = _summary(sc, heard, failure, nodes, codes, wall0, stepping_wall, domain, secured, cpus, peak_rss,
                       stepping_cpu, mode, conflicts, record)
    if failure is not None:
        failure.summary = summary
        raise failure
    return summary


SIM_STATUS = "sim: physics"  # the simulator's /diagnostics status name
# the simulator's counters that run.json's ``sim_by_phase`` splits by phase (real time: steps on a held
# command, deadlines missed, safe-stop steps)
SIM_COUNTERS = ("steps", "held_commands", "deadline_misses", "safe_stop_steps")


def _watch_commanders(status: dict | None, conflicts: list[dict], progress, mode: str) -> None:
    """The simulator applies no command while ``/joint_commands`` has a second publisher (nodes/sim.py):
    each such conflict it counts is said here (a progress line, an entry of run.json's ``command_conflicts``),
    and so is its end. Lockstep waits and goes on after it unchanged; in real time the simulator made its
    safe stop, so the run fails (GraphError)."""
    if status is None:
        return
    values = status["values"]
    count = int(values.get("command_conflicts", 0) or 0)
    extra = int(values.get("extra_command_publishers", 0) or 0)
    if count > len(conflicts):
        conflicts.append({"sim_time_s": float(values.get("sim_time_s", 0.0) or 0.0), "message": status["message"],
                          "ended_at_sim_time_s": None})
        progress(f"sim stalled: {status['message']}")
        if mode == "realtime":
            raise GraphError(f"sim: {status['message']} (real time: safe stop)")
    if conflicts and conflicts[-1]["ended_at_sim_time_s"] is None and extra == 0:
        conflicts[-1]["ended_at_sim_time_s"] = float(values.get("sim_time_s", 0.0) or 0.0)
        progress("sim: one publisher on /joint_commands again: the run goes on")


DISCOVERY = "discovery"  # the secure run's discovery server, a process of the Supervisor


def _wait_for_server(sup: Supervisor, address: str, port: int, timeout: float = 15.0) -> None:
    """Until the discovery server accepts TCP connections at ``address:port`` (GraphError if it exits or
    does not within ``timeout``)."""
    import socket

    end = time.monotonic() + timeout
    while time.monotonic() < end:
        _raise_if_one_died(sup)
        try:
            socket.create_connection((address, port), timeout=0.2).close()
            return
        except OSError:
            time.sleep(0.05)
    raise GraphError(f"the discovery server does not listen at {address}:{port} (see {sup.log_path(DISCOVERY)})")


def last_words(log: Path, lines: int = 2) -> str:
    """The last non-empty lines of a node's log, joined: its own message of why it stopped."""
    try:
        text = [ln.strip() for ln in log.read_text(errors="replace").splitlines() if ln.strip()]
    except OSError:
        return "(no log)"
    return " | ".join(text[-lines:]) or "(empty log)"


def _spin(executor) -> None:
    try:
        executor.spin()
    except Exception:  # the context was shut down
        pass


def _raise_if_one_died(sup: Supervisor) -> None:
    """During start-up: a node that exited is a GraphError naming it with its last log line (exit code 2
    if the node's was 2, a bad parameter)."""
    dead = sup.poll()
    if dead:
        name, rc = dead[0]
        err = GraphError(f"{name} {describe_exit(rc)} during start-up: {last_words(sup.log_path(name), 1)} "
                         f"(see {sup.log_path(name)})")
        err.exit_code = 2 if rc == 2 else 1
        raise err


def step_loop_endpoints() -> dict[str, list[tuple[str, str]]]:
    """For each node of the cell, the step-loop topics it publishes ("pub") or subscribes to ("sub"), from
    the interface table: the graph must show them all before sim time starts."""
    out: dict[str, list[tuple[str, str]]] = {}
    for t in TOPICS:
        if t.step_loop:
            out.setdefault(t.publisher, []).append((t.name, "pub"))
            for sub in t.subscribers:
                out.setdefault(sub, []).append((t.name, "sub"))
    return out


# Secure mode: a node that is not in the graph this long after the start is restarted, once. Seen in 3 of
# about 10 runs of the suite (docs/reliability.md): one node's participant never reached the discovery server
# over TLS, while its process stayed responsive (it stopped cleanly at the run's end) and the others ran.
SECURE_RESTART_S = 20.0


def _has_participant(pid: int) -> bool:
    """Whether process ``pid`` runs Fast DDS threads (``dds.*``): its participant exists."""
    try:
        return any(Path(f"/proc/{pid}/task/{t}/comm").read_text().startswith("dds.")
                   for t in os.listdir(f"/proc/{pid}/task"))
    except OSError:  # it exited (or a thread did, meanwhile)
        return False


def _wait_for_graph(probe, sup: Supervisor, nodes: list[str], timeout: float = 60.0,
                    restart_after: float | None = None, restarted: list | None = None, progress=print,
                    record: str = DEFAULT_RECORD_PROFILE) -> None:
    """Every node discovered and the step loop's topics matched, and the recorder subscribed to each topic
    of its profile ``record`` that has a publisher, or GraphError naming what is missing. With
    ``restart_after``: each node still absent from the graph then is restarted once (its name goes to
    ``restarted``) and the wait starts again from that moment."""
    need_topics = step_loop_endpoints()
    described = executables.by_name()
    end = time.monotonic() + timeout
    restart_at = None if restart_after is None else time.monotonic() + restart_after
    missing = nodes
    while time.monotonic() < end:
        _raise_if_one_died(sup)
        present = {n for n, ns in probe.get_node_names_and_namespaces()}
        missing = [n for n in nodes if n not in present]
        due = restart_at is not None and missing and time.monotonic() > restart_at
        stuck = [n for n in missing if _has_participant(sup.pid(n))] if due else []  # (not one still importing)
        if stuck:
            for name in stuck:
                progress(f"{name}: its participant is not in the graph {restart_after:.0f} s after its start: "
                         f"restarted")
                sup.restart(name, f"its participant not in the graph {restart_after:.0f} s after its start")
                if restarted is not None:
                    restarted.append(name)
            restart_at, end = None, time.monotonic() + timeout
            continue
        if not missing:
            unmatched = [(t, k) for n in nodes for t, k in need_topics.get(n, ())
                         if (probe.count_subscribers(t) if k == "sub" else probe.count_publishers(t)) == 0]
            for rec in (n for n in nodes if described[n].records):  # it subscribes to each topic with a publisher
                unmatched += [(t, "recorded") for t in recorded_topics(record) if probe.count_publishers(t)
                              and not any(i.node_name == rec for i in probe.get_subscriptions_info_by_topic(t))]
            if not unmatched:
                return
            missing = [f"{t} ({k})" for t, k in unmatched]
        time.sleep(0.1)
    raise GraphError(f"not discovered within {timeout:.0f} s: {', '.join(missing)}")




def parse_matched(text: str) -> dict[tuple[str, str], int]:
    """The ``matched_endpoints`` value of a node's /diagnostics (diagnostics.matched_endpoints):
    {("p" or "s", topic): matched count}. Malformed parts are skipped."""
    out = {}
    for part in text.split():
        kind, _, rest = part.partition(":")
        topic, _, count = rest.rpartition("=")
        if kind in ("p", "s") and topic.startswith("/") and count.isdigit():
            out[(kind, topic)] = int(count)
    return out


def unmatched_endpoints(matched: dict[tuple[str, str], int], peers) -> list[str]:
    """The endpoints of one node that have matched fewer than the cell's endpoints on the other side of
    their topic (``peers(kind, topic)``: how many the graph shows), as "p:/topic=1/2" strings."""
    out = []
    for (kind, topic), n in sorted(matched.items()):
        need = peers(kind, topic)
        if n < need:
            out.append(f"{kind}:{topic}={n}/{need}")
    return out


def _wait_for_matching(probe, sup: Supervisor, nodes: list[str], diagnostics: dict, timeout: float = 30.0) -> None:
    """Until every started node's step-loop endpoints have matched the cell's endpoints on the other side
    (its /diagnostics ``matched_endpoints``), or GraphError naming what is unmatched. The graph shows an
    endpoint once discovery has told the probe of it; a pair of nodes may still not have matched each
    other then, and what one sends the other drops until it is resent: starting sim time then delayed the
    learner's first weights by 0.3-0.9 s and stalled the real-time loop (docs/method.md)."""

    def peers(kind: str, topic: str) -> int:
        infos = (probe.get_subscriptions_info_by_topic(topic) if kind == "p"
                 else probe.get_publishers_info_by_topic(topic))
        return sum(1 for i in infos if i.node_name in described)

    described = executables.by_name()
    reporting = [n for n in nodes if described[n].reports_matching]
    end = time.monotonic() + timeout
    pending = {n: ["no /diagnostics yet"] for n in reporting}
    while time.monotonic() < end:
        _raise_if_one_died(sup)
        for n in list(pending):
            status = next((v for k, v in list(diagnostics.items()) if k.startswith(f"{n}:")), None)
            text = (status or {}).get("values", {}).get("matched_endpoints")
            if text is not None:
                pending[n] = unmatched_endpoints(parse_matched(text), peers)
                if not pending[n]:
                    del pending[n]
        if not pending:
            return
        time.sleep(0.1)
    raise GraphError("endpoints not matched within {:.0f} s: {}".format(
        timeout, "; ".join(f"{n}: {', '.join(v)}" for n, v in pending.items())))
