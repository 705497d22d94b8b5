"""Tests of impedance_learning.core.errors: the per-step finiteness guard."""

import numpy as np
import pytest

from impedance_learning.core.errors import all_finite

STATE = (np.array([0.5, -1.0, 2.0, 0.1]), np.zeros(4), np.array([3.0, -4.0]))


def test_a_finite_state_passes():
    assert all_finite(*STATE)


@pytest.mark.parametrize("which, value", [(0, np.nan), (1, np.inf), (2, -np.inf)])
def test_one_non_finite_element_anywhere_fails(which, value):
    arrays = [a.copy() for a in STATE]
    arrays[which][-1] = value
    assert not all_finite(*arrays)


def test_a_sum_past_the_largest_float_fails():
    """Two finite elements of 1e308 overflow the sum: refused (as the numpy sums it replaces did)."""
    assert not all_finite(np.array([1e308, 1e308]))
