"""The launch-free orchestrator: run a scenario on the node graph (sim, controller, learner, env_id).

Each node runs as its own process, started from the same executable ``ros2 run`` would start
(``<prefix>/lib/impedance_learning/<exe>``) with ``--ros-args --params-file config/<exe>.yaml`` and the
scenario's overrides. The run gets its own ROS_DOMAIN_ID (unless one is set) and LOCALHOST discovery.
Sim time starts only once every node is discovered and every topic matched. Stop: SIGINT, then SIGTERM,
then SIGKILL per process group (cell/supervisor.py).
"""

from __future__ import annotations

import json
import os
import sys
import threading
import time
from pathlib import Path

from impedance_learning.core.errors import ImpedanceError

from . import scenario as scenarios
from .supervisor import ProcessSpec, Supervisor, describe_exit, pick_domain_id, release_domain, ros_env

NODES = {"sim": "sim_node", "controller": "controller_node", "learner": "learner_node", "env_id": "env_id_node"}
MODULES = {"sim_node": "sim_node.node", "controller_node": "impedance_learning.controller_node",
           "learner_node": "impedance_learning.learner_node", "env_id_node": "impedance_learning.learner_node"}


class GraphError(ImpedanceError):
    """A node died or did not come up."""


def executable(exe: str) -> list[str]:
    """argv prefix for ``exe``: the ros2-run executable in the ament prefix, else ``python -m module``."""
    try:
        from ament_index_python.packages import get_package_prefix

        path = Path(get_package_prefix("impedance_learning")) / "lib" / "impedance_learning" / exe
        if os.access(path, os.X_OK):
            return [str(path)]
    except Exception:  # not installed in an ament prefix
        pass
    argv = [sys.executable, "-m", MODULES[exe]]
    return argv + (["--env-id"] if exe == "env_id_node" else [])


def node_args(exe: str, sc: scenarios.Scenario, batch: int, delay: int) -> list[str]:
    cfg = scenarios.config_dir() / f"{exe}.yaml"
    args = ["--ros-args", "--params-file", str(cfg)]
    if exe == "sim_node":
        c = sc.values["circle"]
        import math

        x0 = [c["center"][0] + c["radius"] * math.cos(c["start_angle"]),
              c["center"][1] + c["radius"] * math.sin(c["start_angle"])]
        args += ["-p", "autostart:=false", "-p", f"initial_end_point:=[{x0[0]!r}, {x0[1]!r}]",
                 "-p", f"initial_positions:={list(map(float, sc.values['q_guess']))!r}",
                 "-p", f"dt:={float(sc.values['dt'])!r}"]
    else:
        args += ["-p", f"scenario:={sc.source}", "-p", f"seed:={sc.seed}", "-p", "use_sim_time:=true"]
        if exe == "controller_node":
            args += ["-p", f"schedule_batch:={batch}", "-p", f"schedule_delay:={delay}"]
    return args


def run_graph(sc: scenarios.Scenario, out_dir: Path, nodes: list[str] | None = None, progress=print,
              batch: int = 1, delay: int = 1, timeout: float = 3600.0) -> dict:
    """Run ``sc`` on the node graph; returns the run summary. Raises GraphError naming a failed node."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from std_msgs.msg import String
    from std_srvs.srv import Trigger

    from impedance_learning.qos import LATCHED_QOS

    from .experiment import format_header, format_row

    nodes = list(NODES) if nodes is None else nodes
    lock = None
    domain = os.environ.get("ROS_DOMAIN_ID")
    if domain is None:
        domain, lock = pick_domain_id()
    env = ros_env(int(domain))
    os.environ.update({k: env[k] for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE") if k in env})
    trials: list[dict] = []
    finished = threading.Event()
    wall0 = time.perf_counter()
    sup = Supervisor(out_dir / "logs")
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    probe = rclpy.create_node("impedance_cell", context=ctx)
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(probe)
    spin = threading.Thread(target=lambda: _spin(executor), daemon=True)
    codes: dict = {}
    try:
        for name in nodes:
            exe = NODES[name]
            sup.start(ProcessSpec(name, executable(exe) + node_args(exe, sc, batch, delay), env=env))

        def on_trial(msg):
            m = json.loads(msg.data)
            if m.get("done"):
                finished.set()
            else:
                trials.append(m)
                progress(format_row(m))

        probe.create_subscription(String, "/controller/trials", on_trial, LATCHED_QOS)
        spin.start()
        progress(f"graph: ROS_DOMAIN_ID={domain}, nodes {', '.join(nodes)} (logs in {out_dir / 'logs'})")
        _wait_for_graph(probe, sup, nodes)
        if "sim" in nodes:
            client = probe.create_client(Trigger, "/sim/start")
            if not client.wait_for_service(timeout_sec=20.0):
                raise GraphError("sim: ~/start service not available")
            client.call_async(Trigger.Request())
        progress(format_header())
        end = time.monotonic() + timeout
        while not finished.is_set():
            dead = sup.poll()
            if dead:
                name, rc = dead[0]
                raise GraphError(f"{name} {describe_exit(rc)} (see {sup.log_path(name)})")
            if time.monotonic() > end:
                raise GraphError("timed out")
            finished.wait(0.2)
    finally:
        codes = sup.stop()
        executor.shutdown(timeout_sec=1.0)
        probe.destroy_node()
        rclpy.try_shutdown(context=ctx)
        release_domain(lock)
    wall = time.perf_counter() - wall0
    sim_time = max((t["t_end"] for t in trials), default=0.0)
    return {"mode": "graph", "nodes": nodes, "exit_codes": codes, "wall_time_s": wall, "sim_time_s": sim_time,
            "real_time_factor": sim_time / wall if wall > 0 else None, "schedule": {"batch": batch, "delay": delay},
            "trials": trials}


def _spin(executor) -> None:
    try:
        executor.spin()
    except Exception:  # the context was shut down
        pass


def _wait_for_graph(probe, sup: Supervisor, nodes: list[str], timeout: float = 60.0) -> None:
    """Every node discovered and the step loop's topics matched, or GraphError naming what is missing."""
    need_topics = {"sim": [("/joint_commands", "sub"), ("/joint_states", "pub")],
                   "controller": [("/joint_states", "sub"), ("/joint_commands", "pub"), ("/controller/samples", "pub")],
                   "learner": [("/learner/weights", "pub"), ("/controller/samples", "sub")],
                   "env_id": [("/env_id/weights", "pub"), ("/controller/samples", "sub")]}
    end = time.monotonic() + timeout
    missing = nodes
    while time.monotonic() < end:
        dead = sup.poll()
        if dead:
            name, rc = dead[0]
            raise GraphError(f"{name} {describe_exit(rc)} during start-up (see {sup.log_path(name)})")
        present = {n for n, ns in probe.get_node_names_and_namespaces()}
        missing = [n for n in nodes if n not in present]
        if not missing:
            unmatched = [(t, k) for n in nodes for t, k in need_topics[n]
                         if (probe.count_subscribers(t) if k == "sub" else probe.count_publishers(t)) == 0]
            if not unmatched:
                return
            missing = [f"{t} ({k})" for t, k in unmatched]
        time.sleep(0.1)
    raise GraphError(f"not discovered within {timeout:.0f} s: {', '.join(missing)}")
