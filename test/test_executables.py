"""Tests of impedance_learning/executables.py: each node described once, and everything that knows a node
reads that description (the orchestrator's arguments, the parameter and interface tables, secure mode)."""

from __future__ import annotations

import importlib
import runpy
from pathlib import Path

from impedance_learning import executables

FILE = Path(executables.__file__)


def test_setup_py_can_read_the_descriptions_as_a_file():
    """runpy.run_path (what setup.py does, before the package's dependencies are installed) gives the same
    console scripts as the module."""
    assert runpy.run_path(str(FILE))["console_scripts"]() == executables.console_scripts()


def test_every_argument_a_node_takes_is_one_the_orchestrator_gives():
    from impedance_learning.cell.orchestrator import ARGUMENTS

    unknown = {n.executable: set(n.arguments) - set(ARGUMENTS) for n in executables.NODES.values()}
    assert not any(unknown.values()), unknown


def test_every_described_module_has_a_main():
    for node in executables.NODES.values():
        assert callable(getattr(importlib.import_module(node.module), "main", None)), node.module


def test_the_parameter_and_interface_tables_name_the_described_nodes():
    """PARAMETERS has one table per described node and no other; every topic's publisher and subscribers
    and every service's server are described nodes (or the orchestrator's probe, or "every node": the
    topics each node has, /diagnostics and the like)."""
    from impedance_learning.ros.interfaces import SERVICES, TOPICS
    from impedance_learning.ros.parameters import PARAMETERS
    from impedance_learning.ros.secure import ORCHESTRATOR

    names = set(executables.by_name())
    assert set(PARAMETERS) == names
    ends = {t.publisher for t in TOPICS} | {s for t in TOPICS for s in t.subscribers} | {s.server for s in SERVICES}
    assert ends <= names | {ORCHESTRATOR, "every node"}, ends - names


def test_secure_mode_has_an_identity_for_each_node_and_the_recorders_observe():
    from impedance_learning.ros.secure import IDENTITIES, OBSERVERS

    assert set(executables.by_name()) <= set(IDENTITIES)
    assert {n.name for n in executables.NODES.values() if n.records} == set(OBSERVERS) & set(executables.by_name())


def test_only_the_step_loop_has_a_loop_priority():
    """The orchestrator gives loop_priority to the step loop's nodes only, the simulator's above the
    controller's by its description."""
    from impedance_learning.cell.orchestrator import REALTIME_LOOP_PRIORITY, loop_priority_for

    for exe, node in executables.NODES.items():
        got = loop_priority_for(exe, "realtime", None)
        assert got == (REALTIME_LOOP_PRIORITY + node.priority_above_controller if node.step_loop else None), exe
