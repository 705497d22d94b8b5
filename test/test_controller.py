"""Tests of impedance_learning.core.controller and learner (one step at a time, no simulator loop)."""

from types import SimpleNamespace

import numpy as np
import pytest

from impedance_learning.core.controller import Mode
from impedance_learning.core.errors import InputError
from impedance_learning.core.trajectory import LineTrajectory
from impedance_learning.experiment import roles
from impedance_learning.experiment import scenario as sc


@pytest.fixture()
def cell():
    """The smoke scenario's controller, at the start posture, and a learner on the same networks."""
    s = sc.load("smoke")
    side = roles.build_controller_side(s)
    ctrl = side.controller
    return SimpleNamespace(controller=ctrl, learner=roles.build_learner(s, side.networks()), circle=s.circle,
                           model=ctrl.model, q=ctrl.q_rest.copy(), X0=ctrl.model.position(ctrl.q_rest))


def test_command_rejects_non_finite_state(cell):
    """NaN in the joint state raises InputError and leaves the controller usable."""
    cell.controller.start_motion(Mode.TRACK, cell.circle, 4.0)
    q = cell.q.copy()
    with pytest.raises(InputError):
        cell.controller.command(np.array([np.nan, 0, 0, 0]), np.zeros(4), np.zeros(2), 0)
    tau, _ = cell.controller.command(q, np.zeros(4), np.zeros(2), 0)
    assert np.all(np.isfinite(tau))


def test_free_motion_sample_has_no_force_loop(cell):
    """In TRACK mode the sample carries no force error and the FCN output is zero."""
    cell.controller.start_motion(Mode.TRACK, cell.circle, 4.0)
    _, s = cell.controller.command(cell.q, np.zeros(4), np.zeros(2), 10)
    assert s.force_error is None and not s.force_active and np.all(s.O_f == 0)


def test_tracking_learning_grows_diagonal_gains(cell):
    """One learner step on a sample with a position error raises the PCN diagonal."""
    ctrl, learner = cell.controller, cell.learner
    X0 = cell.X0
    ctrl.start_motion(Mode.TRACK, LineTrajectory(tuple(X0 + [0.02, -0.02]), tuple(X0 + [0.02, -0.02]), 1.0), 1.0)
    _, s = ctrl.command(cell.q, np.zeros(4), np.zeros(2), 0)
    before = s.O_p.copy()
    for _ in range(50):
        learner.learn(s)
    _, s2 = ctrl.command(cell.q, np.zeros(4), np.zeros(2), 0)
    assert s2.O_p[0, 0] > before[0, 0] and s2.O_p[1, 1] > before[1, 1]


def test_end_motion_keeps_smoothed_modification(cell):
    """end_motion adds the trial's X_d modifications to the virtual trajectory through a moving average."""
    ctrl = cell.controller
    ctrl.start_motion(Mode.CONTACT, cell.circle, 1.0, key="k")
    ctrl._pending[500, 1] = 1.0
    ctrl.end_motion()
    offs = ctrl.offsets["k"][:, 1]
    assert offs.sum() == pytest.approx(1.0) and offs.max() < 0.1 and offs[500] == offs.max()


def test_push_mode_pushes_with_the_configured_force(cell):
    """At rest, PUSH applies tau = J^T F_push + compensation (the x-y force is F_push)."""
    ctrl = cell.controller
    ctrl.start_motion(Mode.PUSH, None, 1.0)
    q = cell.q.copy()
    tau, _ = ctrl.command(q, np.zeros(4), np.zeros(2), 0)
    J = cell.model.tool_jacobian(q)
    F = np.linalg.lstsq(J.T, tau, rcond=None)[0]
    assert np.allclose(F, [5.0, -5.0], atol=1e-6)


def test_non_finite_network_weights_never_reach_the_torque(cell):
    """PCN weights that became NaN (set_params refuses them, so written in place, as a diverged learning
    step would): the controller renders the last finite gains instead (counted), and the torque stays
    finite."""
    ctrl = cell.controller
    ctrl.start_motion(Mode.TRACK, cell.circle, 4.0)
    tau0, s0 = ctrl.command(cell.q, np.zeros(4), np.zeros(2), 0)
    ctrl.pcn.params[:] = np.nan
    ctrl.pcn._last_x = None
    tau, s = ctrl.command(cell.q, np.zeros(4), np.zeros(2), 1)
    assert np.all(np.isfinite(tau)) and ctrl.impedance_checks["fallback"] == 1
    assert np.array_equal(s.O_p, s0.O_p)
