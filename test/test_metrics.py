"""Tests of impedance_learning.core.metrics."""

import numpy as np
import pytest

from impedance_learning.core.metrics import TrialLog, drift, force_error_mask, liftoff_window, trial_metrics

Y_SURFACE = 0.005  # the synthetic log's planned X_d is below it until step 699 and above it from step 700


def synthetic_log(n=1000):
    log = TrialLog.allocate(n)
    log.X[:, 0] = np.linspace(-0.2, 0.0, n)  # crosses x = -0.1 at step 500
    log.X[700:, 1] = 0.002
    log.Xd[:] = log.X + np.array([0.003, 0.004])  # |X_d - X| = 5 mm everywhere; X_d y 4 mm, from step 700 6 mm
    log.contact[200:800] = True
    log.force_active[200:700] = True
    log.F_c[200:800, 1] = 5.0
    log.F_c[300:400, 1] = 7.0  # 2 N too much on 100 active steps
    log.E_e[200:800] = 0.5
    return log


def test_mask_excludes_onset_switch_and_release():
    """The force-error mask drops 0.1 s after onset, +-5 mm around the switch and steps with F_d released."""
    log = synthetic_log()
    m = force_error_mask(log, -0.1)
    assert not m[200:300].any() and m[300]
    near = np.abs(log.X[:, 0] + 0.1) < 0.005
    assert not (m & near).any() and not m[700:].any()


def test_the_force_error_is_the_rms_over_every_step_in_contact():
    """RMS tracking error 5 mm; rms_force_error is over all 600 contact steps (the 2 N excess on 100 of them),
    nothing left out; the masked one over the masked steps only; mean E_e over contact."""
    log = synthetic_log()
    met = trial_metrics(log, (0.0, 5.0), -0.1, "contact")
    assert met["rms_tracking_error"] == pytest.approx(0.005) and met["max_tracking_error"] == pytest.approx(0.005)
    assert met["rms_force_error"] == pytest.approx(np.sqrt(100 * 4.0 / 600), rel=1e-12)
    n = force_error_mask(log, -0.1).sum()
    assert n < 600 and met["rms_force_error_masked"] == pytest.approx(np.sqrt(100 * 4.0 / n), rel=1e-12)
    assert met["max_force_error"] == pytest.approx(2.0)
    assert met["mean_E_e"] == pytest.approx(0.5) and met["peak_force"] == pytest.approx(7.0)
    assert met["contact_time"] == pytest.approx(0.6)


def test_each_region_left_out_of_the_masked_error_has_its_own():
    """The onset (0.1 s after it), the switch (+-5 mm) and the lift-off (in contact after the planned X_d has
    left the surface) each get their RMS error: 3 N too much on half of the onset window, 4 N too little on
    half of the lift-off, none at the switch."""
    log = synthetic_log()
    log.F_c[250:300, 1] = 8.0  # 3 N too much in the onset window
    log.F_c[750:800, 1] = 1.0  # 4 N too little during the lift-off
    met = trial_metrics(log, (0.0, 5.0), -0.1, "contact", Y_SURFACE)
    assert met["rms_force_error_onset"] == pytest.approx(np.sqrt(50 * 9.0 / 100), rel=1e-12)
    assert met["rms_force_error_liftoff"] == pytest.approx(np.sqrt(50 * 16.0 / 100), rel=1e-12)
    near = (np.abs(log.X[:, 0] + 0.1) < 0.005) & log.contact
    assert met["rms_force_error_switch"] == pytest.approx(0.0) and near.any()


def test_each_region_has_its_mean_e_e():
    """mean_E_e_onset, _switch, _liftoff: the mean E_e over the same regions (1, 2 and 3 N^2 put there);
    mean_E_e_masked over the rest of the contact (0.5 N^2)."""
    log = synthetic_log()
    log.E_e[200:300] = 1.0  # the onset window
    near = (np.abs(log.X[:, 0] + 0.1) < 0.005)
    log.E_e[near] = 2.0
    log.E_e[700:800] = 3.0  # the lift-off
    met = trial_metrics(log, (0.0, 5.0), -0.1, "contact", Y_SURFACE)
    assert (met["mean_E_e_onset"], met["mean_E_e_switch"], met["mean_E_e_liftoff"]) == pytest.approx((1.0, 2.0, 3.0))
    assert met["mean_E_e_masked"] == pytest.approx(0.5)  # the rest of the contact


def test_the_lift_off_starts_after_the_planned_x_d_s_last_step_in_the_surface():
    """liftoff_window: the steps after the planned X_d's last step below y_surface; none without a surface or
    when the planned X_d never enters it."""
    log = synthetic_log()
    w = liftoff_window(log, Y_SURFACE)
    assert not w[:700].any() and w[700:].all()
    assert not liftoff_window(log, None).any() and not liftoff_window(log, -1.0).any()


def test_the_claimed_force_error_keeps_the_onset_and_leaves_out_switch_and_lift_off():
    """rms_force_error_outside_switch_liftoff: over contact but the +-5 mm about the switch and the lift-off
    (steps 700-799), the onset window included: an error put in the onset counts, one in the lift-off or at
    the switch does not."""
    log = synthetic_log()
    log.F_c[200:800, 1] = 5.0
    log.F_c[250:300, 1] = 8.0  # 3 N too much in the onset window: counted
    log.F_c[750:800, 1] = 1.0  # in the lift-off: not counted
    near = (np.abs(log.X[:, 0] + 0.1) < 0.005)
    log.F_c[near & log.contact, 1] = 0.0  # at the switch: not counted
    kept = log.contact & ~near
    kept[700:] = False
    met = trial_metrics(log, (0.0, 5.0), -0.1, "contact", Y_SURFACE)
    assert met["rms_force_error_outside_switch_liftoff"] == pytest.approx(np.sqrt(50 * 9.0 / kept.sum()), rel=1e-12)
    assert "rms_force_error_outside_switch_liftoff" not in trial_metrics(log, (0.0, 5.0), -0.1, "crank")


def test_task_frame_force_uses_rotation():
    """force_in_task_frame applies R^T per step."""
    log = TrialLog.allocate(1)
    a = 0.3
    log.R[0] = [np.cos(a), -np.sin(a), np.sin(a), np.cos(a)]
    log.F_c[0] = [np.cos(a), np.sin(a)]
    assert np.allclose(log.force_in_task_frame()[0], [1.0, 0.0])


def test_the_tangential_part_of_e_e_is_the_task_frame_x_error():
    """mean_E_e_tangential is the mean over contact of 1/2 (R^T (F_c-hat - F_c))_x^2: a task frame turned by
    90 deg makes the world y error (2 N on every contact step) tangential (2 N^2), the world x error not."""
    log = TrialLog.allocate(10)
    log.contact[:] = True
    log.R[:] = [0.0, -1.0, 1.0, 0.0]  # R = rotation by 90 deg: task x is world y
    log.F_c[:] = [0.0, 5.0]
    log.F_hat[:] = [1.0, 7.0]
    met = trial_metrics(log, (0.0, 5.0), -0.1, "crank")
    assert met["mean_E_e_tangential"] == pytest.approx(2.0, rel=1e-12)


def test_no_contact_leaves_force_metrics_empty():
    """A free-motion trial has no force error and no E_e."""
    log = TrialLog.allocate(10)
    met = trial_metrics(log, (0.0, 5.0), -0.1, "free_motion")
    assert met["rms_force_error"] is None and met["mean_E_e"] is None


def test_drift_is_the_largest_rise_after_trial_3_over_the_best_trial_before_it():
    """Trial 4 on: each error less the smallest error before it; the largest such rise."""
    assert drift([1.7, 0.16, 0.15, 0.15, 0.16, 0.27]) == pytest.approx(0.12)
    assert drift([1.0, 0.5, 0.4, 0.3, 0.2]) == pytest.approx(-0.1)  # converging: every rise negative
    assert drift([1.0, 0.2, 0.9]) is None  # fewer than 4 trials


def test_steps_touching_below_the_contact_threshold_are_counted_and_have_their_own_error():
    """10 steps with 0 < |F_c| = 0.03 N before the contact are not contact: counted, and the error over
    every step with a force (contact and those 10, where it is 5 - 0.03 N) is beside the contact one."""
    log = synthetic_log()
    log.F_c[190:200, 1] = 0.03
    met = trial_metrics(log, (0.0, 5.0), -0.1, "contact")
    assert met["touching_outside_contact"] == 10
    expected = np.sqrt((100 * 4.0 + 10 * 4.97 ** 2) / 610)
    assert met["rms_force_error_touching"] == pytest.approx(expected, rel=1e-12)
    assert met["rms_force_error"] == pytest.approx(np.sqrt(100 * 4.0 / 600), rel=1e-12)
