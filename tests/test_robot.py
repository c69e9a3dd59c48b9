"""Tests of labkit.robot: actuator map, Arm addressing and commands, pose error."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from conftest import needs_menagerie_panda

from labkit import models, robot
from labkit.errors import ActuatorError, InvalidInputError, UnknownNameError
from labkit.robot import ActuatorKind, Arm, Command

JOINTS = [f"joint{i}" for i in range(1, 8)]
TAU_MAX = np.array([87.0, 87, 87, 87, 12, 12, 12])

# A model that breaks every shortcut: a free joint and a ball joint first (so
# nq != nv and every later address shifts), actuators in an order unrelated to
# the joints, and actuators that are not joint-space (site, tendon, ball).
MIXED_XML = """
<mujoco model="mixed">
  <compiler angle="radian"/>
  <option gravity="0 0 -9.81"/>
  <worldbody>
    <body name="base" pos="0 0 1">
      <freejoint name="free"/>
      <geom type="box" size="0.1 0.1 0.1" mass="2"/>
      <site name="thruster" pos="0 0 0.1"/>
      <body name="ball_link" pos="0 0 0.2">
        <joint name="ball" type="ball"/>
        <geom type="capsule" fromto="0 0 0 0 0 0.2" size="0.03" mass="0.5"/>
        <body name="l1" pos="0 0 0.2">
          <joint name="h1" type="hinge" axis="0 1 0" range="-1 1"/>
          <geom type="capsule" fromto="0 0 0 0.2 0 0" size="0.03" mass="0.4"/>
          <body name="l2" pos="0.2 0 0">
            <joint name="h2" type="hinge" axis="0 0 1"/>
            <geom type="capsule" fromto="0 0 0 0.2 0 0" size="0.03" mass="0.3"/>
            <body name="l3" pos="0.2 0 0">
              <joint name="s1" type="slide" axis="1 0 0" range="-0.1 0.1"/>
              <geom type="box" size="0.03 0.03 0.03" mass="0.2"/>
              <body name="l4" pos="0.05 0 0">
                <joint name="t1" type="hinge" axis="1 0 0"/>
                <geom type="capsule" fromto="0 0 0 0.1 0 0" size="0.02" mass="0.1"/>
                <site name="tool" pos="0.1 0.02 0.01"/>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <tendon>
    <fixed name="t1_tendon"><joint joint="t1" coef="1"/></fixed>
  </tendon>
  <actuator>
    <motor name="thrust" site="thruster" gear="0 0 1 0 0 0"/>
    <motor name="m_h2" joint="h2" gear="2" ctrlrange="-1 1"/>
    <position name="p_h1" joint="h1" kp="50" kv="5" ctrlrange="-0.5 0.5"/>
    <motor name="m_tendon" tendon="t1_tendon"/>
    <motor name="m_s1" joint="s1" gear="4"/>
    <motor name="m_ball" joint="ball" gear="1 0 0"/>
  </actuator>
</mujoco>
"""


@pytest.fixture(scope="module")
def mixed() -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_string(MIXED_XML)


@pytest.fixture(scope="module")
def panda() -> mujoco.MjModel:
    return models.load("panda")


@pytest.fixture(scope="module")
def panda_position() -> mujoco.MjModel:
    return models.load("panda_position")


def _random_q(model: mujoco.MjModel, arm: Arm, rng: np.random.Generator) -> np.ndarray:
    lo, hi = model.jnt_range[arm.joint_ids].T
    return rng.uniform(lo, hi)


# --- actuator map ------------------------------------------------------------------


@needs_menagerie_panda
def test_actuator_map_menagerie_panda() -> None:
    model = models.load("menagerie:franka_emika_panda")
    acts = robot.actuator_map(model)
    assert len(acts) == 8
    kp = [4500, 4500, 3500, 3500, 2000, 2000, 2000]
    for a, j, k in zip(acts[:7], JOINTS, kp, strict=True):
        assert a.transmission == "joint" and a.joint == j and a.joint_space
        assert a.kind is ActuatorKind.POSITION
        assert a.kp == k and a.kv == pytest.approx(k / 10)
        assert a.qpos_adr == model.joint(j).qposadr[0]
        assert a.dof_adr == model.joint(j).dofadr[0]
    gripper = acts[7]
    assert gripper.transmission == "tendon" and not gripper.joint_space
    assert gripper.joint is None and gripper.qpos_adr == -1 and gripper.dof_adr == -1
    # ctrl 0..255 remapped onto the finger opening is not a joint-space servo.
    assert gripper.kind is ActuatorKind.OTHER
    arm = Arm(model)
    assert arm.joint_names == JOINTS
    np.testing.assert_array_equal(arm.actuator_ids, np.arange(7))


def test_actuator_map_torque_panda(panda: mujoco.MjModel) -> None:
    acts = robot.actuator_map(panda)
    assert [a.joint for a in acts] == JOINTS
    for a, t in zip(acts, TAU_MAX, strict=True):
        assert a.kind is ActuatorKind.TORQUE and a.transmission == "joint"
        assert a.gear == 1.0 and a.kp == 0.0 and a.kv == 0.0
        assert a.ctrl_range == (-t, t)


def test_actuator_map_position_panda(panda_position: mujoco.MjModel) -> None:
    acts = robot.actuator_map(panda_position)
    assert all(a.kind is ActuatorKind.POSITION for a in acts)
    for a in acts:
        j = panda_position.joint(a.joint)
        assert a.ctrl_range == tuple(j.range)


def test_actuator_map_mixed_model(mixed: mujoco.MjModel) -> None:
    assert (mixed.nq, mixed.nv) == (7 + 4 + 4, 6 + 3 + 4)
    acts = {a.name: a for a in robot.actuator_map(mixed)}
    assert [a.id for a in acts.values()] == list(range(mixed.nu))
    assert acts["thrust"].transmission == "site" and not acts["thrust"].joint_space
    assert acts["m_tendon"].transmission == "tendon" and not acts["m_tendon"].joint_space
    # A ball joint is a joint transmission but not one scalar dof.
    assert acts["m_ball"].joint == "ball" and not acts["m_ball"].joint_space
    # Addresses after the free (7 qpos / 6 dof) and ball (4 / 3) joints.
    assert (acts["p_h1"].qpos_adr, acts["p_h1"].dof_adr) == (11, 9)
    assert (acts["m_h2"].qpos_adr, acts["m_h2"].dof_adr) == (12, 10)
    assert (acts["m_s1"].qpos_adr, acts["m_s1"].dof_adr) == (13, 11)
    assert acts["p_h1"].kind is ActuatorKind.POSITION
    assert (acts["p_h1"].kp, acts["p_h1"].kv) == (50.0, 5.0)
    assert acts["m_h2"].kind is ActuatorKind.TORQUE and acts["m_h2"].gear == 2.0
    assert acts["m_h2"].ctrl_range == (-1.0, 1.0) and acts["m_s1"].ctrl_range is None


# --- Arm addressing ----------------------------------------------------------------


def test_arm_selects_addresses_in_mixed_model(mixed: mujoco.MjModel) -> None:
    arm = Arm(mixed, site="tool")
    # Joint-space actuators in actuator order: m_h2, p_h1, m_s1.
    assert arm.joint_names == ["h2", "h1", "s1"]
    np.testing.assert_array_equal(arm.qpos_adr, [12, 11, 13])
    np.testing.assert_array_equal(arm.dof_adr, [10, 9, 11])
    np.testing.assert_array_equal(arm.actuator_ids, [1, 2, 4])
    data = mujoco.MjData(mixed)
    data.qpos[:] = np.arange(mixed.nq) * 0.01
    data.qvel[:] = np.arange(mixed.nv) * -0.1
    # Named accessors are the independent reference for the addresses.
    for i, j in enumerate(arm.joint_names):
        assert arm.q(data)[i] == data.joint(j).qpos[0]
        assert arm.qdot(data)[i] == data.joint(j).qvel[0]
    np.testing.assert_array_equal(arm.joint_range, [[-np.inf, np.inf], [-1, 1], [-0.1, 0.1]])


def test_arm_q_is_a_copy(panda: mujoco.MjModel) -> None:
    data = mujoco.MjData(panda)
    arm = Arm(panda)
    arm.q(data)[:] = 1.0
    arm.qdot(data)[:] = 1.0
    assert not data.qpos.any() and not data.qvel.any()


def test_arm_jacobian_columns_match_finite_differences(mixed: mujoco.MjModel) -> None:
    arm = Arm(mixed, joints=["h1", "h2", "s1"], site="tool")
    data = mujoco.MjData(mixed)
    rng = np.random.default_rng(3)
    data.qpos[:] = mixed.qpos0
    data.qpos[:3] = [0.1, -0.2, 1.0]
    ball = rng.normal(size=4)
    data.qpos[7:11] = ball / np.linalg.norm(ball)
    data.qpos[arm.qpos_adr] = [0.3, -0.7, 0.05]
    mujoco.mj_forward(mixed, data)
    jac = arm.jacobian(data)
    assert jac.shape == (6, 3)
    h = 1e-6
    base = data.qpos.copy()
    for col, adr in enumerate(arm.qpos_adr):
        poses = []
        for sign in (1, -1):
            data.qpos[:] = base
            data.qpos[adr] += sign * h
            mujoco.mj_kinematics(mixed, data)
            poses.append(robot.site_pose(mixed, data, "tool"))
        (p1, q1), (p0, q0) = poses
        np.testing.assert_allclose((p1 - p0) / (2 * h), jac[:3, col], atol=1e-6)
        # orientation_error(q0, q1) is the world rotation vector from q0 to q1.
        omega = robot.orientation_error(q0, q1) / (2 * h)
        np.testing.assert_allclose(omega, jac[3:, col], atol=1e-6)


@pytest.mark.parametrize("bad", ["t1", "ball", "free"])
def test_arm_rejects_joints_without_a_scalar_actuator(mixed: mujoco.MjModel, bad: str) -> None:
    with pytest.raises(ActuatorError, match=repr(bad)):
        Arm(mixed, joints=["h1", bad], site=None)


def test_arm_without_joint_actuators_raises() -> None:
    model = mujoco.MjModel.from_xml_string(
        '<mujoco><worldbody><body><joint name="j"/><geom size="0.1"/><site name="s"/></body>'
        '</worldbody><actuator><motor site="s" gear="1 0 0 0 0 0"/></actuator></mujoco>'
    )
    with pytest.raises(ActuatorError, match="site"):
        Arm(model, site=None)


def test_arm_mass_matrix_is_the_arm_block(mixed: mujoco.MjModel) -> None:
    arm = Arm(mixed, joints=["s1", "h1", "h2"], site=None)
    data = mujoco.MjData(mixed)
    data.qpos[:] = mixed.qpos0
    data.qpos[arm.qpos_adr] = [0.05, 0.4, -1.0]
    mujoco.mj_forward(mixed, data)
    m = arm.mass_matrix(data)
    # Reference: M times unit vectors through mj_mulM, a separate code path.
    ref = np.zeros((arm.n, arm.n))
    for col, dof in enumerate(arm.dof_adr):
        unit, res = np.zeros(mixed.nv), np.zeros(mixed.nv)
        unit[dof] = 1.0
        mujoco.mj_mulM(mixed, data, res, unit)
        ref[:, col] = res[arm.dof_adr]
    np.testing.assert_allclose(m, ref, atol=1e-12)
    np.testing.assert_allclose(m, m.T, atol=1e-12)
    assert np.all(np.linalg.eigvalsh(m) > 0)


# --- commands ----------------------------------------------------------------------


def test_torque_command_divides_by_gear_and_clips(mixed: mujoco.MjModel) -> None:
    arm = Arm(mixed, joints=["h2", "s1"], site=None)
    ctrl = np.full(mixed.nu, 0.25)
    out = arm.ctrl_for([1.0, 2.0], Command.TORQUE, ctrl)
    # gear 2 -> 0.5, gear 4 -> 0.5; the other actuators keep their value.
    np.testing.assert_array_equal(out, [0.25, 0.5, 0.25, 0.25, 0.5, 0.25])
    assert ctrl[1] == 0.25  # a new array, the input untouched
    out = arm.ctrl_for([10.0, -40.0], "torque", ctrl)
    assert out[1] == 1.0  # 10 / 2 = 5 clipped to ctrlrange [-1, 1]
    assert out[4] == -10.0  # no ctrlrange on m_s1
    # The physics agrees: the generalised actuator force is the commanded torque.
    data = mujoco.MjData(mixed)
    data.ctrl[:] = arm.ctrl_for([1.5, -3.0], Command.TORQUE, np.zeros(mixed.nu))
    mujoco.mj_forward(mixed, data)
    np.testing.assert_allclose(data.qfrc_actuator[arm.dof_adr], [1.5, -3.0])


GEARED_XML = """
<mujoco model="geared">
  <compiler angle="radian"/>
  <option gravity="0 0 0"/>
  <worldbody>
    <body name="a"><joint name="a" axis="0 0 1"/><geom size="0.1" mass="1"/></body>
    <body name="b" pos="1 0 0"><joint name="b" axis="0 0 1"/><geom size="0.1" mass="1"/></body>
    <body name="c" pos="2 0 0"><joint name="c" axis="0 0 1"/><geom size="0.1" mass="1"/></body>
  </worldbody>
  <actuator>
    <general name="act_a" joint="a" gear="2" gainprm="5"/>
    <position name="act_b" joint="b" gear="2" kp="100" kv="10"/>
    <velocity name="act_c" joint="c" gear="3" kv="4"/>
  </actuator>
</mujoco>
"""


@pytest.mark.parametrize(
    ("joint", "kind", "value"),
    [("a", Command.TORQUE, 3.0), ("b", Command.POSITION, 0.3), ("c", Command.VELOCITY, -0.5)],
)
def test_commands_respect_gain_and_gear(joint: str, kind: Command, value: float) -> None:
    # Reference: the generalised force MuJoCo itself makes from the ctrl.
    model = mujoco.MjModel.from_xml_string(GEARED_XML)
    arm = Arm(model, joints=[joint], site=None)
    data = mujoco.MjData(model)
    data.ctrl[:] = arm.ctrl_for([value], kind, data.ctrl)
    dof = model.joint(joint).dofadr[0]
    if kind is Command.TORQUE:
        assert arm.actuators[0].gain == 5.0
        mujoco.mj_forward(model, data)
        np.testing.assert_allclose(data.qfrc_actuator[dof], value)  # 3 = gear 2 * gain 5 * 0.3
        return
    # At the commanded position (or velocity) a servo pushes no more, and
    # off it, it pushes back towards it.
    if kind is Command.POSITION:
        data.qpos[model.joint(joint).qposadr[0]] = value
    else:
        data.qvel[dof] = value
    mujoco.mj_forward(model, data)
    np.testing.assert_allclose(data.qfrc_actuator[dof], 0.0, atol=1e-12)
    if kind is Command.POSITION:
        data.qpos[model.joint(joint).qposadr[0]] = value - 0.1
    else:
        data.qvel[dof] = value - 0.1
    mujoco.mj_forward(model, data)
    assert data.qfrc_actuator[dof] > 0


def test_zero_gain_actuator_is_not_a_torque_actuator() -> None:
    model = mujoco.MjModel.from_xml_string(GEARED_XML.replace('gainprm="5"', 'gainprm="0"'))
    assert robot.actuator_map(model)[0].kind is ActuatorKind.OTHER
    with pytest.raises(ActuatorError, match="act_a"):
        Arm(model, joints=["a"], site=None).ctrl_for([1.0], Command.TORQUE, np.zeros(3))


def test_torque_command_on_panda_clips_at_torque_limits(panda: mujoco.MjModel) -> None:
    arm = Arm(panda)
    data = mujoco.MjData(panda)
    arm.apply(data, [100, -100, 10, 0, 20, -20, 5], Command.TORQUE)
    np.testing.assert_array_equal(data.ctrl, [87, -87, 10, 0, 12, -12, 5])


def test_unknown_command_kind_raises_labkit_error(panda: mujoco.MjModel) -> None:
    arm = Arm(panda)
    data = mujoco.MjData(panda)
    with pytest.raises(InvalidInputError, match="torque, position, velocity"):
        arm.apply(data, np.zeros(7), "tourque")
    np.testing.assert_array_equal(data.ctrl, 0.0)
    assert Arm(panda, joints="joint3").joint_names == ["joint3"]  # a name, not its letters


def test_torque_to_position_servos_raises(panda_position: mujoco.MjModel) -> None:
    arm = Arm(panda_position)
    with pytest.raises(ActuatorError, match="position"):
        arm.ctrl_for(np.zeros(7), Command.TORQUE, np.zeros(7))
    with pytest.raises(ActuatorError):
        Arm(models.load("panda")).ctrl_for(np.zeros(7), Command.POSITION, np.zeros(7))


def test_position_targets_clipped_to_ctrlrange(panda_position: mujoco.MjModel) -> None:
    arm = Arm(panda_position)
    lo, hi = panda_position.actuator_ctrlrange.T
    cmd = np.array([5.0, -5.0, 0.1, 1.0, -0.2, 10.0, -10.0])
    out = arm.ctrl_for(cmd, Command.POSITION, np.zeros(7))
    np.testing.assert_array_equal(out, np.clip(cmd, lo, hi))
    assert out[3] == -0.0698 and out[0] == 2.8973 and out[2] == 0.1


@pytest.mark.parametrize(
    "bad", [[np.nan, 0, 0, 0, 0, 0, 0], [0, 0, np.inf, 0, 0, 0, 0], [0, 0, 0], "x"]
)
def test_bad_command_raises_and_leaves_ctrl(panda: mujoco.MjModel, bad) -> None:
    arm = Arm(panda)
    data = mujoco.MjData(panda)
    data.ctrl[:] = np.arange(7) + 0.5
    before = data.ctrl.copy()
    with pytest.raises(InvalidInputError):
        arm.apply(data, bad, Command.TORQUE)
    np.testing.assert_array_equal(data.ctrl, before)


def test_bias_holds_the_torque_panda(panda: mujoco.MjModel) -> None:
    arm = Arm(panda)
    data = mujoco.MjData(panda)
    mujoco.mj_resetDataKeyframe(panda, data, panda.key("home").id)
    for _ in range(200):
        mujoco.mj_forward(panda, data)
        arm.apply(data, arm.bias(data), Command.TORQUE)
        mujoco.mj_step(panda, data)
    np.testing.assert_allclose(arm.q(data), arm.keyframe_q("home"), atol=1e-6)


def test_bias_leaves_out_what_gravcomp_already_applies() -> None:
    model = models.load("panda", gravcomp=True)
    arm = Arm(model)
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    mujoco.mj_forward(model, data)
    assert np.abs(data.qfrc_bias).max() > 1.0  # gravity is there ...
    np.testing.assert_allclose(arm.bias(data), 0.0, atol=1e-9)  # ... and already cancelled


# --- frames and errors -------------------------------------------------------------


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return np.array(
        [
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        ]
    )


def _axis_angle_quat(axis: np.ndarray, angle: float) -> np.ndarray:
    axis = axis / np.linalg.norm(axis)
    return np.r_[np.cos(angle / 2), np.sin(angle / 2) * axis]


@pytest.mark.parametrize("angle", [1e-3, 0.4, 2.0, 3.1])
def test_pose_error_recovers_a_constructed_rotation(angle: float) -> None:
    rng = np.random.default_rng(int(angle * 1000))
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    # Target = a world-frame rotation by angle about axis applied to q.
    target = _quat_mul(_axis_angle_quat(axis, angle), q)
    pos, tpos = rng.normal(size=3), rng.normal(size=3)
    err = robot.pose_error(pos, q, tpos, target)
    np.testing.assert_allclose(err[:3], tpos - pos, atol=1e-12)
    np.testing.assert_allclose(err[3:], angle * axis, atol=1e-9)
    # q and -q are the same rotation: the error must not change.
    np.testing.assert_allclose(robot.pose_error(pos, -q, tpos, -target), err, atol=1e-9)


def test_orientation_error_takes_the_short_way() -> None:
    q = np.array([1.0, 0, 0, 0])
    # 350 degrees about z is -10 degrees about z.
    target = _axis_angle_quat(np.array([0, 0, 1.0]), np.deg2rad(350))
    np.testing.assert_allclose(
        robot.orientation_error(q, target), [0, 0, -np.deg2rad(10)], atol=1e-9
    )


def test_pose_error_linearisation_matches_the_arm_jacobian(panda: mujoco.MjModel) -> None:
    arm = Arm(panda)
    data = mujoco.MjData(panda)
    rng = np.random.default_rng(11)
    for _ in range(5):
        data.qpos[arm.qpos_adr] = _random_q(panda, arm, rng)
        mujoco.mj_forward(panda, data)
        pos, quat = robot.site_pose(panda, data, "attachment_site")
        # A target close to the current pose: the error is small, so
        # e(q + dq) = e(q) - J dq holds to first order.
        tpos = pos + rng.normal(scale=0.01, size=3)
        tquat = _quat_mul(_axis_angle_quat(rng.normal(size=3), 0.01), quat)
        e0 = robot.pose_error(pos, quat, tpos, tquat)
        jac = arm.jacobian(data)
        ref = np.zeros((6, panda.nv))  # MuJoCo's own, for the rows and full options
        mujoco.mj_jacSite(panda, data, ref[:3], ref[3:], panda.site("attachment_site").id)
        np.testing.assert_allclose(jac, ref[:, arm.dof_adr])
        np.testing.assert_allclose(arm.jacobian(data, rows=3), ref[:3, arm.dof_adr])
        full = arm.jacobian(data, full=True)
        assert full.shape == (6, panda.nv)
        np.testing.assert_allclose(full[:, arm.dof_adr], ref[:, arm.dof_adr])
        np.testing.assert_array_equal(np.delete(full, arm.dof_adr, axis=1), 0.0)
        dq = rng.normal(size=arm.n) * 1e-5
        data.qpos[arm.qpos_adr] += dq
        mujoco.mj_kinematics(panda, data)
        e1 = robot.pose_error(*robot.site_pose(panda, data, "attachment_site"), tpos, tquat)
        predicted = e0 - jac @ dq
        # Residual is second order: far below the first-order change |J dq|.
        assert np.linalg.norm(e1 - predicted) < 2e-2 * np.linalg.norm(jac @ dq)


def test_pose_error_rejects_bad_targets() -> None:
    with pytest.raises(InvalidInputError):
        robot.pose_error(np.zeros(3), [1, 0, 0, 0], [np.nan, 0, 0], [1, 0, 0, 0])
    with pytest.raises(InvalidInputError):
        robot.pose_error(np.zeros(3), [1, 0, 0, 0], [0, 0, 0], [0, 0, 0, 0])
    with pytest.raises(InvalidInputError):
        robot.pose_error(np.zeros(3), [1, 0, 0, 0], [0, 0, 0], [1, 0, 0])


def test_site_pose_matches_site_frame(panda: mujoco.MjModel) -> None:
    data = mujoco.MjData(panda)
    mujoco.mj_resetDataKeyframe(panda, data, panda.key("home").id)
    mujoco.mj_forward(panda, data)
    pos, quat = robot.site_pose(panda, data, "attachment_site")
    mat = np.empty(9)
    mujoco.mju_quat2Mat(mat, quat)
    sid = panda.site("attachment_site").id
    np.testing.assert_allclose(mat, data.site_xmat[sid], atol=1e-12)
    np.testing.assert_array_equal(pos, data.site_xpos[sid])
    # At home the tool points straight down.
    np.testing.assert_allclose(mat.reshape(3, 3)[:, 2], [0, 0, -1], atol=1e-4)


# --- names -------------------------------------------------------------------------


def test_unknown_site_lists_sites(panda: mujoco.MjModel) -> None:
    with pytest.raises(UnknownNameError) as info:
        robot.site_id(panda, "tcp")
    assert "'tcp'" in str(info.value)
    assert "attachment_site" in str(info.value) and "elbow_site" in str(info.value)
    with pytest.raises(UnknownNameError, match="attachment_site"):
        Arm(panda, site="tcp")
    with pytest.raises(UnknownNameError, match="attachment_site"):
        robot.site_pose(panda, mujoco.MjData(panda), "tcp")


def test_unknown_joint_lists_joints(panda: mujoco.MjModel) -> None:
    with pytest.raises(UnknownNameError) as info:
        Arm(panda, joints=["joint1", "joint8"])
    msg = str(info.value)
    assert "'joint8'" in msg and all(j in msg for j in JOINTS)
    with pytest.raises(UnknownNameError, match="joint4"):
        robot.joint_id(panda, "elbow")


def test_unknown_body_keyframe_and_mocap() -> None:
    model = models.load("panda_scene")
    with pytest.raises(UnknownNameError, match="hand"):
        robot.body_id(model, "gripper")
    with pytest.raises(UnknownNameError, match="home"):
        Arm(model).keyframe_q("rest")
    with pytest.raises(UnknownNameError, match="mocap"):
        robot.mocap_id(model, "hand")
    assert robot.mocap_id(model, "target") != robot.mocap_id(model, "obstacle")


def test_joint_with_two_actuators_is_listed_once() -> None:
    """A position + velocity servo pair on one joint (a common MJCF idiom)."""
    model = mujoco.MjModel.from_xml_string(
        GEARED_XML.replace(
            '<velocity name="act_c" joint="c" gear="3" kv="4"/>',
            '<velocity name="act_c" joint="c" gear="3" kv="4"/>\n'
            '    <velocity name="act_b_vel" joint="b" kv="1"/>',
        )
    )
    arm = Arm(model, site=None)
    assert arm.joint_names == ["a", "b", "c"]
    # The first actuator of joint b (the position servo) is the arm's.
    np.testing.assert_array_equal(arm.actuator_ids, [0, 1, 2])
    assert arm.kinds[1] is ActuatorKind.POSITION
    with pytest.raises(InvalidInputError, match="twice"):
        Arm(model, joints=["a", "a"], site=None)


def test_zero_gear_actuator_is_not_commandable() -> None:
    model = mujoco.MjModel.from_xml_string(
        GEARED_XML.replace('gear="2" gainprm', 'gear="0" gainprm')
    )
    assert robot.actuator_map(model)[0].kind is ActuatorKind.OTHER
    with pytest.raises(ActuatorError, match="act_a"):
        Arm(model, joints=["a"], site=None).ctrl_for([1.0], Command.TORQUE, np.zeros(3))


def test_bias_also_cancels_joint_springs() -> None:
    """Springs are potential forces like gravity: holding still means cancelling both."""
    model = mujoco.MjModel.from_xml_string(
        """
        <mujoco><worldbody><body name="link">
          <joint name="a" axis="1 0 0" stiffness="5" springref="0.4"/>
          <geom type="capsule" fromto="0 0 0 0 0.3 0" size="0.02" mass="1"/>
        </body></worldbody>
        <actuator><motor joint="a" gear="2"/></actuator></mujoco>"""
    )
    arm = Arm(model, site=None)
    data = mujoco.MjData(model)
    data.qpos[0] = -0.3
    mujoco.mj_forward(model, data)
    assert abs(data.qfrc_spring[0]) > 1.0 and abs(data.qfrc_bias[0]) > 0.1
    data.ctrl[:] = arm.ctrl_for(arm.bias(data), Command.TORQUE, data.ctrl)
    mujoco.mj_forward(model, data)
    assert abs(data.qacc[0]) < 1e-9  # gravity and spring both held
    np.testing.assert_allclose(arm.bias(data, springs=False), data.qfrc_bias[[0]])
