"""Tests of impedance_learning.bench.rounding: the comparison of two runs' metrics and the perturbation."""

import math

import pytest

from impedance_learning.bench import rounding
from impedance_learning.experiment import scenario as scenarios

RUN = [{"phase": "contact", "trial": 1, "rms_force_error": 0.5, "impedance": [1.0, 2.0], "truncated_at": None},
       {"phase": "contact", "trial": 2, "rms_force_error": 0.25, "impedance": [3.0, 4.0], "truncated_at": None}]


def test_identical_runs_differ_by_nothing():
    """A run against itself: 0 absolute, 0 relative."""
    assert rounding.differences(RUN, RUN)[:2] == (0.0, 0.0)


def test_the_largest_difference_is_found_with_its_place():
    """One element of a list metric moved by 1e-3: that is the absolute maximum, named; relative 1e-3 / 4."""
    other = [dict(t) for t in RUN]
    other[1]["impedance"] = [3.0, 4.001]
    worst_abs, worst_rel, where = rounding.differences(RUN, other)
    assert worst_abs == pytest.approx(1e-3, rel=1e-9) and worst_rel == pytest.approx(1e-3 / 4.0, rel=1e-9)
    assert where == "trial 1 impedance"


def test_a_label_that_differs_is_an_infinite_difference():
    """A None against a number (a trial truncated in one run only) is not rounding: inf, named."""
    other = [dict(t) for t in RUN]
    other[0]["truncated_at"] = 2.5
    worst_abs, _, where = rounding.differences(RUN, other)
    assert math.isinf(worst_abs) and "truncated_at" in where


def test_runs_of_different_length_are_refused():
    with pytest.raises(ValueError, match="2 and 1 trials"):
        rounding.differences(RUN, RUN[:1])


def test_the_perturbation_is_one_unit_in_the_last_place_of_the_mass_scale():
    """perturbed(): mass_scale times 1 + 2^-52 (the next float above it, or the one after), nothing else."""
    sc = scenarios.load("smoke")
    new = rounding.perturbed(sc)
    a, b = sc.model_error.mass_scale, new.model_error.mass_scale
    assert 0.0 < b - a <= 2.0 * math.ulp(a)
    assert new.values | {"model_error": None} == sc.values | {"model_error": None}
