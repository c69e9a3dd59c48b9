"""Closed-loop swing-ups: the receding-horizon agent against the MuJoCo models."""

from __future__ import annotations

import mujoco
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


#: Predictive sampling settings that pump energy into the acrobot (big noise, long horizon).
ACROBOT_PUMP = {"n_samples": 64, "exploration": 1.0, "knots": 8, "horizon": 3.0}


def test_acrobot_swingup_and_hold():
    """From hanging: sampling swings the acrobot up, iLQG catches and holds it upright.

    MJPC's acrobot task (Euler, 2 N m at the elbow). Neither planner does both
    alone here: iLQG from hanging converges to the folded local minimum (lower
    link up, upper link down, tip at shoulder height), and predictive sampling
    reaches the top but cannot hold it without feedback. So the agent plans
    with predictive sampling and switches to iLQG (2 s horizon, keeping the
    nominal plan, as MJPC's planner menu does) once both joints are within
    1.5 rad of upright; iLQG's feedback then holds both joints within 0.1 rad of
    upright over the last 2 s of a 20 s run. With seed 0 here it switches at
    6.2 s and holds from 8.8 s; the long run is margin for other machines,
    where BLAS rounding can change the chaotic pumping phase (seeds 1, 3, 5 hold
    from 9.8, 11.6, 16.5 s; seed 2 only from 19.1 s).
    """
    agent = Agent("acrobot-swingup", "sampling", nthread=1, seed=0, **ACROBOT_PUMP)
    model = agent.model
    assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_EULER  # MJPC's integrator
    data = agent.task.make_data()
    n, every = int(round(20.0 / model.opt.timestep)), 2  # plan at 50 Hz
    qpos = np.empty((n, model.nq))
    times = np.empty(n)
    switched = None
    with agent:
        for i in range(n):
            if switched is None and np.abs(_wrap(data.qpos)).max() < 1.5:
                agent.set_planner("ilqg", horizon=2.0)
                switched = data.time
            if i % every == 0:
                agent.plan(model, data)
            data.ctrl[:] = agent.action(model, data)
            qpos[i], times[i] = data.qpos, data.time
            mujoco.mj_step(model, data)
    assert agent.planner_name == "ilqg" and switched is not None
    tip_up = np.cos(qpos[:, 0]) + np.cos(qpos[:, 0] + qpos[:, 1])
    assert tip_up[0] == pytest.approx(-2.0, abs=1e-5)  # starts hanging
    hold = times >= 18.0 - 1e-9
    err = np.abs(_wrap(qpos[hold])).max()
    assert err < 0.1, (switched, err)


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
