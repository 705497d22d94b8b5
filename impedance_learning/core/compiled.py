"""Pieces of the compiled law: each equation of the controller's step is written once, as plain arithmetic
in the module of its concept (the grasp in crank.py, the surface model in environment_model.py, gain
rendering in impedance_law.py, the trajectory modification in learning.py), and compiled by numba where it
is used: composed into the controller's step (step_kernel.impedance_step calls the compiled pieces with no
Python between them) and called from Python where a Python caller needs the same equation (the learner's
crank step, the environment models' own methods).

Importing this module, or a module that declares pieces, does not load numba: a piece is compiled on its
first use. Tools and the simulator that import a concept module for its configuration stay numba-free.

Numba's cache checks only the source file of the function it caches, not the files of the functions it
calls (a documented limitation of numba's caching); :func:`compile_composed` therefore keys the composed
step's cache on the sources of every piece module as well.
"""

from __future__ import annotations

import functools
import hashlib
import importlib
import sys
from pathlib import Path

_FLAGS = {"cache": True, "nogil": True, "fastmath": False, "boundscheck": False}
PIECES: dict[str, "Piece"] = {}  # qualified name -> piece, every piece declared so far


class Piece:
    """A function of the law, in IEEE double precision (no fastmath). Calling it runs the compiled code;
    :attr:`kernel` is the numba dispatcher that compiled callers use; :attr:`py` the source function."""

    def __init__(self, fn):
        functools.update_wrapper(self, fn)
        self.py = fn
        self._kernel = None
        PIECES[f"{fn.__module__}.{fn.__qualname__}"] = self

    @property
    def kernel(self):
        if self._kernel is None:
            import numba

            _let_numba_call_pieces()
            self._kernel = numba.njit(**_FLAGS)(self.py)
        return self._kernel

    def __call__(self, *args):
        kernel = self._kernel
        return (kernel if kernel is not None else self.kernel)(*args)

    def __repr__(self) -> str:
        return f"<piece of the law {self.py.__module__}.{self.py.__qualname__}>"


@functools.cache
def _let_numba_call_pieces() -> None:
    """A piece that calls another (a global of its module) is typed as the other's dispatcher."""
    from numba.core.typing.typeof import typeof_impl

    @typeof_impl.register(Piece)
    def _typeof_piece(value, context):
        return typeof_impl(value.kernel, context)


def piece(fn) -> Piece:
    """Declare ``fn`` a piece of the compiled law (see the module's docstring)."""
    return Piece(fn)


def sources_digest(module_names) -> str:
    """sha256 over the source files of these modules (the composed step's cache key)."""
    h = hashlib.sha256()
    for name in sorted(module_names):
        module = sys.modules.get(name) or importlib.import_module(name)
        h.update(name.encode())
        h.update(Path(module.__file__).read_bytes())
    return h.hexdigest()


def compile_composed(fn, signature, module_names):
    """``fn`` compiled for exactly ``signature`` now (or loaded from numba's cache), where the cache is
    dropped first if the sources of ``module_names`` (the modules whose pieces ``fn`` calls) changed since
    it was written."""
    import numba

    dispatcher = numba.njit(**_FLAGS)(fn)
    cache = getattr(dispatcher, "_cache", None)
    stamp_dir = Path(getattr(cache, "cache_path", "") or "")
    if stamp_dir.is_dir():
        digest = sources_digest(module_names)
        stamp = stamp_dir / f"{fn.__module__.rsplit('.', 1)[-1]}.{fn.__qualname__}.pieces.sha256"
        try:
            fresh = stamp.read_text() == digest
        except OSError:
            fresh = False
        if not fresh:
            cache.flush()
            try:
                stamp.write_text(digest)
            except OSError:
                pass
    dispatcher.compile(signature)
    dispatcher.disable_compile()
    return dispatcher
