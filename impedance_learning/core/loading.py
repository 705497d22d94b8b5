"""A module imported on first use: the compiled kernels (kernels.py) bring numba and its compiler, about
110 MiB per process, which only the processes that compute the arm's dynamics or run the networks need
(not the recorder, or a tool that only reads a scenario)."""

from __future__ import annotations

import importlib


class LazyModule:
    """Stands for module ``name`` under ``alias`` in ``namespace`` (a module's globals) until an attribute
    of it is first used: then it imports the module and puts it in its own place, so that every later use
    is an ordinary module attribute. It is not in sys.modules: nothing that walks the modules (inspect,
    loggers) imports it by looking."""

    def __init__(self, name: str, namespace: dict, alias: str):
        self._name, self._namespace, self._alias = name, namespace, alias

    def __getattr__(self, attr: str):
        module = importlib.import_module(self._name)
        self._namespace[self._alias] = module
        return getattr(module, attr)


def load_now(name: str) -> None:
    """Import module ``name`` now (a node's start-up, rather than its first step)."""
    importlib.import_module(name)
