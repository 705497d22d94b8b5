"""Tests of impedance_learning.core.metrics."""

import numpy as np
import pytest

from impedance_learning.core.metrics import TrialLog, force_error_mask, trial_metrics


def synthetic_log(n=1000):
    log = TrialLog.allocate(n)
    log.X[:, 0] = np.linspace(-0.2, 0.0, n)  # crosses x = -0.1 at step 500
    log.Xd[:] = log.X + np.array([0.003, 0.004])  # |X_d - X| = 5 mm everywhere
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


def test_trial_metrics_values():
    """RMS tracking error 5 mm; RMS force error sqrt(100 * 4 / masked) N; mean E_e over contact."""
    log = synthetic_log()
    met = trial_metrics(log, (0.0, 5.0), -0.1, "contact")
    assert met["rms_tracking_error"] == pytest.approx(0.005) and met["max_tracking_error"] == pytest.approx(0.005)
    n = force_error_mask(log, -0.1).sum()
    assert met["rms_force_error"] == pytest.approx(np.sqrt(100 * 4.0 / n))
    assert met["mean_E_e"] == pytest.approx(0.5) and met["peak_force"] == pytest.approx(7.0)
    assert met["contact_time"] == pytest.approx(0.6)


def test_all_contact_error_counts_the_release():
    """With F_d released (desired 0) the lift-off force of 5 N counts in rms_force_error_all_contact."""
    met = trial_metrics(synthetic_log(), (0.0, 5.0), -0.1, "contact")
    assert met["rms_force_error_all_contact"] > met["rms_force_error"]


def test_task_frame_force_uses_rotation():
    """force_in_task_frame applies R^T per step."""
    log = TrialLog.allocate(1)
    a = 0.3
    log.R[0] = [np.cos(a), -np.sin(a), np.sin(a), np.cos(a)]
    log.F_c[0] = [np.cos(a), np.sin(a)]
    assert np.allclose(log.force_in_task_frame()[0], [1.0, 0.0])


def test_no_contact_leaves_force_metrics_empty():
    """A free-motion trial has no force error and no E_e."""
    log = TrialLog.allocate(10)
    met = trial_metrics(log, (0.0, 5.0), -0.1, "free_motion")
    assert met["rms_force_error"] is None and met["mean_E_e"] is None
