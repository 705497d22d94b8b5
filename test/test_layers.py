"""The house's rule: imports run one way, down the layers (docs/method.md, "Layout"), and the method and the
physics are ROS-free. Read from the sources (every import statement, also those inside functions), and at
run time (what importing them loads)."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

from support import OURS, ROOMS, module_name, room_of, sources
from support import REPO as ROOT

ROS_FREE_BELOW = 3  # layers 0-2: the method, the physics, the experiment
ROS_PACKAGES = ("rclpy", "rcl_interfaces", "builtin_interfaces", "rosidl_runtime_py", "rosgraph_msgs")


def imports(source: str, module: str, is_package: bool) -> list[tuple[int, str]]:
    """(line, imported module) of every import statement of ``source``, relative ones resolved."""
    out = []
    package = module if is_package else module.rpartition(".")[0]
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module
            out.append((node.lineno, target))
            # "from package import module": the module is what is imported
            out += [(node.lineno, f"{target}.{a.name}") for a in node.names
                    if (ROOT / Path(*f"{target}.{a.name}".split("."))).with_suffix(".py").is_file()]
    return out


def violations(source: str, module: str, is_package: bool = False) -> list[str]:
    """Each import of ``source`` that climbs: to a higher layer, or across rooms of one layer; and each ROS
    import below ROS_FREE_BELOW."""
    here, layer = room_of(module)
    out = []
    for line, target in imports(source, module, is_package):
        top = target.split(".")[0]
        if top in OURS:
            there, their_layer = room_of(target)
            if their_layer > layer or (their_layer == layer and there != here):
                out.append(f"{module}:{line} imports {target} (layer {their_layer}, {there}) from layer {layer} "
                           f"({here})")
        elif layer < ROS_FREE_BELOW and (top in ROS_PACKAGES or top.endswith("_msgs") or top.endswith("_srvs")):
            out.append(f"{module}:{line} imports {target}: layer {layer} ({here}) is ROS-free")
    return out


def test_every_module_has_a_room():
    """Every module of the package lies in a room of the layout (a new folder must be placed)."""
    prefixes = {p[0] for p in ROOMS} - {"impedance_learning"}
    unplaced = [m for m in map(module_name, sources()) if m != "impedance_learning"
                and not any(m == p or m.startswith(p + ".") for p in prefixes)]
    assert not unplaced, unplaced


def test_each_folder_is_one_layer():
    """Every module is in its folder's layer (the package's root, impedance_learning/, holds the base's
    files beside the folders of the other layers): "where does X go?" has one answer, the folder."""
    found = []
    for path in sources():
        module = module_name(path)
        folder = module if path.name == "__init__.py" else module.rpartition(".")[0]
        if folder and folder != "impedance_learning" and room_of(module) != room_of(folder):
            found.append(f"{module}: {room_of(module)}, its folder {folder}: {room_of(folder)}")
    assert not found, "\n".join(found)


def test_imports_run_down_the_layers():
    """No module imports one of a higher layer, or of another room of its own layer; the method, the physics
    and the experiment import nothing of ROS."""
    found = []
    for path in sources():
        found += violations(path.read_text(), module_name(path), path.name == "__init__.py")
    assert not found, "\n".join(found)


@pytest.mark.parametrize("module, source, climbs", [
    ("impedance_learning.core.controller", "from impedance_learning.experiment import scenario", True),
    ("impedance_learning.core.controller", "def f():\n    import impedance_learning.cell.cli", True),
    ("impedance_learning.ros.wire", "from ..nodes import controller", True),
    ("impedance_learning.bench.bench", "from impedance_learning.cell import orchestrator", True),
    ("sim_node.physics", "from impedance_learning.nodes import learner", True),
    ("impedance_learning.experiment.roles", "import rclpy", True),
    ("sim_node.physics", "from std_msgs.msg import String", True),
    ("impedance_learning.nodes.learner", "from .learning import LearningNode", False),
    ("impedance_learning.cell.cli", "from impedance_learning.bench.bench import main", False),
    ("impedance_learning.ros.parameters", "from impedance_learning.experiment import scenario", False),
])
def test_the_rule_refuses_an_import_that_climbs(module, source, climbs):
    """The checker itself: it flags imports up the layers, across rooms and of ROS below the ROS layer, and
    passes imports down or within a room."""
    assert bool(violations(source, module)) == climbs


def run(code: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)


BAD = "[m for m in sys.modules if m.split('.')[0] == 'rclpy' or m.split('.')[0].endswith('_msgs')]"


def test_the_ros_free_layers_load_no_ros():
    """Importing every module of the core, the simulator's physics and the experiment loads no rclpy and no
    message package."""
    code = ("import importlib, pkgutil, sys, impedance_learning.core as core, impedance_learning.experiment as ex\n"
            "names = ['impedance_learning.core.' + m.name for m in pkgutil.iter_modules(core.__path__)]\n"
            "names += ['impedance_learning.experiment.' + m.name for m in pkgutil.iter_modules(ex.__path__)]\n"
            "assert len(names) >= 18, names\n"
            "for n in names: importlib.import_module(n)\n"
            "import sim_node.physics, sim_node.environments, sim_node.safety, sim_node.deadlines\n"
            f"bad = {BAD}; print(bad); sys.exit(1 if bad else 0)")
    proc = run(code)
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_every_name_of_the_core_resolves_and_the_simulator_loads_no_numba():
    """Each name in impedance_learning.core.__all__ resolves (lazily, from its module); importing the
    simulator's physics loads neither numba (its dynamics compile or load at their first call) nor the core's
    networks nor Pinocchio (the tests' oracle)."""
    proc = run("import impedance_learning.core as core\n"
               "missing = [n for n in core.__all__ if getattr(core, n, None) is None]\n"
               "assert not missing, missing\n")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    proc = run("import sys, sim_node.physics; loaded = [m for m in sys.modules if m.split('.')[0] == 'numba' "
               "or m.split('.')[0] == 'pinocchio' or m == 'impedance_learning.core.networks']; print(loaded); "
               "sys.exit(1 if loaded else 0)")
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_no_test_module_imports_another():
    """The tests' shared helpers live in support.py (and graph_probe.py, ros_reference.py); a test module
    never imports another test module."""
    found = []
    for path in sorted((ROOT / "test").glob("test_*.py")):
        for line, name in imports(path.read_text(), path.stem, False):
            if name.split(".")[0].startswith("test_"):
                found.append(f"{path.name}:{line}: {name}")
    assert not found, found


MAX_FUNCTION_LINES = 80
def long_functions(source: str, module: str) -> list[tuple[str, int, bool]]:
    """(qualified name, lines, whether its docstring states why it is long: a line starting "Long:")."""
    out = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            n = node.end_lineno - node.lineno + 1
            if n > MAX_FUNCTION_LINES:
                doc = ast.get_docstring(node) or ""
                out.append((f"{module}.{node.name}", n, any(l.strip().startswith("Long:") for l in doc.splitlines())))
    return out


def test_no_function_is_over_80_lines_without_a_stated_reason():
    found = [(name, n) for path in sources() for name, n, reason in long_functions(path.read_text(), module_name(path))
             if not reason]
    assert not found, found


def test_the_line_rule_sees_a_long_function():
    body = "\n".join(f"    x{i} = {i}" for i in range(MAX_FUNCTION_LINES))
    assert long_functions(f"def f():\n{body}\n", "m") == [("m.f", MAX_FUNCTION_LINES + 1, False)]
    reason = f'def f():\n    """Long: one pass."""\n{body}\n'
    assert long_functions(reason, "m") == [("m.f", MAX_FUNCTION_LINES + 2, True)]
