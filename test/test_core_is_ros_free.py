"""The core and the simulator physics import no rclpy and no message packages; the core's package imports
its modules only when one of its names is used."""

import subprocess
import sys

BAD = "[m for m in sys.modules if m.split('.')[0] == 'rclpy' or m.split('.')[0].endswith('_msgs')]"


def run(code: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)


def test_core_and_physics_import_without_ros():
    """Importing every module of impedance_learning.core, and sim_node's physics, environments and safety,
    loads no rclpy / *_msgs module."""
    code = ("import importlib, pkgutil, sys, impedance_learning.core as core\n"
            "names = [m.name for m in pkgutil.iter_modules(core.__path__)]\n"
            "assert len(names) >= 12, names\n"
            "for n in names: importlib.import_module('impedance_learning.core.' + n)\n"
            "import sim_node.physics, sim_node.environments, sim_node.safety\n"
            f"bad = {BAD}; print(bad); sys.exit(1 if bad else 0)")
    proc = run(code)
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_every_name_of_the_core_resolves_and_the_simulator_loads_no_numba():
    """Each name in impedance_learning.core.__all__ resolves (lazily, from its module); importing the
    simulator's physics loads neither numba nor the core's networks (about 110 MiB per process)."""
    code = ("import sys, impedance_learning.core as core\n"
            "missing = [n for n in core.__all__ if getattr(core, n, None) is None]\n"
            "assert not missing, missing\n")
    proc = run(code)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    proc = run("import sys, sim_node.physics; loaded = [m for m in sys.modules if m.split('.')[0] == 'numba' "
               "or m == 'impedance_learning.core.networks']; print(loaded); sys.exit(1 if loaded else 0)")
    assert proc.returncode == 0, proc.stdout + proc.stderr
