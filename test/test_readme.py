"""The README documents what the nodes declare: every parameter is in its parameter table."""

import importlib
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[1] / "README.md"


def _parameter_rows() -> list[str]:
    text = README.read_text()
    assert "### Parameters" in text
    table = text.split("### Parameters", 1)[1].split("\n\n", 2)[1]
    rows = [line for line in table.splitlines() if line.startswith("|")]
    assert len(rows) > 2, "no parameter table under '### Parameters'"
    return rows


@pytest.mark.parametrize("module", ["sim_node.node", "impedance_learning.controller_node",
                                    "impedance_learning.learner_node", "impedance_learning.recorder_node"])
def test_every_declared_parameter_is_in_the_readme_table(module):
    """Each parameter a node declares appears, in backquotes, in a row of the README's parameter table."""
    params = importlib.import_module(module).PARAMS
    assert params
    rows = _parameter_rows()
    missing = [p.name for p in params if not any(f"`{p.name}`" in row for row in rows)]
    assert not missing, f"{module}: not in the README's parameter table: {missing}"
