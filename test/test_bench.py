"""bench/bench.py: the in-process rates it measures come from runs of the loop it says it measures."""

from impedance_learning.bench import bench


def test_the_contact_trial_rate_counts_every_step_of_a_trial_in_contact_part_of_the_time():
    """A contact trial of the smoke circle (4 s, after a free-motion one): its steps are counted, some are in
    contact, and the rate is positive."""
    r = bench.contact_loop_rate("smoke", repeats=1)
    assert r["steps"] == 4000 and 0 < r["contact_steps"] < r["steps"] and r["median_steps_per_s"] > 0


def test_the_sliding_contact_rate_has_the_force_loop_on_almost_every_step():
    """The slide along the surface: the force loop is on for nearly every step (the worst case it names)."""
    s = bench.sliding_contact_rate("smoke", seconds=0.5, repeats=1)
    assert s["steps"] == 500 and s["force_loop_fraction"] > 0.9 and s["median_steps_per_s"] > 0


def test_a_graph_run_that_fails_is_reported_with_its_run_json():
    """bench's graph runs are `impedance_cell run`; one refused at start-up raises GraphRunFailed."""
    import pytest

    with pytest.raises(bench.GraphRunFailed):
        bench.graph_run("no_such_scenario")


def test_the_recording_cost_compares_recorded_and_unrecorded_trials_of_one_cell():
    """recording_cost: a recorded and an unrecorded contact trial of the smoke scenario, both timed (the bag
    closed without an error); the recorder's own time is a share of the recorded trials' time, above 0 and
    below 1."""
    r = bench.recording_cost("smoke", repeats=1)
    assert r["recorded_steps_per_s"] > 0 and r["unrecorded_steps_per_s"] > 0 and 0.0 < r["recorder_share"] < 1.0
