"""labkit's QP IK against independent references, mink's own ``solve_ik`` first.

References: mink's ``solve_ik`` built directly in the test; a damped
least-squares closed form whose task error is an SE(3) logarithm from SciPy
(rotation vector + matrix exponential) and whose Jacobian is a finite
difference of it;
joint positions integrated with ``mj_integratePos``; ``mj_geomDistance``.
"""

from __future__ import annotations

import copy

import mink
import mujoco
import numpy as np
import pytest
import scipy.linalg
from conftest import needs_menagerie_iiwa, needs_menagerie_panda
from scipy.spatial.transform import Rotation

from labkit import models
from labkit.controllers.qp_ik import (
    QPIK,
    CollisionPair,
    FrameTask,
    PostureTask,
    installed_solvers,
)
from labkit.errors import InfeasibleError, InvalidInputError, UnknownNameError
from labkit.robot import Command

ARM = [f"joint{i}" for i in range(1, 8)]
SITE = "attachment_site"

MODELS = [
    "panda_position",
    pytest.param("menagerie:franka_emika_panda", marks=needs_menagerie_panda),
    pytest.param("menagerie:kuka_iiwa_14", marks=needs_menagerie_iiwa),  # joint1..7 too
]


@pytest.fixture(scope="module", params=MODELS)
def arm_model(request):
    return models.load(request.param)


def _random_state(model, data, rng, margin=0.1):
    """Random joint positions strictly inside every joint range, kinematics computed."""
    lo, hi = model.jnt_range[:, 0], model.jnt_range[:, 1]
    for j in range(model.njnt):
        a = model.jnt_qposadr[j]
        data.qpos[a] = rng.uniform(
            lo[j] + margin * (hi[j] - lo[j]), hi[j] - margin * (hi[j] - lo[j])
        )
    mujoco.mj_forward(model, data)


def _random_target(data, sid, rng, scale=0.15):
    pos = data.site_xpos[sid] + rng.normal(0.0, scale, 3)
    quat = rng.normal(size=4)
    return pos, quat / np.linalg.norm(quat)


def _arm_dofs(model):
    return np.array([model.jnt_dofadr[model.joint(j).id] for j in ARM])


def _mink_velocity(ik, data, pos, quat, dt, *, solver="daqp", ranges=None):
    """The same step through mink itself, built from ``ik``'s settings as the chapter builds it.

    mink's variable spans every dof: the dofs outside the arm are held by a
    ``DofFreezingTask`` (an equality constraint, and a unit-cost task that keeps
    mink's Hessian regular there). Ranges come from the model, as mink reads
    them (``ranges``: the model holding ``ik``'s overrides). Returns mink's
    full ``(nv,)`` velocity.
    """
    model, f = ik.model, ik.frame
    cfg = mink.Configuration(model)
    cfg.update(data.qpos)
    cost = f.cost(orientation=quat is not None)
    frame = mink.FrameTask(
        f.site,
        "site",
        position_cost=cost[:3],
        orientation_cost=cost[3:],
        gain=f.gain,
        lm_damping=f.lm_damping,
    )
    if quat is None:  # position-only: the current orientation, weight 0
        quat = cfg.get_transform_frame_to_world(f.site, "site").wxyz_xyz[:4]
    frame.set_target(mink.SE3(np.concatenate([quat, pos])))
    tasks, constraints = [frame], []
    if ik.posture is not None:
        cost = np.zeros(model.nv)
        cost[ik.arm.dof_adr] = ik.posture.cost
        posture = mink.PostureTask(model, cost=cost, gain=ik.posture.gain)
        target = data.qpos.copy()
        target[ik.arm.qpos_adr] = ik.posture_target
        posture.set_target(target)
        tasks.append(posture)
    others = np.setdiff1d(np.arange(model.nv), ik.arm.dof_adr)
    if others.size:
        freeze = mink.DofFreezingTask(model, dof_indices=others.tolist())
        tasks.append(freeze)
        constraints.append(freeze)
    ranged = model if ranges is None else ranges
    limits = [mink.ConfigurationLimit(ranged, gain=ik.limit_gain)] if ik.joint_limits else []
    speeds = {
        j: v for j, v in zip(ik.joint_names, ik.velocity_limits, strict=True) if np.isfinite(v)
    }
    if speeds:
        limits.append(mink.VelocityLimit(model, speeds))
    return mink.solve_ik(
        cfg, tasks, dt, solver, damping=ik.damping, limits=limits, constraints=constraints
    )


def _tightened(model, ranges):
    """A copy of ``model`` holding the given joint ranges, the model mink reads them from."""
    out = copy.copy(model)  # MjModel's copy is a deep copy
    for name, rng in ranges.items():
        out.jnt_range[out.joint(name).id] = rng
    return out


# ----------------------------------------------------------------------------- vs mink


@pytest.mark.parametrize("limits", ["none", "joints", "joints+velocity"])
def test_own_qp_equals_mink_solve_ik(arm_model, limits):
    model = arm_model
    data = mujoco.MjData(model)
    rng = np.random.default_rng(7)
    dt = 0.01
    vel = {j: 1.5 for j in ARM} if limits == "joints+velocity" else None
    ours = QPIK(
        model,
        joints=ARM,
        frame=FrameTask(SITE, position_cost=1.0, orientation_cost=0.5, gain=0.9),
        posture=PostureTask(cost=0.05),
        joint_limits=limits != "none",
        velocity_limits=vel,
    )
    # The reference: mink built by hand, as the chapter does.
    cfg = mink.Configuration(model)
    frame = mink.FrameTask(SITE, "site", position_cost=1.0, orientation_cost=0.5, gain=0.9)
    posture = mink.PostureTask(model, cost=0.05)
    posture.set_target(model.key("home").qpos)  # labkit's default posture target
    mink_limits = []
    if limits != "none":
        mink_limits.append(mink.ConfigurationLimit(model))
    if vel:
        mink_limits.append(mink.VelocityLimit(model, vel))
    dofs = _arm_dofs(model)
    n_active = 0
    for _ in range(12):
        _random_state(model, data, rng)
        pos, quat = _random_target(data, ours.arm.site_id, rng, scale=0.3)
        cfg.update(data.qpos)
        frame.set_target(mink.SE3(np.concatenate([quat, pos])))
        v_mink = mink.solve_ik(cfg, [frame, posture], dt, "daqp", limits=mink_limits)
        res = ours.solve(data, pos, quat, dt)
        np.testing.assert_allclose(res.velocity, v_mink[dofs], rtol=0, atol=1e-6)
        n_active += len(res.active)
    if limits == "joints+velocity":
        assert n_active > 0  # the comparison did exercise active constraints
    if limits == "none":
        assert n_active == 0


def test_own_qp_with_tightened_limits_equals_mink_on_the_tightened_model(arm_model):
    """``joint_ranges`` overrides inside QPIK give mink's answer on a model holding those ranges."""
    model = arm_model
    data = mujoco.MjData(model)
    rng = np.random.default_rng(3)
    tight = {"joint5": (-1.0, 1.0)}
    ours = QPIK(
        model,
        joints=ARM,
        frame=FrameTask(SITE, position_cost=1.0, orientation_cost=1.0),
        posture=PostureTask(cost=1e-2),
        joint_ranges=tight,
        velocity_limits={"joint1": 1.0, "joint2": 0.5},
    )
    ranged = _tightened(model, tight)
    seen = set()
    for _ in range(10):
        _random_state(model, data, rng)
        data.qpos[model.jnt_qposadr[model.joint("joint5").id]] = rng.uniform(-0.95, 0.95)
        mujoco.mj_forward(model, data)
        pos, quat = _random_target(data, ours.arm.site_id, rng, scale=0.3)
        for q_target in (quat, None):  # None: position-only
            a = ours.solve(data, pos, q_target, 0.02)
            v = _mink_velocity(ours, data, pos, q_target, 0.02, ranges=ranged)
            np.testing.assert_allclose(a.velocity, v[ours.arm.dof_adr], rtol=0, atol=1e-6)
            seen.update(a.active)
    assert any(name.startswith(("joint1:velocity", "joint2:velocity")) for name in seen)
    assert any(name.startswith("joint5:") for name in seen)


# ----------------------------------------------------------------- vs closed-form DLS


def _se3_error(model, data, sid, target_pos, target_quat):
    """log(T_site^-1 T_target) as a twist [v, w], independently of mink and labkit.

    The rotation part is SciPy's rotation vector; the translation part solves
    ``V v = t`` with ``V = int_0^1 exp(s [w]x) ds``, the top-right block of the
    matrix exponential of ``[[[w]x, I], [0, 0]]``.
    """
    R_b = data.site_xmat[sid].reshape(3, 3)
    R_t = np.empty(9)
    mujoco.mju_quat2Mat(R_t, target_quat)
    R = R_b.T @ R_t.reshape(3, 3)
    t = R_b.T @ (np.asarray(target_pos) - data.site_xpos[sid])
    w = Rotation.from_matrix(R).as_rotvec()
    block = np.zeros((6, 6))
    block[:3, :3] = [[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]]
    block[:3, 3:] = np.eye(3)
    V = scipy.linalg.expm(block)[:3, 3:]
    return np.concatenate([np.linalg.solve(V, t), w])


def _fd_error_jacobian(model, data, sid, dofs, target_pos, target_quat, h=1e-5):
    scratch = mujoco.MjData(model)
    jac = np.empty((6, len(dofs)))
    for k, d in enumerate(dofs):
        cols = []
        for sign in (1.0, -1.0):
            scratch.qpos[:] = data.qpos
            step = np.zeros(model.nv)
            step[d] = sign * h
            mujoco.mj_integratePos(model, scratch.qpos, step, 1.0)
            mujoco.mj_kinematics(model, scratch)
            cols.append(_se3_error(model, scratch, sid, target_pos, target_quat))
        jac[:, k] = (cols[0] - cols[1]) / (2 * h)
    return jac


def test_no_active_constraint_equals_damped_least_squares(arm_model):
    model = arm_model
    data = mujoco.MjData(model)
    rng = np.random.default_rng(11)
    damping, pc, gain = 1e-3, 0.1, 0.8
    cost = np.array([1.0, 1.0, 1.0, 0.5, 0.5, 0.5])
    dofs = _arm_dofs(model)
    qadr = np.array([model.jnt_qposadr[model.joint(j).id] for j in ARM])
    for _ in range(4):
        _random_state(model, data, rng, margin=0.25)
        posture = data.qpos[qadr] + rng.normal(0.0, 0.05, 7)
        settings = dict(
            joints=ARM,
            frame=FrameTask(SITE, position_cost=1.0, orientation_cost=0.5, gain=gain),
            posture=PostureTask(cost=pc, target=posture),
            damping=damping,
            velocity_limits=10.0,
        )
        ours = QPIK(model, **settings)
        pos, quat = _random_target(data, ours.arm.site_id, rng, scale=0.02)
        # A small rotation away from the current orientation.
        cur = np.empty(4)
        mujoco.mju_mat2Quat(cur, data.site_xmat[ours.arm.site_id])
        quat = cur + 0.05 * quat
        quat /= np.linalg.norm(quat)
        dt = 0.05
        a = ours.solve(data, pos, quat, dt)
        assert a.active == ()
        # Closed form: minimise |W^1/2 (J dq + gain e)|^2 + pc^2 |dq + (q - q_posture)|^2
        # + damping |dq|^2, i.e. dq = -(J^T W J + (pc^2 + damping) I)^-1 (...).
        e = _se3_error(model, data, ours.arm.site_id, pos, quat)
        J = _fd_error_jacobian(model, data, ours.arm.site_id, dofs, pos, quat)
        W = np.diag(cost**2)
        q_err = data.qpos[qadr] - posture
        H = J.T @ W @ J + (pc**2 + damping) * np.eye(7)
        dq = -np.linalg.solve(H, gain * (J.T @ W @ e) + pc**2 * q_err)  # posture gain 1
        np.testing.assert_allclose(a.task_error, e, atol=1e-9)
        np.testing.assert_allclose(a.dq, dq, atol=1e-6)
        v = _mink_velocity(ours, data, pos, quat, dt)  # and mink agrees
        np.testing.assert_allclose(v[dofs] * dt, dq, atol=1e-6)


# ----------------------------------------------------------------------- joint limits


def _dls_step(model, data, sid, dofs, pos, quat, damping=1e-4):
    """Unconstrained mjctrl-style step: dq = J^T (J J^T + damping I)^-1 e (world frame)."""
    jac = np.zeros((6, model.nv))
    mujoco.mj_jacSite(model, data, jac[:3], jac[3:], sid)
    J = jac[:, dofs]
    cur = np.empty(4)
    mujoco.mju_mat2Quat(cur, data.site_xmat[sid])
    conj, diff, err = np.empty(4), np.empty(4), np.empty(6)
    mujoco.mju_negQuat(conj, cur)
    mujoco.mju_mulQuat(diff, quat, conj)
    err[:3] = pos - data.site_xpos[sid]
    mujoco.mju_quat2Vel(err[3:], diff, 1.0)
    return J.T @ np.linalg.solve(J @ J.T + damping * np.eye(6), err)


def test_qp_ik_never_leaves_tightened_limits_but_dls_does():
    model = models.load("panda_position")
    qp_data, dls_data, probe = mujoco.MjData(model), mujoco.MjData(model), mujoco.MjData(model)
    lo, hi = -2.0, -1.0  # joint4 tightened (its full range is [-3.07, -0.07])
    ik = QPIK(model, joints=ARM, posture=PostureTask(cost=1e-2), joint_ranges={"joint4": (lo, hi)})
    sid, dofs = ik.arm.site_id, _arm_dofs(model)
    j4 = model.jnt_qposadr[model.joint("joint4").id]
    home = model.key_qpos[0]
    for d in (qp_data, dls_data):
        d.qpos[:] = home
        mujoco.mj_forward(model, d)
    rng = np.random.default_rng(0)
    qp_q4, dls_q4, named = [], [], 0
    for _ in range(200):
        # A reachable target: forward kinematics of a random configuration.
        probe.qpos[:] = rng.uniform(model.jnt_range[:, 0], model.jnt_range[:, 1])
        mujoco.mj_kinematics(model, probe)
        pos = probe.site_xpos[sid].copy()
        quat = np.empty(4)
        mujoco.mju_mat2Quat(quat, probe.site_xmat[sid])
        for _ in range(4):
            res = ik.solve(qp_data, pos, quat, 0.1)
            mujoco.mj_integratePos(model, qp_data.qpos, res.velocity, 0.1)
            mujoco.mj_forward(model, qp_data)
            qp_q4.append(qp_data.qpos[j4])
            named += any(a.startswith("joint4:") for a in res.active)
            v = _dls_step(model, dls_data, sid, dofs, pos, quat)
            mujoco.mj_integratePos(model, dls_data.qpos, v, 1.0)
            mujoco.mj_forward(model, dls_data)
            dls_q4.append(dls_data.qpos[j4])
    qp_q4, dls_q4 = np.array(qp_q4), np.array(dls_q4)
    assert qp_q4.min() >= lo - 1e-9 and qp_q4.max() <= hi + 1e-9
    assert dls_q4.min() < lo - 0.1 or dls_q4.max() > hi + 0.1
    # The QP did press against the tightened limit and said so.
    assert min(qp_q4.min() - lo, hi - qp_q4.max()) < 1e-2
    assert named > 0


def test_active_report_names_the_joint_at_its_limit():
    model = models.load("panda_position")
    data = mujoco.MjData(model)
    data.qpos[:] = model.key_qpos[0]
    mujoco.mj_forward(model, data)
    free = QPIK(model, joints=ARM, joint_limits=False, posture=PostureTask(cost=1e-2))
    sid = free.arm.site_id
    target = data.site_xpos[sid] + np.array([0.25, -0.1, -0.2])
    dq_free = free.solve(data, target, None, 0.01).dq
    j = int(np.argmax(np.abs(dq_free)))
    name, q = ARM[j], data.qpos[j]
    # Put the limit of that joint halfway along its free step.
    bound = q + 0.5 * dq_free[j]
    rng_j = (q - 1.0, bound) if dq_free[j] > 0 else (bound, q + 1.0)
    ik = QPIK(model, joints=ARM, posture=PostureTask(cost=1e-2), joint_ranges={name: rng_j})
    res = ik.solve(data, target, None, 0.01)
    side = "upper" if dq_free[j] > 0 else "lower"
    assert f"{name}:{side}" in res.active
    assert [a for a in res.active if a.endswith((":upper", ":lower"))] == [f"{name}:{side}"]
    assert res.dq[j] == pytest.approx(0.95 * (bound - q), abs=1e-10)
    # A tight velocity limit is reported as such, by joint name.
    slow = QPIK(model, joints=ARM, velocity_limits={"joint2": 0.1}, posture=PostureTask(1e-2))
    res = slow.solve(data, target, None, 0.01)
    assert any(a.startswith("joint2:velocity") for a in res.active)
    assert abs(res.velocity[1]) == pytest.approx(0.1, abs=1e-9)


def test_command_fits_the_arm_actuators():
    model = models.load("panda_position")
    data = mujoco.MjData(model)
    data.qpos[:] = model.key_qpos[0]
    mujoco.mj_forward(model, data)
    target = data.site_xpos[model.site(SITE).id] + np.array([0.05, 0.0, -0.05])
    res = QPIK(model, joints=ARM).solve(data, target, None, 0.01)
    assert res.kind is Command.POSITION
    np.testing.assert_allclose(res.command, data.qpos[:7] + res.dq, atol=1e-15)
    ctrl = QPIK(model, joints=ARM).arm.ctrl_for(res.command, res.kind, data.ctrl)
    np.testing.assert_allclose(ctrl, np.clip(res.command, *model.actuator_ctrlrange.T))
    assert ctrl is not data.ctrl
    vel = QPIK(model, joints=ARM, output="velocity").solve(data, target, None, 0.01)
    assert vel.kind is Command.VELOCITY
    np.testing.assert_array_equal(vel.command, vel.velocity)
    with pytest.raises(InvalidInputError, match="torque"):
        QPIK(model, output="torque")


# --------------------------------------------------------------------- errors, purity


def _snapshot(data):
    return {k: getattr(data, k).copy() for k in ("qpos", "qvel", "ctrl", "site_xpos", "xpos")}


def test_infeasible_problem_raises_infeasible_error():
    model = models.load("panda_position")
    data = mujoco.MjData(model)
    data.qpos[:] = model.key_qpos[0]  # joint4 = -1.57, outside the range below
    mujoco.mj_forward(model, data)
    settings = dict(joints=ARM, joint_ranges={"joint4": (-1.0, -0.5)}, velocity_limits=0.5)
    target = data.site_xpos[QPIK(model).arm.site_id].copy()
    with pytest.raises(InfeasibleError, match="joint4"):
        QPIK(model, **settings).solve(data, target, None, 0.01)
    with pytest.raises(mink.NoSolutionFound):  # mink on a model holding that range agrees
        ik = QPIK(model, **settings)
        _mink_velocity(
            ik, data, target, None, 0.01, ranges=_tightened(model, settings["joint_ranges"])
        )
    # With a velocity limit that can bring it back in one step, it is feasible.
    res = QPIK(model, **settings).solve(data, target, None, 2.0)
    assert res.dq[3] >= 0.95 * (-1.0 - data.qpos[3]) - 1e-9


def test_nan_target_raises_and_leaves_data_unchanged():
    model = models.load("panda_position")
    data = mujoco.MjData(model)
    data.qpos[:] = model.key_qpos[0]
    mujoco.mj_forward(model, data)
    ik = QPIK(model, joints=ARM, posture=PostureTask(1e-2), velocity_limits=1.0)
    before = _snapshot(data)
    good = data.site_xpos[ik.arm.site_id] + 0.05
    for pos, quat, dt in [
        ([np.nan, 0.0, 0.5], None, 0.01),
        (good, [1.0, np.nan, 0.0, 0.0], 0.01),
        ([np.inf, 0.0, 0.5], None, 0.01),
        (good, None, float("nan")),
        (good[:2], None, 0.01),
    ]:
        with pytest.raises(InvalidInputError):
            ik.solve(data, pos, quat, dt)
    ik.solve(data, good, [0.0, 1.0, 0.0, 0.0], 0.01)  # a real solve is pure too
    for k, v in before.items():
        np.testing.assert_array_equal(getattr(data, k), v, err_msg=k)


def test_daqp_step_equals_mink_through_every_installed_solver():
    """QPIK calls DAQP directly; mink through qpsolvers with any solver gives the same step."""
    model = models.load("panda_position")
    data = mujoco.MjData(model)
    data.qpos[:] = model.key_qpos[0]
    mujoco.mj_forward(model, data)
    ik = QPIK(model, joints=ARM, posture=PostureTask(1e-2), velocity_limits=0.5)
    target = data.site_xpos[ik.arm.site_id] + np.array([0.2, 0.1, -0.1])
    ref = ik.solve(data, target, None, 0.01)
    assert ref.n_variables == 7 and ref.n_inequalities == 28 and ref.active
    solvers = set(installed_solvers())
    assert "daqp" in solvers
    # Exact active-set methods agree to rounding; iterative ones to their own
    # tolerances on mink's stacked rows (steps here are 5e-3 rad; Clarabel's
    # interior point stops about 1e-4 short on parallel rows, OSQP's default is loose).
    tols = {"daqp": 1e-9, "quadprog": 1e-9, "proxqp": 1e-5, "clarabel": 3e-4, "osqp": 2e-3}
    for name in sorted(solvers & tols.keys()):
        v = _mink_velocity(ik, data, target, None, 0.01, solver=name)
        np.testing.assert_allclose(v[ik.arm.dof_adr] * 0.01, ref.dq, atol=tols[name], err_msg=name)


# -------------------------------------------------------------------------- collisions

SCENE = """
<mujoco>
  <compiler angle="radian"/>
  <option timestep="0.01"/>
  <worldbody>
    <geom name="obstacle" type="sphere" size="0.08" pos="0.5 0.5 0"/>
    <body name="link1">
      <joint name="j1" axis="0 0 1" range="-3 3"/>
      <geom type="capsule" fromto="0 0 0 0.5 0 0" size="0.02" contype="0" conaffinity="0"/>
      <body name="link2" pos="0.5 0 0">
        <joint name="j2" axis="0 0 1" range="-3 3"/>
        <geom type="capsule" fromto="0 0 0 0.45 0 0" size="0.02" contype="0" conaffinity="0"/>
        <geom name="tip" type="sphere" size="0.04" pos="0.5 0 0"/>
        <site name="tip_site" pos="0.5 0 0"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <position joint="j1" kp="10"/>
    <position joint="j2" kp="10"/>
  </actuator>
</mujoco>
"""


def _run_planar(model, collision_pairs):
    data = mujoco.MjData(model)
    data.qpos[:] = [0.0, 0.3]
    mujoco.mj_forward(model, data)
    ik = QPIK(
        model,
        frame=FrameTask("tip_site", position_cost=1.0, orientation_cost=0.0, gain=0.1),
        damping=1e-6,
        collision_pairs=collision_pairs,
    )
    g1, g2 = model.geom("tip").id, model.geom("obstacle").id
    fromto = np.empty(6)
    dists, path, active = [], [], set()
    for _ in range(150):
        res = ik.solve(data, [0.1, 0.9, 0.0], None, 0.01)
        active.update(res.active)
        mujoco.mj_integratePos(model, data.qpos, res.velocity, 0.01)
        mujoco.mj_forward(model, data)
        dists.append(mujoco.mj_geomDistance(model, data, g1, g2, 10.0, fromto))
        path.append(data.site_xpos[ik.arm.site_id].copy())
    return np.array(dists), active, np.array(path)


def test_collision_rows_keep_geoms_apart():
    model = mujoco.MjModel.from_xml_string(SCENE)
    pair = CollisionPair("tip", "obstacle", d_min=0.02, detection_distance=0.1)
    # Put the obstacle on the path the tip takes without collision rows.
    model.geom_pos[model.geom("obstacle").id] = [5.0, 5.0, 0.0]
    _, _, path = _run_planar(model, ())
    model.geom_pos[model.geom("obstacle").id] = path[20]
    free, _, _ = _run_planar(model, ())
    kept, active, kept_path = _run_planar(model, [pair])
    assert free.min() < -0.05  # without the rows the tip goes through the obstacle
    assert kept.min() >= pair.d_min - 2e-3  # linearised rows: small first-order slack
    assert pair.name in active
    # It still makes progress towards the target instead of freezing.
    assert np.linalg.norm(kept_path[-1] - path[0]) > 0.3


def test_bad_settings_raise_labkit_errors():
    """Each bad setting is refused when the solver is built, naming what was wrong."""
    model = models.load("panda_position")
    bad = [
        (InvalidInputError, dict(frame=FrameTask(SITE, gain=1.5))),
        (InvalidInputError, dict(frame=FrameTask(SITE, position_cost=-1.0))),
        (InvalidInputError, dict(posture=PostureTask(cost=[1.0, 2.0]))),
        (InvalidInputError, dict(posture=PostureTask(cost=-1.0))),
        (InvalidInputError, dict(limit_gain=0.0)),
        (InvalidInputError, dict(joint_ranges={"joint4": (-1.0, -2.0)})),
        (UnknownNameError, dict(joint_ranges={"joint9": (-1.0, 1.0)})),
        (UnknownNameError, dict(velocity_limits={"joint9": 1.0})),
        (InvalidInputError, dict(velocity_limits={"joint1": -1.0})),
        (UnknownNameError, dict(collision_pairs=[("no_geom", "floor")])),
        (InvalidInputError, dict(damping=-1.0)),
    ]
    for err, kw in bad:
        with pytest.raises(err):
            QPIK(model, joints=ARM, **kw)


def test_range_override_on_an_unlimited_joint_binds():
    """An override on a joint the model leaves unlimited adds its limit rows."""
    model = mujoco.MjModel.from_xml_string(
        SCENE.replace('name="j2" axis="0 0 1" range="-3 3"', 'name="j2" axis="0 0 1"')
    )
    j2 = model.joint("j2").id
    assert not model.jnt_limited[j2]
    data = mujoco.MjData(model)
    data.qpos[:] = [0.0, 0.3]
    mujoco.mj_forward(model, data)
    settings = dict(
        frame=FrameTask("tip_site", position_cost=1.0, orientation_cost=0.0),
        joint_ranges={"j2": (0.2, 0.35)},
        damping=1e-6,
    )
    target = [0.2, 0.9, 0.0]  # folding j2 well past 0.35 gets there fastest
    a = QPIK(model, **settings).solve(data, target, None, 0.01)
    assert "j2:upper" in a.active
    assert a.dq[1] == pytest.approx(0.95 * (0.35 - 0.3), abs=1e-9)


def test_a_free_body_in_the_model_is_no_variable_and_mink_agrees():
    """nq != nv: a free box beside the arm shifts nothing and is not a decision variable."""
    spec = models.spec("panda_position")
    box = spec.worldbody.add_body(name="box", pos=[1.0, 1.0, 0.5])
    box.add_freejoint()
    box.add_geom(size=[0.05, 0.05, 0.05], type=mujoco.mjtGeom.mjGEOM_BOX)
    model = spec.compile()
    assert (model.nq, model.nv) == (14, 13)
    data = mujoco.MjData(model)
    data.qpos[:7] = model.key_qpos[0][:7]
    data.qpos[7:] = [1.0, 1.0, 0.5, 1.0, 0.0, 0.0, 0.0]
    data.qvel[7:] = 0.3  # the box moves; the arm's step must not care
    mujoco.mj_forward(model, data)
    before = _snapshot(data)
    settings = dict(joints=ARM, posture=PostureTask(1e-2), velocity_limits=1.0)
    pos = data.site_xpos[model.site(SITE).id] + 0.05
    ik = QPIK(model, **settings)
    a = ik.solve(data, pos, [0.0, 1.0, 0.0, 0.0], 0.01)
    v = _mink_velocity(ik, data, pos, [0.0, 1.0, 0.0, 0.0], 0.01)
    assert a.velocity.shape == (7,) and a.active
    np.testing.assert_allclose(a.velocity, v[ik.arm.dof_adr], atol=1e-6)
    np.testing.assert_allclose(a.command, data.qpos[:7] + a.dq)
    for k, v in before.items():
        np.testing.assert_array_equal(getattr(data, k), v, err_msg=k)


def test_collision_rows_for_a_visual_obstacle_that_moves():
    """A named pair counts whatever its contact bits, and the step follows mocap moves.

    The scene's obstacle is visual only (contype = conaffinity = 0), which
    mink's own pair filter would drop without a word (S2.12, pitfall 3);
    QPIK keeps it and leaves the model unchanged. Moving the (mocap) obstacle
    next to the hand must change the step.
    """
    from labkit.robot import mocap_id

    model = models.load("panda_position_scene")
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    mujoco.mj_forward(model, data)
    obstacle = model.geom("obstacle").id
    bits = (model.geom_contype[obstacle], model.geom_conaffinity[obstacle])
    pair = CollisionPair("hand_body", "obstacle", d_min=0.02, detection_distance=0.3)
    ik = QPIK(model, collision_pairs=[pair])
    assert (model.geom_contype[obstacle], model.geom_conaffinity[obstacle]) == bits == (0, 0)
    hand = data.xpos[model.geom_bodyid[model.geom("hand_body").id]].copy()
    target = hand + np.array([0.0, 0.0, -0.2])  # straight down from the hand
    far = ik.solve(data, target, dt=0.01)
    assert pair.name not in far.active
    # Put the obstacle just below the hand, in the way of the motion.
    ob_body = model.body(model.geom_bodyid[obstacle]).name
    data.mocap_pos[mocap_id(model, ob_body)] = hand + np.array([0.0, 0.0, -0.08])
    mujoco.mj_forward(model, data)
    near = ik.solve(data, target, dt=0.01)
    assert pair.name in near.active
    assert not np.allclose(near.velocity, far.velocity)


def _arm_on_a_moving_mount(joint):
    """The Panda with a free or ball joint at its base: dofs outside the arm that move the hand."""
    spec = models.spec("panda_position")
    for key in list(spec.keys):  # the keyframes no longer fit the longer qpos
        spec.delete(key)
    root = spec.worldbody.first_body()
    if joint == "free":
        root.add_freejoint()
    else:
        root.add_joint(
            name="mount",
            type=mujoco.mjtJoint.mjJNT_BALL,
            range=[0, 0],
            limited=mujoco.mjtLimited.mjLIMITED_FALSE,
        )
    return spec.compile()


@pytest.mark.parametrize("joint", ["free", "ball"])
def test_every_dof_outside_the_arm_is_frozen(joint):
    """A free or ball joint outside the arm is no decision variable; mink, frozen there, agrees.

    The mount's dofs move the hand, so a solver that let them move would
    reach the target with the base instead of the arm (mink would, left alone:
    its posture task gives a free joint no cost at all).
    """
    model = _arm_on_a_moving_mount(joint)
    assert model.nv == 7 + (6 if joint == "free" else 3)
    data = mujoco.MjData(model)
    data.qpos[:] = model.qpos0
    qadr = [model.jnt_qposadr[model.joint(j).id] for j in ARM]
    data.qpos[qadr] = [0.0, 0.3, 0.0, -1.57, 0.0, 2.0, -0.78]
    mujoco.mj_forward(model, data)
    settings = dict(joints=ARM, posture=PostureTask(1e-2), velocity_limits=1.0)
    pos = data.site_xpos[model.site(SITE).id] + np.array([0.1, 0.05, -0.05])
    ours = QPIK(model, **settings)
    a = ours.solve(data, pos, [0.0, 1.0, 0.0, 0.0], 0.01)
    v = _mink_velocity(ours, data, pos, [0.0, 1.0, 0.0, 0.0], 0.01)
    assert a.active  # the velocity limits bind: the arm alone has to work for it
    np.testing.assert_allclose(a.velocity, v[ours.arm.dof_adr], atol=1e-6)
    # mink's full velocity is exactly zero at every dof outside the arm.
    outside = np.setdiff1d(np.arange(model.nv), ours.arm.dof_adr)
    np.testing.assert_allclose(v[outside], 0.0, atol=1e-12)


def test_a_new_constraint_is_one_new_class():
    """A limit is any object with ``rows`` and ``inequalities(step)``: QPIK needs no edit."""
    from labkit.controllers.qp_limits import Inequalities

    class NoForwardJoint1:
        """dq_1 <= 0: joint1 may only turn backwards."""

        rows = 1

        def inequalities(self, step):
            G = np.zeros((1, step.arm.n))
            G[0, 0] = 1.0
            return Inequalities(G, np.zeros(1), ("joint1:no-forward",))

    model = models.load("panda_position")
    data = mujoco.MjData(model)
    data.qpos[:] = model.key_qpos[0]
    mujoco.mj_forward(model, data)
    ik = QPIK(model, joints=ARM, posture=PostureTask(1e-2))
    target = data.site_xpos[ik.arm.site_id] + np.array([0.0, 0.2, 0.0])
    free = ik.solve(data, target, None, 0.01)
    assert free.dq[0] > 1e-3  # this target turns joint1 forwards
    ik.limits.append(NoForwardJoint1())
    res = ik.solve(data, target, None, 0.01)
    assert res.dq[0] <= 1e-12 and "joint1:no-forward" in res.active
    assert res.n_inequalities == free.n_inequalities + 1
