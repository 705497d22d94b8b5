"""Tests of impedance_learning/cell/cli.py's ``run --record``: the recording profiles on the command line."""

import json

import support
from impedance_learning.cell.cli import build_parser
from impedance_learning.ros.interfaces import RECORD_PROFILES


def parsed_record(*args) -> str:
    return build_parser().parse_args(["run", "--scenario", "smoke", *args]).record


def test_record_takes_the_profiles_lean_by_default_and_no_record_is_record_none():
    assert parsed_record() == "lean"
    assert [parsed_record("--record", p) for p in RECORD_PROFILES] == list(RECORD_PROFILES)
    assert parsed_record("--no-record") == "none"


def test_an_unknown_profile_is_refused_naming_the_option(tmp_path):
    """Exit code 2 and a line naming --record and the profiles; nothing runs."""
    proc = support.cli("run", "--scenario", "smoke", "--record", "bogus", "--out", tmp_path / "run")
    assert proc.returncode == 2
    assert "argument --record: invalid choice: 'bogus' (choose from 'lean', 'all', 'none')" in proc.stderr
    assert not (tmp_path / "run").exists()


def test_record_none_with_the_recorder_among_the_nodes_is_refused(tmp_path):
    """--record none --nodes ...,recorder contradicts itself: exit code 2 naming --record, nothing runs."""
    proc = support.cli("run", "--scenario", "smoke", "--record", "none", "--nodes", "sim,controller,recorder",
                       "--out", tmp_path / "run")
    assert proc.returncode == 2, proc.stderr
    assert "--record: none records nothing, but --nodes names the recorder" in proc.stderr
    assert not (tmp_path / "run").exists()


def test_record_none_writes_no_bag(tmp_path):
    """run --in-process --record none: run.json (record_profile none) and nothing else."""
    out = tmp_path / "run"
    proc = support.cli("run", "--in-process", "--scenario", support.scenario_file(tmp_path, support.TINY),
                       "--record", "none", "--quiet", "--out", out)
    assert proc.returncode == 0, proc.stderr
    assert sorted(p.name for p in out.iterdir()) == ["run.json"]
    assert json.loads((out / "run.json").read_text())["record_profile"] == "none"
