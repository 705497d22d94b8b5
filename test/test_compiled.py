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


def test_the_learners_pieces_are_compiled_at_start_up():
    """core.learner.compile_pieces (a learner node's start-up) leaves the pieces the learners call from
    Python compiled for the types they are called with: a crank learning step compiles nothing more."""
    import numpy as np

    from impedance_learning.core.crank import GraspModel, crank_learn_step, grasp_deflection, grasp_spring
    from impedance_learning.core.learner import compile_pieces
    from impedance_learning.core.learning import scheduled_rate
    from impedance_learning.core.networks import MLP, NetworkConfig

    compile_pieces()
    pieces = (scheduled_rate, grasp_deflection, grasp_spring)
    before = [len(p.kernel.signatures) for p in pieces]
    assert all(before)
    ein = MLP(NetworkConfig((8, 4, 2), 0.01, (1.0,) * 8), np.random.default_rng(0))
    R = np.array([[0.0, -1.0], [1.0, 0.0]])
    x = np.arange(8.0)
    crank_learn_step(ein, GraspModel(np.diag([0.0, 1e4]), np.diag([0.0, 20.0])), x,
                     (np.ones(2), np.zeros(2), np.zeros(2), np.zeros(2), R), np.ones(2), 1e-4, 100.0, 50.0)
    assert [len(p.kernel.signatures) for p in pieces] == before
