"""How soon a participant that joins a running cell sees the whole graph (``bench --graph``).

A newcomer's first look at a cell is ``ros2 topic list --no-daemon`` or ``ros2 node list``: a fresh
DDS participant that spins for 0.5 s of discovery and prints what it saw. :func:`join` is one such
newcomer: a fresh rclpy context and node (its own participant) that polls the ROS graph until every
publisher of the cell's interface table (ros/interfaces.py: each topic's publishing node, and every node's
``/diagnostics``) is seen on its node, and returns the time that took from ``rclpy.init``. :func:`probe`
joins a running ``impedance_cell run`` repeatedly.
"""

from __future__ import annotations

import statistics
import subprocess
import sys
import time

from impedance_learning import executables
from impedance_learning.ros import interfaces

NODES = tuple(n.name for n in executables.NODES.values() if n.reports_matching)


def expected_publishers() -> dict[str, set[str]]:
    """{node: the topics it publishes}, from the interface table."""
    out: dict[str, set[str]] = {n: {"/diagnostics"} for n in NODES}
    for t in interfaces.TOPICS:
        if t.publisher in out:
            out[t.publisher].add(t.name)
    return out


def join(timeout: float = 5.0, poll: float = 0.005, expected: dict[str, set[str]] | None = None,
         created: list[float] | None = None) -> tuple[float | None, dict[str, set[str]]]:
    """One newcomer: (seconds until every expected publisher ({node: topics}, default the cell's) was
    seen, or None within ``timeout``; what was still missing at the end). Counted from ``rclpy.init``; the
    time its context and node took to be made (its participant: about 8 ms, and the process's first one
    also loads the libraries, about 250 ms) is appended to ``created``, since ``ros2 topic list
    --no-daemon`` spins its 0.5 s after its node exists."""
    import rclpy
    from rclpy.node import Node

    expected = expected_publishers() if expected is None else expected
    t0 = time.perf_counter()
    context = rclpy.Context()
    rclpy.init(context=context)
    node = Node(f"discovery_probe_{int(t0 * 1e6) % 10**9}", context=context)
    if created is not None:
        created.append(time.perf_counter() - t0)
    try:
        missing = dict(expected)
        while True:
            for name in list(missing):
                try:
                    seen = {topic for topic, _ in node.get_publisher_names_and_types_by_node(name, "/")}
                except Exception:  # the node is not discovered yet (rclpy raises NodeNameNonExistentError)
                    continue
                left = missing[name] - seen
                if left:
                    missing[name] = left
                else:
                    del missing[name]
            elapsed = time.perf_counter() - t0
            if not missing:
                return elapsed, {}
            if elapsed > timeout:
                return None, missing
            time.sleep(poll)
    finally:
        node.destroy_node()
        rclpy.shutdown(context=context)


def probe(scenario: str = "bench", joins: int = 20, pause: float = 0.05, timeout: float = 5.0) -> dict:
    """Start ``impedance_cell run --scenario <scenario>`` (lockstep, with the recorder), wait until its
    first trial runs, and join it ``joins`` times (one after another, ``pause`` s apart) while it runs.
    Returns the join times [s] (None: not within ``timeout``), how many within 0.5 s, and the run's exit
    code."""
    import os
    import tempfile

    from impedance_learning.ros.domains import release_domain

    run_env, lock = newcomer_domain()
    saved = {k: os.environ.get(k) for k in _DISCOVERY_VARIABLES}
    os.environ.update({k: run_env[k] for k in _DISCOVERY_VARIABLES})  # the newcomers join the run's domain
    try:
        with tempfile.TemporaryDirectory() as tmp:
            return _probe(scenario, joins, pause, timeout, tmp, run_env)
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
        release_domain(lock)


_DISCOVERY_VARIABLES = ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")


def newcomer_domain(base: dict | None = None):
    """(the run's environment, a domain reservation or None): the run takes ROS_DOMAIN_ID from ``base``
    (default os.environ) where it is set, else a domain reserved here (ros/domains.py, held until the
    probe ends), with LOCALHOST discovery as the orchestrator gives it; the newcomers join with the same two
    variables (and Fast DDS's defaults otherwise, as a stock ``ros2`` CLI would)."""
    import os

    from impedance_learning.ros.domains import pick_domain_id, ros_env

    base = dict(os.environ if base is None else base)
    lock = None
    if "ROS_DOMAIN_ID" in base:
        domain = int(base["ROS_DOMAIN_ID"])
    else:
        domain, lock = pick_domain_id()
    return ros_env(domain, base=base), lock


def _probe(scenario: str, joins: int, pause: float, timeout: float, tmp: str, run_env: dict) -> dict:
    """probe's run and joins, the newcomers' variables set."""
    proc = subprocess.Popen([sys.executable, "-m", "impedance_learning.cell.cli", "run", "--scenario", scenario,
                             "--out", tmp], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
                            env=run_env)
    times, missing, after_creation = [], [], []
    try:
        for line in proc.stdout:
            words = line.split()
            if len(words) == 2 and words[0] == "phase":  # "phase <kind>": sim time runs, the cell steps
                break
        while len(times) < joins and proc.poll() is None:
            created: list[float] = []
            t, left = join(timeout, created=created)
            times.append(t)
            after_creation.append(None if t is None else t - created[0])
            if left:
                missing.append(left)
            time.sleep(pause)
        for _ in proc.stdout:
            pass
        code = proc.wait(timeout=600)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    seen = [t for t in times if t is not None]
    return {"times_s": times, "joins": len(times), "within_0_5_s": sum(t <= 0.5 for t in seen),
            "within_0_5_s_of_creation": sum(t is not None and t <= 0.5 for t in after_creation),
            "median_after_creation_s": statistics.median([t for t in after_creation if t is not None])
            if seen else None,
            "median_s": statistics.median(seen) if seen else None, "max_s": max(seen) if seen else None,
            "missing": missing, "run_exit_code": code}


def describe(r: dict) -> str:
    med = "-" if r["median_s"] is None else f"{1e3 * r['median_s']:.0f} ms"
    worst = "-" if r["max_s"] is None else f"{1e3 * r['max_s']:.0f} ms"
    return (f"{r['joins']} joins during the run: every node's publishers seen within 0.5 s in "
            f"{r['within_0_5_s']} of {r['joins']} (counted from rclpy.init); median {med}, slowest {worst}; "
            f"within 0.5 s of the newcomer's node creation (when the CLI's 0.5 s of spinning starts): "
            f"{r['within_0_5_s_of_creation']} of {r['joins']}"
            + (f"; {len(r['missing'])} joins did not see the whole graph in time" if r["missing"] else "")
            + f" (run exit code {r['run_exit_code']})")


if __name__ == "__main__":
    print(describe(probe()))
