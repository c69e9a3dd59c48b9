"""Cartesian impedance: the law, the actuator map, holding a static target."""

from __future__ import annotations

import functools

import mujoco
import numpy as np
import pytest
from conftest import needs_menagerie_iiwa, needs_menagerie_panda

from labkit import models
from labkit.controllers import ImpedanceParams, cartesian_impedance, task_space_inertia
from labkit.errors import ActuatorError, InvalidInputError
from labkit.robot import Arm, site_pose

# Models are read-only here: compile each once per module (Menagerie meshes are slow).
_load = functools.lru_cache(maxsize=None)(models.load)

TORQUE_ARMS = [
    "panda",
    pytest.param("menagerie:kuka_iiwa_14", marks=needs_menagerie_iiwa),
]


def _setup(name, qvel=0.0):
    m = _load(name)
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    arm = Arm(m)
    d.qvel[arm.dof_adr] = qvel * np.linspace(-1, 1, arm.n)
    mujoco.mj_forward(m, d)
    return m, d, arm


@pytest.mark.parametrize("name", TORQUE_ARMS)
def test_impedance_law(name):
    m, d, arm = _setup(name, qvel=0.5)
    pos, quat = site_pose(m, d, arm.site_id)
    target = pos + [0.02, -0.01, 0.03]
    k = np.array([300.0, 200.0, 100.0, 20.0, 20.0, 10.0])
    dmp = np.array([30.0, 20.0, 10.0, 1.0, 1.0, 0.5])
    p = ImpedanceParams(
        pos_stiffness=k[:3], ori_stiffness=k[3:], pos_damping=dmp[:3], ori_damping=dmp[3:],
        clip=False,
    )  # fmt: skip
    r = cartesian_impedance(arm, d, target, quat, p)
    jac = np.zeros((6, m.nv))
    mujoco.mj_jacSite(m, d, jac[:3], jac[3:], arm.site_id)
    e = np.concatenate([target - pos, np.zeros(3)])
    f = k * e - dmp * (jac @ d.qvel)
    h = d.qfrc_bias - d.qfrc_spring  # springs count as bias (iiwa copy)
    np.testing.assert_allclose(r.force, f, atol=1e-9)
    np.testing.assert_allclose(r.command, (jac.T @ f + h)[arm.dof_adr], atol=1e-9)


def test_default_damping_is_critical_per_task_axis():
    m, d, arm = _setup("panda")
    pos, quat = site_pose(m, d, arm.site_id)
    r = cartesian_impedance(arm, d, pos, quat, ImpedanceParams(damping_ratio=0.7))
    jac = np.zeros((6, m.nv))
    mujoco.mj_jacSite(m, d, jac[:3], jac[3:], arm.site_id)
    lam = task_space_inertia(m, d, jac, 1e-3).inertia
    np.testing.assert_allclose(r.damping, 0.7 * 2 * np.sqrt(r.stiffness * np.diag(lam)))
    # A damping given for one part overrides only that part.
    default = 2 * np.sqrt(r.stiffness * np.diag(lam))  # ζ = 1
    part = cartesian_impedance(arm, d, pos, quat, ImpedanceParams(pos_damping=[5.0, 6.0, 7.0]))
    np.testing.assert_allclose(part.damping, np.r_[5.0, 6.0, 7.0, default[3:]])
    part = cartesian_impedance(arm, d, pos, quat, ImpedanceParams(ori_damping=0.5))
    np.testing.assert_allclose(part.damping, np.r_[default[:3], 0.5, 0.5, 0.5])


@needs_menagerie_panda
def test_maps_through_the_arm_not_the_tail():
    """Menagerie Panda: 9 dofs, 8 actuators; the chapter's tau_full[-nu:] is wrong."""
    m = _load("menagerie:franka_emika_panda")
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    mujoco.mj_forward(m, d)
    arm = Arm(m)
    pos, _ = site_pose(m, d, arm.site_id)
    r = cartesian_impedance(arm, d, pos + [0.05, 0, 0], params=ImpedanceParams(clip=False))
    jacp = np.zeros((3, m.nv))
    mujoco.mj_jacSite(m, d, jacp, None, arm.site_id)
    tau_full = jacp.T @ r.force + d.qfrc_bias
    np.testing.assert_allclose(r.command, tau_full[arm.dof_adr])
    chapter = tau_full[-m.nu :]  # dofs 1..8: joint2..joint7 and both fingers
    assert chapter.shape == (8,) and r.command.shape == (7,)
    assert not np.allclose(chapter[:7], r.command, atol=1e-3)
    with pytest.raises(ActuatorError):  # and these actuators are position servos
        arm.apply(d, r.command, r.kind)


@pytest.mark.parametrize("name", TORQUE_ARMS)
def test_holds_static_target(name):
    m, d, arm = _setup(name)
    pos, quat = site_pose(m, d, arm.site_id)
    target = pos + np.array([0.03, -0.03, 0.03])
    for _ in range(1500):  # 3 s; the test steps, the controller does not
        r = cartesian_impedance(arm, d, target, quat)
        arm.apply(d, r.command, r.kind)
        mujoco.mj_step(m, d)
    mujoco.mj_forward(m, d)
    assert np.linalg.norm(site_pose(m, d, arm.site_id)[0] - target) < 2e-3
    assert np.linalg.norm(r.error[3:]) < 0.02
    assert np.abs(arm.qdot(d)).max() < 0.05


def test_bad_input_raises_and_leaves_data_untouched():
    m, d, arm = _setup("panda", qvel=0.1)
    pos, quat = site_pose(m, d, arm.site_id)
    before = (d.qpos.copy(), d.qvel.copy(), d.ctrl.copy())
    with pytest.raises(InvalidInputError):
        cartesian_impedance(arm, d, [np.nan, 0, 0], quat)
    with pytest.raises(InvalidInputError):
        cartesian_impedance(arm, d, pos, quat, target_vel=[np.inf] * 6)
    for kw in (
        {"pos_damping": -1.0},
        {"ori_stiffness": [1.0, -1.0, 1.0]},
        {"pos_stiffness": np.nan},
    ):
        with pytest.raises(InvalidInputError):
            ImpedanceParams(**kw)
    for a, b in zip(before, (d.qpos, d.qvel, d.ctrl), strict=True):
        np.testing.assert_array_equal(a, b)
