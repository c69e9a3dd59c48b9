"""Closed-loop swing-ups: the receding-horizon agent against the MuJoCo models."""

from __future__ import annotations

import os

import numpy as np
import pytest

from labkit.mpc import Agent, simulate


def _wrap(a):
    return np.arctan2(np.sin(a), np.cos(a))


@pytest.mark.parametrize("planner", ["ilqg", "sampling", "mppi"])
def test_cartpole_swingup_and_hold(planner):
    """From hanging, swing up and stay within 0.1 rad of upright over [4 s, 5 s]."""
    with Agent("cartpole-swingup", planner, nthread=1, seed=0, plan_period=0.02) as agent:
        run = simulate(agent, 5.0)
    theta = _wrap(run.qpos[:, 1])
    assert abs(theta[0]) == pytest.approx(np.pi)
    hold = run.time >= 4.0 - 1e-9
    assert np.abs(theta[hold]).max() < 0.1, np.abs(theta[hold]).max()
    assert np.all(np.abs(run.ctrl) <= 1.0)
    assert run.cost[hold].mean() < 0.2 * run.cost[0]


@pytest.mark.skipif(
    os.environ.get("LABKIT_SLOW", "") != "1",
    reason="acrobot swing-up takes ~1-2 min of CPU; run with LABKIT_SLOW=1",
)
def test_acrobot_swingup_sampling():
    """Slow: predictive sampling pumps the acrobot up until both links point up.

    Known limit: with the elbow's 2 N m the planners here reach the top but do
    not yet *hold* it (iLQG from 0.02 rad off upright also saturates and falls).
    """
    with Agent("acrobot-swingup", "sampling", nthread=1, seed=0, plan_period=0.05) as agent:
        run = simulate(agent, 11.0)
    tip_up = np.cos(run.qpos[:, 0]) + np.cos(run.qpos[:, 0] + run.qpos[:, 1])
    assert tip_up[0] == pytest.approx(-2.0)
    assert tip_up.max() > 1.9  # both links near upright at some time


def _hand_distance(task, qpos, target):
    import mujoco

    d = mujoco.MjData(task.model)
    d.qpos[:] = qpos
    mujoco.mj_forward(task.model, d)
    return float(np.linalg.norm(d.sensordata[task.sensor_slice("hand_pos")] - target))


def test_panda_reach_ilqg_follows_mocap_target():
    from labkit import models

    if not any(n in models.BUILTIN for n in ("panda_scene", "panda")):
        pytest.skip("built-in panda model not available")
    with Agent("panda-reach", "ilqg", nthread=1) as agent:
        task = agent.task
        data = task.make_data()
        target = data.sensordata[task.sensor_slice("hand_pos")] + np.array([0.15, 0.1, -0.1])
        data.mocap_pos[0] = target  # the session moves the mocap body; the task follows it
        run = simulate(agent, 0.6, data=data)
    np.testing.assert_allclose(task.parameter("target"), target)
    assert _hand_distance(task, run.qpos[0], target) > 0.2
    assert _hand_distance(task, run.qpos[-1], target) < 0.01


def test_particle_sampling_reaches_goal():
    with Agent("particle", "sampling", nthread=1, seed=0) as agent:
        run = simulate(agent, 2.0)
        goal = agent.task.parameter("goal")
    assert np.linalg.norm(run.qpos[-1] - goal) < 0.02
