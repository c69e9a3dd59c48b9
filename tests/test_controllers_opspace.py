"""Operational-space control: Λ, the dynamically consistent nullspace, both forms."""

from __future__ import annotations

import functools

import mujoco
import numpy as np
import pytest
from conftest import needs_menagerie_iiwa

from labkit import models
from labkit.controllers import (
    OSCParams,
    dynamic_nullspace,
    jac_dot_qdot,
    opspace,
    repulsion_torque,
    task_space_inertia,
)
from labkit.errors import InvalidInputError
from labkit.robot import Arm, Command, site_pose

# Models are read-only here: compile each once per module (Menagerie meshes are slow).
_load = functools.lru_cache(maxsize=None)(models.load)

TORQUE_ARMS = [
    "panda",
    pytest.param("menagerie:kuka_iiwa_14", marks=needs_menagerie_iiwa),
]


def _setup(name, q_offset=0.0, qvel=0.0, seed=0):
    m = _load(name)
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    arm = Arm(m)
    rng = np.random.default_rng(seed)
    d.qpos[arm.qpos_adr] += q_offset * rng.uniform(-1, 1, arm.n)
    d.qvel[arm.dof_adr] = qvel * rng.uniform(-1, 1, arm.n)
    mujoco.mj_forward(m, d)
    return m, d, arm


def _dense_m(m, d):
    full = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, full)
    return full


def _jac(m, d, arm):
    j = np.zeros((6, m.nv))
    mujoco.mj_jacSite(m, d, j[:3], j[3:], arm.site_id)
    return j


def _task_accel(m, d, arm, tau):
    """ẍ = J q̈ + J̇ q̇ after applying tau, on a copy of d (the test may step)."""
    d2 = mujoco.MjData(m)
    d2.qpos[:], d2.qvel[:], d2.act[:] = d.qpos, d.qvel, d.act
    arm.apply(d2, tau, Command.TORQUE)
    mujoco.mj_forward(m, d2)
    jd = np.zeros((6, m.nv))
    sid = arm.site_id
    mujoco.mj_jacDot(m, d2, jd[:3], jd[3:], d2.site_xpos[sid].reshape(3, 1), m.site_bodyid[sid])
    return _jac(m, d2, arm) @ d2.qacc + jd @ d2.qvel


@pytest.mark.parametrize("name", TORQUE_ARMS)
def test_task_inertia_matches_explicit_formula(name):
    m, d, arm = _setup(name, q_offset=0.4)
    j = _jac(m, d, arm)
    minv = np.linalg.inv(_dense_m(m, d))
    ti = task_space_inertia(m, d, j, 0.0)
    np.testing.assert_allclose(ti.minv_jt, minv @ j.T, rtol=1e-9, atol=1e-12)
    ref = np.linalg.inv(j @ minv @ j.T)
    np.testing.assert_allclose(ti.inertia, ref, rtol=1e-7, atol=1e-9 * np.abs(ref).max())
    # The damped version is the σ/(σ²+ε²) filter of Λ⁻¹'s eigenvalues.
    eps = 0.05
    mu, v = np.linalg.eigh(j @ minv @ j.T)
    damped = task_space_inertia(m, d, j, eps)
    np.testing.assert_allclose(damped.inertia, v @ np.diag(mu / (mu**2 + eps**2)) @ v.T, atol=1e-8)


@pytest.mark.parametrize("name", TORQUE_ARMS)
def test_dynamic_nullspace_produces_no_task_acceleration(name):
    m, d, arm = _setup(name, q_offset=0.5, seed=3)
    j = _jac(m, d, arm)
    minv = np.linalg.inv(_dense_m(m, d))
    ti = task_space_inertia(m, d, j, 0.0)
    n = dynamic_nullspace(j, ti.minv_jt, ti.inertia)
    np.testing.assert_allclose(j @ minv @ n, 0.0, atol=1e-9)
    # The kinematic projector is not dynamically consistent: it leaks.
    n_kin = np.eye(m.nv) - np.linalg.pinv(j) @ j
    assert np.abs(j @ minv @ n_kin.T).max() > 1e-3
    # Through the controller and the simulator: changing the nullspace torque
    # changes q̈ but not the task acceleration.
    pos, quat = site_pose(m, d, arm.site_id)
    p = OSCParams(singular_damping=0.0, clip=False)
    a = opspace(arm, d, pos + 0.05, quat, p)
    b = opspace(arm, d, pos + 0.05, quat, p, null_torque=np.linspace(-3, 3, arm.n))
    assert np.abs(a.command - b.command).max() > 0.1
    np.testing.assert_allclose(
        _task_accel(m, d, arm, a.command), _task_accel(m, d, arm, b.command), atol=1e-7
    )


@pytest.mark.parametrize("name", TORQUE_ARMS)
def test_full_form_gives_the_commanded_task_acceleration(name):
    m, d, arm = _setup(name, q_offset=0.3, qvel=1.0, seed=5)
    pos, quat = site_pose(m, d, arm.site_id)
    target = pos + [0.04, -0.03, 0.02]
    common = dict(singular_damping=0.0, clip=False, compensate_damping=True)
    full = opspace(arm, d, target, quat, OSCParams(form="full", **common))
    acc = _task_accel(m, d, arm, full.command)
    np.testing.assert_allclose(acc, full.task_accel, atol=1e-6 * np.abs(full.task_accel).max())
    # The bias form leaves out -Λ J̇ q̇, so it is off by exactly J̇ q̇.
    bias = opspace(arm, d, target, quat, OSCParams(form="bias", **common))
    jdq = jac_dot_qdot(arm, d)
    assert np.linalg.norm(jdq) > 1e-2  # the test state really moves
    acc_b = _task_accel(m, d, arm, bias.command)
    np.testing.assert_allclose(acc_b, bias.task_accel + jdq, atol=1e-6 * np.abs(acc_b).max())
    np.testing.assert_allclose(full.jdot_qdot, jdq)
    np.testing.assert_allclose(bias.task_bias, 0.0)


@pytest.mark.parametrize("name", TORQUE_ARMS)
def test_jdot_qdot_jacdot_matches_finite_difference(name):
    m, d, arm = _setup(name, q_offset=0.4, qvel=1.5, seed=1)
    before = (d.qpos.copy(), d.qvel.copy())
    a = jac_dot_qdot(arm, d, method="jacdot")
    b = jac_dot_qdot(arm, d, method="fd")
    np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-7)
    np.testing.assert_array_equal(before[0], d.qpos)
    np.testing.assert_array_equal(before[1], d.qvel)


@pytest.mark.parametrize("form", ["bias", "full"])
@pytest.mark.parametrize("name", TORQUE_ARMS)
def test_holds_static_target(name, form):
    m, d, arm = _setup(name)
    pos, quat = site_pose(m, d, arm.site_id)
    target = pos + np.array([0.04, -0.03, 0.03])
    params = OSCParams(form=form)
    for _ in range(1500):  # 3 s; the test steps, the controller does not
        r = opspace(arm, d, target, quat, params)
        arm.apply(d, r.command, r.kind)
        mujoco.mj_step(m, d)
    mujoco.mj_forward(m, d)
    p, _ = site_pose(m, d, arm.site_id)
    assert np.linalg.norm(p - target) < 5e-3
    # The iiwa copy's damped spring tendons slow the orientation down (it is
    # still converging after 3 s); the Panda is there already.
    assert np.linalg.norm(r.error[3:]) < (0.1 if "iiwa" in name else 0.02)
    assert np.abs(arm.qdot(d)).max() < 0.05  # at rest, not oscillating


@needs_menagerie_iiwa
def test_iiwa_spring_tendons_need_compensation():
    """The Menagerie iiwa14 copy has two spring tendons: qfrc_bias alone is not enough."""
    m, d, arm = _setup("menagerie:kuka_iiwa_14")
    assert np.abs(d.qfrc_spring).max() > 10.0
    pos, quat = site_pose(m, d, arm.site_id)
    for _ in range(1000):
        r = opspace(arm, d, pos, quat, OSCParams(compensate_springs=False))
        arm.apply(d, r.command, r.kind)
        mujoco.mj_step(m, d)
    assert np.linalg.norm(r.error[:3]) > 0.05


def test_bad_input_raises_and_leaves_data_untouched():
    m, d, arm = _setup("panda", qvel=0.2)
    pos, quat = site_pose(m, d, arm.site_id)
    before = (d.qpos.copy(), d.qvel.copy(), d.ctrl.copy(), d.qacc.copy())
    with pytest.raises(InvalidInputError):
        opspace(arm, d, [np.nan, 0, 0], quat)
    with pytest.raises(InvalidInputError):
        opspace(arm, d, pos, [1, 0, np.inf, 0])
    with pytest.raises(InvalidInputError):
        opspace(arm, d, pos, quat, null_torque=[np.nan] * arm.n)
    with pytest.raises(InvalidInputError):
        opspace(arm, d, pos, quat, OSCParams(null_stiffness=[1.0, 2.0]))
    for kw in (
        {"pos_damping": -1.0},
        {"ori_stiffness": -5.0},
        {"pos_stiffness": np.nan},
        {"singular_damping": -1e-3},
        {"null_damping": -1.0},
        {"form": "fancy"},
        {"jdot": "magic"},
    ):
        with pytest.raises(InvalidInputError):
            OSCParams(**kw)
    for a, b in zip(before, (d.qpos, d.qvel, d.ctrl, d.qacc), strict=True):
        np.testing.assert_array_equal(a, b)


@needs_menagerie_iiwa
def test_singular_configuration_stays_finite_and_says_so():
    m = _load("menagerie:kuka_iiwa_14")
    d = mujoco.MjData(m)
    arm = Arm(m)
    mujoco.mj_forward(m, d)  # qpos0: straight up, joints 1/3/5/7 aligned
    pos, quat = site_pose(m, d, arm.site_id)
    target = pos + [0.2, 0.1, -0.3]
    for form in ("bias", "full"):
        r = opspace(arm, d, target, quat, OSCParams(form=form, clip=False))
        assert r.near_singular and r.eig_min < 1e-8
        assert np.all(np.isfinite(r.command))
        eps = OSCParams().singular_damping
        assert np.linalg.norm(r.task_force - r.task_bias) <= np.linalg.norm(r.task_accel) / (
            2 * eps
        ) * (1 + 1e-9)
    clipped = opspace(arm, d, target, quat)
    lo, hi = m.actuator_ctrlrange.T
    assert np.all(clipped.command >= lo) and np.all(clipped.command <= hi)
    with pytest.raises(InvalidInputError, match="singular"):
        opspace(arm, d, target, quat, OSCParams(singular_damping=0.0))


def test_elbow_repulsion_in_the_nullspace():
    """Exercise 7: push the elbow away without disturbing the end effector."""
    m = _load("panda")
    d = mujoco.MjData(m)
    arm = Arm(m)

    def reset():
        mujoco.mj_resetDataKeyframe(m, d, 0)
        # q2 != 0: at the keyframe joints 1 and 3 are aligned and the elbow has
        # no self-motion to use (the repulsion projects to zero there).
        d.qpos[arm.qpos_adr] += [0.0, 0.4, 0.0, -0.3, 0.0, 0.3, 0.0]
        mujoco.mj_forward(m, d)

    reset()
    pos, quat = site_pose(m, d, arm.site_id)
    params = OSCParams(posture=arm.q(d))
    elbow = d.site("elbow_site").xpos.copy()
    obstacle = elbow + [0.0, 0.1, 0.0]
    # The potential-field formula, by hand.
    tau = repulsion_torque(arm, d, "elbow_site", obstacle, influence=0.3, gain=10.0)
    jacp = np.zeros((3, m.nv))
    mujoco.mj_jacSite(m, d, jacp, None, m.site("elbow_site").id)
    f = 10.0 * (1 / 0.1 - 1 / 0.3) * (elbow - obstacle) / 0.1
    np.testing.assert_allclose(tau, jacp[:, arm.dof_adr].T @ f)
    far = repulsion_torque(arm, d, "elbow_site", elbow + [0.0, 0.5, 0.0])
    np.testing.assert_array_equal(far, 0.0)
    dist, ee_err = {}, {}
    for use in (False, True):
        reset()
        worst = 0.0
        for _ in range(1000):
            extra = repulsion_torque(arm, d, "elbow_site", obstacle) if use else None
            r = opspace(arm, d, pos, quat, params, null_torque=extra)
            arm.apply(d, r.command, r.kind)
            mujoco.mj_step(m, d)
            worst = max(worst, float(np.linalg.norm(r.error[:3])))
        dist[use] = float(np.linalg.norm(d.site("elbow_site").xpos - obstacle))
        ee_err[use] = worst
    assert dist[True] > dist[False] + 2e-3  # the elbow moved away
    assert ee_err[True] < 1e-3  # while the hand stayed put


def test_position_only_task():
    m, d, arm = _setup("panda", q_offset=0.2)
    pos, _ = site_pose(m, d, arm.site_id)
    p = OSCParams(singular_damping=0.0, clip=False, form="full", compensate_damping=True)
    r = opspace(arm, d, pos + [0.03, 0.0, -0.02], None, p)
    assert r.error.shape == (3,) and r.inertia.shape == (3, 3)
    acc = _task_accel(m, d, arm, r.command)[:3]
    np.testing.assert_allclose(acc, r.task_accel, atol=1e-6 * np.abs(r.task_accel).max())


# ------------------------------------------ against the dense formula, fresh results


def _osc_reference(m, d, arm, target_pos, target_quat, p):
    """The bias form written out with dense matrices (np.linalg only): (tau, Λ⁻¹)."""
    from labkit.controllers.joint_space import posture
    from labkit.robot import joint_bias, pose_error

    pos, quat = site_pose(m, d, arm.site_id)
    err = pose_error(pos, quat, target_pos, target_quat)
    j = np.zeros((6, m.nv))
    j[:, arm.dof_adr] = _jac(m, d, arm)[:, arm.dof_adr]
    minv = np.linalg.inv(_dense_m(m, d))
    lam_inv = j @ minv @ j.T
    mu, v = np.linalg.eigh(lam_inv)
    eps = p.singular_damping
    lam = v @ np.diag(mu / (mu**2 + eps**2)) @ v.T
    kp, kd = p.task_gains(6)
    accel = kp * (p.error_gain * err) - kd * (j @ d.qvel)
    knp, knd = p.null_gains(arm.n)
    tau0 = np.zeros(m.nv)
    tau0[arm.dof_adr] = knp * (posture(arm, p.posture) - arm.q(d)) - knd * arm.qdot(d)
    n = np.eye(m.nv) - j.T @ (minv @ j.T @ lam).T
    tau = j.T @ lam @ accel + n @ tau0 + joint_bias(m, d)
    return tau[arm.dof_adr], lam_inv


def _with_free_body(name="panda"):
    """The arm plus a free-floating box: 6 extra dofs the arm does not drive."""
    s = models.spec(name)
    body = s.worldbody.add_body(name="loose", pos=[1.0, 1.0, 0.5])
    body.add_freejoint()
    body.add_geom(size=[0.05, 0.05, 0.05], type=mujoco.mjtGeom.mjGEOM_BOX, mass=1.0)
    return s.compile()


@pytest.mark.parametrize("extra_dofs", [False, True])
def test_opspace_matches_the_dense_formula_and_eig_min_is_the_smallest_eigenvalue(extra_dofs):
    m = _with_free_body() if extra_dofs else _load("panda")
    d = mujoco.MjData(m)
    arm = Arm(m)
    assert (m.nv > arm.n) == extra_dofs
    rng = np.random.default_rng(7)
    p = OSCParams(clip=False)
    for _ in range(5):
        mujoco.mj_resetDataKeyframe(m, d, 0)
        d.qpos[arm.qpos_adr] += rng.uniform(-0.4, 0.4, arm.n)
        d.qvel[arm.dof_adr] = rng.uniform(-1, 1, arm.n)
        mujoco.mj_forward(m, d)
        pos, quat = site_pose(m, d, arm.site_id)
        target = pos + rng.uniform(-0.05, 0.05, 3)
        r = opspace(arm, d, target, quat, p)
        tau, lam_inv = _osc_reference(m, d, arm, target, quat, p)
        np.testing.assert_allclose(r.command, tau, rtol=1e-7, atol=1e-7 * np.abs(tau).max())
        mu_min = np.linalg.eigvalsh(lam_inv)[0]
        assert r.eig_min == pytest.approx(mu_min, rel=1e-7)
        assert r.near_singular == (mu_min < 10 * p.singular_damping)


def test_full_form_with_extra_dofs_gives_the_commanded_task_acceleration():
    m = _with_free_body()
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    arm = Arm(m)
    d.qpos[arm.qpos_adr] += 0.2
    d.qvel[arm.dof_adr] = 0.5
    mujoco.mj_forward(m, d)
    pos, quat = site_pose(m, d, arm.site_id)
    p = OSCParams(form="full", singular_damping=0.0, clip=False, compensate_damping=True)
    r = opspace(arm, d, pos + [0.03, 0.02, -0.01], quat, p)
    acc = _task_accel(m, d, arm, r.command)
    np.testing.assert_allclose(acc, r.task_accel, atol=1e-6 * np.abs(r.task_accel).max())


def test_results_are_fresh_arrays_and_calls_do_not_share_state():
    import threading

    m, d1, arm = _setup("panda", q_offset=0.3, qvel=0.5, seed=2)
    _, d2, _ = _setup("panda", q_offset=0.3, qvel=0.5, seed=9)
    pos, quat = site_pose(m, d1, arm.site_id)
    first = opspace(arm, d1, pos + 0.02, quat)
    kept = {k: np.copy(getattr(first, k)) for k in ("command", "error", "inertia", "task_force")}
    opspace(arm, d2, pos - 0.02, quat)  # a later call must not touch earlier results
    opspace(arm, d2, pos - 0.02, None)  # position-only: other shapes
    for k, v in kept.items():
        np.testing.assert_array_equal(getattr(first, k), v)
    assert not np.shares_memory(first.command, first.unclipped)
    # No shared state: threads get the same answers as one call at a time.
    serial = [opspace(arm, d, pos, quat).command for d in (d1, d2)]
    out: dict[int, list] = {0: [], 1: []}

    def worker(i, d):
        for _ in range(200):
            out[i].append(opspace(arm, d, pos, quat).command)

    threads = [threading.Thread(target=worker, args=(i, d)) for i, d in enumerate((d1, d2))]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for i in (0, 1):
        for c in out[i]:
            np.testing.assert_array_equal(c, serial[i])


@pytest.mark.parametrize(
    "kwargs, words",
    [
        ({"target_pos": [0.1, 0.2]}, "target position"),
        ({"target_pos": "abc"}, "target position"),
        ({"target_quat": [0.0, 0.0, 0.0, 0.0]}, "zero norm"),
        ({"target_quat": [1.0, 0.0, 0.0]}, "target quaternion"),
        ({"target_vel": [0.0] * 5}, "target velocity"),
        ({"target_vel": [0.0, 0.0, np.inf, 0.0, 0.0, 0.0]}, "target velocity"),
        ({"target_acc": [np.nan] * 6}, "target acceleration"),
        ({"null_torque": [0.0] * 3}, "null torque"),
    ],
)
def test_each_bad_input_is_named(kwargs, words):
    m, d, arm = _setup("panda")
    pos, quat = site_pose(m, d, arm.site_id)
    call = {"target_pos": pos, "target_quat": quat, **kwargs}
    with pytest.raises(InvalidInputError, match=words):
        opspace(arm, d, **call)
