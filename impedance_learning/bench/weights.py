"""What taking new weights costs the controller's step loop (``python -m impedance_learning.bench.weights``).

The controller's side of each weights message, as nodes/controller.py does it in the loop's thread: the
CDR bytes decoded and checked (ros/streams.py ``weights_bundle_from_wire``: finite, labelled, the layout
whole), the bundle checked against the networks (core/schedule.py ``StreamedWeights.problem``: version,
source, sizes) and each network's parameters set (``set_params``). Timed for the bundles of the ``paper``
scenario's networks: the learner's (PCN, VCN, FCN) and env_id's (surface EIN, crank EIN, grasp K_c and
B_c), as full bundles (every network changed: the largest a source sends). Per step: each source's cost
over its batch (one bundle every N steps), for the graph's schedule (GRAPH_SCHEDULE) and the real-time
mode's (REALTIME_SCHEDULE). Beside it, the same-run reference: the fixed Python workload (bench/workloads.py).
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

import impedance_learning  # noqa: F401  (first: the package's numeric kernels, portable.py)


def bundles(scenario: str = "crank") -> tuple[dict, dict[str, dict[str, np.ndarray]]]:
    """The controller side's networks by name (the grasp model included) and each source's full bundle."""
    from impedance_learning.core.crank import GraspModel
    from impedance_learning.experiment import scenario as scenarios
    from impedance_learning.experiment.networks import ENV_NETWORKS, LEARNER_NETWORKS
    from impedance_learning.experiment.runner import InProcessCell

    cell = InProcessCell(scenarios.load(scenario))
    targets = dict(cell.side.networks())
    targets["grasp"] = GraspModel(np.diag([100.0, 100.0]), np.diag([10.0, 10.0]))
    names = {"learner": LEARNER_NETWORKS, "env_id": ENV_NETWORKS + ("grasp",)}
    return targets, {source: {n: targets[n].params.copy() for n in ns} for source, ns in names.items()}


def take(data: bytes, source: str, weights, targets: dict) -> None:
    """One weights message taken as the controller takes it: decoded, checked, applied."""
    from impedance_learning.ros.streams import weights_bundle_from_wire

    version, nets = weights_bundle_from_wire(data)
    weights.versions[source] = version - 1  # (each repeat is a newer version)
    if weights.problem(source, version, nets):
        raise AssertionError(weights.problem(source, version, nets))
    for name, params in nets.items():
        targets[name].set_params(params)


def measure(repeats: int = 2000) -> dict:
    """Median microseconds per message of each source, its size, and the per-step cost per schedule."""
    from impedance_learning.bench.workloads import measure as reference
    from impedance_learning.core.schedule import GRAPH_SCHEDULE, REALTIME_SCHEDULE, StreamedWeights
    from impedance_learning.ros.streams import weights_bundle_wire

    targets, by_source = bundles()
    sources = {"learner": tuple(by_source["learner"]), "env_id": tuple(by_source["env_id"])}
    weights = StreamedWeights({s: GRAPH_SCHEDULE.learner for s in sources}, sources, targets)
    ref_before = reference()["python_us"]
    out = {"sources": {}}
    for source, nets in by_source.items():
        data = weights_bundle_wire(7, nets)
        times = np.empty(repeats)
        for i in range(repeats):
            t0 = time.perf_counter_ns()
            take(data, source, weights, targets)
            times[i] = time.perf_counter_ns() - t0
        out["sources"][source] = {"bytes": len(data), "parameters": int(sum(p.size for p in nets.values())),
                                  "median_us": float(np.median(times)) * 1e-3,
                                  "p99_us": float(np.percentile(times, 99)) * 1e-3}
    out["per_step_us"] = {
        name: sum(out["sources"][s]["median_us"] / batch for s, batch in
                  (("learner", sched.batch), ("env_id", sched.env_batch)))
        for name, sched in (("graph", GRAPH_SCHEDULE), ("realtime", REALTIME_SCHEDULE))}
    out["python_workload_us"] = (ref_before, reference()["python_us"])
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=2000)
    r = measure(ap.parse_args(argv).repeats)
    for source, s in r["sources"].items():
        print(f"{source}: {s['parameters']} parameters, {s['bytes']} bytes: {s['median_us']:.1f} us median, "
              f"{s['p99_us']:.1f} us p99 per message")
    for name, us in r["per_step_us"].items():
        print(f"per step, {name} schedule: {us:.1f} us")
    before, after = r["python_workload_us"]
    print(f"reference: Python workload {before:.0f} us before, {after:.0f} us after")
    return 0


if __name__ == "__main__":
    sys.exit(main())
