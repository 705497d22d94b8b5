"""The reference stays what the code declares: the parameter files and docs/interfaces.md are what
ros/reference.py writes from the declarations, and docs/method.md's equation table names functions and
tests that exist."""

from __future__ import annotations

import importlib
import re
from pathlib import Path

import pytest

from impedance_learning.ros import reference
from impedance_learning.ros.parameters import PARAMETERS

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("path", sorted(str(p) for p in reference.expected(ROOT)))
def test_a_generated_file_is_what_the_declarations_give(path):
    """config/<executable>.yaml and docs/interfaces.md equal what `python -m impedance_learning.ros.reference
    --write` writes (a changed default, parameter, topic or scenario key must be regenerated)."""
    want = reference.expected(ROOT)[Path(path)]
    got = (ROOT / path).read_text()
    assert got == want, f"{path} differs from the declarations: run python -m impedance_learning.ros.reference --write"


def test_the_parameter_files_set_every_declared_parameter_at_its_default():
    """Each shipped parameter file sets exactly the node's declared parameters, each at its default (so
    starting a node with its file is starting it with the declarations)."""
    import yaml

    from impedance_learning.executables import NODES

    for exe, node in ((e, n.name) for e, n in NODES.items()):
        (section,) = yaml.safe_load((ROOT / "config" / f"{exe}.yaml").read_text()).values()
        values = section["ros__parameters"]
        assert values == {p.name: p.default for p in PARAMETERS[node]}, exe


def test_generating_notices_a_changed_declaration(monkeypatch):
    """The check can fail: a default changed in the declarations makes the shipped file differ."""
    from dataclasses import replace

    changed = [replace(p, default=7) if p.name == "publish_period" else p for p in PARAMETERS["controller"]]
    monkeypatch.setitem(PARAMETERS, "controller", changed)
    assert reference.expected(ROOT)[Path("config/controller_node.yaml")] != \
        (ROOT / "config" / "controller_node.yaml").read_text()


def _equation_rows() -> list[str]:
    text = (ROOT / "docs" / "method.md").read_text()
    table = text.split("## Equations, functions, tests", 1)[1].split("\n## ", 1)[0]
    return [line for line in table.splitlines() if line.startswith("| ") and not line.startswith("| eq.")]


def test_the_equation_table_names_functions_that_exist():
    """Every `module.name` in the function column of docs/method.md's equation table resolves."""
    missing = []
    for row in _equation_rows():
        cells = row.split("|")
        for ref in re.findall(r"`([a-z_]+(?:\.[A-Za-z_]+)+)`", cells[3]):
            parts = ref.split(".")
            for cut in range(len(parts) - 1, 0, -1):
                module = ".".join(parts[:cut])
                for prefix in ("impedance_learning.", ""):
                    try:
                        obj = importlib.import_module(prefix + module)
                    except ImportError:
                        continue
                    try:
                        for attr in parts[cut:]:
                            obj = getattr(obj, attr)
                    except AttributeError:
                        continue
                    break
                else:
                    continue
                break
            else:
                missing.append(ref)
    assert len(_equation_rows()) >= 20 and not missing, missing


def test_the_equation_table_names_tests_that_exist():
    """Every `test_x.py::test_name` (or `test_name` following one) in the table's test column is a test
    function of that file."""
    missing = []
    for row in _equation_rows():
        current = None
        for ref in re.findall(r"`([^`]+)`", row.split("|")[4]):
            file, _, name = ref.rpartition("::") if "::" in ref else ("", "", ref)
            if file:
                current = ROOT / "test" / file
            if current is None or not name.startswith("test_") or name.endswith("*"):
                continue
            source = current.read_text() if current.is_file() else ""
            if not re.search(rf"^def {re.escape(name.split('[')[0])}\(", source, re.M):
                missing.append(f"{current.name}::{name}")
    assert not missing, missing
