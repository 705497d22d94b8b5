"""Reproduction of the paper's experiment in-process: the smoke scenario learns, runs are deterministic,
and the paper scenario meets the thresholds of the issue (the ones it does not meet are strict xfails with
the measured reason, so they turn into failures the day they pass)."""

import json
import math

import numpy as np
import pytest

import support
from impedance_learning.experiment import scenario as sc

pytestmark = pytest.mark.cell


def start_cli(name, out):
    return support.start_cli("run", "--in-process", "--scenario", name, "--out", out)


def finish_cli(proc, out):
    code, stdout, stderr = support.finish(proc)
    assert code == 0, stderr[-2000:]
    return json.loads((out / "run.json").read_text()), stdout


def run_cli(name, out):
    return finish_cli(start_cli(name, out), out)


def trials(run, phase):
    return [t for t in run["trials"] if t["phase"] == phase]


@pytest.fixture(scope="module")
def smoke(tmp_path_factory):
    return run_cli("smoke", tmp_path_factory.mktemp("smoke"))


def test_smoke_run_json_has_every_field(smoke):
    """run.json carries scenario, seed, versions, wall time and the per-trial metrics."""
    run, stdout = smoke
    for key in ("scenario", "seed", "versions", "wall_time_s", "sim_time_s", "real_time_factor", "trials"):
        assert key in run
    for t in run["trials"]:
        for key in ("phase", "trial", "t_start", "t_end", "rms_tracking_error", "max_tracking_error",
                    "rms_force_error", "peak_force", "mean_E_e", "impedance"):
            assert key in t
        assert len(t["impedance"]) == 12
    assert len(stdout.strip().splitlines()) == len(run["trials"]) + 1  # a header and a line per trial


def test_smoke_free_motion_learning_lowers_tracking_error(smoke):
    """Trial 2 tracks better than trial 1, and both far better than before learning (x5)."""
    run, _ = smoke
    base = trials(run, "before_learning")[0]["rms_tracking_error"]
    fm = [t["rms_tracking_error"] for t in trials(run, "free_motion")]
    assert fm[1] < fm[0] < base / 5


def test_smoke_contact_learning_lowers_force_error(smoke):
    """The RMS force error falls from the first to the last contact trial, and M^-1 (2,2) grows."""
    run, _ = smoke
    c = trials(run, "contact")
    assert c[-1]["rms_force_error"] < 0.8 * c[0]["rms_force_error"]
    assert c[-1]["impedance"][11] > c[0]["impedance"][11] > 0


def test_smoke_crank_estimate_converges(smoke):
    """The crank centre estimate improves over the estimation trials and ends within 2 mm."""
    run, _ = smoke
    e = trials(run, "crank_estimation")
    assert e[-1]["center_error"] < e[0]["center_error"] and e[-1]["center_error"] < 2e-3
    assert all(math.isfinite(t["rms_force_error"]) for t in trials(run, "crank"))


def test_in_process_run_is_deterministic(smoke, smoke_in_process):
    """Two runs of one scenario and seed, in two processes at two times (impedance_cell run and the shared
    in-process run), give identical per-trial metrics."""
    assert smoke[0]["trials"] == json.loads(json.dumps(smoke_in_process["trials"], default=float))


def test_other_seed_changes_the_networks():
    """A different seed gives different initial weights."""
    from impedance_learning.experiment.runner import InProcessCell

    s1, s2 = sc.load("smoke", seed=1), sc.load("smoke", seed=2)
    assert not np.array_equal(InProcessCell(s1).nets["pcn"].params, InProcessCell(s2).nets["pcn"].params)


# ---- the paper's claims: the paper and varied_start scenarios, seed 1 ------------------------------------
# Each claim of cell/results.py is a test; the targets the method misses are strict xfails (they turn into
# failures the day they are met), each with a companion that bounds it where it stands. The figures are
# the README's results table; test_results_tables.py holds that table against these very runs.

NOT_MET = "not met on seed 1: the figures are in the README's results table (impedance_cell results)"


@pytest.fixture(scope="module")
def paper(paper_and_varied_start):
    return paper_and_varied_start["paper"]


@pytest.fixture(scope="module")
def varied(paper_and_varied_start):
    return paper_and_varied_start["varied_start"]


def claim(run, key):
    from impedance_learning.cell.results import measure

    value, met = measure(run)[key]
    return value, met


# The strict xfails' companions: each missed figure no worse than it stands (seed 1, the README's table)
# with a 10 % margin, so that a regression fails while an improvement shows (the xfail then passes: strict).
TODAY = {("paper", "pcn_off_diagonal"): 0.19, ("paper", "contact_force_claimed"): 1.58,
         ("paper", "crank_E_e_ratio"): 0.99,
         ("varied_start", "contact_force_claimed"): 1.39}
MARGIN = 0.10


@pytest.mark.parametrize("scenario, key", sorted(TODAY))
def test_a_missed_target_is_no_worse_than_today(paper, varied, scenario, key):
    """The figure of a target the method misses (seed 1) stays within 10 % of where it stands."""
    run = {"paper": paper, "varied_start": varied}[scenario]
    value, met = claim(run, key)
    assert value <= TODAY[(scenario, key)] * (1 + MARGIN), (scenario, key, value)


def test_paper_free_motion_trial_2_error(paper):
    """Free motion: RMS tracking error in trial 2 <= 2 mm and <= 1/5 of the no-learning error."""
    assert claim(paper, "free_trial2")[1]


def test_paper_free_motion_gain_diagonals_positive(paper):
    """The learned PCN and VCN gain diagonals are positive."""
    imp = trials(paper, "free_motion")[-1]["impedance"]
    assert imp[0] > 0 and imp[3] > 0 and imp[4] > 0 and imp[7] > 0


@pytest.mark.xfail(strict=True, raises=AssertionError, reason=NOT_MET)
def test_paper_free_motion_pcn_off_diagonals_small(paper):
    """PCN (M^-1 K): off-diagonal gains under 10 % of the diagonal ones after free-motion learning."""
    assert claim(paper, "pcn_off_diagonal")[1]


def test_paper_free_motion_vcn_off_diagonals_small(paper):
    """VCN (M^-1 B): off-diagonal gains under 10 % of the diagonal ones after free-motion learning."""
    assert claim(paper, "vcn_off_diagonal")[1]


def test_paper_contact_learning_lowers_the_force_error_over_all_contact(paper):
    """Contact: the force error over every step in contact falls from trial 1 to trial 10, by half at least."""
    c = trials(paper, "contact")
    assert c[9]["rms_force_error"] < 0.5 * c[0]["rms_force_error"]


@pytest.mark.xfail(strict=True, raises=AssertionError, reason=NOT_MET)
def test_paper_contact_force_error_trial_10(paper):
    """Contact: the force error over every step in contact in trial 10 but the +-5 mm about the model switch
    and the lift-off, the onset included, <= 0.5 N (Fig. 10)."""
    assert claim(paper, "contact_force_claimed")[1]


def test_paper_contact_ein_learns(paper):
    """Contact: in trial 10 the learned EIN's mean E_e is at most a tenth of the EIN at its initial weights'."""
    assert claim(paper, "contact_E_e_ratio")[1]


def test_paper_contact_inverse_inertia_22_dominant(paper):
    """Contact: M^-1 (2,2) dominates the other elements (Fig. 11)."""
    assert claim(paper, "contact_Minv22")[1]


def test_paper_crank_estimation_within_5_trials(paper):
    """Crank: centre and radius errors under 1 mm after 5 estimation trials."""
    assert claim(paper, "crank_estimate")[1]


def test_paper_crank_radial_force_last_trial(paper):
    """Crank: radial force error in trial 10 <= 0.5 N and <= 1/3 of trial 1's."""
    assert claim(paper, "crank_force_last")[1]


def test_paper_crank_radial_force_does_not_drift(paper):
    """Crank: no trial after the third has a radial force error more than 0.1 N above the best trial before it
    (Fig. 17: the force "gradually converges"); with the geometry refitted after each trial (deviation 10)."""
    assert claim(paper, "crank_drift")[1]


def test_paper_crank_inverse_inertia_22_dominant(paper):
    """Crank: M^-1 (2,2) dominates the other elements in trial 10 (Fig. 18)."""
    assert claim(paper, "crank_Minv22")[1]


@pytest.mark.xfail(strict=True, raises=AssertionError, reason=NOT_MET)
def test_paper_crank_ein_learns(paper):
    """Crank: in trial 10 the learned crank EIN's mean E_e is at most a tenth of the EIN at its initial weights'."""
    assert claim(paper, "crank_E_e_ratio")[1]


def test_paper_trial_counts_and_schedule(paper):
    """>= 3 free-motion trials, 10 contact trials, 10 crank trials; every network updated every step (the
    paper's schedule, in-process)."""
    assert len(trials(paper, "free_motion")) >= 3
    assert len(trials(paper, "contact")) == 10 and len(trials(paper, "crank")) == 10
    assert paper["schedule"] == {"batch": 1, "delay": 1, "env_batch": 1, "env_delay": 1}


def test_varied_start_draws_another_start_for_every_contact_trial(varied):
    """varied_start: each contact trial starts elsewhere on the circle, in another posture, against a moved
    surface, within the stated ranges (0.3 rad, 0.3 rad, 2 cm), and no two alike."""
    c = trials(varied, "contact")
    angles = [t["start_angle_offset"] for t in c]
    heights = [t["surface_offset"] for t in c]
    assert len(set(angles)) == len(c) == 10 and all(abs(a) <= 0.3 for a in angles)
    assert all(abs(h) <= 0.02 for h in heights) and max(heights) - min(heights) > 0.01
    assert all(max(map(abs, t["posture_offset"])) <= 0.3 for t in c)


def test_varied_start_contact_learning_still_converges(varied):
    """varied_start: the force error over all contact falls from trial 1 to trial 10 by half at least, and the
    EIN learns (trial 10: E_e at most a tenth of the initial EIN's)."""
    c = trials(varied, "contact")
    assert c[9]["rms_force_error"] < 0.5 * c[0]["rms_force_error"]
    assert claim(varied, "contact_E_e_ratio")[1]


@pytest.mark.xfail(strict=True, raises=AssertionError, reason=NOT_MET)
def test_varied_start_contact_force_error_trial_10(varied):
    """varied_start: the force error over every step in contact in trial 10 but the +-5 mm about the model
    switch and the lift-off, the onset included, <= 0.5 N."""
    assert claim(varied, "contact_force_claimed")[1]
