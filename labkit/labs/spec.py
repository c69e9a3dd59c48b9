"""What a lab builder returns: the session part, the view part, and the lab's extras."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import mujoco

from labkit.params import ParamSet


@dataclass
class PlotSpec:
    """A live plot: a title, series names and how to read them from a snapshot."""

    title: str
    names: Sequence[str]
    read: Callable[[Any], Sequence[float] | None]


@dataclass
class SessionSpec:
    """What the :class:`labkit.sim.Session` of a lab needs.

    Attributes
    ----------
    model, model_name
        The compiled model and its name (recorded in logs).
    params
        What a student tunes.
    policy, control_dt, slow, slow_dt, quantities
        Passed to :class:`labkit.sim.Session`.
    keyframe
        Start (and reset) from this keyframe.
    on_reset
        ``on_reset(model, data)`` after the keyframe, at the start and after
        every reset, in the simulation thread (logged like any state change).
    """

    model: mujoco.MjModel
    model_name: str
    params: ParamSet
    policy: Callable | None = None
    control_dt: float | None = None
    slow: Callable | None = None
    slow_dt: float | None = None
    quantities: Callable | None = None
    keyframe: str | None = None
    on_reset: Callable[[mujoco.MjModel, mujoco.MjData], None] | None = None


@dataclass
class ViewSpec:
    """What the :class:`labkit.viewer.Viewer` of a lab shows.

    Attributes
    ----------
    target, sites, push, gain_param, traces
        Viewer options (see :class:`labkit.viewer.Viewer`).
    hidden_bodies, param_target, legend
        Viewer options (see :class:`labkit.viewer.Viewer`): bodies not drawn,
        a draggable marker bound to a parameter, and lines that explain what
        else the scene shows (in the label language: ``tl(...)`` when built).
    plots
        Live plots.
    frame_hooks
        ``hook(viewer, snapshot)`` extras run on the render thread.
    """

    target: str | None = "auto"
    sites: Sequence[str] | None = None
    push: dict[str, Any] | None = None
    gain_param: str | None = None
    traces: bool = False
    hidden_bodies: Sequence[str] = ()
    param_target: tuple[str, str, int] | None = None
    legend: Sequence[str] = ()
    plots: list[PlotSpec] = field(default_factory=list)
    frame_hooks: list[Callable] = field(default_factory=list)


@dataclass
class LabSpec:
    """A lab: its session part, its view part, and what else it owns.

    Attributes
    ----------
    session, view
        See :class:`SessionSpec` and :class:`ViewSpec`.
    agent
        The :class:`labkit.mpc.Agent` of an MPC lab (``None`` otherwise).
    task
        The :class:`labkit.mpc.Task` of an MPC lab (``None`` otherwise).
    on_open
        ``on_open(lab)``, once the :class:`~labkit.labs.lab.Lab` and its
        session exist (e.g. to subscribe to snapshots, or read the periods
        ``labs.open`` settled on).
    on_stop
        Called when the lab stops (free planner threads and the like).
    """

    session: SessionSpec
    view: ViewSpec = field(default_factory=ViewSpec)
    agent: Any = None
    task: Any = None
    on_open: Callable[[Any], None] | None = None
    on_stop: Callable[[], None] | None = None
