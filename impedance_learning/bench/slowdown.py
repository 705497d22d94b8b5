"""``impedance_cell slowdown``: emulate a slow phase of this VM, reproducibly, by taking a fraction of each
CPU away from everything else in short bursts.

The slow phases this VM goes through (the in-process loop at half its speed, the ping-pong twice as slow;
docs/performance.md) come and go on the host's schedule, so a change cannot be measured in one when it is
wanted. This takes their main effect on the cell: less CPU time per millisecond for the step loops. One
worker process per CPU, pinned to it under ``SCHED_FIFO`` 99 (where that is permitted; above every thread
of the cell), spins for bursts of exponentially distributed length (mean ``burst_ms``, 0.1 ms by default:
far below the 1 ms period, so no single burst makes a deadline unreachable, unlike the hypervisor's steal)
and sleeps between them so that the bursts take ``fraction`` of the CPU. Each worker reports the fraction
it actually took (its sleeps overshoot a little, so somewhat less than asked). The module imports no rclpy.
"""

from __future__ import annotations

import random
import sys
import time

from .percpu import PerCpuProcesses, stop_on_signals, worker_main


def bursts(fraction: float, burst_s: float, seconds: float, rng: random.Random, clock=time.perf_counter,
           sleep=time.sleep, stop: list | None = None) -> tuple[float, float]:
    """Spin for bursts of mean ``burst_s`` (exponential) and sleep ``burst * (1 - fraction) / fraction``
    after each, for ``seconds`` (or until ``stop`` is non-empty); (busy seconds, elapsed seconds)."""
    if not 0.0 < fraction < 1.0:
        raise ValueError(f"fraction must be in (0, 1), got {fraction}")
    stop = [] if stop is None else stop
    start = clock()
    busy = 0.0
    while not stop and clock() - start < seconds:
        b = rng.expovariate(1.0 / burst_s)
        t0 = clock()
        while clock() - t0 < b:
            pass
        busy += clock() - t0
        sleep(b * (1.0 - fraction) / fraction)
    return busy, clock() - start


class Slowdown(PerCpuProcesses):
    """Burst workers on ``cpus`` (default: every CPU this process may use) taking ``fraction`` of each."""

    module = "impedance_learning.bench.slowdown"

    def __init__(self, fraction: float, burst_ms: float = 0.1, cpus=None, seconds: float = 3600.0):
        if not 0.0 < fraction < 1.0:
            raise ValueError(f"--fraction must be in (0, 1), got {fraction}")
        if not burst_ms > 0.0:
            raise ValueError(f"--burst-ms must be positive, got {burst_ms}")
        super().__init__(cpus, seconds, ("--fraction", str(fraction), "--burst-ms", str(burst_ms)))


def describe(result: dict) -> str:
    if "error" in result:
        return f"CPU {result['cpu']}: {result['error']}"
    return (f"CPU {result['cpu']} ({result['policy']}): took {100 * result['taken']:.1f} % of the CPU "
            f"for {result['seconds']:.1f} s in bursts of mean {result['burst_ms']:g} ms")


def _worker_main(cpu: int, seconds: float, fraction: float, burst_ms: float) -> int:
    def work(stop: list) -> dict:
        busy, elapsed = bursts(fraction, burst_ms / 1e3, seconds, random.Random(cpu), stop=stop)
        return {"taken": busy / max(elapsed, 1e-9), "seconds": elapsed, "burst_ms": burst_ms}

    return worker_main(cpu, work)


def main(fraction: float, burst_ms: float = 0.1, seconds: float = 3600.0) -> int:
    """``impedance_cell slowdown``: take ``fraction`` of every CPU until ``seconds`` are up or Ctrl-C;
    print what each worker took."""
    try:
        workers = Slowdown(fraction, burst_ms, seconds=seconds)
    except ValueError as exc:
        print(f"impedance_cell slowdown: {exc}", file=sys.stderr)
        return 2
    stop = stop_on_signals()  # (SIGTERM too: a shell starts a background job with SIGINT ignored)
    workers.start()
    print(f"taking {100 * fraction:g} % of CPUs {', '.join(map(str, workers.cpus))} in bursts of mean "
          f"{burst_ms:g} ms for {seconds:g} s (Ctrl-C or SIGTERM ends it)", flush=True)
    while workers.running() and not stop:
        time.sleep(0.05)
    results = workers.stop()
    for r in results:
        print(describe(r))
    return 0 if all("error" not in r for r in results) else 1


if __name__ == "__main__":
    import argparse

    parser = argparse.ArgumentParser(description="one burst worker (impedance_cell slowdown starts them)")
    parser.add_argument("--cpu", type=int, required=True)
    parser.add_argument("--seconds", type=float, default=3600.0)
    parser.add_argument("--fraction", type=float, required=True)
    parser.add_argument("--burst-ms", type=float, default=0.1)
    a = parser.parse_args()
    sys.exit(_worker_main(a.cpu, a.seconds, a.fraction, a.burst_ms))
