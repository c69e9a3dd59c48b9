"""The receding-horizon agent a simulation session drives.

A session calls, from its simulation thread,

* ``agent.plan(model, data)`` every slow (planning) period: the agent copies
  the state with ``mj_getState`` (it never writes the caller's ``MjData``),
  shifts the previous plan to start now (warm start) and runs planner
  iterations from the current state;
* ``agent.action(model, data)`` every control period: the control of the
  current policy at ``data.time`` (with iLQG's feedback ``K (x - x_nom)``).

Settings (``horizon``, ``n_samples``, ``exploration``, ``temperature`` ...)
and the planner itself can change between iterations; switching planner
keeps the nominal plan. :func:`simulate` runs a closed loop headless (tests,
benchmarks, notebooks). To plan on a thread of its own while a session
runs in real time, wrap the agent in a
:class:`~labkit.mpc.background.BackgroundPlanner` (the MPC lab does).
"""

from __future__ import annotations

import threading
import time
from collections import deque
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

from labkit.checks import finite_array, positive
from labkit.errors import InvalidInputError
from labkit.mpc import planners as _planners
from labkit.mpc import tasks as _tasks
from labkit.mpc.planners.base import Iteration, Planner, Stats
from labkit.mpc.task import Task


class Agent:
    """Receding-horizon MPC agent.

    Parameters
    ----------
    task
        A :class:`~labkit.mpc.task.Task` or a built-in task name.
    planner
        Planner name (see :func:`labkit.mpc.planners.names`).
    nthread
        Rollout threads (``None``: all cores but one).
    seed
        Planner seed; the same seed and thread count give the same plans.
    plan_period
        Seconds of sim time between re-plans, for loops that ask
        :meth:`due` (50 Hz by default).
    iterations
        Planner iterations per :meth:`plan` call.
    history
        How many iterations' statistics to keep.
    **settings
        Planner settings.

    Examples
    --------
    >>> agent = Agent("cartpole-swingup", "ilqg")
    >>> data = agent.task.make_data()
    >>> stats = agent.plan(agent.model, data)
    >>> data.ctrl[:] = agent.action(agent.model, data)
    """

    def __init__(
        self,
        task: Task | str,
        planner: str = "sampling",
        *,
        nthread: int | None = None,
        seed: int = 0,
        plan_period: float = 0.02,
        iterations: int = 1,
        history: int = 1000,
        **settings: Any,
    ):
        self.task = _tasks.make(task) if isinstance(task, str) else task
        self.nthread = nthread
        self.seed = int(seed)
        self.plan_period = positive("plan_period", plan_period)
        self.iterations = self._check_iterations(iterations)
        self.planner: Planner = _planners.make(
            planner,
            self.task,
            nthread=nthread,
            seed=seed,
            **self._with_task_defaults(planner, settings),
        )
        self.history: deque[Stats] = deque(maxlen=int(history))
        self.last: Iteration | None = None
        self._lock = threading.RLock()
        self._last_plan_time: float | None = None

    def _with_task_defaults(self, planner: str, settings: dict[str, Any]) -> dict[str, Any]:
        """The task's recommended settings for this planner, overridden by ``settings``."""
        return {**self.task.settings.get(planner, {}), **settings}

    @staticmethod
    def _check_iterations(n: int) -> int:
        if int(n) != n or n < 1:
            raise InvalidInputError(f"iterations must be an integer >= 1, got {n!r}")
        return int(n)

    # ---- properties ---------------------------------------------------------------
    @property
    def model(self) -> mujoco.MjModel:
        """The task's planning model (simulate this one)."""
        return self.task.model

    @property
    def planner_name(self) -> str:
        """Name of the current planner."""
        return self.planner.name

    @property
    def settings(self) -> dict[str, Any]:
        """A copy of the current planner settings."""
        return dict(self.planner.settings)

    @property
    def policy(self):
        """The current :class:`~labkit.mpc.trajectory.Policy` (``None`` before planning)."""
        return self.planner.policy

    @property
    def stats(self) -> Stats | None:
        """Statistics of the last iteration."""
        return None if self.last is None else self.last.stats

    @property
    def traces(self) -> np.ndarray | None:
        """``(B, H, 3)`` trace points of the last iteration's candidate rollouts."""
        return None if self.last is None else self.last.traces

    @property
    def best_trace(self) -> np.ndarray | None:
        """``(H, 3)`` trace points along the chosen plan."""
        return None if self.last is None else self.last.best_trace

    # ---- settings ----------------------------------------------------------------
    def set(self, **settings: Any) -> None:
        """Change planner settings (a ``planner`` key switches planner).

        Raises
        ------
        UnknownNameError
            For an unknown setting or planner.
        """
        with self._lock:
            if "iterations" in settings:
                self.iterations = self._check_iterations(settings.pop("iterations"))
            if "plan_period" in settings:
                self.plan_period = positive("plan_period", settings.pop("plan_period"))
            name = settings.pop("planner", None)
            if name is not None and name != self.planner.name:
                self.set_planner(name, **settings)
            elif settings:
                self.planner.set(**settings)

    def set_planner(self, name: str, **settings: Any) -> None:
        """Switch planner, keeping the horizon and the nominal plan."""
        with self._lock:
            old = self.planner
            keep = {k: v for k, v in old.settings.items() if k in _shared_settings(name)}
            keep.update(self.task.settings.get(name, {}))
            keep["horizon"] = old.settings["horizon"]
            keep.update(settings)
            new = _planners.make(name, self.task, nthread=self.nthread, seed=self.seed, **keep)
            new.warm_start(old.policy)
            self.planner = new
            old.close()

    def reset(self) -> None:
        """Forget the plan and the statistics (e.g. after a task reset)."""
        with self._lock:
            self.planner.reset()
            self.history.clear()
            self.last = None
            self._last_plan_time = None

    # ---- the two calls a session makes ------------------------------------------------
    def due(self, data: mujoco.MjData) -> bool:
        """Whether ``plan_period`` of sim time has passed since the last plan."""
        t = self._last_plan_time
        return t is None or data.time - t >= self.plan_period - 1e-9 or data.time < t

    def plan(
        self, model: mujoco.MjModel, data: mujoco.MjData, iterations: int | None = None
    ) -> Stats:
        """Re-plan from the state in ``data`` (read only) and return the statistics.

        Raises
        ------
        InvalidInputError
            If the state holds NaN or infinity, or the model does not match.
        """
        with self._lock:
            x = self.planner.sim.state_of(model, data)
            finite_array("simulation state", x)
            self.task.observe(model, data)
            if model.nmocap:
                self.planner.sim.set_mocap(data.mocap_pos, data.mocap_quat)
            for _ in range(iterations or self.iterations):
                self.last = self.planner.iterate(x)
                self.history.append(self.last.stats)
            self._last_plan_time = float(data.time)
            return self.last.stats

    def action(self, model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
        """Control ``(nu,)`` of the current policy at ``data.time`` (reads ``data`` only)."""
        with self._lock:
            policy = self.planner.policy
            if policy is None:
                u = np.zeros(model.nu)
                r = self.planner.ctrl_range
                return u if r is None else np.clip(u, r[:, 0], r[:, 1])
            dx = None
            if policy.K is not None and policy.states is not None:
                x = self.planner.sim.state_of(model, data)
                k = policy.index(data.time)
                dx = self.planner.sim.difference(x, policy.states[k])
                if not np.all(np.isfinite(dx)):
                    raise InvalidInputError("simulation state holds NaN or infinite values")
            return policy.action(float(data.time), dx)

    def close(self) -> None:
        """Stop the planner's rollout threads."""
        self.planner.close()

    def __enter__(self) -> Agent:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _shared_settings(name: str) -> set[str]:
    cls = _planners.PLANNERS.get(name)
    return {"horizon"} | (set(cls.defaults) if cls is not None else set())


@dataclass
class ClosedLoop:
    """A headless closed-loop run (arrays, one row per physics step).

    Attributes
    ----------
    time, qpos, qvel, ctrl, cost
        Sim time, state, applied control and running task cost per step.
    plan_stats
        Statistics of every planner iteration.
    wall
        Wall-clock seconds of the whole run.
    plan_wall
        Wall-clock seconds spent inside :meth:`Agent.plan`.
    """

    time: np.ndarray
    qpos: np.ndarray
    qvel: np.ndarray
    ctrl: np.ndarray
    cost: np.ndarray
    plan_stats: list[Stats]
    wall: float
    plan_wall: float

    @property
    def realtime_factor(self) -> float:
        """Sim seconds per wall second (> 1 means faster than real time)."""
        span = float(self.time[-1] - self.time[0]) if self.time.size > 1 else 0.0
        return span / self.wall if self.wall > 0 else float("inf")


def simulate(
    agent: Agent,
    duration: float,
    *,
    data: mujoco.MjData | None = None,
    plan_period: float | None = None,
) -> ClosedLoop:
    """Run the agent in closed loop on its own ``MjData`` for ``duration`` s.

    Plans every ``plan_period`` of sim time (default ``agent.plan_period``),
    acts every physics step (zero-order hold in between is up to the caller's
    session; here control = physics rate).
    """
    positive("duration", duration)
    model = agent.model
    d = mujoco.MjData(model)
    if data is None:
        agent.task.reset(d)
    else:
        x = agent.planner.sim.state_of(model, data)
        mujoco.mj_setState(model, d, x, mujoco.mjtState.mjSTATE_FULLPHYSICS)
        d.mocap_pos[:], d.mocap_quat[:] = data.mocap_pos, data.mocap_quat
        mujoco.mj_forward(model, d)
    period = agent.plan_period if plan_period is None else positive("plan_period", plan_period)
    n = int(round(duration / model.opt.timestep))
    every = max(1, int(round(period / model.opt.timestep)))
    T, Q, V, U, C = (
        np.empty(n),
        np.empty((n, model.nq)),
        np.empty((n, model.nv)),
        np.empty((n, model.nu)),
        np.empty(n),
    )
    stats: list[Stats] = []
    plan_wall = 0.0
    t_start = time.perf_counter()
    for i in range(n):
        if i % every == 0:
            t = time.perf_counter()
            agent.plan(model, d)
            plan_wall += time.perf_counter() - t
            stats.append(agent.stats)
        d.ctrl[:] = agent.action(model, d)
        T[i], Q[i], V[i], U[i] = d.time, d.qpos, d.qvel, d.ctrl
        mujoco.mj_forward(model, d)  # sensors of *this* state for the cost (mj_step redoes it)
        C[i] = agent.task.cost(model, d)["total"]
        mujoco.mj_step(model, d)
    return ClosedLoop(T, Q, V, U, C, stats, time.perf_counter() - t_start, plan_wall)
