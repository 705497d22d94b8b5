"""Tests of impedance_learning/bench/weights.py: what taking new weights costs the controller's loop."""

import numpy as np

from impedance_learning.bench import weights as bench
from impedance_learning.core.schedule import GRAPH_SCHEDULE, StreamedWeights
from impedance_learning.ros.streams import weights_bundle_wire


def test_take_sets_every_network_of_the_bundle():
    """A bundle of other parameters, taken: each network of the controller side holds them after."""
    targets, by_source = bench.bundles()
    sources = {s: tuple(nets) for s, nets in by_source.items()}
    weights = StreamedWeights({s: GRAPH_SCHEDULE.learner for s in sources}, sources, targets)
    for source, nets in by_source.items():
        other = {n: p + 0.5 for n, p in nets.items()}
        bench.take(weights_bundle_wire(3, other), source, weights, targets)
        assert all(np.array_equal(targets[n].params, other[n]) for n in other), source


def test_the_real_time_schedule_takes_less_per_step_than_the_graphs():
    """measure: each source's message timed and sized; per step, env_id's bundle every 10 steps (the
    real-time schedule) costs less than one every step (the graph's)."""
    r = bench.measure(repeats=50)
    assert set(r["sources"]) == {"learner", "env_id"}
    assert all(s["median_us"] > 0 and s["bytes"] > 8 * s["parameters"] for s in r["sources"].values())
    assert r["per_step_us"]["realtime"] < r["per_step_us"]["graph"]


def test_the_flood_benchs_junk_is_as_long_as_a_bundle_decoded_whole_and_refused():
    """bench/flood.py's junk: within the controller's length limit (so it is decoded, not dropped unread),
    a valid bundle's layout, and refused by StreamedWeights.problem (it changes no network)."""
    from impedance_learning.bench.flood import junk
    from impedance_learning.ros.streams import weights_bundle_from_wire, weights_bundle_limit

    targets, by_source = bench.bundles()
    sources = {s: tuple(nets) for s, nets in by_source.items()}
    weights = StreamedWeights({s: GRAPH_SCHEDULE.learner for s in sources}, sources, targets)
    for source, data in junk("crank").items():
        limit = weights_bundle_limit({n: p.size for n, p in by_source[source].items()})
        assert len(data) <= limit, source
        version, nets = weights_bundle_from_wire(data)
        assert sum(p.size for p in nets.values()) == sum(p.size for p in by_source[source].values())
        assert "unknown network" in weights.problem(source, version, nets)
