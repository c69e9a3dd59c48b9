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
    reason="acrobot swing-up takes ~1 min of CPU; run with LABKIT_SLOW=1",
)
def test_acrobot_swingup_sampling():
    """Slow: predictive sampling swings the acrobot's tip to the target."""
    with Agent("acrobot-swingup", "sampling", nthread=1, seed=1, plan_period=0.05) as agent:
        run = simulate(agent, 12.0)
    tip_up = np.cos(run.qpos[:, 0]) + np.cos(run.qpos[:, 0] + run.qpos[:, 1])
    assert tip_up[run.time >= 11.0].min() > 1.8  # both links near upright
