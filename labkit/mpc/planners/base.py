"""The interface every planner shares: settings, warm start, one iteration."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike

from labkit.checks import finite_array
from labkit.errors import InvalidInputError, UnknownNameError
from labkit.mpc.analytic_dynamics import AnalyticSimulator, Dynamics
from labkit.mpc.dynamics import MujocoSimulator
from labkit.mpc.planners.tunable import HORIZON, Setting
from labkit.mpc.task import CostBreakdown, Task
from labkit.mpc.trajectory import Policy


@dataclass
class Stats:
    """Statistics of one planner iteration (what the GUI plots).

    Attributes
    ----------
    planner
        Planner name.
    iteration
        Iteration counter of this planner (1 for the first).
    cost
        Trajectory cost (mean of per-step costs) of the new nominal plan.
    nominal_cost
        Cost of the warm-started nominal plan before this iteration.
    improvement
        ``nominal_cost - cost`` (>= 0 for greedy and line-search planners).
    terms
        Per-term contributions to ``cost``.
    times
        Seconds spent in ``rollout``, ``derivatives``, ``backward``, ``cost``,
        ``update`` and ``total``.
    extra
        Planner-specific values (iLQG: ``mu``, ``step``, ``expected``,
        ``ratio``, ``accepted``; MPPI: ``temperature``, ``ess`` ...).
    """

    planner: str
    iteration: int
    cost: float
    nominal_cost: float
    improvement: float
    terms: dict[str, float]
    times: dict[str, float]
    extra: dict[str, Any] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        """Flat dictionary (for logs and plots)."""
        out: dict[str, Any] = {
            "planner": self.planner,
            "iteration": self.iteration,
            "cost": self.cost,
            "nominal_cost": self.nominal_cost,
            "improvement": self.improvement,
        }
        out.update({f"term/{k}": v for k, v in self.terms.items()})
        out.update({f"time/{k}": v for k, v in self.times.items()})
        out.update(self.extra)
        return out


@dataclass
class Iteration:
    """What one call of :meth:`Planner.iterate` returns.

    Attributes
    ----------
    policy
        The new plan (acted on by :meth:`Policy.action`).
    stats
        :class:`Stats` of this iteration.
    traces
        ``(B, H, 3)`` positions of the task's trace point along every
        candidate rollout, or ``None`` when the task names no trace sensor.
    best_trace
        ``(H, 3)`` the same along the chosen plan, or ``None``.
    rollouts
        ``(B, H + 1, nstate)`` states of every candidate rollout (for traces
        of any other site or body: ``mj_setState`` + ``mj_kinematics`` per state).
    best
        Index of the chosen candidate in ``rollouts`` (``None``: the nominal
        was kept and is not among them).
    """

    policy: Policy
    stats: Stats
    traces: np.ndarray | None = None
    best_trace: np.ndarray | None = None
    rollouts: np.ndarray | None = None
    best: int | None = None


@dataclass
class Evaluated:
    """A batch of rollouts and their costs."""

    X: np.ndarray
    S: np.ndarray
    U: np.ndarray
    cost: CostBreakdown
    t_rollout: float
    t_cost: float


class Planner:
    """Base class: settings, simulator, warm start and rollout scoring.

    Parameters
    ----------
    task
        The task to plan for.
    dynamics
        Optional analytic :class:`~labkit.mpc.dynamics.Dynamics` to plan with
        instead of the task's MuJoCo model.
    nthread
        Rollout threads (``None``: all cores but one).
    seed
        Seed of the planner's random generator.
    **settings
        Planner settings (each class's ``declared``), plus ``horizon`` (s).
    """

    name: ClassVar[str] = "base"
    #: Every setting, declared once (:class:`Setting`); a subclass lists its own.
    declared: ClassVar[tuple[Setting, ...]] = (HORIZON,)
    #: Derived from ``declared``: name -> default (the horizon comes from the task).
    defaults: ClassVar[dict[str, Any]] = {}
    #: Derived from ``declared``: the settings a GUI may put on sliders.
    tunables: ClassVar[tuple[Setting, ...]] = (HORIZON,)

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        names = [s.name for s in cls.declared]
        if len(set(names)) != len(names) or names[:1] != ["horizon"]:
            raise InvalidInputError(
                f"planner {cls.__name__}: declared settings must start with HORIZON and "
                f"name each setting once, got {names}"
            )
        cls.defaults = {s.name: s.default for s in cls.declared[1:]}
        cls.tunables = tuple(s for s in cls.declared if s.tunable)

    def __init__(
        self,
        task: Task,
        *,
        dynamics: Dynamics | None = None,
        nthread: int | None = None,
        seed: int = 0,
        **settings: Any,
    ):
        self.task = task
        self.sim = (
            AnalyticSimulator(dynamics)
            if dynamics is not None
            else MujocoSimulator(task.model, nthread=nthread)
        )
        self.seed = int(seed)
        self.rng = np.random.default_rng(self.seed)
        self.settings: dict[str, Any] = {"horizon": float(task.horizon), **self.defaults}
        self.set(**settings)
        self.policy: Policy | None = None
        self.iteration = 0
        self._trace_slice = (
            task.sensor_slice(task.trace) if task.trace and dynamics is None else None
        )

    # ---- settings -------------------------------------------------------------------
    def set(self, **settings: Any) -> None:
        """Change settings between iterations.

        Each value is checked against its :class:`Setting`; a change also
        restarts the planner state the setting names in ``resets``.

        Raises
        ------
        UnknownNameError
            For a setting this planner does not have (the message lists them).
        InvalidInputError
            For a value out of range (e.g. a horizon shorter than one step).
        """
        for key, value in settings.items():
            if key not in self.settings:
                valid = ", ".join(sorted(self.settings))
                raise UnknownNameError(
                    f"planner {self.name!r} has no setting {key!r}; its settings are: {valid}"
                )
            setting = next(s for s in self.declared if s.name == key)
            self.settings[key] = self._validate(setting, value)
            for state in setting.resets:  # e.g. CEM's adapted std, rebuilt next iteration
                setattr(self, state, None)

    def _validate(self, setting: Setting, value: Any) -> Any:
        if setting.name == "horizon":  # the one bound that depends on the model
            h = float(finite_array("horizon", value))
            if h < self.sim.dt - 1e-12:
                raise InvalidInputError(
                    f"horizon must cover at least one time step ({self.sim.dt} s), got {h} s"
                )
            return h
        return setting.check(value)

    @property
    def steps(self) -> int:
        """Horizon in control steps H = round(horizon / dt)."""
        return max(1, int(round(self.settings["horizon"] / self.sim.dt)))

    @property
    def ctrl_range(self) -> np.ndarray | None:
        """``(nu, 2)`` control bounds or ``None``."""
        return self.sim.ctrl_range

    def clamp(self, U: np.ndarray) -> np.ndarray:
        """Clamp controls into the control range."""
        r = self.sim.ctrl_range
        return U if r is None else np.clip(U, r[:, 0], r[:, 1])

    # ---- warm start -------------------------------------------------------------------
    def reset(self) -> None:
        """Forget the nominal plan (the next iteration starts from u = 0)."""
        self.policy = None
        self.iteration = 0

    def warm_start(self, policy: Policy | None) -> None:
        """Adopt another planner's plan as this planner's nominal (planner switch)."""
        self.policy = policy

    def nominal(self, t0: float, times: np.ndarray | None = None) -> np.ndarray:
        """Previous plan shifted to start at ``t0`` (zeros when there is none)."""
        if times is None:
            times = t0 + self.sim.dt * np.arange(self.steps)
        if self.policy is None:
            return np.zeros((len(times), self.sim.nu))
        return self.clamp(self.policy.controls_at(times))

    # ---- scoring ------------------------------------------------------------------------
    def check_state(self, x0: ArrayLike) -> np.ndarray:
        """Validate the start state: finite, right size."""
        return finite_array("planner start state", x0, (self.sim.nstate,))

    def evaluate(self, x0: np.ndarray, U: np.ndarray) -> Evaluated:
        """Roll out ``U (B, H, nu)`` from ``x0`` and score it with the task."""
        t = time.perf_counter()
        X, S = self.sim.rollout(x0, U)
        t1 = time.perf_counter()
        run, last = self.sim.states(X, U, S)
        cost = self.task.trajectory_cost(run, last)
        # A diverged rollout must lose, not poison the selection with NaN.
        cost.total = np.where(np.isfinite(cost.total), cost.total, np.inf)
        return Evaluated(X, S, U, cost, t1 - t, time.perf_counter() - t1)

    def traces(self, ev: Evaluated) -> np.ndarray | None:
        """Trace-sensor positions ``(B, H, 3)`` along every rollout, if the task has one."""
        if self._trace_slice is None:
            return None
        return ev.S[..., self._trace_slice].copy()

    def terms(self, ev: Evaluated, i: int) -> dict[str, float]:
        """Per-term costs of rollout ``i``."""
        return {n: float(v) for n, v in zip(ev.cost.names, ev.cost.per_term[i], strict=True)}

    def start_time(self, x0: np.ndarray, t0: float | None) -> float:
        """Plan start time: given, else the state's time (MuJoCo) or 0."""
        if t0 is not None:
            return float(t0)
        return float(x0[0]) if isinstance(self.sim, MujocoSimulator) else 0.0

    # ---- the iteration ----------------------------------------------------------------
    def iterate(self, x0: np.ndarray, t0: float | None = None) -> Iteration:
        """Improve the plan from state ``x0`` (full physics state) once."""
        raise NotImplementedError

    def close(self) -> None:
        """Release the rollout threads."""
        self.sim.close()
