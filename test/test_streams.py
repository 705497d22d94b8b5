"""ros/streams.py: the samples and weights streams carry what the learners and the controller need,
exactly."""

import numpy as np
import pytest
from rclpy.serialization import deserialize_message
from std_msgs.msg import Float64MultiArray

import ros_reference as ref
from impedance_learning.core.errors import InputError
from impedance_learning.ros import streams


@pytest.fixture(scope="module")
def smoke_samples():
    """Every sample of the smoke scenario, as the in-process runner's env learner sees them."""
    from impedance_learning.experiment import scenario as sc
    from impedance_learning.experiment.program import scenario_program
    from impedance_learning.experiment.runner import InProcessCell

    cell = InProcessCell(sc.load("smoke"))
    samples = []
    orig = cell.env_learner.learn
    cell.env_learner.learn = lambda s: (samples.append(s), orig(s))[1]
    cell.drive(scenario_program(cell.side, sc.load("smoke").phases))
    return cell, samples


def test_samples_roundtrip_feeds_learners_identically(smoke_samples):
    """Samples packed into a message and unpacked drive the learners to exactly the same weights, and
    carry X and X-dot exactly."""
    from impedance_learning.core.learner import EnvironmentLearner, Learner
    from impedance_learning.experiment.networks import copy_network

    cell, samples = smoke_samples
    assert any(s.force_active and s.mode.value == "contact" for s in samples)
    assert any(s.force_active and s.mode.value == "crank" for s in samples)
    nets = [{k: copy_network(cell.nets[k]) for k in ("pcn", "vcn", "fcn", "ein", "ein_crank")} for _ in range(2)]
    rates = cell.scenario.rates
    learners = [(Learner(rates, cell.dt, n["pcn"], n["vcn"], n["fcn"]),
                 EnvironmentLearner(rates, n["ein"], n["ein_crank"])) for n in nets]
    for _, env in learners:
        env.grasp = cell.scenario.crank_model.grasp()
    rows = [streams.sample_row(s, True) for s in samples]
    _, unpacked = streams.samples_from_wire(streams.sample_rows_wire(3, rows))
    for s, (u, learn) in zip(samples, unpacked):
        assert learn and u.step == s.step
        assert np.array_equal(u.X, s.X) and np.array_equal(u.Xdot, s.Xdot)  # the crank estimator's inputs
        for (lrn, env), smp in zip(learners, (s, u)):
            lrn.learn(smp)
            env.learn(smp)
    for k in nets[0]:
        assert np.array_equal(nets[0][k].params, nets[1][k].params), k
    assert np.array_equal(learners[0][1].grasp.params, learners[1][1].grasp.params)


def test_samples_bytes_are_the_float64multiarray_rclpy_reads(smoke_samples):
    """sample_rows_wire's bytes deserialize (rclpy) to the Float64MultiArray of the same rows, layout
    "steps@<first>" x "field" included, on the samples of the smoke scenario (free motion, contact,
    crank), flagged learning or not; an empty batch too."""
    _, samples = smoke_samples
    assert {s.mode.value for s in samples} >= {"track", "contact", "crank"}
    flags = [k % 3 != 0 for k in range(len(samples))]
    for first in range(0, len(samples), 997):  # batches across the whole run
        batch, fl = samples[first:first + 10], flags[first:first + 10]
        data = streams.sample_rows_wire(first, [streams.sample_row(s, f) for s, f in zip(batch, fl)])
        assert deserialize_message(data, Float64MultiArray) == ref.samples_msg(first, batch, fl)
    assert deserialize_message(streams.sample_rows_wire(5, []), Float64MultiArray) == ref.samples_msg(5, [], [])


def test_weights_bundle_round_trips_with_unchanged_networks():
    """A weights bundle carries each network's parameters exactly, None for an unchanged one, and its
    version; its bytes are the Float64MultiArray rclpy reads."""
    nets = {"pcn": np.arange(5.0), "vcn": None, "fcn": np.linspace(-1, 1, 7)}
    data = streams.weights_bundle_wire(42, nets)
    version, got = streams.weights_bundle_from_wire(data)
    assert version == 42 and got["vcn"] is None
    assert np.array_equal(got["pcn"], nets["pcn"]) and np.array_equal(got["fcn"], nets["fcn"])
    assert deserialize_message(data, Float64MultiArray) == ref.weights_bundle_msg(42, nets)


@pytest.mark.parametrize("labels", [["pcn"], ["pcn@1", "vcn@2"], ["@1"], ["pcn@x"]])
def test_a_weights_bundle_with_a_bad_label_is_refused(labels):
    """A label without '@<version>', with a non-numeric version, or versions that disagree: InputError."""
    from impedance_learning.ros.wire import multiarray_wire

    dims = [(label, 1, 1) for label in labels]
    with pytest.raises(InputError):
        streams.weights_bundle_from_wire(multiarray_wire(dims, np.ones(len(labels))))


@pytest.mark.parametrize("data", [b"", b"junk", b"\x00\x01\x00\x00"])
def test_samples_from_junk_bytes_are_refused(data):
    """Bytes that are no samples message are an InputError, never another exception."""
    with pytest.raises(InputError):
        streams.samples_from_wire(data)


def test_the_weights_limit_is_the_longest_bundle_a_source_can_send():
    """weights_bundle_limit: a full bundle at the largest version is exactly that long, any version below
    it or a bundle with unchanged networks shorter; one parameter more is longer."""
    sizes = {"pcn": 30, "vcn": 12, "fcn": 7}
    limit = streams.weights_bundle_limit(sizes)
    full = {n: np.ones(k) for n, k in sizes.items()}
    assert len(streams.weights_bundle_wire(streams.MAX_VERSION, full)) == limit
    assert len(streams.weights_bundle_wire(1, full)) < limit
    assert len(streams.weights_bundle_wire(streams.MAX_VERSION, {**full, "fcn": None})) < limit
    assert len(streams.weights_bundle_wire(1, {**full, "fcn": np.ones(8)})) > len(streams.weights_bundle_wire(1, full))
    assert streams.weights_bundle_limit({**sizes, "fcn": 8}) > limit
