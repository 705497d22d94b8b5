"""Entry points of the node executables (setup.py's console scripts, what ``ros2 run`` starts).

A node spends its first half second or so importing numpy, rclpy and Pinocchio. A SIGINT or SIGTERM in
that time (Ctrl-C right after the start, or the orchestrator stopping the cell because another node
failed at start-up) would end it with a KeyboardInterrupt traceback and exit code 130, or -15. So the
two signals are held back (blocked) from the first line, in every thread the process will start, and
:func:`impedance_learning.params.spin` takes them (``sigwait``, impedance_learning/stopping.py) once the
node is built and its executor made: a stop during start-up then ends the node like any other stop, exit
code 0. This module imports nothing else before blocking them.
"""

from __future__ import annotations

import signal

HELD_SIGNALS = frozenset({signal.SIGINT, signal.SIGTERM})


def _run(module: str, function: str = "main") -> int:
    signal.pthread_sigmask(signal.SIG_BLOCK, HELD_SIGNALS)
    import importlib

    return getattr(importlib.import_module(module), function)()


def sim_node() -> int:
    return _run("sim_node.node")


def controller_node() -> int:
    return _run("impedance_learning.controller_node")


def learner_node() -> int:
    return _run("impedance_learning.learner_node")


def env_id_node() -> int:
    return _run("impedance_learning.learner_node", "env_id_main")


def recorder() -> int:
    return _run("impedance_learning.recorder_node")
