"""Tests of impedance_learning.core.schedule and of the in-process runner on it."""

import numpy as np
import pytest

from impedance_learning.experiment import scenario as sc
from impedance_learning.experiment.runner import run_scenario
from impedance_learning.core.errors import ConfigError
from impedance_learning.core.schedule import LearningSchedule, StreamedWeights, WeightSync


class Box:
    def __init__(self, v):
        self.params = np.array([float(v)])

    def set_params(self, p):
        self.params[:] = p


def test_batches_used_at_step():
    """N = 10, D = 5: batch 0 (steps 0-9) is used from step 14, batch 1 from step 24."""
    s = LearningSchedule(batch=10, delay=5)
    assert [s.batches_used_at(k) for k in (0, 13, 14, 23, 24)] == [0, 0, 1, 1, 2]


def test_immediate_schedule_uses_every_earlier_sample():
    """N = D = 1: at step k the weights include samples 0..k-1."""
    s = LearningSchedule()
    assert s.immediate and all(s.batches_used_at(k) == k for k in range(5))


def test_sync_applies_snapshot_at_batch_end_plus_delay():
    """The controller copy sees the learner's value of step 9 exactly from step 14 on."""
    trained, used = Box(0), Box(0)
    sync = WeightSync(LearningSchedule(batch=10, delay=5))
    sync.add_pair(trained, used)
    seen = []
    for k in range(30):
        sync.before_step(k)
        seen.append(used.params[0])
        trained.params[0] = k + 1  # "learning" sample k
        sync.learned(k)
    assert seen[13] == 0 and seen[14] == 10 and seen[23] == 10 and seen[24] == 20


def test_delayed_schedule_refuses_shared_objects():
    """A delayed schedule with trained is used would bypass the delay: refused."""
    b = Box(0)
    with pytest.raises(ValueError):
        WeightSync(LearningSchedule(batch=2, delay=3)).add_pair(b, b)


def test_bad_schedule_is_a_config_error():
    """delay 0 names schedule.delay."""
    with pytest.raises(ConfigError, match="schedule.delay"):
        LearningSchedule(batch=1, delay=0)


def streamed(learner=LearningSchedule(batch=2, delay=2), env=LearningSchedule(batch=1, delay=2)):
    """The node graph's two streams: the learner's pcn (every batch), env_id's ein and grasp (sparse)."""
    targets = {"pcn": Box(0), "ein": Box(0)}
    return StreamedWeights({"learner": learner, "env_id": env}, {"learner": ("pcn",), "env_id": ("ein", "grasp")},
                           targets, sparse=("env_id",)), targets


def one(v):
    return np.array([float(v)])


def test_streamed_weights_are_applied_at_the_step_the_schedule_says():
    """N = 2, D = 2: version 1 (batch 0, steps 0-1) is used from step 3, version 2 from step 5; in lockstep
    a due version that has not arrived holds the step (None), and nothing is applied meanwhile."""
    w, t = streamed()
    assert w.apply(2, wait=True) is False and t["pcn"].params[0] == 0
    assert w.apply(3, wait=True) is None
    assert w.receive("learner", 1, {"pcn": one(1)}) == "" and w.receive("learner", 2, {"pcn": one(2)}) == ""
    assert w.apply(3, wait=True) is False and t["pcn"].params[0] == 1  # version 2 is not due before step 5
    assert w.apply(5, wait=True) is False and t["pcn"].params[0] == 2


def test_in_real_time_the_newest_arrived_version_is_used_and_the_step_counted_late():
    w, t = streamed()
    w.receive("learner", 1, {"pcn": one(1)})
    assert w.apply(5, wait=False) is True and t["pcn"].params[0] == 1  # version 2 was due


def test_a_sparse_source_is_waited_for_only_on_the_batches_noted():
    """env_id sends a version only for a batch with a sample it trains on: batch 0 is noted, batch 1 not;
    at step 3 (batches 0 and 1 due) only version 1 (batch 0) is waited for."""
    w, t = streamed(learner=LearningSchedule(batch=100, delay=1))
    w.expect("env_id", 0)
    w.expect("env_id", 0)  # (once per batch)
    assert w.expects("env_id", 0) and not w.expects("env_id", 1)
    assert w.apply(3, wait=True) is None
    assert w.receive("env_id", 1, {"ein": one(7)}) == ""
    assert w.apply(3, wait=True) is False and t["ein"].params[0] == 7


def test_a_bundle_that_is_old_foreign_or_of_the_wrong_size_is_dropped_and_changes_nothing():
    w, t = streamed()
    assert w.receive("learner", 2, {"pcn": one(2)}) == ""
    assert w.problem("learner", 2, {"pcn": one(3)}) == "old version 2 (have 2)"
    assert w.receive("learner", 1, {"pcn": one(1)}) == "old version 1 (have 2)"
    assert w.receive("learner", 3, {"ein": one(1)}) == "unknown network 'ein'"
    assert w.receive("learner", 3, {"pcn": np.zeros(2)}) == "pcn: 2 parameters, expected 1"
    assert w.versions["learner"] == 2 and list(w.received["pcn"]) == [2]


def test_a_target_added_later_takes_the_versions_kept_for_it():
    """The grasp model exists once the crank phase creates it; what arrived for it before is applied then."""
    w, t = streamed()
    w.expect("env_id", 0)
    w.receive("env_id", 1, {"grasp": one(5)})
    t["grasp"] = Box(0)
    assert w.apply(2, wait=True) is False and t["grasp"].params[0] == 5


def test_copies_on_an_immediate_schedule_equal_shared_networks(smoke_in_process):
    """With N = D = 1, controller copies synced every step give exactly the shared-network metrics (the
    shared run: the smoke scenario's own, immediate schedule shares them): the learners recompute
    everything at their own weights."""
    s = sc.load("smoke")
    assert s.schedule.learner.immediate and s.schedule.env.immediate and smoke_in_process["schedule"] == \
        {"batch": 1, "delay": 1, "env_batch": 1, "env_delay": 1}
    copies = run_scenario(s, progress=lambda line: None, share=False)["trials"]
    assert smoke_in_process["trials"] == copies
