"""Modules loaded on first use: the compiled kernels (kernels.py) bring numba and its compiler, about
110 MiB per process, which only the processes that run the networks need (not the simulator, the recorder,
or a tool that only reads a scenario)."""

from __future__ import annotations

import importlib.util
import sys
from types import ModuleType


def lazy_module(name: str) -> ModuleType:
    """The module ``name``, executed when one of its attributes is first used (importlib's LazyLoader);
    from then on an ordinary module, at no cost per attribute."""
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.find_spec(name)
    loader = importlib.util.LazyLoader(spec.loader)
    spec.loader = loader
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    loader.exec_module(module)
    return module


def load_now(module: ModuleType) -> ModuleType:
    """Execute a lazily loaded module now (a node's start-up, rather than its first step)."""
    getattr(module, "__dict__")
    return module
