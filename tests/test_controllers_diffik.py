"""Differential IK: damped least squares against closed forms, and on the Panda."""

from __future__ import annotations

import functools

import mujoco
import numpy as np
import pytest
from conftest import needs_menagerie_panda

from labkit import models
from labkit.controllers import (
    DiffIKParams,
    adaptive_damping,
    damped_pinv,
    damped_pinv_left,
    damped_pinv_right,
    diffik,
    dls_velocity,
    nullspace_projector,
)
from labkit.errors import InvalidInputError
from labkit.robot import Arm, Command, site_pose

# Models are read-only here: compile each once per module (Menagerie meshes are slow).
_load = functools.lru_cache(maxsize=None)(models.load)

RNG = np.random.default_rng(7)


def _jac_with_singular_values(sigmas, m=6, n=7, seed=0):
    """J = U diag(σ) Vᵀ with random orthonormal U (m x m), V (n x n)."""
    rng = np.random.default_rng(seed)
    u, _ = np.linalg.qr(rng.normal(size=(m, m)))
    v, _ = np.linalg.qr(rng.normal(size=(n, n)))
    s = np.zeros((m, n))
    s[: len(sigmas), : len(sigmas)] = np.diag(sigmas)
    return u @ s @ v.T, u, v


# ---------------------------------------------------------------- closed forms


@pytest.mark.parametrize("shape", [(6, 7), (3, 7), (7, 6), (6, 6)])
@pytest.mark.parametrize("lam2", [1e-4, 1e-2, 1.0])
def test_push_through_identity(shape, lam2):
    j = RNG.normal(size=shape)
    left = damped_pinv_left(j, lam2)
    right = damped_pinv_right(j, lam2)
    # Independent reference: the formulas with explicit inverses.
    ref_l = np.linalg.inv(j.T @ j + lam2 * np.eye(shape[1])) @ j.T
    ref_r = j.T @ np.linalg.inv(j @ j.T + lam2 * np.eye(shape[0]))
    np.testing.assert_allclose(left, ref_l, atol=1e-10)
    np.testing.assert_allclose(right, ref_r, atol=1e-10)
    np.testing.assert_allclose(left, right, atol=1e-10)
    np.testing.assert_allclose(damped_pinv(j, lam2), right, atol=1e-10)


def test_damped_inverse_svd_form():
    sig = np.array([2.0, 1.0, 0.5, 0.1, 1e-3, 1e-6])
    j, u, v = _jac_with_singular_values(sig)
    for lam2 in (1e-6, 1e-4, 1e-2):
        filt = sig / (sig**2 + lam2)
        ref = v[:, :6] @ np.diag(filt) @ u.T
        np.testing.assert_allclose(damped_pinv(j, lam2), ref, atol=1e-8 * filt.max())
    # λ = 0 recovers the Moore-Penrose inverse for a full-rank J.
    j2 = RNG.normal(size=(6, 7))
    np.testing.assert_allclose(damped_pinv(j2, 0.0), np.linalg.pinv(j2), atol=1e-10)


def test_joint_speed_bounded_with_damping_and_blows_up_without():
    lam2 = 1e-4  # λ = 0.01: speed per unit twist bounded by 1/(2λ) = 50
    speeds_damped, speeds_undamped = [], []
    for s in (1e-1, 1e-3, 1e-5, 1e-6, 1e-9):
        sig = np.array([1.5, 1.2, 1.0, 0.8, 0.5, s])
        j, u, _ = _jac_with_singular_values(sig)
        twist = u[:, -1]  # ask for motion exactly along the vanishing direction
        dq, info = dls_velocity(j, twist, damping=lam2)
        assert info.sigma_min == pytest.approx(s, rel=1e-5, abs=1e-12)
        assert info.condition == pytest.approx(1.5 / s, rel=1e-4)
        assert np.linalg.norm(dq) <= 1.0 / (2.0 * np.sqrt(lam2)) + 1e-9
        assert np.linalg.norm(dq) == pytest.approx(s / (s**2 + lam2), rel=1e-5)
        speeds_damped.append(info.max_joint_speed)
        if s >= 1e-6:  # σ² must stay above rounding for the undamped solve
            dq0, info0 = dls_velocity(j, twist, damping=0.0)
            assert np.linalg.norm(dq0) == pytest.approx(1.0 / s, rel=1e-4)
            speeds_undamped.append(info0.max_joint_speed)
    assert speeds_damped[-1] < 1e-3  # suppressed, not amplified, as σ -> 0
    assert speeds_undamped[-1] > 1e5  # the undamped inverse explodes (1/σ)
    assert all(b > a for a, b in zip(speeds_undamped, speeds_undamped[1:], strict=False))


def test_adaptive_damping_formula_and_effect():
    eps, base, top = 0.05, 1e-4, 0.04
    assert adaptive_damping(0.0, base, top, eps) == pytest.approx(base + top)
    assert adaptive_damping(eps / 2, base, top, eps) == pytest.approx(base + top * 0.75)
    assert adaptive_damping(eps, base, top, eps) == base
    assert adaptive_damping(1.0, base, top, eps) == base
    sig = np.array([1.5, 1.2, 1.0, 0.8, 0.5, 0.02])
    j, u, _ = _jac_with_singular_values(sig)
    fixed, fi = dls_velocity(j, u[:, -1], damping=base)
    adapt, ai = dls_velocity(j, u[:, -1], damping=base, damping_max=top, sigma_threshold=eps)
    assert ai.damping == pytest.approx(base + top * (1 - (0.02 / eps) ** 2))
    assert ai.near_singular and fi.near_singular
    assert np.linalg.norm(adapt) < 0.1 * np.linalg.norm(fixed)
    # A well-conditioned J is untouched.
    j2, u2, _ = _jac_with_singular_values(np.ones(6))
    a, _ = dls_velocity(j2, u2[:, 0], damping=base, damping_max=top, sigma_threshold=eps)
    b, _ = dls_velocity(j2, u2[:, 0], damping=base)
    np.testing.assert_allclose(a, b)


def test_speed_limit_rescales_uniformly():
    j = RNG.normal(size=(6, 7))
    twist = 10 * RNG.normal(size=6)
    free, fi = dls_velocity(j, twist, damping=1e-4)
    lim, li = dls_velocity(j, twist, damping=1e-4, max_joint_speed=0.785)
    assert fi.max_joint_speed > 0.785 and not fi.scaled
    assert li.scaled and li.max_joint_speed == pytest.approx(0.785)
    np.testing.assert_allclose(lim, free * 0.785 / np.abs(free).max())


def test_nullspace_projector_leaves_task_unchanged():
    for shape in [(6, 7), (3, 7)]:
        j = RNG.normal(size=shape)
        v = RNG.normal(size=shape[1])
        p = nullspace_projector(j)
        np.testing.assert_allclose(j @ p @ v, 0.0, atol=1e-12)
        np.testing.assert_allclose(p @ p, p, atol=1e-12)  # a projector
        assert np.linalg.matrix_rank(p, tol=1e-8) == shape[1] - shape[0]
    j = RNG.normal(size=(6, 7))
    tw = RNG.normal(size=6)
    base, _ = dls_velocity(j, tw, damping=1e-4)
    withn, _ = dls_velocity(j, tw, damping=1e-4, nullspace_velocity=RNG.normal(size=7))
    assert np.linalg.norm(withn - base) > 1e-3
    np.testing.assert_allclose(j @ withn, j @ base, atol=1e-12)


# ---------------------------------------------------------------- models

POSITION_PANDAS = [
    "panda_position",
    pytest.param("menagerie:franka_emika_panda", marks=needs_menagerie_panda),
]


def _setup(name, gravcomp=True):
    m = _load(name, gravcomp=gravcomp)
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    mujoco.mj_forward(m, d)
    return m, d, Arm(m)


@pytest.mark.parametrize("name", POSITION_PANDAS)
def test_nullspace_through_controller(name):
    m, d, arm = _setup(name)
    d.qpos[arm.qpos_adr] += 0.3  # away from the posture so the posture term acts
    mujoco.mj_forward(m, d)
    pos, quat = site_pose(m, d, arm.site_id)
    target = pos + [0.05, 0.0, -0.05]
    plain = diffik(arm, d, target, quat, DiffIKParams(max_joint_speed=None))
    withn = diffik(arm, d, target, quat, DiffIKParams.mjctrl_nullspace(max_joint_speed=None))
    jac = arm.jacobian(d)
    assert np.linalg.norm(withn.qdot - plain.qdot) > 0.1
    np.testing.assert_allclose(jac @ withn.qdot, jac @ plain.qdot, atol=1e-9)


def _static_error(m, d, arm):
    pos, quat = site_pose(m, d, arm.site_id)
    target = pos + np.array([0.08, -0.06, -0.05])
    for _ in range(1500):  # 3 s
        r = diffik(arm, d, target, quat)
        arm.apply(d, r.command, r.kind)
        mujoco.mj_step(m, d)
    mujoco.mj_forward(m, d)
    assert r.kind is Command.POSITION
    return np.linalg.norm(site_pose(m, d, arm.site_id)[0] - target), r


@pytest.mark.parametrize("name", POSITION_PANDAS)
def test_static_target_steady_error_below_2mm(name):
    err, r = _static_error(*_setup(name, gravcomp=True))
    assert err < 2e-3
    assert np.linalg.norm(r.error[3:]) < 1e-2


@needs_menagerie_panda
def test_static_error_without_gravity_compensation():
    """The servos sag ~9 mm without gravcomp (mjctrl's silent no-op)."""
    err, _ = _static_error(*_setup("menagerie:franka_emika_panda", gravcomp=False))
    assert err > 5e-3


def _track_circle(m, d, arm, params, seconds=3.0):
    centre, quat = site_pose(m, d, arm.site_id)
    dt = m.opt.timestep
    errs, frozen = [], []
    start = centre + [0.1, 0.0, 0.0]
    for k in range(int(seconds / dt)):
        t = k * dt
        target = centre + 0.1 * np.array([np.cos(np.pi * t), np.sin(np.pi * t), 0.0])
        r = diffik(arm, d, target, quat, params)
        arm.apply(d, r.command, r.kind)
        mujoco.mj_step(m, d)
        if t > 1.0:
            errs.append(np.linalg.norm(r.error[:3]))
            frozen.append(np.linalg.norm(target - start))
    return np.array(errs), np.array(frozen)


@pytest.mark.parametrize("name", POSITION_PANDAS)
def test_tracks_moving_circle(name):
    """mjctrl's demo target: a 0.1 m circle at 0.5 Hz (0.31 m/s)."""
    m, d, arm = _setup(name, gravcomp=True)
    errs, frozen = _track_circle(m, d, arm, DiffIKParams(max_joint_speed=None))
    # The position servos (kv/kp = 0.1 s) lag by ~ 0.31 m/s * 0.1 s = 3 cm; a
    # pure phase lag, so the error is nearly constant. An arm that did not
    # move would be ~0.13 m off on average.
    assert np.mean(errs) < 0.04
    assert np.std(errs) < 0.1 * np.mean(errs)
    assert np.mean(errs) < 0.4 * np.mean(frozen)
    # With mjctrl's 0.785 rad/s limit the arm saturates on this circle but
    # stays on it within a bounded lag.
    mujoco.mj_resetDataKeyframe(m, d, 0)
    mujoco.mj_forward(m, d)
    errs, _ = _track_circle(m, d, arm, DiffIKParams())
    assert np.max(errs) < 0.1


def test_position_targets_with_free_joint():
    """nq != nv: targets must go through jnt_qposadr and mj_integratePos."""
    xml = """
    <mujoco><compiler angle="radian"/><worldbody>
      <body name="box" pos="0 0 1"><freejoint/><geom type="box" size=".1 .1 .1"/></body>
      <body name="l1"><joint name="a" axis="0 0 1" range="-1 1"/>
        <geom type="capsule" fromto="0 0 0 .3 0 0" size=".02"/>
        <body name="l2" pos=".3 0 0"><joint name="b" axis="0 1 0" range="-0.5 0.5"/>
          <geom type="capsule" fromto="0 0 0 .3 0 0" size=".02"/>
          <site name="tip" pos=".3 0 0"/></body></body>
    </worldbody>
    <actuator><position joint="a" kp="100"/><position joint="b" kp="100"/></actuator>
    </mujoco>"""
    m = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(m)
    d.qpos[7:9] = [0.2, 0.4]
    d.qvel[:6] = 1.0  # the free body moves; targets must ignore it
    mujoco.mj_forward(m, d)
    arm = Arm(m, site="tip")
    assert m.nq == 9 and m.nv == 8
    before = (d.qpos.copy(), d.qvel.copy(), d.ctrl.copy())
    q = arm.integrated(d.qpos, [0.5, 0.5], 0.1, clip=True)
    np.testing.assert_allclose(q, [0.25, 0.45])
    q = arm.integrated(d.qpos, [0.5, 5.0], 0.1, clip=True)  # b would pass its limit
    np.testing.assert_allclose(q, [0.25, 0.5])
    for a, b in zip(before, (d.qpos, d.qvel, d.ctrl), strict=True):
        np.testing.assert_array_equal(a, b)
    r = diffik(arm, d, d.site_xpos[0] + [0.0, 0.05, 0.0], params=DiffIKParams(max_joint_speed=None))
    assert r.error.shape == (3,) and np.all(np.isfinite(r.command))


# ---------------------------------------------------------------- bad input


def test_bad_input_raises_and_leaves_data_untouched():
    m, d, arm = _setup("panda_position")
    pos, quat = site_pose(m, d, arm.site_id)
    before = (d.qpos.copy(), d.qvel.copy(), d.ctrl.copy())
    for bad in ([np.nan, 0, 0], [np.inf, 0, 0], [0, 0]):
        with pytest.raises(InvalidInputError):
            diffik(arm, d, bad, quat)
    with pytest.raises(InvalidInputError):
        diffik(arm, d, pos, [np.nan, 1, 0, 0])
    with pytest.raises(InvalidInputError):
        diffik(arm, d, pos, [0, 0, 0, 0])
    for kw in (
        {"damping": 0.0},
        {"damping": -1e-4},
        {"damping": np.nan},
        {"integration_dt": 0},
        {"max_joint_speed": -1},
        {"nullspace_gain": -1.0},
        {"output": "torque"},
        {"output": "joint angles"},
    ):
        with pytest.raises(InvalidInputError):
            DiffIKParams(**kw)
    with pytest.raises(InvalidInputError):  # a 3-joint gain vector for a 7-joint arm
        diffik(arm, d, pos, quat, DiffIKParams(nullspace_gain=[1.0, 2.0, 3.0]))
    with pytest.raises(InvalidInputError):
        arm.integrated(d.qpos, np.full(7, np.nan), 0.1)
    for a, b in zip(before, (d.qpos, d.qvel, d.ctrl), strict=True):
        np.testing.assert_array_equal(a, b)


def test_singular_configuration_stays_finite_and_says_so():
    m, d, arm = _setup("panda_position")
    # A singular configuration inside the joint ranges, found by minimising
    # the smallest singular value of the 6 x 7 Jacobian (sigma_min ~ 3e-7).
    d.qpos[arm.qpos_adr] = [0.3504, -0.9772, -0.5693, -0.467, 0.0, 3.7525, -0.7567]
    mujoco.mj_forward(m, d)
    pos, quat = site_pose(m, d, arm.site_id)
    target = pos + [0.3, 0.2, 0.4]  # out of reach, pulling along singular directions
    tilt = np.array([np.cos(0.4), np.sin(0.4), 0.0, 0.0])
    r = diffik(arm, d, target, tilt, DiffIKParams(max_joint_speed=None))
    assert r.info.near_singular and r.condition > 1e3 and r.sigma_min < 1e-3
    assert np.all(np.isfinite(r.qdot)) and np.all(np.isfinite(r.command))
    bound = np.linalg.norm(r.twist) / (2 * np.sqrt(r.info.damping))
    assert np.linalg.norm(r.qdot) <= bound
    limited = diffik(arm, d, target, tilt)
    assert limited.info.scaled and limited.max_joint_speed == pytest.approx(0.785)
    lo, hi = arm.joint_range.T
    assert np.all(limited.command >= lo) and np.all(limited.command <= hi)
    adaptive = diffik(arm, d, target, tilt, DiffIKParams(max_joint_speed=None, damping_max=0.05))
    assert adaptive.info.damping > r.info.damping
    assert adaptive.info.max_joint_speed_raw < r.info.max_joint_speed_raw


def test_velocity_output_and_actuator_check():
    from labkit.errors import ActuatorError

    m, d, arm = _setup("panda_position")
    pos, quat = site_pose(m, d, arm.site_id)
    r = diffik(arm, d, pos + [0.05, 0.0, 0.0], quat, DiffIKParams(output="velocity"))
    assert r.kind is Command.VELOCITY
    np.testing.assert_array_equal(r.command, r.qdot)
    # q_target is still q + qdot * integration_dt (no joint near a limit here).
    np.testing.assert_allclose(r.q_target, arm.q(d) + 0.1 * r.qdot)
    with pytest.raises(ActuatorError):  # velocity commands do not fit position servos
        arm.apply(d, r.command, r.kind)


def test_undamped_step_at_an_exact_singularity_is_the_pseudoinverse():
    """λ = 0 on a rank-deficient J: the Moore-Penrose step, not a LinAlgError."""
    sig = np.array([1.5, 1.2, 1.0, 0.8, 0.5, 0.0])
    j, u, _ = _jac_with_singular_values(sig)
    twist = RNG.normal(size=6)
    dq, info = dls_velocity(j, twist, damping=0.0)
    assert info.sigma_min < 1e-12 and info.condition > 1e12
    np.testing.assert_allclose(dq, np.linalg.pinv(j, rcond=1e-10) @ twist, atol=1e-10)
    # Damped or not, the same SVD also serves the nullspace term.
    vn = RNG.normal(size=7)
    dqn, _ = dls_velocity(j, twist, damping=0.0, nullspace_velocity=vn)
    np.testing.assert_allclose(j @ dqn, j @ dq, atol=1e-12)


# ---------------------------------------------------------------- mjctrl's two lines


def _mjctrl_nullspace_step(model, data, arm, target_pos, target_quat, q0):
    """mjctrl's ``diffik_nullspace.py`` control step, written inline as it writes it.

    Independent of labkit's law: plain MuJoCo and NumPy, the script's
    constants (Kpos = Kori = 0.95, integration_dt = 0.1, λ² = 1e-4,
    Kn = [10]*4 + [5]*3, max_angvel = 0.785). The only change: the Jacobian's
    columns and qpos are indexed through the arm's dofs (the script assumes
    nq == nv == 7; the Menagerie Panda has two finger joints more).
    """
    dof_ids = arm.dof_adr
    integration_dt, damping, max_angvel = 0.1, 1e-4, 0.785
    Kpos, Kori = 0.95, 0.95
    Kn = np.asarray([10.0, 10.0, 10.0, 10.0, 5.0, 5.0, 5.0])
    diag = damping * np.eye(6)
    eye = np.eye(len(dof_ids))
    twist = np.zeros(6)
    site_quat, site_quat_conj, error_quat = np.zeros(4), np.zeros(4), np.zeros(4)
    jac = np.zeros((6, model.nv))

    dx = target_pos - data.site_xpos[arm.site_id]
    twist[:3] = Kpos * dx / integration_dt
    mujoco.mju_mat2Quat(site_quat, data.site_xmat[arm.site_id])
    mujoco.mju_negQuat(site_quat_conj, site_quat)
    mujoco.mju_mulQuat(error_quat, target_quat, site_quat_conj)
    mujoco.mju_quat2Vel(twist[3:], error_quat, 1.0)
    twist[3:] *= Kori / integration_dt
    mujoco.mj_jacSite(model, data, jac[:3], jac[3:], arm.site_id)
    jac = jac[:, dof_ids]
    # The two lines: damped least squares, then the nullspace posture term.
    dq = jac.T @ np.linalg.solve(jac @ jac.T + diag, twist)
    dq += (eye - np.linalg.pinv(jac) @ jac) @ (Kn * (q0 - data.qpos[arm.qpos_adr]))
    dq_abs_max = np.abs(dq).max()
    if dq_abs_max > max_angvel:
        dq *= max_angvel / dq_abs_max
    return dq


@needs_menagerie_panda
def test_diffik_equals_mjctrl_inline_law_on_menagerie_panda():
    """The library's law and mjctrl's two lines agree to 1e-12 on random Panda states."""
    m, d, arm = _setup("menagerie:franka_emika_panda")
    rng = np.random.default_rng(3)
    home = d.qpos.copy()
    q0 = arm.q(d)
    params = DiffIKParams.mjctrl_nullspace(posture=q0, output="velocity")
    for _ in range(20):
        d.qpos[:] = home
        d.qpos[arm.qpos_adr] += rng.normal(0.0, 0.3, arm.n)
        mujoco.mj_forward(m, d)
        pos, quat = site_pose(m, d, arm.site_id)
        target = pos + rng.normal(0.0, 0.1, 3)
        tq = quat + rng.normal(0.0, 0.1, 4)
        tq /= np.linalg.norm(tq)
        want = _mjctrl_nullspace_step(m, d, arm, target, tq, q0)
        got = diffik(arm, d, target, tq, params)
        np.testing.assert_allclose(got.qdot, want, rtol=0, atol=1e-12)
        # Plain diffik (no nullspace term, no speed limit): mjctrl's one line.
        plain = diffik(arm, d, target, tq, DiffIKParams(max_joint_speed=None))
        J = np.zeros((6, m.nv))
        mujoco.mj_jacSite(m, d, J[:3], J[3:], arm.site_id)
        J = J[:, arm.dof_adr]
        ref = J.T @ np.linalg.solve(J @ J.T + 1e-4 * np.eye(6), plain.twist)
        np.testing.assert_allclose(plain.qdot, ref, rtol=0, atol=1e-12)


def test_diagnostics_are_computed_only_when_read():
    """The law runs no SVD; σ_min and the condition number come from the stored J on demand."""
    sig = np.array([1.5, 1.2, 1.0, 0.8, 0.5, 0.01])
    j, u, _ = _jac_with_singular_values(sig)
    _, info = dls_velocity(j, u[:, 0], damping=1e-4)
    assert "singular_values" not in info.__dict__  # nothing computed yet
    assert info.sigma_min == pytest.approx(0.01) and info.condition == pytest.approx(150.0)
    assert "singular_values" in info.__dict__  # computed once, then kept
    _, late = dls_velocity(j, u[:, 0], damping=1e-4)
    j[:] = 0.0  # the caller reusing its array does not change the diagnostics
    assert late.sigma_max == pytest.approx(1.5) and late.sigma_min == pytest.approx(0.01)


def test_gains_built_once_per_parameter_set_never_go_stale():
    """The cached K_n and q₀ belong to one (params, arm) pair; the caller's arrays stay theirs."""
    m, d, arm = _setup("panda_position")
    q0 = arm.q(d).copy()
    params = DiffIKParams.mjctrl_nullspace(posture=q0, output="velocity", max_joint_speed=None)
    pos, quat = site_pose(m, d, arm.site_id)
    first = diffik(arm, d, pos + 0.05, quat, params)
    again = diffik(arm, d, pos + 0.05, quat, params)
    np.testing.assert_array_equal(first.qdot, again.qdot)
    assert q0.flags.writeable  # the cache copies what it keeps read-only
    # A new parameter set with another posture is a new entry, not the old arrays.
    moved = DiffIKParams.mjctrl_nullspace(posture=q0 + 0.3, output="velocity", max_joint_speed=None)
    other = diffik(arm, d, pos + 0.05, quat, moved)
    J = np.zeros((6, m.nv))
    mujoco.mj_jacSite(m, d, J[:3], J[3:], arm.site_id)
    J = J[:, arm.dof_adr]
    P = np.eye(arm.n) - np.linalg.pinv(J) @ J
    Kn = np.asarray([10.0] * 4 + [5.0] * 3)
    np.testing.assert_allclose(other.qdot - first.qdot, P @ (Kn * 0.3), atol=1e-9)
