"""Model-predictive control in the style of MJPC: tasks, planners, agent.

API summary (names are stable)
------------------------------
Tasks (:mod:`labkit.mpc.task`, :mod:`labkit.mpc.tasks`)

* ``tasks.make(name) -> Task``; ``tasks.names()``: ``cartpole-balance``,
  ``cartpole-swingup``, ``acrobot-swingup``, ``particle``, ``panda-reach``.
* ``Task``: ``.model`` (simulate this MjModel; tasks add ``framepos`` sensors
  and, for ``panda-reach``, gravity compensation through MjSpec), ``.terms`` (``ResidualTerm``:
  name, residual, norm, weight, p, dim), ``.term_names``,
  ``.set_weight(term, w)``, ``.parameters``, ``.parameter(name)``,
  ``.set_parameter(name, value)`` (unknown name -> ``UnknownNameError``),
  ``.mocap`` (parameters that follow a mocap body, read by ``observe``),
  ``.reset(data)``, ``.make_data()``, ``.cost(model, data) -> {term: c, "total": c}``,
  ``.trajectory_cost(states) -> CostBreakdown`` (mean of per-step costs),
  ``.settings`` (recommended planner settings per planner, used by ``Agent``),
  ``.trace`` (sensor whose path the GUI draws), ``.sensor_slice(name)``.
* Norms (:mod:`labkit.mpc.norms`): ``quadratic`` 0.5 r^2, ``smooth_abs``
  sqrt(r^2 + p^2) - p, ``cosh``.

Planners (:mod:`labkit.mpc.planners`)

* ``planners.make(name, task, nthread=None, seed=0, dynamics=None, **settings)``;
  ``planners.names()``: ``sampling``, ``mppi``, ``cem``, ``ilqg``, ``gradient``.
* ``planner.iterate(x0, t0=None) -> Iteration(policy, stats, traces, best_trace)``;
  ``x0`` is the full-physics state (``mj_getState``, ``mjSTATE_FULLPHYSICS``).
* ``planner.set(**settings)``, ``planner.settings``, ``planner.reset()``,
  ``planner.warm_start(policy)``, ``planner.close()``.
* ``Stats``: ``planner, iteration, cost, nominal_cost, improvement, terms
  (per term), times (rollout, derivatives, backward, cost, update, total),
  extra`` (iLQG: ``mu, step, expected, ratio, accepted, rollouts,
  converged``; MPPI:
  ``temperature, ess``); ``stats.as_dict()``.

Agent (:mod:`labkit.mpc.agent`)

* ``Agent(task_or_name, planner="sampling", nthread=None, seed=0,
  plan_period=0.02, iterations=1, **settings)``.
* ``agent.plan(model, data) -> Stats`` (slow period; copies the state, never
  writes ``data``), ``agent.action(model, data) -> ctrl (nu,)`` (control
  period; iLQG adds feedback), ``agent.due(data)``.
* ``agent.set(horizon=..., n_samples=..., exploration=..., temperature=...,
  planner="ilqg")``, ``agent.set_planner(name)`` (keeps the nominal plan),
  ``agent.settings``, ``agent.planner_name``, ``agent.reset()``, ``agent.close()``.
* ``agent.stats``, ``agent.history`` (deque of ``Stats``), ``agent.traces``
  ``(B, H, 3)`` candidate trace points, ``agent.best_trace`` ``(H, 3)``,
  ``agent.policy``, ``agent.model``, ``agent.task``.
* ``simulate(agent, duration) -> ClosedLoop`` (headless closed loop with
  ``time, qpos, qvel, ctrl, cost, plan_stats, realtime_factor``).

Analytic dynamics (:mod:`labkit.mpc.dynamics`): any object with ``nx, nu,
dt, nq, ctrl_range, step(x, u), derivatives(x, u)`` (the ``Dynamics``
protocol) can replace MuJoCo: ``planners.make("ilqg", task, dynamics=dyn)``;
:mod:`labkit.mpc.analytic` holds exercise 5's cart-pole (``CartPoleAnalytic``,
``cartpole_task``). Benchmarks: ``python bench/mpc.py``.

Conventions: the plan has H = round(horizon / dt) controls ``u_0..u_{H-1}``
and states ``x_0..x_H``; step t's cost pairs ``x_t`` with ``u_t``; the
reported cost is the mean over the H steps (+ terminal terms / H; MJPC
averages H + 1 points, see Decisions). iLQG works on the summed cost
internally (H times the mean).

Decisions (where labkit departs from, or fills gaps in, MJPC)
-------------------------------------------------------------
Full list with sources: ``docs/decisions.md`` (D-mpc1, D-mpc2).

* iLQG's ``mu`` schedule is MJPC's by default (``mu_schedule="mjpc"``:
  ``UpdateRegularization`` in ``mjpc/planners/ilqg/backward_pass.cc``, the
  decrease test first, every change compounded through a rate);
  ``mu_schedule="labkit"`` is labkit's earlier increase-first, plain-factor
  rule. Both use MJPC's constants (start 1, factor 2, bounds 1e-6, 1e6).
* iLQG's line search runs closed-loop rollouts, ``u = clamp(u_nom +
  alpha k + K (x - x_nom))``, as MJPC's does (its ``ActionRollouts`` add
  the feedback term). Default ``line_search="backtrack"``: alpha = 1 first,
  then smaller, one rollout at a time, stop at the first decrease (usually 1
  rollout); ``"parallel"`` is MJPC's log-spaced batch (MJPC runs it on
  parallel threads; labkit often plans on one core, where it costs ~10
  rollouts) without MJPC's extra ``alpha = 0`` candidate: when no step
  lowers the cost labkit keeps the nominal, which is what that candidate
  does. No accepted step raises the cost; a converged iteration (predicted
  decrease below ``tolerance``) skips the search (MJPC has no such skip).
* The reported cost is the mean over the H steps that pair a state with its
  control (+ terminal terms / H); MJPC's return is the mean over all H + 1
  points, the final state included (its control a copy of the last one).
  Spline knots span the controls, (H - 1) dt; MJPC's span (T - 1) dt = H dt
  (to the final state, T = H + 1 points), with zero-order knots
  (T - 1) dt / n apart; labkit spaces every kind (H - 1) dt / (n - 1).
* ``cartpole-swingup`` adds a ``swing`` term (wrapped angle, quadratic, w=1)
  to MJPC's four: their cost is flat at hanging, where local methods stall.
  iLQG also perturbs its very first nominal slightly (``init_noise``) to
  leave the symmetric equilibrium.
* ``acrobot-swingup`` is MJPC's task (Euler, quadratic tip distance w=50,
  velocity w=1, control w=0.05, 2 s). ``models/acrobot.xml`` keeps RK4 (the
  session tests need an RK4 model); the task compiles it with Euler. No
  single planner both swings it up and holds it here: iLQG from hanging
  converges to the folded local minimum, sampling reaches the top but cannot
  hold it; the closed-loop test swings up with sampling and switches to
  iLQG (whose feedback holds it). RK4 models are differentiated by one-step
  batched rollouts, because ``mjd_transitionFD`` rejects RK4.
* ``panda-reach`` compiles the torque Panda with gravity compensation in the
  spec, so u = 0 holds the arm and sampling noise means "extra torque".
"""

from labkit.mpc import analytic, norms, planners, tasks
from labkit.mpc.agent import Agent, ClosedLoop, simulate
from labkit.mpc.background import BackgroundPlanner
from labkit.mpc.dynamics import AnalyticSimulator, Dynamics, MujocoSimulator
from labkit.mpc.planners import Iteration, Planner, Stats
from labkit.mpc.task import CostBreakdown, ResidualTerm, States, Task
from labkit.mpc.trajectory import Policy

__all__ = [
    "BackgroundPlanner",
    "Agent",
    "AnalyticSimulator",
    "ClosedLoop",
    "CostBreakdown",
    "Dynamics",
    "Iteration",
    "MujocoSimulator",
    "Planner",
    "Policy",
    "ResidualTerm",
    "States",
    "Stats",
    "Task",
    "analytic",
    "norms",
    "planners",
    "simulate",
    "tasks",
]
