"""bench/workloads.py: the fixed reference workloads and the ratios bench prints beside its figures."""

import math

import pytest

from impedance_learning.bench import workloads


def test_the_workloads_are_fixed_computations():
    """Each workload computes the same finite checksum every run (a fixed amount of work, nothing random),
    and another one for another amount of work."""
    for workload in (workloads.python_workload, workloads.numpy_workload):
        checksum = workload()
        assert isinstance(checksum, float) and math.isfinite(checksum), checksum
        assert workload() == checksum and workload(7) != checksum


def test_measure_times_both_workloads_in_microseconds():
    ref = workloads.measure(runs=3)
    assert set(ref) == {"python_us", "numpy_us"}
    assert all(math.isfinite(v) and v > 0 for v in ref.values())


def test_the_ratios_are_the_figure_in_units_of_the_reference():
    """5000 steps/s against a 2000 us workload: 10 steps per workload; 300 us of CPU per step against it:
    0.15 workloads; 2.0x real time at 1 kHz against a 400 us round trip: 0.8 of the round-trip limit."""
    assert workloads.rate_ratio(5000.0, 2000.0) == pytest.approx(10.0, rel=1e-12)
    assert workloads.cpu_ratio(300.0, 2000.0) == pytest.approx(0.15, rel=1e-12)
    assert workloads.round_trip_share(2.0, 400.0) == pytest.approx(0.8, rel=1e-12)


def test_the_ratio_of_a_rate_does_not_move_with_the_machines_speed():
    """A phase twice as fast halves the workload time and doubles the same code's rate: the ratio stays."""
    assert workloads.rate_ratio(2 * 4000.0, 1000.0) == pytest.approx(workloads.rate_ratio(4000.0, 2000.0))
