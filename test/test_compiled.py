"""Tests of impedance_learning.core.compiled: pieces of the law compiled on first use, a composed step whose
cache follows the pieces' sources, and concept modules that do not load numba."""

from __future__ import annotations

import subprocess
import sys
import textwrap

from impedance_learning.core import compiled

PIECE = """
from impedance_learning.core.compiled import piece

@piece
def gain(x):
    return {factor} * x

@piece
def twice_gain(x):
    return 2.0 * gain(x)  # a piece calling a piece
"""

COMPOSED = """
import numba
from impedance_learning.core.compiled import compile_composed
import pieces

_gain = pieces.twice_gain.kernel

def step(x):
    return _gain(x) + 1.0

step = compile_composed(step, numba.float64(numba.float64), ("pieces", __name__))
"""


def _run(where, code: str) -> str:
    proc = subprocess.run([sys.executable, "-c", code], cwd=where, capture_output=True, text=True, timeout=300,
                          env={"PYTHONPATH": f"{where}:{':'.join(sys.path)}", "PATH": "/usr/bin:/bin"})
    assert proc.returncode == 0, proc.stderr
    return proc.stdout.strip()


def test_a_composed_step_follows_a_change_in_a_piece_it_calls(tmp_path):
    """The step compiled and cached, then the piece's source changed (not the step's): the next process
    computes with the new piece (numba's own cache would have kept the old one), and a process with nothing
    changed loads the cache (the same result)."""
    (tmp_path / "composed.py").write_text(COMPOSED)
    (tmp_path / "pieces.py").write_text(PIECE.format(factor="3.0"))
    call = "import composed; print(composed.step(1.0), sum(composed.step.stats.cache_hits.values()))"
    assert _run(tmp_path, call).split() == ["7.0", "0"]
    assert _run(tmp_path, call).split() == ["7.0", "1"]  # (loaded from the cache)
    (tmp_path / "pieces.py").write_text(PIECE.format(factor="5.0"))
    assert _run(tmp_path, call).split() == ["11.0", "0"]


def test_a_piece_called_from_python_is_the_compiled_code():
    """Calling a piece runs its numba dispatcher; ``py`` keeps the source function."""
    from impedance_learning.core.learning import scheduled_rate

    assert isinstance(scheduled_rate, compiled.Piece)
    assert scheduled_rate(0.01, 10.0, 0.1) == scheduled_rate.py(0.01, 10.0, 0.1)
    assert scheduled_rate.kernel.signatures  # compiled by the call


def test_the_concept_modules_do_not_load_numba():
    """Importing the modules that declare pieces (for their configurations) loads no numba: a tool or the
    simulator that reads a scenario stays numba-free."""
    code = textwrap.dedent("""
        import sys
        import impedance_learning.core.crank, impedance_learning.core.environment_model
        import impedance_learning.core.impedance_law, impedance_learning.core.learning
        import impedance_learning.experiment.scenario
        print("numba" in sys.modules)
        """)
    assert _run(".", code) == "False"


def test_every_piece_module_is_in_the_steps_cache_key():
    """step_kernel keys its cache on the sources of every module that declares a piece it may call."""
    from impedance_learning.core import step_kernel

    modules = {name.rsplit(".", 1)[0] for name in compiled.PIECES}
    assert modules <= set(step_kernel.PIECE_MODULES), modules - set(step_kernel.PIECE_MODULES)
