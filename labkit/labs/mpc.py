"""The MPC lab: an MJPC-style agent on any task, with any planner (S2.1, S2.8-9).

Its planner sliders come from the planners' own :attr:`Planner.tunables`
declarations, so a new planner needs no edit here.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import mujoco
import numpy as np

from labkit.errors import InvalidInputError, UnknownNameError
from labkit.i18n.fonts import tl
from labkit.labs.common import quantity_reader, tip_push
from labkit.labs.registry import register
from labkit.labs.spec import LabSpec, PlotSpec, SessionSpec, ViewSpec
from labkit.params import Param, ParamSet, bool_param, choice_param, float_param, int_param


def tunable_sliders(agent: Any, task: Any) -> list[Param]:
    """One slider per setting any planner declares tunable (the horizon first).

    Each starts at the current planner's value, else the task's
    recommendation, else a planner's default; a value outside the declared
    range widens the range rather than show a value the planner does not use.
    """
    from labkit.mpc import planners

    readers: dict[str, list[str]] = {}
    decl: dict[str, Any] = {}
    for name, cls in planners.PLANNERS.items():
        for t in cls.tunables:
            decl.setdefault(t.name, t)
            readers.setdefault(t.name, []).append(name)
    out = []
    for key, t in decl.items():
        value = _setting_value(agent, task, key)
        if value is None:
            continue
        # Composed when the lab is built, in the label language of that time
        # (a GUI shows it as the slider's hint).
        doc = tl(t.doc)
        if key != "horizon":
            doc += tl("; read by {planners}", planners=", ".join(sorted(readers[key])))
            ignored = sorted(set(planners.names()) - set(readers[key]))
            if ignored:
                doc += tl(" (ignored by {planners})", planners=", ".join(ignored))
        if t.choices:
            out.append(choice_param(key, value, list(t.choices), doc=doc))
        elif t.integer:
            v = int(value)
            out.append(int_param(key, v, min(int(t.low), v), max(int(t.high), v), doc=doc))
        else:
            v = float(value)
            if t.log and v <= 0:
                v = float(t.low)
            low, high = min(float(t.low), v), max(float(t.high), v)
            out.append(float_param(key, v, low, high, log=t.log, unit=t.unit, doc=doc))
    return out


def _setting_value(agent: Any, task: Any, key: str) -> Any:
    from labkit.mpc import planners

    if key in agent.settings:
        return agent.settings[key]
    for name in planners.names():
        if task.settings.get(name, {}).get(key) is not None:
            return task.settings[name][key]
    for name in planners.names():
        if planners.PLANNERS[name].defaults.get(key) is not None:
            return planners.PLANNERS[name].defaults[key]
    return None


#: How the MPC lab plans (the ``planning`` option).
PLANNING_MODES = ("auto", "sync", "background")


class MPCControl:
    """The agent in the session: ``plan`` in the slow period, ``action`` every step.

    Every parameter reaches the agent through the session's command queue
    (applied in the simulation thread between steps, logged as events).

    Planning modes (docs/decisions.md): ``"sync"`` plans inside the slow
    callback on sim time (deterministic: tests, ``--log``, headless runs);
    ``"background"`` posts the state to a
    :class:`~labkit.mpc.background.BackgroundPlanner` and acts on its newest
    finished policy; ``"auto"`` (the default) plans in the background while
    the session runs in its own thread (an interactive lab) without a log,
    and synchronously otherwise.
    """

    def __init__(
        self,
        agent: Any,
        task: Any,
        params: ParamSet,
        settings: tuple[str, ...],
        planning: str = "auto",
    ) -> None:
        from labkit.mpc.background import BackgroundPlanner

        if planning not in PLANNING_MODES:
            raise InvalidInputError(
                f"planning must be one of {', '.join(PLANNING_MODES)}, got {planning!r}"
            )
        self.agent, self.task, self.params, self.settings = agent, task, params, settings
        self.planning = planning
        self.background = BackgroundPlanner(agent)
        self.session: Any = None
        model = task.model
        zero = np.zeros(model.nu)
        if model.nu and model.actuator_ctrllimited.any():
            zero = np.clip(zero, model.actuator_ctrlrange[:, 0], model.actuator_ctrlrange[:, 1])
        self.idle_ctrl = zero
        self.values = {"planner_ms": 0.0, **{f"cost_{n}": 0.0 for n in [*task.term_names, "total"]}}
        self.switched = False  # the planner changed: move the sliders after it
        params.observe(self.on_param)

    def in_background(self) -> bool:
        """Whether this step plans on the background thread (see the class notes)."""
        if self.planning != "auto":
            return self.planning == "background"
        s = self.session
        return s is not None and s.running and s.stepper.logger is None

    def on_param(self, name: str, value: Any) -> None:
        """A parameter changed (in the simulation thread): tell the agent or the task."""
        agent = self.agent
        if name == "planner":
            agent.set_planner(str(value))
            self.switched = True
        elif name in self.settings:
            if name in agent.settings:  # a setting of another planner is harmless: ignored
                agent.set(**{name: value})  # the planner restarts what its tunable resets
        elif name.startswith("w_"):
            self.task.set_weight(name[2:], float(value))
        elif name.startswith("p_"):
            self.task.set_parameter(name[2:], np.array([float(value)]))

    def slow(self, m: mujoco.MjModel, d: mujoco.MjData) -> None:
        bg = self.background
        if self.in_background():
            if self.params["plan"]:
                bg.start().post(m, d)
                pub = bg.published
                if pub is not None:
                    self.values["planner_ms"] = 1e3 * float(pub.stats.times.get("total", 0.0))
            return
        if bg.running:  # back to synchronous planning: one planner at a time
            bg.stop()
        if self.params["plan"]:
            stats = self.agent.plan(m, d)
            self.values["planner_ms"] = 1e3 * float(stats.times.get("total", 0.0))

    def __call__(self, m: mujoco.MjModel, d: mujoco.MjData) -> np.ndarray:
        if not self.params["action"]:
            return self.idle_ctrl
        if self.in_background():
            bg, plan = self.background, bool(self.params["plan"])
            if plan and not bg.running:  # the first step in background mode
                bg.start().post(m, d)
            return bg.action(m, d, wait=plan)
        return self.agent.action(m, d)

    def reset(self) -> None:
        """The session calls this after a reset."""
        self.background.reset()  # drop a plan in flight from the old state
        self.agent.reset()

    def close(self) -> None:
        """Stop the planner thread and the agent's rollout threads."""
        self.background.stop()
        self.agent.close()

    def quantities(self, m: mujoco.MjModel, d: mujoco.MjData) -> dict[str, float]:
        for k, v in self.task.cost(m, d).items():
            self.values[f"cost_{k}"] = float(v)
        return dict(self.values)

    def open(self, lab: Any) -> None:
        """Adopt the lab's slow period; after a planner switch, move the sliders."""
        session = lab.session
        self.session = session
        if abs(session.stepper.slow_rate.period - self.agent.plan_period) > 1e-12:
            self.agent.set(
                plan_period=session.stepper.slow_rate.period
            )  # labs.open(..., slow_dt=...)

        def sync_sliders(_snapshot: Any) -> None:
            # A snapshot is published after the commands of a turn are applied
            # and logged, so these changes are logged after the planner switch.
            if not self.switched:
                return
            self.switched = False
            current = self.agent.settings
            for key in self.settings:
                if key in current and current[key] != self.params[key]:
                    try:
                        session.set_param(key, current[key])
                    except InvalidInputError:
                        pass  # outside the slider's range: leave the slider where it is

        session.subscribe(sync_sliders)


def _mocap_body(model: mujoco.MjModel, name: str) -> bool:
    bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)
    return bid >= 0 and model.body_mocapid[bid] >= 0


def _trace_hook(agent: Any, max_samples: int = 24) -> Callable:
    def hook(viewer: Any, snap: Any) -> None:
        if viewer.traces is None or not viewer.traces.visible:
            return
        last = agent.last  # one attribute read: the planner swaps it whole
        if last is not None:
            samples = None if last.traces is None else list(last.traces[:max_samples])
            viewer.traces.update(last.best_trace, samples)

    return hook


@register(
    "mpc",
    "MJPC-style MPC: pick --task and --planner; plan / action toggles, cost plots (S2.1, S2.8-9)",
    options=("task", "planner", "planning"),
)
def mpc_lab(
    task: str = "cartpole-swingup", planner: str = "ilqg", planning: str = "auto"
) -> LabSpec:
    """A receding-horizon agent with MJPC's Plan / Action toggles.

    Parameters: ``planner`` (a switch keeps the nominal plan and the horizon,
    gives the new planner its task-recommended settings, then moves the
    sliders to them, each a logged change), ``plan``, ``action``, one slider
    per tunable planner setting (:func:`tunable_sliders`), ``w_<term>`` cost
    weights and ``p_<parameter>`` scalar task parameters.

    ``planning``: ``"auto"`` (background planning while the lab is served
    without a log, synchronous otherwise), ``"sync"`` or ``"background"``
    (see :class:`MPCControl`).
    """
    from labkit.mpc import Agent, planners, tasks

    t = tasks.make(task)  # unknown name -> UnknownNameError listing the tasks
    if planner not in planners.names():
        raise UnknownNameError(
            f"unknown planner {planner!r}; planners are: {', '.join(planners.names())}"
        )
    if planning not in PLANNING_MODES:
        raise InvalidInputError(
            f"planning must be one of {', '.join(PLANNING_MODES)}, got {planning!r}"
        )
    agent = Agent(t, planner)
    model = t.model
    sliders = tunable_sliders(agent, t)
    decls = [
        choice_param("planner", planner, planners.names(), doc="switch keeps the nominal plan"),
        bool_param("plan", True, doc="run the planner (MJPC's Plan toggle)"),
        bool_param("action", True, doc="apply its controls (MJPC's Action toggle)"),
        *sliders,
    ]
    for term in t.terms:
        w = float(term.weight)
        decls.append(
            float_param(f"w_{term.name}", max(w, 1e-3), 1e-3, max(100.0, 10 * w), log=True)
        )
    # Scalar task parameters that no mocap body drives (MJPC's residual
    # parameters, e.g. the cart-pole's goal position).
    marker = None
    for n, v in t.parameters.items():
        if np.size(v) == 1 and n not in t.mocap:
            v = float(np.asarray(v).ravel()[0])
            span = 1.5 * max(1.0, abs(v))
            decls.append(float_param(f"p_{n}", v, v - span, v + span, doc="task parameter"))
            if marker is None and _mocap_body(model, n):
                # A mocap body of the parameter's name marks it (the cart-pole's
                # goal ball): drawn where the parameter puts it, dragged along x.
                marker = (f"p_{n}", n, 0)
    bound = {body for body, _ in t.mocap.values()}
    unused = [
        model.body(b).name
        for b in range(model.nbody)
        if model.body_mocapid[b] >= 0
        and model.body(b).name not in bound
        and (marker is None or model.body(b).name != marker[1])
    ]
    params = ParamSet(decls)
    mpc = MPCControl(agent, t, params, tuple(p.name for p in sliders), planning)
    act_names = [
        mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_ACTUATOR, i) or f"u{i}"
        for i in range(min(model.nu, 8))
    ]
    costs = ["total", *t.term_names]
    return LabSpec(
        SessionSpec(
            model,
            f"mpc:{t.name}",
            params,
            policy=mpc,
            slow=mpc.slow,
            slow_dt=agent.plan_period,
            quantities=mpc.quantities,
            keyframe=getattr(t, "start", None),
        ),
        ViewSpec(
            # Drag the mocap body a task parameter follows (panda-reach's
            # target, the particle's goal); tasks without one get no gizmo.
            target=next((body for body, _ in t.mocap.values()), None),
            param_target=marker,
            hidden_bodies=unused,  # mocap props the task does not use (the Panda's obstacle)
            # The cart-pole's most telling experiment: knock the pole, watch it recover.
            push=tip_push(model),
            traces=True,
            plots=[
                PlotSpec("cost", costs, quantity_reader(*[f"cost_{n}" for n in costs])),
                PlotSpec("actions", act_names, lambda s: list(s.ctrl[: len(act_names)])),
                PlotSpec("planner [ms/iteration]", ["planner"], quantity_reader("planner_ms")),
            ],
            frame_hooks=[_trace_hook(agent)],
        ),
        agent=agent,
        task=t,
        on_open=mpc.open,
        on_stop=mpc.close,
    )
