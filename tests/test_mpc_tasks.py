"""Tasks, norms, splines and cost bookkeeping of labkit.mpc."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from labkit.errors import InvalidInputError, UnknownNameError
from labkit.mpc import norms, planners, tasks
from labkit.mpc.task import States
from labkit.mpc.trajectory import interpolation_matrix


@pytest.mark.parametrize("name", ["quadratic", "smooth_abs", "cosh"])
def test_norm_gradient_and_hessian_match_finite_differences(name):
    norm = norms.get(name)
    rng = np.random.default_rng(0)
    r = rng.normal(size=3) * 0.3
    p, eps = 0.2, 1e-6
    grad = np.array(
        [(norm.value(r + eps * e, p) - norm.value(r - eps * e, p)) / (2 * eps) for e in np.eye(3)]
    )
    hess = np.array(
        [(norm.grad(r + eps * e, p) - norm.grad(r - eps * e, p)) / (2 * eps) for e in np.eye(3)]
    )
    np.testing.assert_allclose(norm.grad(r, p), grad, atol=1e-7)
    np.testing.assert_allclose(norm.hess(r, p), hess, atol=1e-6)


def test_smooth_abs_formula():
    r = np.array([[0.3], [-2.0]])
    np.testing.assert_allclose(
        norms.get("smooth_abs").value(r, 0.1), np.sqrt(r[:, 0] ** 2 + 0.01) - 0.1
    )
    np.testing.assert_allclose(norms.get("quadratic").value(r, 0.1), 0.5 * r[:, 0] ** 2)
    with pytest.raises(UnknownNameError, match="valid norms"):
        norms.get("huber-ish")


def test_cartpole_balance_is_mjpc_cost():
    task = tasks.make("cartpole-balance")
    got = {t.name: (t.norm, t.weight, t.p if t.norm != "quadratic" else None) for t in task.terms}
    assert got == {
        "vertical": ("smooth_abs", 10.0, 0.01),
        "centred": ("smooth_abs", 10.0, 0.1),
        "velocity": ("quadratic", 0.1, None),
        "control": ("quadratic", 0.1, None),
    }
    assert task.horizon == 1.0 and task.start == "upright"
    d = task.make_data()
    d.qpos[:] = [0.3, 0.4]
    d.qvel[:] = [0.0, 0.5]
    d.ctrl[:] = 0.2
    c = task.cost(task.model, d)
    want = (
        10 * (np.sqrt((np.cos(0.4) - 1) ** 2 + 1e-4) - 0.01)
        + 10 * (np.sqrt(0.09 + 0.01) - 0.1)
        + 0.1 * 0.5 * 0.25
        + 0.1 * 0.5 * 0.04
    )
    assert c["total"] == pytest.approx(want)
    assert tasks.make("cartpole-swingup").start == "hanging"


def test_trajectory_cost_is_mean_of_stepwise_costs():
    """Batched rollout + vectorised cost == a plain mj_step loop with task.cost."""
    task = tasks.make("acrobot-swingup")  # uses a sensor in its residual
    pl = planners.make("sampling", task, nthread=1, horizon=0.3)
    d = task.make_data()
    x0 = pl.sim.state_of(task.model, d)
    U = np.random.default_rng(1).uniform(-1, 1, size=(2, pl.steps, 1))
    ev = pl.evaluate(x0, U)
    for b in range(2):
        e = task.make_data()
        costs = []
        for t in range(pl.steps):
            e.ctrl[:] = U[b, t]
            mujoco.mj_forward(task.model, e)
            costs.append(task.cost(task.model, e)["total"])
            mujoco.mj_step(task.model, e)
        assert ev.cost.total[b] == pytest.approx(np.mean(costs), rel=1e-9)
        assert ev.cost.per_term[b].sum() == pytest.approx(ev.cost.total[b])


def test_parameters_weights_and_errors():
    task = tasks.make("cartpole-balance")
    task.set_parameter("goal", [0.5])
    assert task.parameter("goal")[0] == 0.5
    with pytest.raises(UnknownNameError, match="goal"):
        task.set_parameter("target", [0.0])
    with pytest.raises(InvalidInputError):
        task.set_parameter("goal", [np.nan])
    with pytest.raises(InvalidInputError):
        task.set_parameter("goal", [0.0, 1.0])
    task.set_weight("control", 0.5)
    assert task.term("control").weight == 0.5
    with pytest.raises(UnknownNameError):
        task.set_weight("nope", 1.0)
    with pytest.raises(UnknownNameError, match="built-in tasks"):
        tasks.make("cartpole-juggle")


def test_mocap_bound_parameter_follows_goal_body():
    task = tasks.make("particle")
    d = task.make_data()
    d.mocap_pos[0, :2] = [-0.1, 0.25]
    before = d.mocap_pos.copy()
    task.observe(task.model, d)
    np.testing.assert_allclose(task.parameter("goal"), [-0.1, 0.25])
    np.testing.assert_array_equal(d.mocap_pos, before)


@pytest.mark.parametrize("kind", ["zero", "linear", "cubic"])
def test_splines_hit_knots_and_reproduce_lines(kind):
    kt = np.linspace(0.0, 1.0, 5)
    W = interpolation_matrix(kt, kt, kind)
    np.testing.assert_allclose(W, np.eye(5), atol=1e-12)
    t = np.linspace(0.0, 1.0, 41)
    W = interpolation_matrix(kt, t, kind)
    np.testing.assert_allclose(W.sum(axis=1), 1.0)  # constants are reproduced
    if kind != "zero":
        np.testing.assert_allclose(W @ (2 * kt - 1), 2 * t - 1, atol=1e-12)
    if kind == "cubic":  # finite-difference slopes are exact for a quadratic inside
        inner = (t >= kt[1]) & (t <= kt[-2])
        np.testing.assert_allclose((W @ kt**2)[inner], t[inner] ** 2, atol=1e-12)


def test_states_from_data_copies():
    task = tasks.make("cartpole-balance")
    d = task.make_data()
    s = States.from_data(task.model, d)
    s.qpos[0] = 5.0
    assert d.qpos[0] == 0.0
