"""Iterative IK: gradient, Gauss-Newton, LM; LM against mujoco.minimize."""

from __future__ import annotations

import io

import mujoco
import numpy as np
import pytest
from mujoco import minimize

from labkit import models
from labkit.controllers.iterative_ik import IKParams, solve_ik
from labkit.errors import InvalidInputError
from labkit.robot import Arm, pose_error, site_pose

SIX = [f"joint{i}" for i in range(1, 7)]


def _panda(joints=None):
    m = models.load("panda_position")
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    mujoco.mj_forward(m, d)
    return m, d, Arm(m, joints=joints)


def _fk_target(m, d, arm, q):
    d2 = mujoco.MjData(m)
    d2.qpos[:] = d.qpos
    d2.qpos[arm.qpos_adr] = q
    mujoco.mj_forward(m, d2)
    return site_pose(m, d2, arm.site_id)


def test_lm_matches_mujoco_minimize_least_squares(capsys):
    """Same problem (6 joints, 6-D pose, locally unique solution), same answer."""
    m, d, arm = _panda(SIX)
    q_star = arm.q(d) + np.array([0.3, -0.25, 0.2, 0.35, -0.3, 0.25])
    tp, tq = _fk_target(m, d, arm, q_star)
    ours = solve_ik(arm, d, tp, tq, "lm", IKParams(tol=1e-10, max_iters=200))

    scratch = mujoco.MjData(m)
    scratch.qpos[:] = d.qpos

    def residual(x):
        x = x.reshape(arm.n, -1)
        out = np.empty((6, x.shape[1]))
        for k in range(x.shape[1]):
            scratch.qpos[arm.qpos_adr] = x[:, k]
            mujoco.mj_kinematics(m, scratch)
            pos, quat = site_pose(m, scratch, arm.site_id)
            out[:, k] = pose_error(pos, quat, tp, tq)
        return out

    x, trace = minimize.least_squares(
        arm.q(d), residual, bounds=[arm.joint_range[:, 0], arm.joint_range[:, 1]],
        output=io.StringIO(), max_iter=200,
    )  # fmt: skip
    assert ours.converged and ours.error_norm < 1e-10
    assert np.linalg.norm(residual(x)) < 1e-7
    np.testing.assert_allclose(ours.q, q_star, atol=1e-7)
    np.testing.assert_allclose(ours.q, x, atol=1e-6)
    with capsys.disabled():
        print(
            f"\n  LM iterations: labkit {ours.iterations} ({ours.evaluations} FK evaluations), "
            f"mujoco.minimize {len(trace)} (finite-difference Jacobian)"
        )


def test_gauss_newton_converges_fast_gradient_slowly():
    m, d, arm = _panda()
    q_star = arm.q(d) + np.array([0.2, -0.2, 0.2, 0.3, -0.2, 0.2, 0.1])
    tp, tq = _fk_target(m, d, arm, q_star)
    gn = solve_ik(arm, d, tp, tq, "gauss_newton", IKParams(tol=1e-10))
    gd = solve_ik(arm, d, tp, tq, "gradient", IKParams(tol=1e-10, max_iters=200))
    assert gn.converged and gn.iterations <= 8
    e = np.asarray(gn.history.error_norm)
    # Quadratic convergence: e_{k+1} <= C e_k^2 in the last steps.
    tail = [(a, b) for a, b in zip(e[:-1], e[1:], strict=True) if a < 1e-2 and b > 1e-13]
    assert tail and all(b <= 20 * a**2 for a, b in tail)
    assert not gd.converged and gd.error_norm < gd.history.error_norm[0]
    assert gd.iterations == 200
    # Gradient descent with a small step decreases the error monotonically.
    assert np.all(np.diff(gd.history.error_norm) <= 1e-12)


def test_lm_accept_reject_bookkeeping():
    m, d, arm = _panda()
    q_star = arm.q(d) + np.array([1.0, -0.6, 0.8, 0.9, -1.0, 0.8, 0.6])
    tp, tq = _fk_target(m, d, arm, q_star)
    p = IKParams(lm_lambda=1e-9, lm_factor=10.0, max_iters=100)  # start far too trusting
    r = solve_ik(arm, d, tp, tq, "lm", p)
    h = r.history
    n = r.iterations
    assert len(h.error_norm) == n + 1
    assert len(h.step_norm) == len(h.lam) == len(h.max_step) == len(h.accepted) == n
    assert not all(h.accepted), "this start should produce rejected steps"
    e = np.asarray(h.error_norm)
    for k in range(n):
        if h.accepted[k]:
            assert e[k + 1] < e[k]
        else:
            assert e[k + 1] == e[k]
        if k + 1 < n:
            want = h.lam[k] / 10.0 if h.accepted[k] else h.lam[k] * 10.0
            assert h.lam[k + 1] == pytest.approx(np.clip(want, p.lm_lambda_min, p.lm_lambda_max))
    assert r.converged
    # Rejected trial steps never moved the arm: the speed counts accepted steps only.
    accepted_steps = [s for s, ok in zip(h.max_step, h.accepted, strict=True) if ok]
    assert r.max_joint_velocity == pytest.approx(max(accepted_steps) / p.dt)
    np.testing.assert_allclose(h.max_joint_velocity(0.002), np.asarray(h.max_step) / 0.002)


def test_damping_sweep_near_singularity_trades_speed_for_accuracy():
    """Exercise 6 in miniature: fixed-λ LM towards an unreachable, stretched target."""
    m, d, arm = _panda()
    q_sing = np.array([0.3504, -0.9772, -0.5693, -0.467, 0.0, 3.7525, -0.7567])
    tp, tq = _fk_target(m, d, arm, q_sing)
    rows = []
    for lam in (1e-6, 1e-4, 1e-2, 1.0):
        p = IKParams(lm_lambda=lam, lm_adaptive=False, max_iters=30)
        r = solve_ik(arm, d, tp + [0.0, 0.0, 0.05], tq, "lm", p, q0=q_sing)
        assert np.all(np.isfinite(r.q))
        rows.append((lam, max(r.history.max_step), r.error_norm))
    steps = [s for _, s, _ in rows]
    assert all(b < a for a, b in zip(steps, steps[1:], strict=False))  # more λ, smaller steps
    assert rows[0][1] > 10 * rows[-1][1]


def test_position_only_and_data_untouched():
    m, d, arm = _panda()
    before = (d.qpos.copy(), d.qvel.copy(), d.ctrl.copy(), d.site_xpos.copy())
    tp = d.site_xpos[arm.site_id] + [0.1, 0.05, -0.1]
    for method in ("gauss_newton", "lm"):
        r = solve_ik(arm, d, tp, None, method)
        assert r.converged and r.error.shape == (3,)
        lo, hi = arm.joint_range.T
        assert np.all(r.q >= lo) and np.all(r.q <= hi)
        assert np.allclose(_fk_target(m, d, arm, r.q)[0], tp, atol=1e-5)
    for a, b in zip(before, (d.qpos, d.qvel, d.ctrl, d.site_xpos), strict=True):
        np.testing.assert_array_equal(a, b)


def test_bad_input_raises_and_leaves_data_untouched():
    m, d, arm = _panda()
    pos, quat = site_pose(m, d, arm.site_id)
    before = (d.qpos.copy(), d.qvel.copy(), d.ctrl.copy())
    with pytest.raises(InvalidInputError):
        solve_ik(arm, d, [np.nan, 0, 0], quat)
    with pytest.raises(InvalidInputError):
        solve_ik(arm, d, pos, quat, q0=[np.inf] * arm.n)
    with pytest.raises(InvalidInputError):
        solve_ik(arm, d, pos, quat, method="newton-raphson")
    for kw in (
        {"lm_lambda": 0.0},
        {"lm_lambda": -1e-3},
        {"damping": -1e-6},
        {"step_size": 0.0},
        {"lm_factor": 1.0},
        {"max_iters": 0},
        {"tol": np.nan},
    ):
        with pytest.raises(InvalidInputError):
            IKParams(**kw)
    for a, b in zip(before, (d.qpos, d.qvel, d.ctrl), strict=True):
        np.testing.assert_array_equal(a, b)


def test_lm_stops_when_the_largest_damping_is_rejected():
    """An unreachable target: LM settles at the least-squares optimum and stops.

    Once a step is rejected at ``lm_lambda_max`` no damping can help, so the
    solve ends there instead of spending the iteration budget on rejections.
    """
    m, d, arm = _panda()
    p0, q0 = site_pose(m, d, arm.site_id)
    far = p0 + np.array([3.0, 0.0, 0.0])  # 3 m away: out of the Panda's reach
    p = IKParams(max_iters=500, lm_lambda_max=1e6)
    r = solve_ik(arm, d, far, q0, "lm", p)
    h = r.history
    assert not r.converged
    assert r.iterations < p.max_iters
    assert not h.accepted[-1] and h.lam[-1] == pytest.approx(p.lm_lambda_max)
    # The final iterate is a stationary point of 0.5 |e|^2: J^T e ~ 0.
    d2 = mujoco.MjData(m)
    d2.qpos[:] = r.qpos
    mujoco.mj_forward(m, d2)
    jac = arm.jacobian(d2)
    grad = jac.T @ pose_error(*site_pose(m, d2, arm.site_id), far, q0)
    assert np.linalg.norm(grad) < 1e-3 * np.linalg.norm(jac.T) * r.error_norm + 1e-6
