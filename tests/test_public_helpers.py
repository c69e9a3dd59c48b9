"""Helpers notebooks used to re-implement, now public: Arm.integrate, start_state, bind_host."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from labkit.errors import InvalidInputError
from labkit.robot import Arm

# A free-floating box next to a two-joint arm: nq != nv, so a qpos slice is wrong.
XML = """
<mujoco><worldbody>
  <body name="box" pos="1 0 0"><freejoint/><geom type="box" size=".1 .1 .1"/></body>
  <body><joint name="a" axis="0 0 1"/><geom type="capsule" size=".05" fromto="0 0 0 .3 0 0"/>
    <body pos=".3 0 0"><joint name="b" axis="0 0 1"/>
      <geom type="capsule" size=".05" fromto="0 0 0 .3 0 0"/>
      <site name="tip" pos=".3 0 0"/></body></body>
</worldbody><actuator><motor joint="a"/><motor joint="b"/></actuator></mujoco>
"""


def test_arm_integrate_moves_only_the_arm_joints_and_updates_kinematics():
    model = mujoco.MjModel.from_xml_string(XML)
    data = mujoco.MjData(model)
    data.qpos[3:7] = [0.9, 0.1, 0.3, 0.3]
    data.qpos[3:7] /= np.linalg.norm(data.qpos[3:7])
    mujoco.mj_forward(model, data)
    arm = Arm(model, joints=["a", "b"], site="tip")
    before = data.qpos.copy()
    arm.integrate(data, [0.5, -1.0], 0.1)
    np.testing.assert_allclose(arm.q(data), before[arm.qpos_adr] + [0.05, -0.1])
    np.testing.assert_array_equal(data.qpos[:7], before[:7])  # the free body did not move
    # Kinematics follow: the tip is where a planar two-link arm puts it.
    qa, qb = arm.q(data)
    tip = [0.3 * np.cos(qa) + 0.3 * np.cos(qa + qb), 0.3 * np.sin(qa) + 0.3 * np.sin(qa + qb), 0]
    np.testing.assert_allclose(data.site_xpos[model.site("tip").id], tip, atol=1e-12)
    with pytest.raises(InvalidInputError, match="joint velocity"):
        arm.integrate(data, [np.nan, 0.0], 0.1)


def test_start_state_is_the_full_physics_state_at_qpos():
    from labkit.mpc import tasks
    from labkit.mpc.dynamics import FULL, start_state

    task = tasks.make("cartpole-swingup")
    qpos = np.array([0.2, 0.5])
    x = start_state(task, qpos)
    d = mujoco.MjData(task.model)
    mujoco.mj_setState(task.model, d, x, FULL)
    np.testing.assert_array_equal(d.qpos, qpos)
    assert x.shape == (mujoco.mj_stateSize(task.model, FULL),)
    np.testing.assert_array_equal(start_state(task)[1 : 1 + task.model.nq], task.make_data().qpos)
    with pytest.raises(InvalidInputError, match="qpos"):
        start_state(task, [0.0])


def test_bind_host_reads_labkit_host_once(monkeypatch):
    from labkit.network import DEFAULT_HOST, bind_host

    monkeypatch.delenv("LABKIT_HOST", raising=False)
    assert bind_host() == DEFAULT_HOST == "127.0.0.1"
    monkeypatch.setenv("LABKIT_HOST", " 0.0.0.0 ")
    assert bind_host() == "0.0.0.0"
    assert bind_host("localhost") == "localhost"


def test_observers_add_remove_and_copy():
    from labkit.observers import Observers

    obs = Observers()
    seen: list[int] = []
    remove = obs.add(seen.append)
    for fn in obs.current():
        fn(1)
    remove()
    remove()
    assert seen == [1] and len(obs) == 0 and obs.current() == []
