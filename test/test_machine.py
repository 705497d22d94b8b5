"""The benchmark's reading of the hypervisor's steal time (bench/machine.py), which tells a slow phase of the
VM from a slow cell."""

import pytest

from impedance_learning.bench import machine

STAT = """cpu  4915625 1442 309506 5754602 44673 0 90981 518699 0 0
cpu0 2254680 764 126360 3107669 33609 0 63067 270184 0 0
intr 1 2 3
"""


def test_cpu_times_reads_the_aggregate_line():
    steal, total = machine.cpu_times(STAT)
    assert steal == 518699
    assert total == 4915625 + 1442 + 309506 + 5754602 + 44673 + 0 + 90981 + 518699


def test_cpu_times_of_a_kernel_without_steal_counts_it_as_zero():
    assert machine.cpu_times("cpu  10 0 5 85\n") == (0, 100)


def test_steal_fraction_is_the_share_of_the_ticks_between_two_readings():
    assert machine.steal_fraction((100, 1000), (130, 1200)) == pytest.approx(0.15, abs=1e-12)


def test_steal_fraction_without_elapsed_ticks_is_unknown():
    assert machine.steal_fraction((5, 1000), (5, 1000)) is None


def test_cpu_times_of_this_machine_grow():
    a = machine.cpu_times()
    sum(i * i for i in range(200_000))  # a few milliseconds of CPU
    b = machine.cpu_times()
    assert a[1] > 0 and b[1] >= a[1] and b[0] >= a[0]
