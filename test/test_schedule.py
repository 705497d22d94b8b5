"""Tests of impedance_learning.core.schedule and of the in-process runner on it."""

import numpy as np
import pytest

from impedance_learning.experiment import scenario as sc
from impedance_learning.experiment.runner import run_scenario
from impedance_learning.core.errors import ConfigError
from impedance_learning.core.schedule import LearningSchedule, WeightSync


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


def test_copies_on_an_immediate_schedule_equal_shared_networks(smoke_in_process):
    """With N = D = 1, controller copies synced every step give exactly the shared-network metrics (the
    shared run: the smoke scenario's own, immediate schedule shares them): the learners recompute
    everything at their own weights."""
    s = sc.load("smoke")
    assert s.schedule.learner.immediate and s.schedule.env.immediate and smoke_in_process["schedule"] == \
        {"batch": 1, "delay": 1, "env_batch": 1, "env_delay": 1}
    copies = run_scenario(s, progress=lambda line: None, share=False)["trials"]
    assert smoke_in_process["trials"] == copies
