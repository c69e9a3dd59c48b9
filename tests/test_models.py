"""Tests of labkit.models and the built-in MJCF files (the Panda above all)."""

from __future__ import annotations

import os
import subprocess
import sys
import zipfile
from pathlib import Path

import mujoco
import numpy as np
import pytest
from conftest import REPO, needs_menagerie_panda

from labkit import models
from labkit.errors import UnknownNameError

PANDAS = ["panda", "panda_scene", "panda_position", "panda_position_scene"]
JOINTS = [f"joint{i}" for i in range(1, 8)]

# Franka Emika Panda datasheet values, typed in here independently of the XML.
Q_MIN = np.array([-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973])
Q_MAX = np.array([2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973])
DQ_MAX = np.array([2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61])
TAU_MAX = np.array([87.0, 87, 87, 87, 12, 12, 12])
HOME = np.array([0, 0, 0, -1.5708, 0, 1.5708, -0.7853])


def _joint_qpos_adr(model: mujoco.MjModel) -> np.ndarray:
    return np.array([model.joint(j).qposadr[0] for j in JOINTS])


def _rotation_angle(r1: np.ndarray, r2: np.ndarray) -> float:
    """Angle of the rotation between two rotation matrices (radians)."""
    c = (np.trace(r1.T @ r2) - 1.0) / 2.0
    return float(np.arccos(np.clip(c, -1.0, 1.0)))


# --- loading -------------------------------------------------------------------


@pytest.mark.parametrize("name", models.names())
def test_every_builtin_loads_and_steps(name: str) -> None:
    model = models.load(name)
    assert model.opt.timestep > 0
    data = mujoco.MjData(model)
    if model.nkey:
        mujoco.mj_resetDataKeyframe(model, data, 0)
    for _ in range(20):
        mujoco.mj_step(model, data)
    assert np.all(np.isfinite(data.qpos))
    # The registered file is the one that loads.
    assert models.path(name).is_file()


def test_builtin_registry_covers_the_pandas() -> None:
    for name in PANDAS:
        assert name in models.names()
        assert models.BUILTIN[name].doc


@pytest.mark.parametrize("bad", ["pandaa", "", "menagerie", "Panda"])
def test_unknown_name_lists_valid_names(bad: str) -> None:
    with pytest.raises(UnknownNameError) as info:
        models.load(bad)
    msg = str(info.value)
    assert repr(bad) in msg
    for name in models.names():
        assert name in msg


@pytest.mark.parametrize("bad", [None, 3, Path("panda.xml")])
def test_non_string_name_raises_labkit_error(bad) -> None:
    with pytest.raises(UnknownNameError, match="built-in models are"):
        models.load(bad)


def test_unknown_menagerie_robot_raises() -> None:
    with pytest.raises(UnknownNameError, match="no_such_robot"):
        models.load("menagerie:no_such_robot")


# --- the Panda's facts ------------------------------------------------------------


@pytest.mark.parametrize("name", PANDAS)
def test_panda_structure_and_limits(name: str) -> None:
    model = models.load(name)
    # Seven hinges, no fingers: nq == nv == nu == 7 for every variant.
    assert model.nq == model.nv == model.nu == 7
    ids = [model.joint(j).id for j in JOINTS]
    assert all(model.jnt_type[i] == mujoco.mjtJoint.mjJNT_HINGE for i in ids)
    assert np.all(model.jnt_limited[ids])
    np.testing.assert_array_equal(model.jnt_range[ids, 0], Q_MIN)
    np.testing.assert_array_equal(model.jnt_range[ids, 1], Q_MAX)
    # Torque limits hold at the joints whatever the actuator.
    np.testing.assert_array_equal(model.jnt_actfrcrange[ids], np.c_[-TAU_MAX, TAU_MAX])
    np.testing.assert_array_equal(model.numeric("velocity_limit").data, DQ_MAX)
    for site in ("attachment_site", "elbow_site"):
        assert model.site(site).id >= 0


def test_panda_torque_actuators_are_the_torque_limits() -> None:
    model = models.load("panda")
    for i, j in enumerate(JOINTS):
        assert model.joint(model.actuator_trnid[i, 0]).name == j
        assert model.actuator_biastype[i] == mujoco.mjtBias.mjBIAS_NONE
        assert model.actuator_gear[i, 0] == 1.0
        np.testing.assert_array_equal(model.actuator_ctrlrange[i], [-TAU_MAX[i], TAU_MAX[i]])


def test_panda_position_servos_span_the_joint_range() -> None:
    model = models.load("panda_position")
    kp = np.array([4500, 4500, 3500, 3500, 2000, 2000, 2000.0])
    for i, j in enumerate(JOINTS):
        assert model.joint(model.actuator_trnid[i, 0]).name == j
        np.testing.assert_array_equal(model.actuator_ctrlrange[i], [Q_MIN[i], Q_MAX[i]])
        np.testing.assert_array_equal(model.actuator_forcerange[i], [-TAU_MAX[i], TAU_MAX[i]])
        assert model.actuator_gainprm[i, 0] == kp[i]
        np.testing.assert_allclose(model.actuator_biasprm[i, :3], [0, -kp[i], -kp[i] / 10])


@pytest.mark.parametrize("name", PANDAS)
def test_panda_home_keyframe(name: str) -> None:
    model = models.load(name)
    key = model.key("home")
    np.testing.assert_array_equal(key.qpos[_joint_qpos_adr(model)], HOME)
    # A position servo's home target is the home pose, a motor's is zero torque.
    want_ctrl = HOME if "position" in name else np.zeros(7)
    np.testing.assert_array_equal(key.ctrl, want_ctrl)


@pytest.mark.parametrize("name", ["panda_scene", "panda_position_scene"])
def test_panda_scene_mocaps_are_visual_only(name: str) -> None:
    model = models.load(name)
    for body in ("target", "obstacle"):
        b = model.body(body)
        assert model.body_mocapid[b.id] >= 0
        geoms = [g for g in range(model.ngeom) if model.geom_bodyid[g] == b.id]
        assert geoms
        assert not np.any(model.geom_contype[geoms]) and not np.any(model.geom_conaffinity[geoms])
    assert model.geom("floor").type == mujoco.mjtGeom.mjGEOM_PLANE
    assert model.nlight >= 1
    # At home nothing touches anything: the obstacle is visual and the arm clears the floor.
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    mujoco.mj_forward(model, data)
    assert data.ncon == 0


@needs_menagerie_panda
def test_panda_forward_kinematics_matches_menagerie() -> None:
    ours = models.load("panda")
    ref = models.load("menagerie:franka_emika_panda")
    d_ours, d_ref = mujoco.MjData(ours), mujoco.MjData(ref)
    s_ours, s_ref = ours.site("attachment_site").id, ref.site("attachment_site").id
    a_ours, a_ref = _joint_qpos_adr(ours), _joint_qpos_adr(ref)
    # Sample inside the Menagerie's own limits, an independent source for the ranges.
    lo, hi = ref.jnt_range[[ref.joint(j).id for j in JOINTS]].T
    rng = np.random.default_rng(20190101)
    pos_err, rot_err = [], []
    for _ in range(100):
        q = rng.uniform(lo, hi)
        d_ours.qpos[a_ours] = q
        d_ref.qpos[a_ref] = q
        mujoco.mj_kinematics(ours, d_ours)
        mujoco.mj_kinematics(ref, d_ref)
        pos_err.append(np.linalg.norm(d_ours.site_xpos[s_ours] - d_ref.site_xpos[s_ref]))
        rot_err.append(
            _rotation_angle(
                d_ours.site_xmat[s_ours].reshape(3, 3), d_ref.site_xmat[s_ref].reshape(3, 3)
            )
        )
    assert max(pos_err) < 1e-3, f"attachment_site position off by {max(pos_err):.2e} m"
    assert max(rot_err) < 1e-2, f"attachment_site orientation off by {max(rot_err):.2e} rad"


@needs_menagerie_panda
def test_panda_dynamics_close_to_menagerie() -> None:
    # Both carry Gaz et al.'s link inertials; only the hand differs (ours is a
    # box estimate, the Menagerie's adds two fingers), so gravity torques and
    # the inertia matrix agree to a few percent and a typo in a link would not.
    ours = models.load("panda")
    ref = models.load("menagerie:franka_emika_panda/panda")
    d_ours, d_ref = mujoco.MjData(ours), mujoco.MjData(ref)
    a_ours, a_ref = _joint_qpos_adr(ours), _joint_qpos_adr(ref)
    dof_ref = np.array([ref.joint(j).dofadr[0] for j in JOINTS])
    np.testing.assert_allclose(ours.body_mass.sum(), ref.body_mass.sum(), atol=0.05)
    rng = np.random.default_rng(2019)
    lo, hi = ours.jnt_range[[ours.joint(j).id for j in JOINTS]].T
    for _ in range(10):
        q = rng.uniform(lo, hi)
        d_ours.qpos[a_ours] = q
        d_ref.qpos[a_ref] = q
        mujoco.mj_forward(ours, d_ours)
        mujoco.mj_forward(ref, d_ref)
        g_ours, g_ref = d_ours.qfrc_bias, d_ref.qfrc_bias[dof_ref]
        assert np.linalg.norm(g_ours - g_ref) < 0.05 * np.linalg.norm(g_ref)
        m_ours, m_ref = np.zeros((ours.nv, ours.nv)), np.zeros((ref.nv, ref.nv))
        mujoco.mj_fullM(ours, d_ours, m_ours)
        mujoco.mj_fullM(ref, d_ref, m_ref)
        m_ref = m_ref[np.ix_(dof_ref, dof_ref)]
        assert np.abs(m_ours - m_ref).max() < 0.03 * np.abs(m_ref).max()


# --- gravity compensation ----------------------------------------------------------


def _gravity_torque(model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
    """Generalised gravity force sum_b J_b^T m_b g, from body Jacobians at the COMs."""
    tau = np.zeros(model.nv)
    jacp = np.zeros((3, model.nv))
    for b in range(1, model.nbody):
        mujoco.mj_jac(model, data, jacp, None, data.xipos[b], b)
        tau += jacp.T @ (model.body_mass[b] * model.opt.gravity)
    return tau


def test_gravcomp_in_spec_cancels_gravity() -> None:
    model = models.load("panda", gravcomp=True)
    assert model.ngravcomp > 0
    data = mujoco.MjData(model)
    rng = np.random.default_rng(7)
    lo, hi = model.jnt_range.T
    for _ in range(5):
        data.qpos[:] = rng.uniform(lo, hi)
        data.qvel[:] = 0.0  # at rest: qfrc_bias is pure gravity, no Coriolis
        mujoco.mj_forward(model, data)
        g = _gravity_torque(model, data)
        assert np.linalg.norm(g) > 1.0  # the check below is not vacuous
        np.testing.assert_allclose(data.qfrc_bias, -g, atol=1e-9)
        np.testing.assert_allclose(data.qfrc_gravcomp, -g, atol=1e-9)
        np.testing.assert_allclose(data.qfrc_gravcomp - data.qfrc_bias, 0.0, atol=1e-9)
        # With zero torque the arm does not accelerate.
        np.testing.assert_allclose(data.qacc, 0.0, atol=1e-6)


def test_gravcomp_set_after_compiling_does_nothing() -> None:
    # The seed's pitfall: body_gravcomp on a model compiled without it is ignored.
    model = models.load("panda", gravcomp=False)
    assert model.ngravcomp == 0
    model.body_gravcomp[:] = 1.0
    assert model.ngravcomp == 0
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    mujoco.mj_forward(model, data)
    np.testing.assert_array_equal(data.qfrc_gravcomp, 0.0)
    assert np.abs(data.qacc).max() > 0.1  # the arm falls


def test_builtin_gravcomp_defaults() -> None:
    # Position servos sag without it; torque controllers add qfrc_bias themselves.
    assert models.load("panda_position").ngravcomp > 0
    assert models.load("panda_position_scene").ngravcomp > 0
    assert models.load("panda").ngravcomp == 0
    assert models.load("panda_position", gravcomp=False).ngravcomp == 0


def test_position_panda_holds_home_with_gravcomp() -> None:
    model = models.load("panda_position")
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    for _ in range(250):
        mujoco.mj_step(model, data)
    np.testing.assert_allclose(data.qpos, HOME, atol=1e-6)
    # Without compensation the servos sag by g(q) / kp, visibly more.
    model = models.load("panda_position", gravcomp=False)
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    for _ in range(250):
        mujoco.mj_step(model, data)
    assert np.abs(data.qpos - HOME).max() > 1e-3


# --- packaging ---------------------------------------------------------------------


def test_wheel_ships_the_models(tmp_path: Path) -> None:
    pytest.importorskip("hatchling", reason="hatchling (the build backend) is not installed")
    from hatchling.builders.wheel import WheelBuilder

    wheel = Path(next(iter(WheelBuilder(str(REPO)).build(directory=str(tmp_path)))))
    with zipfile.ZipFile(wheel) as zf:
        names = set(zf.namelist())
        unpacked = tmp_path / "site"
        zf.extractall(unpacked)
    for xml in sorted((REPO / "models").glob("*.xml")):
        assert f"labkit/_models/{xml.name}" in names, f"{xml.name} missing from {wheel.name}"
    # The unpacked wheel (not the checkout) must find and compile its models,
    # includes and all, through labkit.models.
    code = (
        "import labkit, labkit.models as m; "
        f"assert labkit.__file__.startswith({str(unpacked)!r}), labkit.__file__; "
        "assert m.models_dir().name == '_models', m.models_dir(); "
        "[m.load(n) for n in m.names()]"
    )
    subprocess.run(
        [sys.executable, "-c", code],
        cwd=tmp_path,
        env={**os.environ, "PYTHONPATH": str(unpacked)},
        check=True,
    )
