"""Tests of impedance_learning/bench/holds.py: the in-process emulation of a real-time cell's late commands."""

import numpy as np
import pytest

from impedance_learning.bench.holds import LateCommands


def drive(late: LateCommands, taus, phase="crank"):
    late.phases.append(phase)
    return [late(k, np.array([t])) for k, t in enumerate(taus)]


@pytest.mark.parametrize("policy, expected", [("hold", [[2.0]]), ("extrapolate", [[3.0]]),
                                              ("skip", [[5.0], [5.0]])])
def test_a_late_command_leaves_the_simulator_what_its_policy_says(policy, expected):
    """After torques 1 and 2, a late tau_2 = 5: hold applies 2, extrapolate 2 * 2 - 1, skip 5 twice."""
    late = LateCommands(1.0, "crank", policy, seed=0)
    out = drive(late, [1.0, 2.0, 5.0])
    assert [list(t) for t in out[0]] == [[1.0]] and [list(t) for t in out[1]] == [[2.0]]
    assert [list(t) for t in out[2]] == expected
    assert late.late == 1 and late.steps == 3


def test_no_command_is_late_outside_the_phase_or_at_fraction_0():
    for late, phase in ((LateCommands(1.0, "crank", "hold", seed=0), "contact"),
                        (LateCommands(0.0, "crank", "hold", seed=0), "crank")):
        out = drive(late, [1.0, 2.0, 5.0, 7.0], phase)
        assert [float(t[0][0]) for t in out] == [1.0, 2.0, 5.0, 7.0] and late.late == 0


def test_the_fraction_of_late_commands_is_the_one_asked_for():
    late = LateCommands(0.1, "crank", "hold", seed=3)
    drive(late, np.arange(20000.0))
    assert abs(late.late / late.steps - 0.1) < 0.01
