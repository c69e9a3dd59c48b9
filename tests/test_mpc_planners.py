"""Planner mathematics checked against independent references."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from labkit.errors import InvalidInputError, UnknownNameError
from labkit.mpc import planners, tasks
from labkit.mpc.derivatives import cost_derivatives
from labkit.mpc.planners.gradient import adjoint_gradient
from labkit.mpc.task import ResidualTerm, Task


def _start(pl, task, perturb=None):
    d = task.make_data()
    if perturb is not None:
        d.qpos[:] += perturb
    return pl.sim.state_of(task.model, d)


def _stepwise_cost(task, U, perturb=None):
    """Independent reference: mj_step loop and task.cost, mean over steps."""
    d = task.make_data()
    if perturb is not None:
        d.qpos[:] += perturb
    costs = []
    for u in U:
        d.ctrl[:] = u
        mujoco.mj_forward(task.model, d)
        costs.append(task.cost(task.model, d)["total"])
        mujoco.mj_step(task.model, d)
    return float(np.mean(costs))


def test_registry_names_and_unknown():
    assert set(planners.names()) == {"sampling", "mppi", "cem", "ilqg", "gradient"}
    task = tasks.make("particle")
    with pytest.raises(UnknownNameError, match="planners are"):
        planners.make("ddp", task)
    with pytest.raises(UnknownNameError, match="settings are"):
        planners.make("sampling", task, temperature=0.1)


def test_predictive_sampling_never_worse_than_nominal():
    task = tasks.make("cartpole-swingup")
    pl = planners.make("sampling", task, nthread=1, seed=3, n_samples=16, exploration=0.3)
    x0 = _start(pl, task)
    costs = []
    for _ in range(8):
        it = pl.iterate(x0, 0.0)
        s = it.stats
        assert s.cost <= s.nominal_cost
        assert s.improvement >= 0
        costs.append(s.cost)
        # The chosen plan's cost is what an independent mj_step loop measures.
        assert s.cost == pytest.approx(_stepwise_cost(task, it.policy.ctrl), rel=1e-9)
    assert np.all(np.diff(costs) <= 1e-12)  # same start state: greedy never gets worse
    assert it.traces.shape == (16, pl.steps, 3)


def test_mppi_zero_temperature_equals_greedy():
    task = tasks.make("cartpole-swingup")
    kw = dict(nthread=1, seed=7, n_samples=12, exploration=0.4)
    greedy = planners.make("sampling", task, **kw)
    x0 = _start(greedy, task)
    for lam in (0.0, 1e-12):
        greedy.reset()
        greedy.rng = np.random.default_rng(7)
        mppi = planners.make("mppi", task, temperature=lam, **kw)
        for _ in range(5):
            a = greedy.iterate(x0, 0.0)
            b = mppi.iterate(x0, 0.0)
            np.testing.assert_array_equal(a.policy.knots, b.policy.knots)
    # A high temperature averages: the new nominal is not the best sample.
    hot = planners.make("mppi", task, temperature=1e3, **kw)
    it = hot.iterate(x0, 0.0)
    assert it.stats.extra["ess"] > 6


def test_mppi_weights_are_softmax():
    task = tasks.make("particle")
    pl = planners.make("mppi", task, temperature=0.5, nthread=1)
    c = np.array([1.0, 2.0, 0.5, np.inf])
    w = pl.weights(c)
    ref = np.exp(-c[:3] / 0.5) / np.exp(-c[:3] / 0.5).sum()
    np.testing.assert_allclose(w[:3], ref)
    assert w[3] == 0


def test_cem_std_shrinks_on_convex_task():
    task = tasks.make("particle")  # linear dynamics, quadratic costs
    pl = planners.make("cem", task, nthread=1, seed=0, n_samples=30, horizon=0.5, knots=4)
    x0 = _start(pl, task)
    first = pl.iterate(x0, 0.0).stats
    std0 = pl.noise_scale().mean()
    stds = [first.extra["std_mean"]]
    for _ in range(10):
        stds.append(pl.iterate(x0, 0.0).stats.extra["std_mean"])
    assert stds[-1] < 0.3 * std0
    assert stds[-1] >= 0.01 * 0.5 * 2.0 - 1e-12  # the floor (std_min of half the range)
    assert pl.elite_count() == 3


@pytest.mark.parametrize("name", ["sampling", "mppi", "cem", "ilqg", "gradient"])
def test_determinism_and_limits(name):
    task = tasks.make("cartpole-swingup")
    runs = []
    for _ in range(2):
        pl = planners.make(name, task, nthread=2, seed=11, horizon=0.5)
        x0 = _start(pl, task, perturb=[0.0, 0.1])
        its = [pl.iterate(x0, 0.0) for _ in range(3)]
        runs.append(np.stack([i.policy.ctrl for i in its]))
        pl.close()
    np.testing.assert_array_equal(runs[0], runs[1])
    assert np.all(np.abs(runs[0]) <= 1.0)  # control limits respected


@pytest.mark.parametrize("line_search", ["backtrack", "parallel"])
def test_ilqg_never_accepts_a_cost_increase(line_search):
    task = tasks.make("cartpole-swingup")
    pl = planners.make("ilqg", task, nthread=1, seed=0, line_search=line_search)
    x0 = _start(pl, task)
    prev = np.inf
    accepted = 0
    for _ in range(25):
        it = pl.iterate(x0, 0.0)
        s = it.stats
        assert s.cost <= s.nominal_cost
        assert s.cost <= prev + 1e-12
        if s.extra["accepted"]:
            accepted += 1
            assert s.cost < s.nominal_cost
            assert s.cost == pytest.approx(_stepwise_cost(task, it.policy.ctrl), rel=1e-9)
        else:
            assert s.improvement == 0
        assert 1e-6 <= s.extra["mu"] <= 1e6
        prev = s.cost
    assert accepted >= 10


@pytest.mark.parametrize("line_search", ["backtrack", "parallel"])
def test_ilqg_mu_schedule_labkit(line_search):
    """labkit's rule: x2 on failure, z < 0.1 or s < 0.06 (first); /2 on z > 0.5 or s > 0.3."""
    task = tasks.make("cartpole-balance")
    # tolerance=0: always search (the converged skip, labkit's addition, is tested apart).
    pl = planners.make(
        "ilqg",
        task,
        nthread=1,
        init_noise=0.0,
        line_search=line_search,
        tolerance=0.0,
        mu_schedule="labkit",
    )
    x0 = _start(pl, task, perturb=[0.0, 0.2])
    assert pl.mu == 1.0
    seen = set()
    for _ in range(40):
        mu = pl.mu
        e = pl.iterate(x0, 0.0).stats.extra
        z, s = e["ratio"], e["step"]
        if e["converged"]:  # labkit: no search was run, so mu stays
            want, kind = mu, "converged"
        elif not e["accepted"] or z < 0.1 or s < 0.06:
            want, kind = min(2 * mu, 1e6), "up"
        elif z > 0.5 or s > 0.3:
            want, kind = max(mu / 2, 1e-6), "down"
        else:
            want, kind = mu, "keep"
        assert e["mu"] == pytest.approx(want)
        seen.add(kind)
    assert {"up", "down"} <= seen


def _mjpc_scale(mu, rate, factor):
    """MJPC's ScaleRegularization (mjpc/planners/ilqg/backward_pass.cc), written out."""
    rate = max(rate * factor, factor) if factor > 1 else min(rate * factor, factor)
    return min(max(mu * rate, 1e-6), 1e6), rate


@pytest.mark.parametrize("line_search", ["backtrack", "parallel"])
def test_ilqg_mu_schedule_mjpc(line_search):
    """The default is MJPC's UpdateRegularization: decrease tested first, compounding rate."""
    task = tasks.make("cartpole-balance")
    pl = planners.make(
        "ilqg", task, nthread=1, init_noise=0.0, line_search=line_search, tolerance=0.0
    )
    assert pl.settings["mu_schedule"] == "mjpc"
    x0 = _start(pl, task, perturb=[0.0, 0.2])
    mu, rate = 1.0, 1.0
    seen = set()
    for _ in range(40):
        e = pl.iterate(x0, 0.0).stats.extra
        assert e["backward_failures"] == 0  # (a failure would scale mu before the search)
        if e["converged"]:
            seen.add("converged")
            continue
        z = min(max(e["ratio"], 0.0), 2.0) if e["accepted"] else 0.0
        s = e["step"] if e["accepted"] else 0.0
        if z > 0.5 or s > 0.3:
            mu, rate = _mjpc_scale(mu, rate, 0.5)
            seen.add("down")
        elif z < 0.1 or s < 0.06:
            mu, rate = _mjpc_scale(mu, rate, 2.0)
            seen.add("up")
        assert e["mu"] == pytest.approx(mu)
    assert "down" in seen
    # compounding: after k consecutive decreases mu fell by 2^(1+2+...+k), not 2^k
    pl.reset()
    pl.mu, pl.mu_rate = 1.0, 1.0
    for _ in range(3):
        pl.update_mu(ratio=1.0, step=1.0, accepted=True)
    assert pl.mu == pytest.approx(2.0 ** -(1 + 2 + 3))


def test_ilqg_new_mu_init_restarts_the_schedule():
    """set(mu_init=...) restarts mu and MJPC's compounding rate (the lab's mu_init slider)."""
    pl = planners.make("ilqg", tasks.make("cartpole-balance"), nthread=1)
    for _ in range(4):
        pl.update_mu(ratio=1.0, step=1.0, accepted=True)
    assert pl.mu_rate < 0.1
    pl.set(mu_init=1000.0)
    assert (pl.mu, pl.mu_rate) == (1000.0, 1.0)
    pl.update_mu(ratio=1.0, step=1.0, accepted=True)
    assert pl.mu == pytest.approx(500.0)  # one plain halving, not the old rate
    pl.close()


def test_ilqg_mu_schedules_differ_where_the_order_matters():
    """A full step that delivers too little (s = 1, z = 0.05): MJPC shrinks mu, labkit grows it."""
    task = tasks.make("cartpole-balance")
    for schedule, want in (("mjpc", 0.5), ("labkit", 2.0)):
        pl = planners.make("ilqg", task, nthread=1, mu_schedule=schedule)
        pl.update_mu(ratio=0.05, step=1.0, accepted=True)
        assert pl.mu == pytest.approx(want)
        pl.close()
    with pytest.raises(InvalidInputError, match="mu_schedule"):
        planners.make("ilqg", task, nthread=1, mu_schedule="tassa")


def test_dynamics_derivatives_match_finite_differences():
    """A, B from mjd_transitionFD vs. central differences of mj_step (independent)."""
    task = tasks.make("cartpole-swingup")
    pl = planners.make("ilqg", task, nthread=1)
    m = task.model
    d = task.make_data()
    d.qpos[:] = [0.2, 2.5]
    d.qvel[:] = [0.3, -1.0]
    x = pl.sim.state_of(m, d)
    u = np.array([0.4])
    A, B, _, _ = pl.sim.derivatives(x[None], u[None])

    def step(xv, uv):
        e = mujoco.MjData(m)
        mujoco.mj_setState(m, e, xv, mujoco.mjtState.mjSTATE_FULLPHYSICS)
        e.ctrl[:] = uv
        mujoco.mj_step(m, e)
        return np.concatenate([e.qpos, e.qvel])

    eps = 1e-6
    A_fd = np.zeros((4, 4))
    for i in range(4):
        dx = np.zeros_like(x)
        dx[1 + i] = eps
        A_fd[:, i] = (step(x + dx, u) - step(x - dx, u)) / (2 * eps)
    B_fd = ((step(x, u + eps) - step(x, u - eps)) / (2 * eps))[:, None]
    np.testing.assert_allclose(A[0], A_fd, atol=1e-4)
    np.testing.assert_allclose(B[0], B_fd, atol=1e-4)


@pytest.mark.parametrize("name", ["cartpole-swingup", "acrobot-swingup"])
def test_adjoint_gradient_matches_finite_differences_of_cost(name):
    """dJ/dU via mjd_transitionFD + cost derivatives + adjoint vs. FD of rollouts."""
    task = tasks.make(name)
    pl = planners.make("ilqg", task, nthread=1, horizon=0.2)
    x0 = _start(pl, task, perturb=[0.1, 0.3])
    U = np.random.default_rng(0).uniform(-0.5, 0.5, size=(pl.steps, 1))
    X, S = pl.sim.rollout(x0, U[None])
    A, B, C, D = pl.sim.derivatives(X[0], U, sensors=pl.sim.ns > 0)
    d = cost_derivatives(task, pl.sim, X[0], U, S[0], C, D)
    g = adjoint_gradient(A, B, d)
    eps = 1e-5
    H = pl.steps
    Up = np.repeat(U[None], 2 * H, axis=0)
    for t in range(H):
        Up[2 * t, t] += eps
        Up[2 * t + 1, t] -= eps
    J = pl.evaluate(x0, Up).cost.total * H  # summed cost
    g_fd = (J[0::2] - J[1::2]) / (2 * eps)
    # Forward differences (eps 1e-6) inside vs. central differences here.
    np.testing.assert_allclose(g[:, 0], g_fd, rtol=1e-4, atol=1e-4 * np.abs(g_fd).max())


class _DoubleIntegrator:
    """Linear dynamics: x = [p, v], x' = A x + B u (an independent LQ reference)."""

    nx, nu, nq, dt = 2, 1, 1, 0.1
    ctrl_range = None

    def __init__(self):
        self.A = np.array([[1.0, self.dt], [0.0, 1.0]])
        self.B = np.array([[0.5 * self.dt**2], [self.dt]])

    def step(self, x, u):
        return x @ self.A.T + u @ self.B.T

    def derivatives(self, x, u):
        return self.A.copy(), self.B.copy()


def test_ilqg_solves_lq_problem_in_one_step():
    """On linear dynamics with quadratic costs, one iteration (mu tiny) is the exact optimum."""
    dyn = _DoubleIntegrator()
    q, r, qf = 1.0, 0.1, 5.0
    task = Task(
        name="lq",
        model=None,
        terms=[
            ResidualTerm("p", lambda s, p: s.qpos[..., 0] - 1.0, "quadratic", q),
            ResidualTerm("u", lambda s, p: s.ctrl[..., 0], "quadratic", r, uses_ctrl=True),
        ],
        terminal=[ResidualTerm("pf", lambda s, p: s.qpos[..., 0] - 1.0, "quadratic", qf)],
        horizon=2.0,
    )
    pl = planners.make("ilqg", task, dynamics=dyn, mu_init=1e-9, mu_min=1e-9, init_noise=0.0)
    H = pl.steps
    x0 = np.array([0.0, 0.0])
    it = pl.iterate(x0)
    assert it.stats.extra["step"] == 1.0
    # Reference: positions p_t = c_t + G_t U are linear in U; minimise the QP directly.
    G = np.zeros((H + 1, H))
    x = np.zeros((H, 2))
    for t in range(H):
        x = x @ dyn.A.T
        x[t] += dyn.B[:, 0]
        G[t + 1] = x[:, 0]
    Wp = np.full(H + 1, q)
    Wp[0] = 0.0
    Wp[H] = qf
    # cost = 0.5 sum_t q (p_t - 1)^2 (t < H) + 0.5 qf (p_H - 1)^2 + 0.5 r |U|^2
    Hm = G.T @ np.diag(Wp) @ G + r * np.eye(H)
    rhs = G.T @ (Wp * 1.0)
    U_ref = np.linalg.solve(Hm, rhs)
    np.testing.assert_allclose(it.policy.ctrl[:, 0], U_ref, rtol=1e-6, atol=1e-8)


def test_ilqg_gauss_newton_hessian_exact_for_linear_residuals():
    task = tasks.make("particle")
    pl = planners.make("ilqg", task, nthread=1, horizon=0.05)
    x0 = _start(pl, task)
    U = np.full((pl.steps, 2), 0.3)
    X, S = pl.sim.rollout(x0, U[None])
    d = cost_derivatives(task, pl.sim, X[0], U, S[0])
    # Residuals are linear in (qpos, qvel, ctrl): l_xx = diag(5, 5, 0.1, 0.1), l_uu = 0.1 I.
    np.testing.assert_allclose(d.lxx[0], np.diag([5.0, 5.0, 0.1, 0.1]), atol=1e-6)
    np.testing.assert_allclose(d.luu[0], 0.1 * np.eye(2), atol=1e-6)
    np.testing.assert_allclose(d.lux[0], 0.0, atol=1e-6)


def test_bad_inputs():
    task = tasks.make("cartpole-swingup")
    with pytest.raises(InvalidInputError, match="horizon"):
        planners.make("ilqg", task, horizon=0.0)
    pl = planners.make("sampling", task, nthread=1)
    with pytest.raises(InvalidInputError, match="horizon"):
        pl.set(horizon=0)
    x0 = _start(pl, task)
    x0[2] = np.nan
    with pytest.raises(InvalidInputError, match="NaN"):
        pl.iterate(x0)
    with pytest.raises(InvalidInputError):
        pl.set(n_samples=0)
    spec = mujoco.MjSpec.from_string(
        task.model.__class__.__name__ and open(_cartpole_path()).read()
    )
    spec.actuators[0].ctrlrange = [0.2, 1.0]
    bad = Task("bad", spec.compile(), task.terms, parameters={"goal": [0.0]})
    with pytest.raises(InvalidInputError, match="excludes u = 0"):
        planners.make("ilqg", bad)


def _cartpole_path():
    from labkit import models

    return models.path("cartpole")


def test_rollout_derivatives_match_transition_fd():
    """The RK4 path (one-step batched rollouts) agrees with central differences of mj_step."""
    from labkit import models
    from labkit.mpc.dynamics import MujocoSimulator

    spec = models.spec("acrobot")  # the model file keeps RK4 (the task compiles it as Euler)
    spec.add_sensor(
        name="tip_pos",
        type=mujoco.mjtSensor.mjSENS_FRAMEPOS,
        objtype=mujoco.mjtObj.mjOBJ_SITE,
        objname="tip",
    )
    m = spec.compile()
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4
    sim = MujocoSimulator(m, nthread=1)
    assert sim.rk4
    d = mujoco.MjData(m)
    d.qpos[:] = [3.142 + 0.3, -0.4]
    x0 = sim.state_of(m, d)
    steps = 5
    U = np.full((steps, 1), 0.3)
    X, _ = sim.rollout(x0, U[None])
    A, B, C, D = sim.derivatives(X[0], U, sensors=True)  # rollout differences (RK4)
    eps = 1e-6
    for t in range(steps):
        # Independent reference: central differences of mj_step on the RK4 model.
        def step(x, u):
            mujoco.mj_setState(m, d, x, mujoco.mjtState.mjSTATE_FULLPHYSICS)
            d.ctrl[:] = u
            mujoco.mj_step(m, d)
            return np.concatenate([d.qpos, d.qvel])

        x = X[0, t]
        A_fd = np.zeros((4, 4))
        for i in range(4):
            dx = np.zeros_like(x)
            dx[1 + i] = eps
            A_fd[:, i] = (step(x + dx, U[t]) - step(x - dx, U[t])) / (2 * eps)
        B_fd = (step(x, U[t] + eps) - step(x, U[t] - eps)) / (2 * eps)
        np.testing.assert_allclose(A[t], A_fd, atol=1e-4)
        np.testing.assert_allclose(B[t, :, 0], B_fd, atol=1e-4)
    assert C.shape == (steps, 3, 4) and D.shape == (steps, 3, 1)
    sim.close()


def test_gradient_planner_descends_and_matches_stepwise_cost():
    task = tasks.make("cartpole-balance")
    pl = planners.make("gradient", task, nthread=1)
    x0 = _start(pl, task, perturb=[0.0, 0.2])
    costs = []
    for _ in range(8):
        it = pl.iterate(x0, 0.0)
        assert it.stats.cost <= it.stats.nominal_cost
        costs.append(it.stats.cost)
    assert np.all(np.diff(costs) <= 0) and costs[-1] < 0.95 * costs[0]
    assert costs[-1] == pytest.approx(
        _stepwise_cost(task, it.policy.ctrl, perturb=[0.0, 0.2]), rel=1e-9
    )


def test_mppi_time_correlated_noise():
    task = tasks.make("particle")
    pl = planners.make("mppi", task, nthread=1, seed=0, noise_correlation=0.9)
    eps = pl.sample_noise(20000, (6, 2))
    np.testing.assert_allclose(eps.std(axis=0), 1.0, atol=0.03)  # variance kept at 1
    lag1 = np.mean(eps[:, 1:] * eps[:, :-1])
    assert lag1 == pytest.approx(0.9, abs=0.02)
    with pytest.raises(InvalidInputError):
        pl.set(noise_correlation=1.0)


def _textbook_backward(A, B, d, mu):
    """Independent reference: the unconstrained Riccati recursion, term by term."""
    H, ndx, nu = B.shape
    Vx, Vxx = d.fx.copy(), d.fxx.copy()
    k, K = np.zeros((H, nu)), np.zeros((H, nu, ndx))
    dV1 = dV2 = 0.0
    for t in reversed(range(H)):
        Qx = d.lx[t] + A[t].T @ Vx
        Qu = d.lu[t] + B[t].T @ Vx
        Qxx = d.lxx[t] + A[t].T @ Vxx @ A[t]
        Qux = d.lux[t] + B[t].T @ Vxx @ A[t]
        Quu = d.luu[t] + B[t].T @ Vxx @ B[t]
        inv = np.linalg.inv(Quu + mu * np.eye(nu))
        k[t], K[t] = -inv @ Qu, -inv @ Qux
        Vx = Qx + K[t].T @ Quu @ k[t] + K[t].T @ Qu + Qux.T @ k[t]
        Vxx = Qxx + K[t].T @ Quu @ K[t] + K[t].T @ Qux + Qux.T @ K[t]
        dV1 += k[t] @ Qu
        dV2 += 0.5 * k[t] @ Quu @ k[t]
    return k, K, dV1, dV2


@pytest.mark.parametrize("nu", [1, 3])
def test_backward_pass_matches_textbook_riccati(nu):
    """The augmented, vectorised backward pass == the textbook recursion (no bounds)."""
    from test_mpc_backward_pass import random_lq_problem

    from labkit.mpc.planners.ilqg import backward_pass

    H = 30
    A, B, d = random_lq_problem(nu, H=H)
    U = np.zeros((H, nu))
    got = backward_pass(A, B, d, 0.3, U, None)
    want = _textbook_backward(A, B, d, 0.3)
    for g, w in zip(got, want, strict=True):
        np.testing.assert_allclose(g, w, rtol=1e-9, atol=1e-10)


@pytest.mark.parametrize("name", ["cartpole-swingup", "panda-reach"])
def test_rollout_feedback_matches_an_mj_step_loop(name):
    """Closed-loop rollouts == a hand-written loop u = clamp(u_ff + K (x - x_ref)); the
    applied controls replayed open loop reproduce the states."""
    from labkit import models

    if name == "panda-reach" and not any(n in models.BUILTIN for n in ("panda_scene", "panda")):
        pytest.skip("built-in panda model not available")
    task = tasks.make(name)
    pl = planners.make("ilqg", task, nthread=2, horizon=0.1)
    sim, m = pl.sim, task.model
    x0 = _start(pl, task)
    H, rng = pl.steps, np.random.default_rng(5)
    X_ref, _ = sim.rollout(x0, rng.uniform(-0.3, 0.3, (1, H, sim.nu)))
    K = rng.standard_normal((H, sim.nu, sim.ndx))
    lo, hi = sim.ctrl_range[:, 0], sim.ctrl_range[:, 1]
    Uff = rng.uniform(lo, hi, (3, H, sim.nu)) * 0.5
    for B_ in (1, 3):  # the single-data loop and the pooled one-step rollouts
        X, S, Ua = sim.rollout_feedback(x0, Uff[:B_], X_ref[0], K)
        d = mujoco.MjData(m)
        for b in range(B_):
            mujoco.mj_setState(m, d, x0, mujoco.mjtState.mjSTATE_FULLPHYSICS)
            for t in range(H):
                x = np.empty(sim.nstate)
                mujoco.mj_getState(m, d, x, mujoco.mjtState.mjSTATE_FULLPHYSICS)
                np.testing.assert_allclose(X[b, t], x, rtol=0, atol=1e-12)
                dx = np.concatenate([d.qpos, d.qvel]) - X_ref[0, t, 1 : 1 + sim.ndx]
                u = np.clip(Uff[b, t] + K[t] @ dx, lo, hi)
                np.testing.assert_allclose(Ua[b, t], u, rtol=1e-12, atol=1e-12)
                d.ctrl[:] = u
                mujoco.mj_step(m, d)
                np.testing.assert_allclose(S[b, t], d.sensordata, atol=1e-12)
        Xo, So = sim.rollout(x0, Ua)
        np.testing.assert_allclose(Xo, X, atol=1e-12)
    pl.close()


def test_ilqg_converged_skips_the_line_search():
    task = tasks.make("particle")  # convex: converges in a few iterations
    pl = planners.make("ilqg", task, nthread=1, seed=0)
    x0 = _start(pl, task)
    extras = [pl.iterate(x0, 0.0).stats.extra for _ in range(25)]
    assert extras[0]["accepted"] and extras[0]["rollouts"] >= 1
    skipped = [i for i, e in enumerate(extras) if e["converged"]]
    assert skipped and all(extras[i]["rollouts"] == 0 for i in skipped)
    assert not any(extras[i]["accepted"] for i in skipped)
    assert all(extras[i]["mu"] == extras[i - 1]["mu"] for i in skipped)  # mu unchanged
    with pytest.raises(InvalidInputError):
        pl.set(line_search="golden")


def test_cost_derivatives_probe_only_the_inputs_a_term_reads():
    from labkit.mpc.derivatives import GROUPS, dependencies
    from labkit.mpc.task import States

    task = tasks.make("acrobot-swingup")
    pl = planners.make("ilqg", task, nthread=1, horizon=0.05)
    x0 = _start(pl, task, perturb=[0.2, -0.1])
    U = np.full((pl.steps, 1), 0.2)
    X, S = pl.sim.rollout(x0, U[None])
    run, _ = pl.sim.states(X, U[None], S)
    run = States(
        *(np.asarray(a)[0] for a in (run.time, run.qpos, run.qvel, run.act, run.ctrl, run.sensor))
    )
    deps = {
        t.name: dict(zip(GROUPS, dependencies(t, pl.sim, run, task.parameters), strict=True))
        for t in task.terms
    }
    assert deps["distance"] == {
        "qpos": False,
        "qvel": False,
        "act": False,
        "ctrl": False,
        "sensor": True,
    }
    assert deps["velocity"]["qvel"] and not deps["velocity"]["qpos"]
    assert deps["control"]["ctrl"] and not deps["control"]["qvel"]
    # A residual that hides NaN behind a comparison is still caught by the value probe.
    hidden = ResidualTerm("hidden", lambda s, p: np.where(s.qvel[..., 0] > 0, s.qvel[..., 0], 0.0))
    assert dependencies(hidden, pl.sim, run, task.parameters)[1]
