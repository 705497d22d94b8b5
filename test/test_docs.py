"""The documents name what exists: every function, class, method and test that docs/method.md's equation
table names is defined in the package or in test/, every folder of the README's layout exists, and the
README lists the rooms in the layers' order (support.ROOMS, test_layers.py's rule). Read from the sources (ast), nothing
imported."""

from __future__ import annotations

import ast
import fnmatch
import re
from functools import cache

import pytest

from support import REPO as ROOT
from support import ROOMS, room_of

PACKAGES = ("impedance_learning", "sim_node")
TICKED = re.compile(r"`([^`]+)`")


@cache
def definitions() -> dict[str, dict[str, set[str]]]:
    """{module: {top-level name: its members (methods, class attributes, dataclass fields)}} of the package."""
    out = {}
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            names: dict[str, set[str]] = {}
            for node in ast.parse(path.read_text()).body:
                if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                    names[node.name] = set()
                elif isinstance(node, ast.ClassDef):
                    members = set()
                    for item in node.body:
                        if isinstance(item, (ast.FunctionDef, ast.AsyncFunctionDef)):
                            members.add(item.name)
                        elif isinstance(item, ast.AnnAssign) and isinstance(item.target, ast.Name):
                            members.add(item.target.id)
                        elif isinstance(item, ast.Assign):
                            members.update(t.id for t in item.targets if isinstance(t, ast.Name))
                    names[node.name] = members
                elif isinstance(node, ast.Assign):
                    names.update({t.id: set() for t in node.targets if isinstance(t, ast.Name)})
            out[".".join(parts)] = names
    return out


@cache
def functions_of_tests() -> dict[str, set[str]]:
    """{test file name: its test function names}."""
    return {p.name: {n.name for n in ast.parse(p.read_text()).body if isinstance(n, ast.FunctionDef)}
            for p in sorted((ROOT / "test").glob("test_*.py"))}


def defined(name: str, classes: list[set[str]] = ()) -> bool:
    """Whether ``name`` (``module.Name[.member]`` with the package prefix optional, a bare ``Name[.member]``
    found in any module, or a member of one of ``classes``, the members of the classes named before it in
    the cell) is defined in the package."""
    name = name.split("(")[0].strip()
    parts = name.split(".")
    mods = definitions()
    for k in range(len(parts) - 1, 0, -1):  # the longest module prefix, with or without the package's name
        module = ".".join(parts[:k])
        for full in (module, f"impedance_learning.{module}"):
            if full in mods:
                return member(mods[full], parts[k:])
    return any(member(names, parts) for names in mods.values()) or (
        len(parts) == 1 and any(parts[0] in members for members in classes))


def classes_named(name: str) -> list[set[str]]:
    """The members of every class that ``name`` names (``[module.]Class[.member]``)."""
    parts = name.split("(")[0].strip().split(".")
    return [names[p] for names in definitions().values() for p in parts if names.get(p)]


def member(names: dict[str, set[str]], parts: list[str]) -> bool:
    if not parts or parts[0] not in names:
        return False
    return len(parts) == 1 or (len(parts) == 2 and parts[1] in names[parts[0]])


def equation_table() -> list[tuple[str, str, str]]:
    """(equations, function column, test column) of each row of docs/method.md's equation table."""
    text = (ROOT / "docs" / "method.md").read_text()
    table = text.split("## Equations, functions, tests", 1)[1].split("\n## ", 1)[0]
    rows = []
    for line in table.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 4 and cells[0] not in ("eq.", "---"):
            rows.append((cells[0], cells[2], cells[3]))
    assert len(rows) >= 20, "the equation table was not found"
    return rows


def named_tests(column: str) -> list[tuple[str | None, str]]:
    """(test file or None, test name or pattern) of every ticked name of a test column; a bare name belongs
    to the file named last before it in the cell (None: none was)."""
    out, file = [], None
    for token in TICKED.findall(column):
        token = token.split("[")[0]
        if "::" in token:
            file, token = token.split("::", 1)
        elif token.endswith(".py"):
            file, token = token, "*"
        out.append((file, token))
    return out


ROWS = equation_table()


@pytest.mark.parametrize("eq,functions", [(r[0], r[1]) for r in ROWS], ids=[r[0] for r in ROWS])
def test_every_function_the_equation_table_names_exists(eq, functions):
    named = TICKED.findall(functions)
    assert named, f"eq. {eq}: no function named"
    missing, classes = [], []
    for n in named:
        if not defined(n, classes):
            missing.append(n)
        classes += classes_named(n)
    assert not missing, f"eq. {eq}: docs/method.md names what the package does not define: {missing}"


@pytest.mark.parametrize("eq,column", [(r[0], r[2]) for r in ROWS], ids=[r[0] for r in ROWS])
def test_every_test_the_equation_table_names_exists(eq, column):
    named = named_tests(column)
    missing = []
    for file, pattern in named:
        files = [file] if file else list(functions_of_tests())
        assert all(f in functions_of_tests() for f in files), f"eq. {eq}: no test file {file}"
        if not any(fnmatch.filter(functions_of_tests()[f], pattern) for f in files):
            missing.append(f"{file or 'test/'}::{pattern}")
    assert not missing, f"eq. {eq}: docs/method.md names tests that do not exist: {missing}"


def readme_layout() -> list[str]:
    """The folders of the README's layout block, in its order."""
    text = (ROOT / "README.md").read_text()
    block = text.split("## Layout", 1)[1].split("```", 2)[1]
    return [line.split()[0] for line in block.splitlines() if line and not line[0].isspace()]


def test_every_folder_of_the_readme_layout_exists():
    folders = readme_layout()
    assert len(folders) >= 8
    assert [f for f in folders if not (ROOT / f).is_dir()] == []


def test_the_readme_lists_the_rooms_in_the_layers_order():
    """Every room that is a folder of the package is listed, and each one's layer (its __init__'s room) is
    no lower than the one listed before it."""
    listed = [f.strip("/").replace("/", ".") for f in readme_layout() if f.split("/")[0] in PACKAGES]
    rooms = {p for p, _, _ in ROOMS if (ROOT / p.replace(".", "/")).is_dir()} - {"impedance_learning"}  # (the base)
    assert set(listed) == rooms
    layers = [(room_of(m)[1], m) for m in listed]
    assert layers == sorted(layers, key=lambda x: x[0]), layers
