"""impedance_learning/portable.py: the same numeric kernels on every x86-64-v3 CPU, chosen before numpy loads."""

import json
import os
import subprocess
import sys

import pytest

import support
from impedance_learning import portable

AVX2 = frozenset({"sse2", "avx", "avx2", "fma"})


def test_an_avx2_machine_gets_the_haswell_kernels_and_numpys_avx2_loops():
    assert portable.pinned_environment({}, "x86_64", AVX2) == {
        "OPENBLAS_CORETYPE": "Haswell", "NPY_DISABLE_CPU_FEATURES": "X86_V4 AVX512_ICL AVX512_SPR"}


def test_a_choice_of_the_user_is_kept():
    """A variable the user set is left as it is (the other still pinned)."""
    got = portable.pinned_environment({"OPENBLAS_CORETYPE": "SkylakeX"}, "x86_64", AVX2)
    assert got == {"NPY_DISABLE_CPU_FEATURES": "X86_V4 AVX512_ICL AVX512_SPR"}
    assert portable.pinned_environment({"OPENBLAS_CORETYPE": "Zen", "NPY_DISABLE_CPU_FEATURES": ""},
                                       "x86_64", AVX2) == {}


@pytest.mark.parametrize("machine, flags", [("x86_64", frozenset({"sse2", "avx"})), ("aarch64", AVX2)])
def test_a_cpu_without_avx2_or_another_architecture_keeps_its_own_blas_kernels(machine, flags):
    """Haswell kernels on a CPU without AVX2 would be illegal instructions; elsewhere nothing is set."""
    assert "OPENBLAS_CORETYPE" not in portable.pinned_environment({}, machine, flags)
    if machine != "x86_64":
        assert portable.pinned_environment({}, machine, flags) == {}


def test_cpu_flags_are_read_from_cpuinfo():
    assert portable.cpu_flags("processor : 0\nflags\t\t: fpu sse2 avx2 fma\n\n") == {"fpu", "sse2", "avx2", "fma"}
    assert portable.cpu_flags("") == frozenset()


def test_a_process_of_the_package_runs_the_pinned_blas_kernels():
    """A fresh Python that imports the package first (as every executable of it does) runs OpenBLAS's
    Haswell kernels on this AVX2 machine, whatever it would pick by itself; with the variable set by the
    user, the user's."""
    if not portable.BLAS_CORE_NEEDS <= portable.cpu_flags():
        pytest.skip("this CPU has no AVX2 and FMA: it keeps its own kernels")
    code = ("import os, json, impedance_learning, numpy; from impedance_learning.portable import blas_core; "
            "print(json.dumps([blas_core(), os.environ.get('OPENBLAS_CORETYPE')]))")
    base = {k: v for k, v in os.environ.items() if k not in ("OPENBLAS_CORETYPE", "NPY_DISABLE_CPU_FEATURES")}
    got = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=base, check=True)
    assert json.loads(got.stdout) == ["Haswell", "Haswell"]
    got = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         env=dict(base, OPENBLAS_CORETYPE="Sandybridge"))
    assert json.loads(got.stdout) == ["Sandybridge", "Sandybridge"]


def test_run_json_records_the_blas_kernels_of_the_run(tmp_path):
    """run.json's versions name the BLAS kernels the run computed with (this process's: the test run's own
    conftest imports the package first)."""
    from impedance_learning.cell.run import versions

    if portable.BLAS_CORE_NEEDS <= portable.cpu_flags():
        assert versions()["blas_core"] == "Haswell"
    proc = support.cli("run", "--in-process", "--scenario", support.scenario_file(tmp_path, support.TINY),
                       "--no-record", "--quiet", "--out", tmp_path / "run")
    assert proc.returncode == 0, proc.stderr
    assert json.loads((tmp_path / "run" / "run.json").read_text())["versions"]["blas_core"] == versions()["blas_core"]
