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



def test_the_crank_trials_pull_the_null_space_towards_the_posture_they_start_in(tmp_path):
    """On the crank the null-space stiffness is crank_null_stiffness, towards the posture the arm holds the
    handle in before the first crank trial: the same rest posture in every crank trial, its end point on
    the crank's circle (within 2 mm). (Without the pull nothing holds the redundant joints from trial to
    trial, docs/method.md.)"""
    import numpy as np

    path = tmp_path / "crank.yaml"
    path.write_text("name: short_crank\nseed: 1\ncircle: {period: 4.0}\nprogram: {crank_period: 2.0}\n"
                    "controller: {crank_null_stiffness: 1.5}\n"
                    "phases:\n  - {kind: free_motion, trials: 2, min_trials: 2}\n"
                    "  - {kind: crank, trials: 2, estimation_trials: 3}\n")
    s = sc.load(str(path))
    cell = InProcessCell(s)
    ctrl = cell.controller
    seen = []

    def on_trial(done):
        if done.metrics["phase"] == "crank":
            seen.append((ctrl.cfg.null_stiffness, ctrl.q_rest.copy()))

    drive_recording(cell, scenario_program(cell.side, s.phases), on_trial)
    assert [k for k, _ in seen] == [1.5, 1.5]
    assert np.array_equal(seen[0][1], seen[1][1])
    est = cell.side.estimator  # the rest posture holds the handle: its end point is on the estimated crank
    assert abs(np.linalg.norm(ctrl.model.position(seen[0][1]) - est.center) - est.radius) < 2e-3


NO_ESTIMATE = """name: no_estimate
seed: 1
estimation: {v0: 5.0}
circle: {period: 1.0}
program: {max_push_time: 0.5}
phases:
  - {kind: free_motion, trials: 1, min_trials: 1}
  - {kind: crank, trials: 1, estimation_trials: 1}
"""


def test_a_crank_that_cannot_be_estimated_stops_the_run_in_one_line(tmp_path):
    """No estimate within max_push_time (the handle never reaches v0): ``impedance_cell run --in-process``
    exits 1 with one line saying why, no traceback; run.json has status no_estimate and where it stopped,
    and the bag is finished (its metadata written)."""
    import json

    import support

    scenario = tmp_path / "no_estimate.yaml"
    scenario.write_text(NO_ESTIMATE)
    proc = support.cli("run", "--in-process", "--scenario", scenario, "--quiet", "--out", tmp_path / "run")
    assert proc.returncode == 1, proc.stderr[-2000:]
    assert "Traceback" not in proc.stderr and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert "no estimate: the crank estimation produced no estimate within max_push_time (0.5 s)" in proc.stderr
    data = json.loads((tmp_path / "run" / "run.json").read_text())
    assert data["status"] == "no_estimate" and data["where"]["phase"] == "crank", data["where"]
    assert (tmp_path / "run" / "metadata.yaml").is_file() and (tmp_path / "run" / "run_0.mcap").stat().st_size > 0


def test_the_given_geometry_probe_puts_the_true_crank_into_the_crank_trials(tmp_path):
    """estimation.given (the ablation's probe): the estimates are made and reported as before, and the crank
    trials run on the true centre and radius (their centre and radius errors 0); without it they run on the
    estimate (errors > 0)."""
    errors = {}
    for given in (False, True):
        path = tmp_path / f"given_{given}.yaml"
        path.write_text(f"name: given\nseed: 1\nestimation: {{given: {str(given).lower()}}}\ncircle: {{period: 1.0}}\n"
                        "program: {crank_period: 1.0}\n"
                        "phases:\n  - {kind: free_motion, trials: 1, min_trials: 1}\n"
                        "  - {kind: crank, trials: 1, estimation_trials: 2}\n")
        s = sc.load(str(path))
        cell = InProcessCell(s)
        events = drive_recording(cell, scenario_program(cell.side, s.phases))
        done = [e.metrics for e in events if isinstance(e, TrialDone)]
        est = [m for m in done if m["phase"] == "crank_estimation"]
        crank = [m for m in done if m["phase"] == "crank"]
        errors[given] = (est[-1]["center_error"], crank[0]["center_error"], crank[0]["radius_error"])
    assert errors[True][0] == errors[False][0] > 0  # the same estimates either way
    assert errors[False][1] > 0 and errors[True][1:] == (0.0, 0.0)


def test_a_drawn_crank_is_the_simulators_and_the_controllers_truth(tmp_path):
    """With crank_varied the simulator's crank and the controller side's handle and truth are the seed's
    draw, not section crank."""
    import numpy as np

    s = sc.load("crank_varied", seed=2)
    cell = InProcessCell(s)
    drawn = s.true_crank
    assert drawn.center != s.crank.center
    assert np.allclose(cell.side.truth["center"], drawn.center) and cell.side.truth["radius"] == drawn.radius
    assert np.allclose(cell.side.crank_handle, drawn.handle())
    assert cell.sim.crank_cfg == drawn


def _crank_trials(tmp_path, name, extra, trials=2, program="", logs=False):
    path = tmp_path / f"{name}.yaml"
    path.write_text(f"name: {name}\nseed: 1\n{extra}circle: {{period: 1.0}}\nprogram: {{crank_period: 4.0{program}}}\n"
                    "phases:\n  - {kind: free_motion, trials: 1, min_trials: 1}\n"
                    f"  - {{kind: crank, trials: {trials}, estimation_trials: 5}}\n")
    s = sc.load(str(path))
    cell = InProcessCell(s)
    events = drive_recording(cell, scenario_program(cell.side, s.phases))
    done = [e for e in events if isinstance(e, TrialDone)]
    return done if logs else [e.metrics for e in done]


def test_the_refit_gives_the_next_crank_trial_the_geometry_of_the_handle_path(tmp_path):
    """estimation.refine (the extension, on by default): trial 2 runs on the centre and radius fitted to trial
    1's handle path, within 0.05 mm of the true crank where the estimates left it more than 0.1 mm off; with
    refine off trial 2 keeps the estimate."""
    errors = {}
    for refine in (False, True):
        done = _crank_trials(tmp_path, f"refine_{refine}", f"estimation: {{refine: {str(refine).lower()}}}\n")
        crank = [m for m in done if m["phase"] == "crank"]
        errors[refine] = [(m["center_error"], m["radius_error"]) for m in crank]
    assert errors[False][1] == errors[False][0] == errors[True][0]
    assert max(errors[True][0]) > 1e-4  # the estimate
    assert max(errors[True][1]) < 5e-5


def test_the_arm_can_be_led_off_the_handle_before_the_grasp(tmp_path):
    """program.handle_error: led 1 mm off the handle along +x, the grasp starts preloaded: at the push's first
    step with the crank attached (its second sample) the force along x is K_grasp x 1 mm = 10 N lower than
    when led onto the handle (the default), within 1 N; along y within 1 N of it."""
    first = {}
    for err in (0.0, 0.001):
        done = _crank_trials(tmp_path, f"off_{err:g}", "", trials=1, program=f", handle_error: {err}", logs=True)
        first[err] = next(e for e in done if e.metrics["phase"] == "crank_estimation").log.F_c[1]
    assert abs((first[0.0][0] - first[0.001][0]) - 10.0) < 1.0 and abs(first[0.0][1] - first[0.001][1]) < 1.0, first
