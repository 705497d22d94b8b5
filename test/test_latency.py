"""The latency probe (cell/latency.py): its figures, its deadline rule (the simulator's), and a real probe."""

import pytest

import support
from impedance_learning.bench import latency

MS = 1_000_000


def test_lateness_stats_counts_only_wake_ups_more_than_one_period_late_as_misses():
    late = [10_000] * 96 + [MS, MS + 1, 3 * MS, 500_000]  # exactly one period late is still on time
    s = latency.lateness_stats(late, MS)
    assert s["periods"] == 100 and s["misses"] == 2
    assert s["miss_percent"] == pytest.approx(2.0, abs=1e-12)
    assert s["median_us"] == pytest.approx(10.0, abs=1e-9) and s["max_us"] == pytest.approx(3000.0, abs=1e-9)


def test_lateness_stats_of_nothing_is_unknown_not_zero():
    s = latency.lateness_stats([], MS)
    assert s["periods"] == 0 and s["miss_percent"] is None and s["max_us"] is None


def test_the_next_deadline_is_one_period_on_and_restarts_after_a_miss():
    assert latency.next_deadline(5 * MS, 5 * MS + 300_000, MS) == 6 * MS
    assert latency.next_deadline(5 * MS, 6 * MS, MS) == 6 * MS  # one period late: not a miss
    assert latency.next_deadline(5 * MS, 8 * MS + 1, MS) == 9 * MS + 1  # no burst of late periods


class FakeTime:
    """A clock that the fake sleep advances, plus a stall of ``stall`` ns at the ``at``-th sleep."""

    def __init__(self, at: int, stall: int):
        self.now, self.sleeps, self.at, self.stall = 0, 0, at, stall

    def clock(self) -> int:
        return self.now

    def sleep(self, seconds: float) -> None:
        self.sleeps += 1
        self.now += int(round(seconds * 1e9)) + 20_000 + (self.stall if self.sleeps == self.at else 0)


def test_probe_measures_lateness_against_absolute_deadlines():
    t = FakeTime(at=50, stall=2_500_000)  # one 2.5 ms stall among 20 us wake-up delays
    late = latency.probe(0.1, MS, clock=t.clock, sleep=t.sleep)
    s = latency.lateness_stats(late, MS)
    assert s["misses"] == 1
    assert s["median_us"] == pytest.approx(20.0, abs=1e-9)  # no drift: deadlines are absolute
    assert 95 <= s["periods"] <= 100  # 100 ms of 1 ms periods, less the stall's


@pytest.mark.alone
def test_a_real_probe_on_each_cpu_reports_its_periods_and_policy():
    """A probe of 0.5 s pinned to a CPU under SCHED_FIFO 99: about 500 periods (300-510: a probe
    preempted by the hypervisor wakes fewer times), its policy, its lateness."""
    import os
    import time


    support.require("fifo")
    cpu = sorted(os.sched_getaffinity(0))[0]
    probe = latency.LatencyProbe(cpus=[cpu], seconds=0.5).start()
    deadline = time.monotonic() + support.CLI_TIMEOUT_S
    while probe.running() and time.monotonic() < deadline:  # it ends by itself after 0.5 s of probing
        time.sleep(0.05)
    (r,) = probe.stop()
    assert "error" not in r, r
    assert r["cpu"] == cpu and 300 <= r["periods"] <= 510
    assert r["policy"] == "SCHED_FIFO 99", r
    assert 0.0 <= r["median_us"] <= r["max_us"]
    assert "more than 1 ms late" in latency.describe(r)
