"""Entry points of the node executables (setup.py's console scripts, what ``ros2 run`` starts): one per
executable of :data:`impedance_learning.executables.NODES`, ``impedance_learning.ros.entry:<executable>``.

A node spends its first half second or so importing numpy, rclpy and numba. A SIGINT or SIGTERM in
that time (Ctrl-C right after the start, or the orchestrator stopping the cell because another node
failed at start-up) would end it with a KeyboardInterrupt traceback and exit code 130, or -15. So the
two signals are held back (blocked) from the first line, in every thread the process will start, and
:func:`impedance_learning.ros.process.spin` takes them (``sigwait``) once the node is built and its
executor made: a stop during start-up then ends the node like any other stop, exit code 0. This module
imports nothing else before blocking them.
"""

from __future__ import annotations

import signal

from impedance_learning.executables import NODES

HELD_SIGNALS = frozenset({signal.SIGINT, signal.SIGTERM})


def take_ignored_signals() -> None:
    """A stop signal the process inherited as ignored (a node started as ``cmd &`` by a non-interactive
    shell has SIGINT ignored) would be discarded, not held for ``sigwait``: give it Python's handler
    (held back by the mask, it stays pending until the spin takes it)."""
    for sig in HELD_SIGNALS:
        if signal.getsignal(sig) is signal.SIG_IGN:
            signal.signal(sig, signal.default_int_handler)


def run(module: str, function: str = "main") -> int:
    """Block the stop signals, then import ``module`` and return what its ``function`` returns."""
    signal.pthread_sigmask(signal.SIG_BLOCK, HELD_SIGNALS)
    take_ignored_signals()
    import importlib

    return getattr(importlib.import_module(module), function)()


def __getattr__(name: str):
    """``entry.<executable>``: the console script's function for that node executable."""
    if name not in NODES:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    module = NODES[name].module

    def main() -> int:
        return run(module)

    main.__name__ = main.__qualname__ = name
    return main
