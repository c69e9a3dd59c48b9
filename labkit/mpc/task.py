"""Residual-based tasks in the style of MJPC.

A :class:`Task` is a list of :class:`ResidualTerm` objects plus named task
parameters (a goal, a target ...). Each term maps the state, control and
sensor values of a step to a residual vector ``r``; its cost is
``weight * norm(r)``. A step's cost is the sum over terms and a trajectory's
cost is the **mean** of its per-step costs (as MJPC), plus optional terminal
terms on the last state, divided by the horizon too.

Residual functions are vectorised: they receive a :class:`States` whose
arrays carry any leading batch shape ``(..., dim)`` and must return
``(..., term.dim)``. That lets a planner score all ``N x H`` steps of a
batched rollout in a handful of NumPy operations.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import mujoco
import numpy as np
from numpy.typing import ArrayLike

from labkit.checks import finite_array
from labkit.errors import InvalidInputError, UnknownNameError
from labkit.mpc import norms

ResidualFn = Callable[["States", Mapping[str, np.ndarray]], np.ndarray]


@dataclass
class States:
    """Physical quantities along trajectories, with any leading batch shape.

    Attributes
    ----------
    time, qpos, qvel, act, ctrl, sensor
        Arrays of shape ``(...,)``, ``(..., nq)``, ``(..., nv)``, ``(..., na)``,
        ``(..., nu)`` and ``(..., nsensordata)``. ``ctrl`` at step ``t`` is the
        control applied *at* state ``t``; ``sensor`` is evaluated at state ``t``.
    """

    time: np.ndarray
    qpos: np.ndarray
    qvel: np.ndarray
    act: np.ndarray
    ctrl: np.ndarray
    sensor: np.ndarray

    @classmethod
    def from_data(cls, model: mujoco.MjModel, data: mujoco.MjData) -> States:
        """One step (batch shape ``()``) read from ``data`` (copies)."""
        return cls(
            time=np.asarray(data.time, dtype=float),
            qpos=data.qpos.copy(),
            qvel=data.qvel.copy(),
            act=data.act.copy(),
            ctrl=data.ctrl.copy(),
            sensor=data.sensordata.copy(),
        )


@dataclass
class ResidualTerm:
    """One cost term: ``weight * norm(residual(states, params), p)``.

    Parameters
    ----------
    name
        Unique name (used for per-term plots and weight sliders).
    residual
        Vectorised function ``(states, params) -> (..., dim)``.
    norm
        ``"quadratic"`` (0.5 r^2), ``"smooth_abs"`` (sqrt(r^2+p^2)-p) or ``"cosh"``.
    weight
        Non-negative weight.
    p
        The norm's shape parameter (ignored by the quadratic norm).
    dim
        Residual dimension.
    uses_ctrl
        Whether the residual depends on the control (terminal terms must not).
    """

    name: str
    residual: ResidualFn
    norm: str = "quadratic"
    weight: float = 1.0
    p: float = 0.1
    dim: int = 1
    uses_ctrl: bool = False

    def __post_init__(self) -> None:
        norms.get(self.norm)  # fail early on a typo
        if not np.isfinite(self.weight) or self.weight < 0:
            raise InvalidInputError(f"term {self.name!r}: weight must be >= 0, got {self.weight}")
        if self.norm != "quadratic" and not self.p > 0:
            raise InvalidInputError(f"term {self.name!r}: norm parameter p must be > 0")

    def evaluate(self, states: States, params: Mapping[str, np.ndarray]) -> np.ndarray:
        """Return the residual ``(..., dim)``, checked for shape."""
        r = np.asarray(self.residual(states, params), dtype=float)
        batch = states.qpos.shape[:-1]
        if r.shape == batch and self.dim == 1:
            r = r[..., None]
        if r.shape != batch + (self.dim,):
            raise InvalidInputError(
                f"term {self.name!r} returned shape {r.shape}, expected {batch + (self.dim,)}"
            )
        return r

    def cost(self, r: np.ndarray) -> np.ndarray:
        """``weight * norm(r)`` of a residual ``(..., dim)``."""
        return self.weight * norms.get(self.norm).value(r, self.p)


@dataclass
class CostBreakdown:
    """The cost of a batch of trajectories, total and per term.

    Attributes
    ----------
    total
        ``(B,)`` mean of per-step costs plus terminal cost / H.
    per_step
        ``(B, H)`` cost of each step (sum over terms).
    per_term
        ``(B, nterm)`` each term's contribution to ``total`` (terminal terms last).
    names
        The term names, in the order of ``per_term``.
    """

    total: np.ndarray
    per_step: np.ndarray
    per_term: np.ndarray
    names: list[str]


@dataclass
class Task:
    """A planning task: a model, residual terms, parameters and a start state.

    Parameters
    ----------
    name
        Task name.
    model
        The planning model (may carry sensors the task added through MjSpec).
    terms
        Running residual terms, evaluated at every step.
    parameters
        Named task parameters (arrays), changeable while planning.
    horizon
        Default planning horizon in seconds.
    start
        Keyframe name of the start state.
    terminal
        Optional terminal terms on the last state (state only).
    mocap
        Parameters that follow a mocap body: ``{param: (body, components)}``;
        :meth:`observe` copies ``data.mocap_pos[body][components]`` into them.
    trace
        Name of the sensor (a ``framepos``) whose values along each rollout the
        planner keeps for drawing sample traces.
    doc
        One line for listings.
    settings
        Recommended planner settings per planner name (``{"sampling":
        {"n_samples": 32}}``); :class:`~labkit.mpc.agent.Agent` starts from
        them, explicit settings override them.
    """

    name: str
    model: mujoco.MjModel | None
    terms: list[ResidualTerm]
    parameters: dict[str, np.ndarray] = field(default_factory=dict)
    horizon: float = 1.0
    start: str | None = None
    terminal: list[ResidualTerm] = field(default_factory=list)
    mocap: dict[str, tuple[str, Sequence[int]]] = field(default_factory=dict)
    trace: str | None = None
    doc: str = ""
    settings: dict[str, dict] = field(default_factory=dict)

    def __post_init__(self) -> None:
        names = [t.name for t in self.terms + self.terminal]
        if len(set(names)) != len(names):
            raise InvalidInputError(f"task {self.name!r}: term names must be unique, got {names}")
        for t in self.terminal:
            if t.uses_ctrl:
                raise InvalidInputError(f"terminal term {t.name!r} must not use the control")
        self.parameters = {
            k: finite_array(f"parameter {k!r}", v).copy() for k, v in self.parameters.items()
        }
        for param, (body, _) in self.mocap.items():
            if param not in self.parameters:
                raise UnknownNameError(f"mocap binding names unknown parameter {param!r}")
            bid = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, body)
            if bid < 0 or self.model.body_mocapid[bid] < 0:
                raise UnknownNameError(f"task {self.name!r}: no mocap body named {body!r}")

    # ---- names, parameters, weights -------------------------------------------------
    @property
    def term_names(self) -> list[str]:
        """Running term names followed by terminal term names."""
        return [t.name for t in self.terms + self.terminal]

    def term(self, name: str) -> ResidualTerm:
        """Return a term by name (running or terminal)."""
        for t in self.terms + self.terminal:
            if t.name == name:
                return t
        raise UnknownNameError(
            f"task {self.name!r} has no term {name!r}; its terms are: {', '.join(self.term_names)}"
        )

    def set_weight(self, name: str, weight: float) -> None:
        """Change one term's weight (takes effect at the next planner iteration)."""
        w = float(finite_array(f"weight of {name!r}", weight))
        if w < 0:
            raise InvalidInputError(f"weight of {name!r} must be >= 0, got {w}")
        self.term(name).weight = w

    def parameter(self, name: str) -> np.ndarray:
        """Return a copy of a task parameter."""
        self._check_param(name)
        return self.parameters[name].copy()

    def set_parameter(self, name: str, value: ArrayLike) -> None:
        """Set a task parameter (same shape as before, finite).

        Raises
        ------
        UnknownNameError
            If the task has no such parameter; the message lists them.
        InvalidInputError
            If the value is NaN/infinite or of the wrong shape.
        """
        self._check_param(name)
        old = self.parameters[name]
        self.parameters[name] = finite_array(f"parameter {name!r}", value, old.shape).copy()

    def _check_param(self, name: str) -> None:
        if name not in self.parameters:
            valid = ", ".join(sorted(self.parameters)) or "(none)"
            raise UnknownNameError(
                f"task {self.name!r} has no parameter {name!r}; its parameters are: {valid}"
            )

    def observe(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        """Copy mocap-bound parameters from ``data`` (reads, never writes ``data``)."""
        for param, (body, comps) in self.mocap.items():
            bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, body)
            if bid < 0 or model.body_mocapid[bid] < 0:
                continue
            pos = data.mocap_pos[model.body_mocapid[bid]]
            self.parameters[param] = np.asarray(pos[list(comps)], dtype=float).reshape(
                self.parameters[param].shape
            )

    # ---- start state ---------------------------------------------------------------
    def reset(self, data: mujoco.MjData) -> None:
        """Put ``data`` (yours, for ``self.model``) into the task's start state."""
        mujoco.mj_resetData(self.model, data)
        if self.start is not None:
            kid = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_KEY, self.start)
            if kid < 0:
                raise UnknownNameError(f"task {self.name!r}: no keyframe {self.start!r}")
            mujoco.mj_resetDataKeyframe(self.model, data, kid)
        mujoco.mj_forward(self.model, data)

    def make_data(self) -> mujoco.MjData:
        """A fresh ``MjData`` for ``self.model`` in the start state."""
        d = mujoco.MjData(self.model)
        self.reset(d)
        return d

    def sensor_slice(self, name: str) -> slice:
        """The slice of ``sensordata`` that holds the named sensor."""
        sid = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SENSOR, name)
        if sid < 0:
            raise UnknownNameError(f"task {self.name!r}: no sensor {name!r}")
        adr, dim = int(self.model.sensor_adr[sid]), int(self.model.sensor_dim[sid])
        return slice(adr, adr + dim)

    # ---- costs ------------------------------------------------------------------
    def residuals(self, states: States, terminal: bool = False) -> list[np.ndarray]:
        """Residual of every running (or terminal) term, each ``(..., dim)``."""
        terms = self.terminal if terminal else self.terms
        return [t.evaluate(states, self.parameters) for t in terms]

    def step_cost(self, states: States) -> tuple[np.ndarray, np.ndarray]:
        """Return ``(total (...), per_term (..., nterm))`` of running steps."""
        per = [t.cost(r) for t, r in zip(self.terms, self.residuals(states), strict=True)]
        per_term = np.stack(per, axis=-1)
        return per_term.sum(axis=-1), per_term

    def cost(self, model: mujoco.MjModel, data: mujoco.MjData) -> dict[str, float]:
        """Per-term and total running cost of the current step in ``data``.

        ``data.sensordata`` must be current (call ``mj_forward`` first if the
        task uses sensors); this reads, never writes ``data``.
        """
        _, per = self.step_cost(States.from_data(model, data))
        out = {t.name: float(c) for t, c in zip(self.terms, per, strict=True)}
        out["total"] = float(per.sum())
        return out

    def trajectory_cost(self, running: States, last: States | None = None) -> CostBreakdown:
        """Cost of trajectories: running states ``(B, H, .)``, last states ``(B, .)``.

        Total = mean over the H running steps + (terminal cost of the last state) / H.
        """
        per_step, per_term = self.step_cost(running)
        H = per_step.shape[-1]
        total = per_step.mean(axis=-1)
        contributions = [per_term.mean(axis=-2)]
        if self.terminal and last is not None:
            rs = self.residuals(last, terminal=True)
            term = np.stack([t.cost(r) for t, r in zip(self.terminal, rs, strict=True)], -1) / H
            total = total + term.sum(axis=-1)
            contributions.append(term)
        elif self.terminal:
            contributions.append(np.zeros(per_term.shape[:-2] + (len(self.terminal),)))
        return CostBreakdown(
            total=total,
            per_step=per_step,
            per_term=np.concatenate(contributions, axis=-1),
            names=self.term_names,
        )
