"""Tests of impedance_learning.core.controller and learner (one step at a time, no simulator loop)."""

from types import SimpleNamespace

import numpy as np
import pytest

from impedance_learning.core.controller import Mode
from impedance_learning.core.crank import CrankEnvironmentModel, CrankModelConfig
from impedance_learning.core.errors import InputError
from impedance_learning.core.trajectory import LineTrajectory
from impedance_learning.experiment import roles
from impedance_learning.experiment import scenario as sc

import oracles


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
    """With carry_virtual_trajectory (the iterative variant, off by default), end_motion adds the trial's X_d
    modifications to the virtual trajectory through a moving average."""
    from dataclasses import replace

    ctrl = cell.controller
    ctrl.cfg = replace(ctrl.cfg, carry_virtual_trajectory=True)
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


def _gains(net, k: float):
    """``net`` (the PCN or the VCN) made to output the same diagonal gains k whatever the input, as a trained
    one might: zero weights, and output biases with a_L tanh(b) = (k, 0, 0, k)."""
    params = np.zeros(net.n_params)
    c = net.cfg.sizes[-2]
    biases = net.n_params - 4 * (c + 1) + c + (c + 1) * np.arange(4)  # the last block [W | b], row-major
    params[biases] = np.arctanh(np.array([k, 0.0, 0.0, k]) / net.cfg.output_gain)
    net.set_params(params)
    return net


def _pressing(cell, depth_rate=0.005):
    """A contact motion whose planned X_d descends (the given model then predicts contact below the onset
    point), learned-looking PCN/VCN gains, and the state at the start posture."""
    _gains(cell.controller.pcn, 10.0), _gains(cell.controller.vcn, 15.0)
    X0 = cell.X0
    cell.controller.start_motion(Mode.CONTACT, LineTrajectory(tuple(X0), tuple(X0 - [0.0, depth_rate]), 1.0), 1.0,
                                 key="contact")
    return cell.q, np.zeros(4)


def test_f_d_in_the_world_frame_is_r_f_d_while_the_force_loop_acts_and_zero_otherwise(cell):
    """F_d_world: on the surface with the force loop on, F_d itself (R the identity); with a crank's R, R F_d
    (to 1e-12); in free motion zero."""
    ctrl = cell.controller
    q, qd = _pressing(cell)
    for k in range(120):
        _, s = ctrl.command(q, qd, np.array([0.0, 8.0]), k)
    assert s.force_active and s.R is None and np.linalg.norm(ctrl.F_d) > 0
    assert np.array_equal(ctrl.F_d_world(s), ctrl.F_d)
    c, n = np.cos(0.3), np.sin(0.3)
    R = np.array([[c, -n], [n, c]])
    turned = ctrl.F_d_world(SimpleNamespace(force_active=True, R=R))
    assert np.allclose(turned, [-n * ctrl.F_d[1] + c * ctrl.F_d[0], c * ctrl.F_d[1] + n * ctrl.F_d[0]], rtol=0, atol=1e-12)
    ctrl.start_motion(Mode.TRACK, cell.circle, 4.0)
    _, s = ctrl.command(cell.q, np.zeros(4), np.zeros(2), 0)
    assert not s.force_active and np.array_equal(ctrl.F_d_world(s), np.zeros(2))


def test_eqs_31_32_modify_x_d_on_line_while_the_force_loop_acts(cell):
    """In contact with F_c-hat below F_d (the arm at rest at the onset point: the given model predicts no
    force) the virtual trajectory moves into the surface (-y), a little more every step (the modification
    accumulates) once the onset hold (0.1 s) is over; out of contact X_v is X_d again."""
    ctrl = cell.controller
    q, qd = _pressing(cell)
    F = np.array([0.0, 8.0])
    offsets = []
    for k in range(130):
        _, s = ctrl.command(q, qd, F, k)
        offsets.append((s.Xv - s.Xd)[1])
    assert s.force_active and offsets[99] == 0.0  # (held for 0.1 s after the onset)
    assert offsets[-1] < offsets[115] < 0.0  # growing, into the surface
    _, s = ctrl.command(q, qd, np.zeros(2), 130)  # contact lost: the force loop is off from this step
    assert not s.force_active
    _, s = ctrl.command(q, qd, np.zeros(2), 131)  # and the modification gone from the next
    assert np.array_equal(s.Xv, s.Xd)


def test_nothing_is_carried_from_one_trial_to_the_next_by_default(cell):
    """A second trial starts with X_v = X_d: the modifications of the first stay in it (the paper's
    on-line method "without using past results"); no per-sample offsets are kept."""
    ctrl = cell.controller
    q, qd = _pressing(cell)
    for k in range(130):
        _, s = ctrl.command(q, qd, np.array([0.0, 8.0]), k)
    assert (s.Xv - s.Xd)[1] < 0.0
    ctrl.end_motion()
    _pressing(cell)
    _, s = ctrl.command(q, qd, np.array([0.0, 8.0]), 0)
    assert ctrl.offsets == {} and np.allclose(s.Xv, s.Xd, atol=1e-9)


@pytest.mark.parametrize("block, name", [(0, "X"), (1, "X-dot"), (2, "X-ddot")])
def test_the_sensitivity_includes_the_eins_derivatives_as_finite_differences_give_them(cell, block, name):
    """surface_model_derivatives is -dF_c-hat/d(X, X-dot, X-ddot) of F_c-hat = F_cm + F_cn (eqs. 22-23), the
    EIN's part included: equal to central differences (1e-6 relative) with trained-looking EIN weights."""
    ctrl = cell.controller
    sm = ctrl.surface_model
    rng = np.random.default_rng(4)
    sm.ein.set_params(rng.uniform(-0.5, 0.5, sm.ein.n_params))  # a non-trivial EIN
    X0 = np.asarray(cell.X0)
    sm.X_e, sm.in_contact = X0 + [0.0, 0.004], True  # 4 mm into the surface
    state = [X0, np.array([0.05, -0.02]), np.array([0.3, -0.4])]
    F_c = np.array([0.5, 40.0])
    _, env_in, _ = sm.estimate(F_c, *state)
    got = ctrl.surface_model_derivatives(env_in)[block]
    h = 1e-6
    cols = []
    for e in np.eye(2):
        plus = [v + h * e if i == block else v for i, v in enumerate(state)]
        minus = [v - h * e if i == block else v for i, v in enumerate(state)]
        cols.append(-(sm.estimate(F_c, *plus)[0] - sm.estimate(F_c, *minus)[0]) / (2 * h))
    assert np.allclose(got, np.column_stack(cols), rtol=1e-6, atol=1e-6 * np.abs(got).max()), name


def test_the_crank_starts_from_a_fresh_fcn(cell):
    """fresh_fcn_for_crank: the learner puts the FCN back at its initial weights on the first crank sample,
    once (section 5.2.3); the contact phase's FCN is not kept."""
    from impedance_learning.core.controller import Sample

    learner = cell.learner
    initial = learner.fcn.params.copy()
    learner.fcn.set_params(initial + 0.1)  # as if the contact phase had trained it
    z2, z22 = np.zeros(2), np.zeros((2, 2))
    crank = Sample(Mode.CRANK, 0, z2, z2, np.zeros(8), None, None, None, None, z2, z2, z2, z2, z2, z2, None,
                   z22, z22, z22, True, False)
    learner.learn(crank)
    assert np.array_equal(learner.fcn.params, initial)
    learner.fcn.set_params(initial + 0.2)
    learner.learn(crank)
    assert np.array_equal(learner.fcn.params, initial + 0.2)  # once only



def test_on_the_crank_the_modification_of_x_d_stays_radial_as_the_handle_turns(cell):
    """Eqs. 31-32 on the crank: the accumulated modification of X_d is kept in the task frame, so an offset
    built up along the radius at one handle angle is along the radius at the next (a world-frame offset
    would be tangential a quarter turn later)."""
    from impedance_learning.core.trajectory import CircleTrajectory

    ctrl = cell.controller
    _gains(ctrl.pcn, 10.0), _gains(ctrl.vcn, 15.0)
    center, radius = np.array([0.2, 0.0]), 0.2
    cm = CrankEnvironmentModel(center, radius, 0.066, 0.0, CrankModelConfig().grasp(), ctrl.surface_model.ein,
                               ctrl.dt)
    cm.ein.set_params(np.zeros(cm.ein.n_params))
    ctrl.crank_model = cm
    ctrl.start_motion(Mode.CRANK, CircleTrajectory(tuple(center), radius, np.pi, 8.0), 8.0, key="crank")
    q_guess = np.array([1.2, 0.6, 0.6, 0.6])
    angles = (np.pi, np.pi / 2)  # handle at (0, 0), then a quarter turn back at (0.2, 0.2)
    for i, phi in enumerate(angles):
        X = center + radius * np.array([np.cos(phi), np.sin(phi)])
        q = ctrl.model.inverse_kinematics(X, q_guess)
        for k in range(20 * i, 20 * i + 20):
            _, s = ctrl.command(q, np.zeros(4), np.zeros(2), k)  # no force: F_c-hat below F_d
        offset = s.Xv - s.Xd
        radial = (center - X) / radius
        assert np.linalg.norm(offset) > 1e-9
        assert abs(radial[0] * offset[1] - radial[1] * offset[0]) < 1e-6 * np.linalg.norm(offset), phi


SAMPLE_ARRAYS = ("dX", "dXdot", "pv_inputs", "f_inputs", "force_error", "S", "env_inputs", "F_hat", "X", "Xdot", "Xd",
                 "Xv", "R", "O_p", "O_v", "O_f")
SAMPLE_SCALARS = ("in_contact", "force_active", "E_e", "E_e_initial")


@pytest.mark.parametrize("change", [{}, {"force_loop_gate": False}, {"sensitivity_with_ein": False},
                                    {"modify_stiff_axes_only": False}, {"carry_virtual_trajectory": True},
                                    {"crank": CrankModelConfig(one_step=True, diagonal=True, adapt_all=False)},
                                    {"clamp": False}])
def test_the_compiled_step_equals_the_oracle_step(change):
    """step_kernel.impedance_step (TRACK, then CONTACT with onsets, the onset hold, the force loop, then CRANK
    in its task frame) against the oracles' step (test/oracles.py: the equations again in numpy) on the same
    states, both learning from their own
    samples each step (so the networks' cached activations are used as the learners find them): torque,
    every sample array (the crank's cache too), the safety check's counts, the virtual trajectory, the
    contact state and the grasp equal to 1e-10 of each one's scale at every step, the flags exactly. The
    crank as printed (eq. 46 integrated, K_c, B_c full and every entry adapted), and (``crank``) as the
    one-step predictor with diagonal K_c, B_c adapted where coupled; (``clamp``) eq. 22 without its clamp."""
    from dataclasses import replace

    change = dict(change)
    crank_cfg = change.pop("crank", CrankModelConfig())
    clamp = change.pop("clamp", True)
    s = sc.load("smoke")
    cells = []
    for oracle in (False, True):
        side = roles.build_controller_side(s)
        ctrl = side.controller
        if oracle:
            ctrl.__class__ = oracles.PythonController
        ctrl.cfg = replace(ctrl.cfg, **change)
        ctrl.surface_model.env = replace(ctrl.surface_model.env, clamp=clamp)
        nets = side.networks()
        env_learner = roles.build_env_learner(s, nets)
        X_rest = ctrl.model.position(ctrl.q_rest)
        env_learner.grasp = crank_cfg.grasp()
        ctrl.crank_model = CrankEnvironmentModel(X_rest + [0.02, 0.2], 0.2, 0.066, 0.01, env_learner.grasp,
                                                 side.ein_crank, ctrl.dt, crank_cfg.one_step)
        cells.append((ctrl, roles.build_learner(s, nets), env_learner))
    assert type(cells[1][0]) is oracles.PythonController and type(cells[0][0]) is not oracles.PythonController
    q0 = cells[0][0].q_rest.copy()
    X0 = cells[0][0].model.position(q0)
    rng = np.random.default_rng(7)
    plan = [(Mode.TRACK, cells[0][0].dt * 300, lambda k: np.zeros(2))]
    plan.append((Mode.CONTACT, cells[0][0].dt * 400,  # contact from step 20 to 330, lost for 5 steps at 150
                 lambda k: np.array([0.3, 6.0]) + rng.normal(0.0, 0.5, 2) if 20 <= k < 330 and not 150 <= k < 155
                 else np.zeros(2)))
    plan.append((Mode.CRANK, cells[0][0].dt * 300, lambda k: rng.normal(0.0, 3.0, 2)))
    worst = 0.0
    for mode, duration, force in plan:
        traj = LineTrajectory(tuple(X0), tuple(X0 + [0.01, -0.004]), duration)
        for ctrl, _, _ in cells:
            ctrl.start_motion(mode, traj, duration, key=mode.value)
        for k in range(int(round(duration / cells[0][0].dt))):
            q = q0 + rng.normal(0.0, 0.01, 4)
            qd, F = rng.normal(0.0, 0.1, 4), force(k)
            out = [ctrl.command(q, qd, F, k) for ctrl, _, _ in cells]
            (tau_a, a), (tau_b, b) = out
            pairs = [(tau_a, tau_b)] + [(getattr(a, f), getattr(b, f)) for f in SAMPLE_ARRAYS]
            parts = (a.env_part, b.env_part) if isinstance(a.env_part, tuple) else ((a.env_part,), (b.env_part,))
            assert len(parts[0]) == len(parts[1])  # the surface's F_cm, or the crank's cache
            pairs += list(zip(*parts))
            pairs += [(cells[0][0].virtual, cells[1][0].virtual)]
            for x, y in pairs:
                assert (x is None) == (y is None)
                if x is not None:
                    d = np.max(np.abs(np.asarray(x) - y)) / max(np.max(np.abs(y)), 1e-9)
                    worst = max(worst, d)
                    assert d <= 1e-10, (mode, k)
            assert all(getattr(a, f) == pytest.approx(getattr(b, f), rel=1e-10, abs=1e-15) for f in SAMPLE_SCALARS)
            assert (a.in_contact, a.force_active) == (b.in_contact, b.force_active)
            for ctrl, learner, env_learner in cells:
                sample = out[0][1] if ctrl is cells[0][0] else out[1][1]
                learner.learn(sample)
                env_learner.learn(sample)
        for ctrl, _, _ in cells:
            ctrl.end_motion()
    a, b = cells[0][0], cells[1][0]
    assert a.impedance_checks == b.impedance_checks
    for field in ("in_contact", "has_X_e", "onsets", "steps"):
        assert a.surface_model.contact_state[field] == b.surface_model.contact_state[field], field
    assert np.allclose(a.surface_model.contact_state["X_e"], b.surface_model.contact_state["X_e"], rtol=0, atol=1e-12)
    assert np.allclose(a.crank_model.grasp.params, b.crank_model.grasp.params, rtol=1e-10, atol=0)
    assert a.surface_model.onsets == 2 and a.impedance_checks["shifted"] > 0
    print(f"largest relative difference {worst:.1e}")


def test_a_state_of_the_wrong_size_is_refused_before_the_compiled_step(cell):
    """Three joint positions for a four-joint arm: InputError (the kernel reads without bounds checks)."""
    cell.controller.start_motion(Mode.TRACK, cell.circle, 4.0)
    with pytest.raises(InputError, match="expected 4 joint positions"):
        cell.controller.command(cell.q[:3], np.zeros(3), np.zeros(2), 0)


def test_the_push_follows_the_direction_of_motion_low_passed():
    """push_direction (deviation 6): from the first direction, a turn of X-dot by 90 deg is followed first
    order: after one step by dt / (tau + dt) of it, after 5 tau to within 1 % (1e-12 on the first step)."""
    from impedance_learning.core.controller import push_direction

    ex, ey, dt, tau = np.array([1.0, 0.0]), np.array([0.0, 1.0]), 1e-3, 0.1
    d = push_direction(ex, None, dt, tau)
    assert np.allclose(d, ex, atol=0.0)
    d = push_direction(ey, d, dt, tau)
    assert d == pytest.approx([1.0 - dt / (tau + dt), dt / (tau + dt)], abs=1e-12)
    for _ in range(int(5 * tau / dt)):
        d = push_direction(ey, d, dt, tau)
    assert np.degrees(np.arctan2(d[0], d[1])) < 0.01 * 90.0
