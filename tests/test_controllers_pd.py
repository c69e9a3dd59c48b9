"""Joint PD with bias compensation and torque limits."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from labkit import models
from labkit.controllers import PDParams, joint_pd
from labkit.errors import InvalidInputError
from labkit.robot import Arm, Command

# Arm first, free body last: the arm's dofs are the *head* of qvel, so the
# chapter's "tail of qfrc_bias" shortcut would read the free body's dofs.
ARM_THEN_FREE = """
<mujoco><compiler angle="radian"/><option gravity="0 0 -9.81"/>
<worldbody>
  <body name="l1" pos="0 0 1"><joint name="a" axis="0 1 0" range="-2 2"/>
    <geom type="capsule" fromto="0 0 0 .3 0 0" size=".03" mass="1"/>
    <body name="l2" pos=".3 0 0"><joint name="b" axis="0 1 0" range="-2 2"/>
      <geom type="capsule" fromto="0 0 0 .3 0 0" size=".03" mass="1"/>
      <site name="tip" pos=".3 0 0"/></body></body>
  <body name="box" pos="1 0 1"><freejoint/><geom type="box" size=".1 .1 .1" mass="5"/></body>
</worldbody>
<actuator>
  <motor joint="a" ctrlrange="-30 30"/><motor joint="b" gear="2" ctrlrange="-5 5"/>
</actuator>
</mujoco>"""


def _panda(name="panda"):
    m = models.load(name)
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    mujoco.mj_forward(m, d)
    return m, d, Arm(m)


def test_pd_formula_and_bias_at_the_arm_dofs():
    m = mujoco.MjModel.from_xml_string(ARM_THEN_FREE)
    d = mujoco.MjData(m)
    d.qpos[:2] = [0.3, -0.4]
    d.qvel[:2] = [0.5, -1.0]
    d.qvel[2:] = 0.7  # the free body moves too
    mujoco.mj_forward(m, d)
    arm = Arm(m, site="tip")
    qd, vd, ff = np.array([0.5, 0.1]), np.array([0.2, 0.0]), np.array([0.3, -0.2])
    r = joint_pd(
        arm, d, qd, PDParams(kp=[20.0, 10.0], kd=[2.0, 1.0], clip=False), qd_des=vd, tau_ff=ff
    )
    fb = np.array([20.0, 10.0]) * (qd - d.qpos[:2]) + np.array([2.0, 1.0]) * (vd - d.qvel[:2])
    np.testing.assert_allclose(r.feedback, fb)
    np.testing.assert_allclose(r.bias, d.qfrc_bias[:2])
    assert np.abs(d.qfrc_bias[-2:] - d.qfrc_bias[:2]).max() > 1.0  # the tail is different
    np.testing.assert_allclose(r.command, fb + d.qfrc_bias[:2] + ff)
    assert r.kind is Command.TORQUE
    p_off = PDParams(kp=[20.0, 10.0], kd=[2.0, 1.0], bias_compensation=False)
    off = joint_pd(arm, d, qd, p_off, qd_des=vd)
    np.testing.assert_allclose(off.command, fb)


def test_torque_limits_from_force_and_control_ranges():
    m = mujoco.MjModel.from_xml_string(ARM_THEN_FREE)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    arm = Arm(m, site="tip")
    r = joint_pd(arm, d, [2.0, -2.0], PDParams(kp=1000.0, kd=0.0))
    # joint a: ctrl range ±30 with gear 1; joint b: ±5 with gear 2 -> ±10 N m.
    np.testing.assert_allclose(r.command, [30.0, -10.0])
    assert r.clipped and abs(r.unclipped[0]) > 30
    # The Arm maps the torque back to ctrl = torque / gear, inside ctrlrange.
    np.testing.assert_allclose(arm.ctrl_for(r.command, r.kind, d.ctrl), [30.0, -5.0])


def test_default_damping_uses_the_joint_inertia():
    m, d, arm = _panda()
    r = joint_pd(arm, d, arm.q(d), PDParams(kp=100.0, damping_ratio=0.8))
    full = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, full)
    np.testing.assert_allclose(r.kd, 0.8 * 2 * np.sqrt(100.0 * np.diag(full)[arm.dof_adr]))


def test_gravcomp_model_is_not_compensated_twice():
    m, d, arm = _panda("panda_position")  # compiled with gravity compensation
    assert m.ngravcomp > 0 and np.abs(d.qfrc_bias).max() > 1.0
    r = joint_pd(arm, d, arm.q(d), PDParams(kp=0.0, kd=0.0, clip=False))
    np.testing.assert_allclose(r.bias, 0.0, atol=1e-9)  # gravity is already cancelled


def test_step_response_needs_bias_compensation():
    m, d, arm = _panda()
    q_start = arm.q(d)
    step = np.array([0.2, -0.15, 0.1, 0.2, -0.1, 0.15, 0.1])
    q_des = q_start + step
    results = {}
    for comp in (True, False):
        mujoco.mj_resetDataKeyframe(m, d, 0)
        mujoco.mj_forward(m, d)
        p = PDParams(kp=200.0, bias_compensation=comp)
        peak = 0.0
        for _ in range(1500):  # 3 s
            r = joint_pd(arm, d, q_des, p)
            arm.apply(d, r.command, r.kind)
            mujoco.mj_step(m, d)
            peak = max(peak, float(np.max((arm.q(d) - q_des) * np.sign(step))))
        results[comp] = (np.abs(arm.q(d) - q_des).max(), peak)
    err_on, overshoot = results[True]
    err_off, _ = results[False]
    assert err_on < 2e-3
    assert overshoot < 0.02  # near-critical damping: barely overshoots a 0.1-0.2 rad step
    assert err_off > 10 * err_on  # gravity sag: K_p e = g(q) without the bias term


def test_bad_input_raises_and_leaves_data_untouched():
    m, d, arm = _panda()
    before = (d.qpos.copy(), d.qvel.copy(), d.ctrl.copy())
    with pytest.raises(InvalidInputError):
        joint_pd(arm, d, [np.nan] * arm.n)
    with pytest.raises(InvalidInputError):
        joint_pd(arm, d, [0.0] * 3)
    with pytest.raises(InvalidInputError):
        joint_pd(arm, d, arm.q(d), qd_des=[np.inf] * arm.n)
    for kw in ({"kp": -1.0}, {"kd": -0.5}, {"kd": [1.0, np.nan]}, {"damping_ratio": -1}):
        with pytest.raises(InvalidInputError):
            PDParams(**kw)
    with pytest.raises(InvalidInputError):
        joint_pd(arm, d, arm.q(d), PDParams(kp=[1.0, 2.0]))
    for a, b in zip(before, (d.qpos, d.qvel, d.ctrl), strict=True):
        np.testing.assert_array_equal(a, b)


def test_torque_limits_scale_with_gear_and_gain():
    """Joint torque = gear * clamp(gain * ctrl, forcerange): limits follow both."""
    from labkit.controllers.joint_space import compute_torque_limits

    xml = """
    <mujoco>
      <worldbody><body><joint name="a" type="hinge"/><geom size="0.1" mass="1"/>
        <body pos="0 0 1"><joint name="b" type="hinge"/><geom size="0.1" mass="1"/>
          <body pos="0 0 1"><joint name="c" type="hinge" actuatorfrcrange="-1.5 1.5"/>
            <geom size="0.1" mass="1"/></body></body>
      </body></worldbody>
      <actuator>
        <motor joint="a" gear="2" ctrlrange="-1 1"/>
        <general joint="b" gear="3" gainprm="4" ctrlrange="-1 1" forcerange="-2 2"/>
        <motor joint="c" gear="2" ctrlrange="-10 10"/>
      </actuator>
    </mujoco>"""
    model = mujoco.MjModel.from_xml_string(xml)
    lo, hi = compute_torque_limits(Arm(model, site=None))
    # a: gear 2 * ctrl 1 -> 2; b: min(gain 4 * ctrl 1, force 2) * gear 3 -> 6;
    # c: gear 2 * ctrl 10 = 20, but the joint's actuatorfrcrange caps it at 1.5.
    np.testing.assert_allclose(hi, [2.0, 6.0, 1.5])
    np.testing.assert_allclose(lo, [-2.0, -6.0, -1.5])
    # Independent check: MuJoCo's own actuator force at saturation.
    data = mujoco.MjData(model)
    data.ctrl[:] = [5.0, 5.0, 50.0]  # beyond the range: clamped by MuJoCo too
    mujoco.mj_forward(model, data)
    np.testing.assert_allclose(data.qfrc_actuator, hi)
    data.ctrl[:] = [-5.0, -5.0, -50.0]
    mujoco.mj_forward(model, data)
    np.testing.assert_allclose(data.qfrc_actuator, lo)


def test_torque_limits_ignore_a_servo_ctrlrange():
    """A position servo's ctrlrange bounds its target, not its torque."""
    from labkit.controllers.joint_space import compute_torque_limits

    model = models.load("panda_position")
    lo, hi = compute_torque_limits(Arm(model))
    # Only the force range (±87 / ±12 N m) limits the torque, not kp * ctrlrange.
    np.testing.assert_allclose(hi, model.actuator_forcerange[:, 1])
    np.testing.assert_allclose(lo, model.actuator_forcerange[:, 0])
