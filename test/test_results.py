"""cell/results.py: the claims measured from a run's trials."""

import pytest

from impedance_learning.cell.results import measure


def _trial(phase, k, force, impedance=None, **extra):
    imp = impedance or [1, 0, 0, 1] * 2 + [0.01, 0.0, 0.02, 1.0]
    return dict(phase=phase, trial=k, rms_force_error=force, impedance=imp, **extra)


def test_a_crank_run_gets_its_drift_and_m_inv_claims():
    """The crank trials' radial force errors give crank_drift (met at most 0.1 N) and trial 10's M^-1 gives
    crank_Minv22 ((2,2) over the largest other element, met above 10)."""
    errors = [1.7, 0.17, 0.16, 0.16, 0.16, 0.17, 0.19, 0.21, 0.23, 0.27]
    run = {"trials": [_trial("crank", k, e) for k, e in enumerate(errors, start=1)]}
    got = measure(run)
    assert got["crank_drift"][0] == pytest.approx(0.11) and got["crank_drift"][1] is False
    assert got["crank_Minv22"] == (pytest.approx(50.0), True)
    assert got["crank_force_last"][1] is True  # 0.27 <= 0.5 and <= 1.7 / 3


def test_the_contact_claim_is_the_error_outside_switch_and_lift_off():
    """contact_force_claimed is trial 10's rms_force_error_outside_switch_liftoff against 0.5 N; the
    all-contact figure beside it is not a target."""
    run = {"trials": [_trial("contact", k, 2.0, rms_force_error_outside_switch_liftoff=v)
                      for k, v in ((1, 3.0), (2, 0.4))]}
    got = measure(run)
    assert got["contact_force_claimed"] == (0.4, True) and got["contact_force_last"] == (2.0, None)
