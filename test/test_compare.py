"""Tests of impedance_learning/cell/compare.py: two runs side by side."""

import json

import pytest

import support
from impedance_learning.cell import compare


def _run(tmp_path, name, trials, **extra):
    d = tmp_path / name
    d.mkdir()
    (d / "run.json").write_text(json.dumps({"trials": trials, **extra}))
    return d


def trial(phase, n, **metrics):
    return {"phase": phase, "trial": n, **metrics}


def test_the_worst_relative_difference_is_taken_per_phase_over_the_paired_trials():
    """Trials paired by phase and number; a trial only one run has, and a zero base metric, left out."""
    base = {"trials": [trial("crank", 1, rms_force_error=0.2), trial("crank", 2, rms_force_error=0.1),
                       trial("contact", 1, rms_force_error=0.0, peak_force=5.0)]}
    other = {"trials": [trial("crank", 1, rms_force_error=0.25), trial("crank", 2, rms_force_error=0.09),
                        trial("crank", 3, rms_force_error=9.0), trial("contact", 1, rms_force_error=1.0, peak_force=4.0)]}
    got = compare.worst(base, other)
    assert got["crank"] == {"rms_force_error": pytest.approx(0.25, abs=1e-12)}
    assert got["contact"] == {"peak_force": pytest.approx(0.2, abs=1e-12)}


def test_held_commands_and_misses_are_shares_of_each_phases_steps():
    run = {"sim_by_phase": {"crank": {"steps": 1000, "held_commands": 5, "deadline_misses": 1, "safe_stop_steps": 0},
                            "empty": {"steps": 0, "held_commands": 0, "deadline_misses": 0, "safe_stop_steps": 0}}}
    assert compare.held_shares(run) == {"crank": (0.005, 0.001)}


def test_the_command_prints_each_trial_and_each_phases_worst(tmp_path):
    base = _run(tmp_path, "base", [trial("crank", 1, rms_force_error=0.2)], mode="in-process")
    other = _run(tmp_path, "other", [trial("crank", 1, rms_force_error=0.3)], mode="graph-realtime",
                 sim_by_phase={"crank": {"steps": 2000, "held_commands": 9, "deadline_misses": 0}})
    proc = support.cli("compare", base, other)
    assert proc.returncode == 0, proc.stderr
    assert "crank: worst |other/base - 1|: rms_force_error 50.0% (other 0.45% held, 0.000% missed)" in proc.stdout
    assert any(line.split()[:2] == ["crank", "1"] and "0.2" in line and "0.3" in line
               for line in proc.stdout.splitlines())


def test_a_directory_without_a_run_is_one_line_and_exit_2(tmp_path):
    other = _run(tmp_path, "other", [])
    proc = support.cli("compare", tmp_path / "missing", other)
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert "missing/run.json: not a run's run.json" in proc.stderr
