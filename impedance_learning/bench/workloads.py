"""Fixed workloads timed beside every figure of ``bench``, so that two runs in different phases of the VM
can be compared (docs/performance.md, "Measuring").

This VM's speed moves by up to 3x between phases. A figure alone (steps/s, a real-time factor, CPU time
per step) says as much about the phase as about the code; the same figure divided by a reference measured
in the same run says about the code. Three references:

* the **Python workload**: a fixed pure-Python loop (float arithmetic, attribute and list access, small
  function calls: what the cell's per-step Python does), in microseconds;
* the **numpy workload**: a fixed set of the small-array operations of one step (2x2 and 4x4 products, a
  concatenation, a 4x4 solve, a norm), in microseconds;
* the **rclpy round trip** between two processes (``pingpong.measure``), for the graph's figures.

A rate R [steps/s] is reported against a workload of T us as R x T / 1e6: the steps done in the time of
one workload (dimensionless; a faster phase speeds both). A CPU time per step C [us] as C / T. A lockstep
real-time factor F at 1 kHz against a round trip of P us as F x P / 1000: the share of the round-trip limit
(one round trip per step) the graph reaches.
"""

from __future__ import annotations

import statistics
import time

import numpy as np

# the workloads' sizes: each takes a few milliseconds on this VM, so a median of many runs is quick
PYTHON_ITERATIONS = 20_000
NUMPY_ITERATIONS = 200


class _Point:
    __slots__ = ("x", "y")

    def __init__(self, x: float, y: float):
        self.x, self.y = x, y


def _scale(p: _Point, k: float) -> _Point:
    return _Point(p.x * k, p.y * k)


def python_workload(n: int = PYTHON_ITERATIONS) -> float:
    """The fixed pure-Python loop; returns a checksum (so nothing is optimised away)."""
    acc = 0.0
    items = [0.5, 1.5, 2.5, 3.5]
    p = _Point(0.1, 0.2)
    for i in range(n):
        q = _scale(p, 1.0 + 1e-6 * (i & 7))
        acc += q.x * items[i & 3] - q.y
        if acc > 1e6:
            acc -= 1e6
    return acc


def numpy_workload(n: int = NUMPY_ITERATIONS) -> float:
    """The fixed small-array workload; returns a checksum."""
    rng = np.random.default_rng(0)
    A2, v2 = rng.standard_normal((2, 2)), rng.standard_normal(2)
    A4 = rng.standard_normal((4, 4)) + 4.0 * np.eye(4)
    J = rng.standard_normal((2, 4))
    acc = 0.0
    for _ in range(n):
        x = A2 @ v2 + v2
        tau = J.T @ x
        q = np.linalg.solve(A4, tau)
        z = np.concatenate((x, q, v2))
        acc += float(np.hypot(z[0], z[1])) + float(z.sum())
    return acc


def _median_us(fn, runs: int) -> float:
    times = []
    for _ in range(runs):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1e6 * statistics.median(times)


def measure(runs: int = 15) -> dict:
    """Median microseconds of each workload over ``runs`` runs (after one untimed warm-up)."""
    python_workload(), numpy_workload()
    return {"python_us": _median_us(python_workload, runs), "numpy_us": _median_us(numpy_workload, runs)}


def rate_ratio(steps_per_s: float, workload_us: float) -> float:
    """Steps done in the time of one workload run: R x T / 1e6."""
    return steps_per_s * workload_us / 1e6


def cpu_ratio(cpu_us_per_step: float, workload_us: float) -> float:
    """CPU time per step in workload runs: C / T."""
    return cpu_us_per_step / workload_us


def round_trip_share(real_time_factor: float, round_trip_us: float, rate_hz: float = 1000.0) -> float:
    """The share of the round-trip limit a lockstep graph reaches: F x rate x P / 1e6 (1.0: one step per
    round trip)."""
    return real_time_factor * rate_hz * round_trip_us / 1e6


def describe(ref: dict) -> str:
    return (f"reference workloads: Python {ref['python_us']:.0f} us, numpy {ref['numpy_us']:.0f} us "
            f"(median of {PYTHON_ITERATIONS} loop iterations / {NUMPY_ITERATIONS} small-array steps)")
