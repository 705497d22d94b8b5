"""``impedance_cell latency``: how late this machine wakes a top-priority 1 kHz thread (a cyclictest-like
probe), the floor under the real-time simulator's deadline misses.

One probe process per CPU, pinned to it, under ``SCHED_FIFO`` priority 99 where that is permitted: it
sleeps to absolute 1 ms deadlines and records how late each wake-up came. Nothing in the guest preempts
such a thread, so what makes it late is the hypervisor taking the virtual CPU away (steal), an interrupt
or a kernel section that cannot be preempted. A wake-up more than one period late is counted as a miss by
the same rule as the simulator's (``sim_node.deadlines.next_deadline``): no program on that CPU could have
met that deadline. ``impedance_cell bench --graph`` runs the probe alongside its real-time run.

Each probe costs a wake-up per millisecond (about 1 % of a CPU here). The module imports no rclpy.
"""

from __future__ import annotations

import sys
import time

from sim_node.deadlines import next_deadline  # the simulator's own rule

from .machine import cpu_times, steal_fraction
from .percpu import PerCpuProcesses, worker_main

PERIOD_NS = 1_000_000


def lateness_stats(late_ns: list[int], period_ns: int = PERIOD_NS) -> dict:
    """Figures of a list of wake-up latenesses [ns]: count, median, p99, p99.9 and max [us], and the misses
    (more than one period late) as a count and a percentage."""
    n = len(late_ns)
    if n == 0:
        return {"periods": 0, "misses": 0, "miss_percent": None, "median_us": None, "p99_us": None,
                "p999_us": None, "max_us": None}
    xs = sorted(late_ns)

    def at(q: float) -> float:
        return xs[min(n - 1, int(q * n))] / 1e3

    misses = sum(1 for x in xs if x > period_ns)
    return {"periods": n, "misses": misses, "miss_percent": 100.0 * misses / n, "median_us": at(0.5),
            "p99_us": at(0.99), "p999_us": at(0.999), "max_us": xs[-1] / 1e3}


def probe(seconds: float, period_ns: int = PERIOD_NS, clock=time.monotonic_ns, sleep=time.sleep,
          stop: list | None = None) -> list[int]:
    """Wake on absolute deadlines for ``seconds`` (or until ``stop`` is non-empty); the lateness of each
    wake-up [ns]."""
    stop = [] if stop is None else stop
    late: list[int] = []
    end = clock() + int(seconds * 1e9)
    deadline = clock() + period_ns
    while not stop:
        now = clock()
        if now >= end:
            break
        if deadline > now:
            sleep((deadline - now) / 1e9)
        woke = clock()
        late.append(woke - deadline)
        deadline = next_deadline(deadline, woke, period_ns)
    return late


def _probe_main(cpu: int, seconds: float) -> int:
    """One probe process: probe for ``seconds``, print its figures (lateness_stats) as JSON."""
    return worker_main(cpu, lambda stop: lateness_stats(probe(seconds, stop=stop)))


class LatencyProbe(PerCpuProcesses):
    """Probe processes on ``cpus`` (default: every CPU this process may use): lateness_stats per CPU,
    plus ``cpu`` and ``policy``."""

    module = "impedance_learning.bench.latency"


def describe(result: dict) -> str:
    """One CPU's figures as a line of text."""
    if "error" in result:
        return f"CPU {result['cpu']}: {result['error']}"
    if not result["periods"]:
        return f"CPU {result['cpu']}: no periods"
    return (f"CPU {result['cpu']} ({result['policy']}): {result['periods']} periods, lateness median "
            f"{result['median_us']:.0f} us, p99 {result['p99_us']:.0f} us, p99.9 {result['p999_us']:.0f} us, "
            f"max {result['max_us']:.0f} us; more than 1 ms late: {result['misses']} "
            f"({result['miss_percent']:.2f} %)")


def main(seconds: float = 30.0) -> int:
    """``impedance_cell latency``: probe every CPU for ``seconds`` and print the figures."""
    before = cpu_times()
    probe_set = LatencyProbe(seconds=seconds).start()
    time.sleep(seconds)
    results = probe_set.stop()
    steal = steal_fraction(before, cpu_times())
    for r in results:
        print(describe(r))
    print("CPU steal -" if steal is None else f"CPU steal {100 * steal:.1f} % over the probe")
    return 0 if all("error" not in r for r in results) else 1


if __name__ == "__main__":
    import argparse

    parser = argparse.ArgumentParser(description="one latency probe process (impedance_cell latency starts them)")
    parser.add_argument("--cpu", type=int, required=True)
    parser.add_argument("--seconds", type=float, default=30.0)
    args = parser.parse_args()
    sys.exit(_probe_main(args.cpu, args.seconds))
