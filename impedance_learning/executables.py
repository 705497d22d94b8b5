"""The package's executables, each node described once.

``setup.py`` reads this file as it is (it imports only the standard library) to make the console scripts,
which ``ros2 run`` finds in ``<prefix>/lib/impedance_learning/``. A node executable runs ``main()`` of its
module through ``impedance_learning.ros.entry``, which holds SIGINT and SIGTERM back while the module
imports. What else knows a node reads its :class:`Node` here: the orchestrator (what to start, with which
arguments, on which CPUs, at which priority, in which order to stop), secure mode (its identity and
whether it observes the whole graph), the parameter and interface tables (keyed by the node's name; the
tests check them against this list), ``ros2 run``.
"""

from dataclasses import dataclass

PACKAGE = "impedance_learning"


@dataclass(frozen=True)
class Node:
    """One node of the cell.

    ``arguments``: what the orchestrator gives it, by name (cell/orchestrator.py's ARGUMENTS says what each
    is). ``step_loop``: part of the lockstep exchange (sim <-> controller): one CPU for the loop, and under
    real time SCHED_FIFO at the controller's priority plus ``priority_above_controller``. ``reports_matching``:
    its /diagnostics carry ``matched_endpoints``, and sim time starts once they have all matched.
    ``records``: it records the others (started only when the run is recorded, stopped last so that it
    writes what is queued, and a discovery server's SUPER_CLIENT in secure mode: it sees the whole graph).
    ``start_service``: a Trigger service the orchestrator calls once the graph has matched (the simulator's
    ``~/start``: sim time starts).
    """

    executable: str
    module: str
    name: str
    arguments: tuple[str, ...]
    step_loop: bool = False
    priority_above_controller: int = 0
    reports_matching: bool = False
    records: bool = False
    start_service: str = ""


_CLIENT = ("params_file", "scenario", "seed", "sim_time", "schedule")  # what the controller and the learners take
NODES = {n.executable: n for n in (
    Node("sim_node", "impedance_learning.nodes.sim", "sim", ("params_file", "loop_priority", "scenario", "mode"),
         step_loop=True, priority_above_controller=1, reports_matching=True, start_service="/sim/start"),
    Node("controller_node", "impedance_learning.nodes.controller", "controller",
         ("params_file", "loop_priority") + _CLIENT[1:] + ("wait_for_weights",), step_loop=True,
         reports_matching=True),
    Node("learner_node", "impedance_learning.nodes.learner", "learner",
         _CLIENT + ("sim_time_from_samples", "checkpoint_dir"), reports_matching=True),
    Node("env_id_node", "impedance_learning.nodes.env_id", "env_id",
         _CLIENT + ("sim_time_from_samples", "checkpoint_dir"), reports_matching=True),
    Node("recorder", "impedance_learning.nodes.recorder", "recorder",
         ("params_file", "output", "record_profile", "sim_time"), records=True),
)}

# executable -> entry point of a command that is not a node
COMMANDS = {
    "impedance_cell": "impedance_learning.cell.cli:main",
}


def by_name() -> dict[str, Node]:
    """node name -> its description (of NODES as it is now)."""
    return {n.name: n for n in NODES.values()}


def console_scripts() -> list[str]:
    """setuptools' console_scripts: 'name = module:function'."""
    return ([f"{name} = {target}" for name, target in COMMANDS.items()]
            + [f"{name} = impedance_learning.ros.entry:{name}" for name in NODES])
