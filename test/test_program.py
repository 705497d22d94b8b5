"""Tests of impedance_learning.experiment.program: the scenario as a step-driven program."""

from impedance_learning.experiment import scenario as sc
from impedance_learning.experiment.runner import InProcessCell
from impedance_learning.experiment.program import PhaseStarted, TrialDone, scenario_program


def drive_recording(cell, program, on_trial=None):
    """InProcessCell.drive, also recording the PhaseStarted events the program yields (drive itself ignores them)."""
    events = []

    def tap(gen):
        reply = None
        try:
            event = next(gen)
            while True:
                if isinstance(event, (PhaseStarted, TrialDone)):
                    events.append(event)
                    if isinstance(event, TrialDone) and on_trial is not None:
                        on_trial(event)
                reply = yield event
                event = gen.send(reply)
        except StopIteration:
            return []

    cell.drive(tap(program))
    return events


def short_scenario(tmp_path):
    path = tmp_path / "short.yaml"
    path.write_text("name: short\nseed: 1\ncircle: {period: 1.0}\n"
                    "phases:\n  - {kind: free_motion, trials: 3, min_trials: 3}\n  - {kind: contact, trials: 2}\n")
    return sc.load(str(path))


def test_each_phase_is_announced_with_its_planned_trials(tmp_path):
    """PhaseStarted comes before the phase's first trial, with the scenario's number of trials."""
    s = short_scenario(tmp_path)
    cell = InProcessCell(s)
    events = drive_recording(cell, scenario_program(cell.side, s.phases))
    kinds = [(e.kind, e.trials) if isinstance(e, PhaseStarted) else e.metrics["phase"] for e in events]
    assert kinds == [("free_motion", 3), "free_motion", "free_motion", "free_motion", ("contact", 2), "contact",
                     "contact"]


def test_end_phase_ends_the_phase_after_the_trial_in_progress(tmp_path):
    """A request made when free-motion trial 1 reports ends free motion there; contact still runs whole."""
    s = short_scenario(tmp_path)
    cell = InProcessCell(s)

    def on_trial(done):
        if done.metrics["phase"] == "free_motion" and done.metrics["trial"] == 1:
            cell.side.end_phase = True  # what ~/next_phase of the controller node does

    events = drive_recording(cell, scenario_program(cell.side, s.phases), on_trial)
    trials = [(e.metrics["phase"], e.metrics["trial"]) for e in events if isinstance(e, TrialDone)]
    assert trials == [("free_motion", 1), ("contact", 1), ("contact", 2)]
