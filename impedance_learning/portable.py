"""The same arithmetic on every x86-64 CPU: which numeric kernels a run uses, chosen before numpy loads.

numpy's OpenBLAS picks its matrix kernels by the CPU it finds (Haswell kernels on an AMD EPYC or any AVX2
machine, SkylakeX on an AVX-512 Xeon), and a kernel of another family sums in another order: on this
project's ``smoke`` scenario, OpenBLAS's Sandybridge kernels instead of its Haswell ones changed 192 of the
364 per-trial figures (by up to 8e-10 relative), and on a marginally stable run they decide whether it
diverges (docs/performance.md, "The same figures on every CPU"). numpy's own SIMD loops are picked the same
way (their AVX-512 versions of exp, tanh, ... are other approximations). The compiled kernels (numba) are
not: their native and generic builds gave bit-identical figures here. So, unless the user chose otherwise
(the variable is set), every process of the package takes

- ``OPENBLAS_CORETYPE=Haswell`` where the CPU has AVX2 and FMA (every x86-64-v3 CPU: Intel since 2013,
  AMD since 2015); an older CPU keeps its own kernels, and its figures may differ in the last bits;
- ``NPY_DISABLE_CPU_FEATURES`` naming numpy's AVX-512 groups: numpy's AVX2 loops on every CPU.

Both are read once, when numpy loads its libraries: this runs from the package's ``__init__`` (and
``sim_node``'s), before numpy is imported by anything of ours; a process that imported numpy earlier keeps
what it loaded (``blas_core()`` says which kernel it has; run.json records it). Child processes inherit the
variables. Nothing here imports numpy.
"""

from __future__ import annotations

import os
import platform

BLAS_CORE = "Haswell"
BLAS_CORE_NEEDS = frozenset({"avx2", "fma"})  # what the Haswell kernels execute
NUMPY_DISABLED = "X86_V4 AVX512_ICL AVX512_SPR"  # numpy 2.4's dispatch groups above AVX2


def cpu_flags(cpuinfo: str | None = None) -> frozenset[str]:
    """The CPU's feature flags, from /proc/cpuinfo (empty where there is none)."""
    if cpuinfo is None:
        try:
            with open("/proc/cpuinfo") as f:
                cpuinfo = f.read()
        except OSError:
            return frozenset()
    for line in cpuinfo.splitlines():
        if line.startswith("flags"):
            return frozenset(line.split(":", 1)[1].split())
    return frozenset()


def pinned_environment(environ, machine: str, flags: frozenset[str]) -> dict[str, str]:
    """The variables :func:`pin_numeric_kernels` sets in ``environ``: none the user set, and only on x86-64."""
    if machine not in ("x86_64", "AMD64"):
        return {}
    out = {}
    if "OPENBLAS_CORETYPE" not in environ and BLAS_CORE_NEEDS <= flags:
        out["OPENBLAS_CORETYPE"] = BLAS_CORE
    if "NPY_DISABLE_CPU_FEATURES" not in environ:
        out["NPY_DISABLE_CPU_FEATURES"] = NUMPY_DISABLED
    return out


def pin_numeric_kernels() -> None:
    """Set the portable kernels' variables in this process's environment (see the module's docstring)."""
    os.environ.update(pinned_environment(os.environ, platform.machine(), cpu_flags()))


def blas_core() -> str | None:
    """The kernel family numpy's OpenBLAS runs in this process ("Haswell", "SkylakeX", ...), None if unknown."""
    import ctypes
    import glob

    import numpy

    libs = glob.glob(os.path.join(os.path.dirname(numpy.__file__), os.pardir, "numpy.libs", "*openblas*"))
    for path in libs:
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        for symbol in ("scipy_openblas_get_corename64_", "openblas_get_corename64_", "openblas_get_corename"):
            function = getattr(lib, symbol, None)
            if function is not None:
                function.restype = ctypes.c_char_p
                return function().decode()
    return None
