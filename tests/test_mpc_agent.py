"""The receding-horizon agent: the session-facing API."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from labkit.errors import InvalidInputError, UnknownNameError
from labkit.mpc import Agent, tasks


def _snapshot(model, data):
    x = np.empty(mujoco.mj_stateSize(model, mujoco.mjtState.mjSTATE_INTEGRATION))
    mujoco.mj_getState(model, data, x, mujoco.mjtState.mjSTATE_INTEGRATION)
    return x, data.sensordata.copy(), data.qacc.copy()


@pytest.mark.parametrize("planner", ["sampling", "ilqg"])
def test_agent_never_writes_callers_data(planner):
    agent = Agent("particle", planner, nthread=1)
    model = agent.model
    data = agent.task.make_data()
    data.qvel[:] = [0.1, -0.2]
    data.ctrl[:] = [0.3, 0.4]
    mujoco.mj_forward(model, data)
    before = _snapshot(model, data)
    agent.plan(model, data)
    u = agent.action(model, data)
    after = _snapshot(model, data)
    for a, b in zip(before, after, strict=True):
        np.testing.assert_array_equal(a, b)
    assert u.shape == (model.nu,) and np.all(np.abs(u) <= 1)
    agent.close()


def test_action_is_policy_at_current_time_with_feedback():
    agent = Agent("cartpole-swingup", "ilqg", nthread=1)
    model, data = agent.model, agent.task.make_data()
    agent.plan(model, data)
    pol = agent.policy
    # On the nominal state the action is the nominal control ...
    np.testing.assert_allclose(agent.action(model, data), np.clip(pol.ctrl[0], -1, 1))
    # ... and off it, u_nom + K (x - x_nom), clamped.
    data.qvel[1] += 0.05
    want = np.clip(pol.ctrl[0] + pol.K[0] @ np.r_[0.0, 0.0, 0.0, 0.05], -1, 1)
    np.testing.assert_allclose(agent.action(model, data), want)
    # Later in sim time the agent reads further along the plan.
    data.time = 3 * model.opt.timestep
    data.qvel[1] -= 0.05
    np.testing.assert_allclose(
        agent.action(model, data),
        np.clip(
            pol.ctrl[3]
            + pol.K[3]
            @ (
                agent.planner.sim.difference(agent.planner.sim.state_of(model, data), pol.states[3])
            ),
            -1,
            1,
        ),
    )


def test_warm_start_shifts_previous_plan():
    agent = Agent("cartpole-balance", "sampling", nthread=1, seed=0)
    model, data = agent.model, agent.task.make_data()
    data.qpos[1] = 0.1
    agent.plan(model, data)
    old = agent.policy
    data.time = 0.2
    times = 0.2 + model.opt.timestep * np.arange(agent.planner.steps)
    shifted = agent.planner.nominal(0.2, times)
    np.testing.assert_allclose(shifted, np.clip(old.controls_at(times), -1, 1))
    # Beyond the old plan the last control is held.
    np.testing.assert_allclose(shifted[-1], old.controls_at(np.array([old.t0 + 10.0]))[0])


def test_settings_and_planner_switch_keep_nominal():
    agent = Agent("cartpole-swingup", "sampling", nthread=1, seed=0)
    model, data = agent.model, agent.task.make_data()
    agent.set(horizon=0.8, n_samples=8, exploration=0.3)
    assert agent.settings["horizon"] == 0.8 and agent.settings["n_samples"] == 8
    stats = agent.plan(model, data)
    assert stats.planner == "sampling" and set(stats.terms) == set(agent.task.term_names)
    assert agent.traces.shape == (8, 80, 3) and agent.best_trace.shape == (80, 3)
    old = agent.policy
    agent.set(planner="ilqg")
    assert agent.planner_name == "ilqg" and agent.settings["horizon"] == 0.8
    times = old.t0 + model.opt.timestep * np.arange(agent.planner.steps)
    np.testing.assert_allclose(
        agent.planner.nominal(old.t0), np.clip(old.controls_at(times), -1, 1)
    )
    s = agent.plan(model, data)
    assert s.planner == "ilqg" and {"mu", "step"} <= set(s.extra)
    assert {"rollout", "derivatives", "backward", "update", "total"} <= set(s.times)
    agent.set(planner="mppi", temperature=0.2)
    assert agent.settings["temperature"] == 0.2
    assert len(agent.history) == 2
    with pytest.raises(UnknownNameError, match="settings are"):
        agent.set(temprature=0.1)
    with pytest.raises(UnknownNameError, match="planners are"):
        agent.set(planner="rrt")
    agent.close()


def test_task_parameter_change_moves_the_plan():
    agent = Agent("cartpole-balance", "ilqg", nthread=1)
    model, data = agent.model, agent.task.make_data()
    agent.task.set_parameter("goal", [0.8])
    for _ in range(10):
        agent.plan(model, data)
    assert agent.policy.states[-1, 1] > 0.1  # the cart heads for x = 0.8
    with pytest.raises(UnknownNameError, match="parameters are: goal"):
        agent.task.set_parameter("target", [0.0])


def test_bad_inputs():
    with pytest.raises(UnknownNameError, match="built-in tasks"):
        Agent("cartpole-flip")
    with pytest.raises(InvalidInputError, match="horizon"):
        Agent("cartpole-balance", horizon=0.0)
    agent = Agent("cartpole-balance", nthread=1)
    data = agent.task.make_data()
    data.qvel[0] = np.nan
    with pytest.raises(InvalidInputError, match="NaN"):
        agent.plan(agent.model, data)
    other = tasks.make("particle")
    with pytest.raises(InvalidInputError, match="does not match"):
        agent.plan(other.model, other.make_data())
    with pytest.raises(InvalidInputError):
        agent.set(iterations=0)
