"""A running lab (session, parameters, viewer, plots) and :func:`open`.

A lab is a model, a controller or planner wired into a
:class:`labkit.sim.Session`, a :class:`labkit.params.ParamSet` of what a
student tunes, and (when shown) a :class:`labkit.viewer.Viewer` with its
panels and live plots. Labs are declared by builder functions registered
in :mod:`labkit.labs.registry`; a builder returns a
:class:`~labkit.labs.spec.LabSpec`.
"""

from __future__ import annotations

import contextlib
import math
import numbers
import threading
from collections.abc import Callable
from typing import Any

import mujoco

from labkit.errors import InvalidInputError
from labkit.fast import lab_wall_limit
from labkit.i18n.fonts import tl
from labkit.labs.registry import entry
from labkit.labs.spec import LabSpec
from labkit.sim import Session

_OPEN: dict[str, Lab] = {}
_OPEN_LOCK = threading.Lock()


def initial_data(
    model: mujoco.MjModel, keyframe: str | None, on_reset: Callable | None = None
) -> mujoco.MjData:
    """A fresh ``MjData`` at ``keyframe`` (when the model has it), after ``on_reset``."""
    data = mujoco.MjData(model)
    if keyframe is not None:
        kid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_KEY, keyframe)
        if kid >= 0:
            mujoco.mj_resetDataKeyframe(model, data, kid)
    if on_reset is not None:
        mujoco.mj_forward(model, data)
        on_reset(model, data)
    return data


class Lab:
    """A running lab: session, parameters, viewer and plots.

    Create it with :func:`labkit.labs.open`.

    Attributes
    ----------
    name
        The lab name.
    spec
        The builder's :class:`LabSpec`.
    session
        The :class:`labkit.sim.Session` (owns ``MjData``).
    params
        The lab's :class:`labkit.params.ParamSet`.
    viewer
        The :class:`labkit.viewer.Viewer`, or ``None`` when headless.
    plots
        ``{title: LivePlot}`` once the viewer exists.
    agent
        The :class:`labkit.mpc.Agent` of an MPC lab (``None`` for the other
        labs). Read it (``lab.agent.settings``, ``lab.agent.stats``,
        ``lab.agent.history``); change its settings through the parameters
        (``lab.session.set_param("n_samples", 64)``) so the change is applied
        between steps and logged.
    """

    def __init__(
        self,
        name: str,
        spec: LabSpec,
        *,
        seed: int = 0,
        log: bool = False,
        render_dt: float = 1.0 / 60.0,
        speed: float = 1.0,
    ) -> None:
        self.render_hz = 1.0 / render_dt
        self.name = name
        self.spec = spec
        s = spec.session
        self.model = s.model
        self.params = s.params
        self.session = Session(
            s.model,
            policy=s.policy,
            control_dt=s.control_dt,
            slow=s.slow,
            slow_dt=s.slow_dt,
            params=s.params,
            quantities=s.quantities,
            render_dt=render_dt,
            speed=speed,
            log=log,
            lab=name,
            model_name=s.model_name,
            seed=seed,
            data=initial_data(s.model, s.keyframe, s.on_reset),
            on_reset=s.on_reset,
        )
        self.viewer: Any = None
        self.plots: dict[str, Any] = {}
        self._panel: Any = None  # the latest ipywidgets panel (widgets())
        self._stopped = False
        if spec.on_open is not None:
            spec.on_open(self)

    @property
    def agent(self) -> Any:
        """The MPC agent (:class:`labkit.mpc.Agent`), or ``None`` for a non-MPC lab."""
        return self.spec.agent

    # -- running ------------------------------------------------------------

    def serve(self, host: str | None = None, port: int | None = None) -> Lab:
        """Start the viewer server (idempotent) and the simulation."""
        if self.viewer is None:
            self.viewer = self._make_viewer(host, port)
        self.session.start()
        limit = lab_wall_limit()
        if limit is not None:  # under the test harness: simulate a while, then rest
            timer = threading.Timer(limit, self.session.stop)
            timer.daemon = True
            timer.start()
        return self

    start = serve

    def _make_viewer(self, host: str | None, port: int | None) -> Any:
        from labkit.viewer.app import Viewer

        view = self.spec.view
        viewer = Viewer(
            self.session,
            host=host,
            port=port,
            title=f"labkit · {self.name}",
            render_hz=self.render_hz,
            target=view.target,
            sites=view.sites,
            push=view.push,
            gain_param=view.gain_param,
            traces=view.traces,
            reset_keyframe=self.spec.session.keyframe,
            hidden_bodies=view.hidden_bodies,
            param_target=view.param_target,
            legend=view.legend,
            start=False,
        )
        try:
            for p in view.plots:
                # Shown in the label language; the lab keeps the English title as the key.
                plot = viewer.add_plot(tl(p.title), [tl(n) for n in p.names])
                self.plots[p.title] = plot

                def hook(_v: Any, snap: Any, plot: Any = plot, read: Callable = p.read) -> None:
                    values = read(snap)
                    if values is not None:
                        plot.append(snap.time, values)

                viewer.on_frame(hook)
            for h in view.frame_hooks:
                viewer.on_frame(h)
            viewer.start()
        except BaseException:
            viewer.stop()
            raise
        return viewer

    def run(self, seconds: float) -> Lab:
        """Run ``seconds`` of sim time now, headless and deterministic (blocks)."""
        self.session.run_for(seconds)
        return self

    def save_log(self, path: Any) -> Any:
        """Write the episode log (the lab must be opened with ``log=True``)."""
        return self.session.save_log(path)

    @property
    def url(self) -> str | None:
        """The viewer's URL, or ``None`` when no viewer runs."""
        return None if self.viewer is None else self.viewer.url

    def show(self, height: int = 520, mode: str | None = None) -> Any:
        """Start the viewer if needed and return a notebook display of it.

        ``mode``: ``"local"`` (IFrame), ``"proxy"`` (JupyterHub/Binder through
        jupyter-server-proxy) or ``"static"`` (recorded playback); default:
        guessed from the environment (:func:`labkit.viewer.embed.embed_mode`).
        """
        self.serve()
        return self.viewer.show(height=height, mode=mode)

    def widgets(self) -> Any:
        """An ipywidgets panel of the parameters, wired through the session.

        Edits go through ``session.set_param`` (validated, applied between
        steps, logged); changes from the viewer's sliders show up here too.
        """
        from labkit.viewer.widgets import param_panel

        # Re-running the cell replaces the panel: unbind the old one so its
        # observer does not keep updating widgets nobody sees.
        self._unbind_panel()
        self._panel = param_panel(self.params, on_change=self.session.set_param)
        return self._panel

    def _unbind_panel(self) -> None:
        panel, self._panel = self._panel, None
        if panel is not None:
            with contextlib.suppress(Exception):
                panel.unbind()

    def stop(self) -> None:
        """Stop the simulation, the viewer and its server (safe to call twice)."""
        if self._stopped:
            return
        self._stopped = True
        self._unbind_panel()
        if self.viewer is not None:
            with contextlib.suppress(Exception):
                self.viewer.stop()
        with contextlib.suppress(Exception):
            self.session.stop()
        if self.spec.on_stop is not None:
            with contextlib.suppress(Exception):
                self.spec.on_stop()
        with _OPEN_LOCK:
            if _OPEN.get(self.name) is self:
                del _OPEN[self.name]

    close = stop

    def __enter__(self) -> Lab:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.stop()

    def _repr_html_(self) -> str:  # a bare `lab` at the end of a cell shows the viewer
        return self.show()._repr_html_()

    def __repr__(self) -> str:
        state = "stopped" if self._stopped else ("serving " + self.url if self.viewer else "ready")
        return f"<Lab {self.name!r} {state}>"


def open(  # noqa: A001 - the natural name: labkit.labs.open("opspace")
    name: str,
    *,
    serve: bool = True,
    host: str | None = None,
    port: int | None = None,
    seed: int = 0,
    log: bool = False,
    speed: float = 1.0,
    render_hz: float = 60.0,
    control_dt: float | None = None,
    slow_dt: float | None = None,
    **options: Any,
) -> Lab:
    """Build a lab and (by default) start its simulation and viewer server.

    Opening a lab that is already open under the same name stops the old one
    first, so re-running a notebook cell never leaks threads or ports.

    Parameters
    ----------
    name
        A lab name (see :func:`names`).
    serve
        Start the session and the viewer now; ``False`` builds a paused,
        headless lab (use :meth:`Lab.run` or :meth:`Lab.serve`).
    host, port
        Viewer address (default 127.0.0.1 / ``LABKIT_HOST`` and a free port).
    seed
        Random seed (recorded in the log).
    log
        Record an episode log (:meth:`Lab.save_log`).
    speed
        Wall-clock pacing factor (slow motion below 1).
    render_hz
        Frames per second sent to browsers (30 halves the browser's work on
        slow machines; 60 is smoother).
    control_dt, slow_dt
        Override the lab's control period (the policy runs every
        ``control_dt`` of sim time, zero-order hold in between) and its slow
        (planner / target) period; ``None`` keeps the lab's own. Each must be
        a finite number of seconds, at least the model's timestep; a lab
        without a slow layer takes no ``slow_dt``.
    options
        Lab-specific options (e.g. ``task=``, ``planner=`` for ``mpc``).
    """
    e = entry(name)
    unknown = set(options) - set(e.options)
    if unknown:
        valid = ", ".join(e.options) or "none"
        raise InvalidInputError(
            f"lab {name!r} has no option {', '.join(sorted(unknown))}; its options: {valid}"
        )
    if not 1.0 <= float(render_hz) <= 240.0:
        raise InvalidInputError(f"render_hz must be in [1, 240], got {render_hz}")
    periods = {
        k: _check_period(k, v) for k, v in (("control_dt", control_dt), ("slow_dt", slow_dt))
    }
    # Build first: bad input (an unknown task, a bad option value) raises here
    # and leaves a lab that is already open running (rule 7).
    spec = e.build(**{k: v for k, v in options.items() if v is not None})
    try:
        _apply_periods(name, spec, periods)
    except BaseException:
        if spec.on_stop is not None:  # free what the builder started (planner threads)
            with contextlib.suppress(Exception):
                spec.on_stop()
        raise
    with _OPEN_LOCK:
        old = _OPEN.pop(name, None)
    if old is not None:
        old.stop()
    lab = Lab(name, spec, seed=seed, log=log, speed=speed, render_dt=1.0 / float(render_hz))
    with _OPEN_LOCK:
        _OPEN[name] = lab
    if serve:
        try:
            lab.serve(host, port)
        except BaseException:
            lab.stop()
            raise
    return lab


def _check_period(name: str, value: Any) -> float | None:
    """A period override: ``None`` or a positive, finite number of seconds."""
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise InvalidInputError(f"{name} must be a number of seconds, got {value!r}")
    v = float(value)
    if not math.isfinite(v) or v <= 0:
        raise InvalidInputError(f"{name} must be a positive, finite number of seconds, got {v}")
    return v


def _apply_periods(lab: str, spec: LabSpec, periods: dict[str, float | None]) -> None:
    """Write validated period overrides into ``spec`` (checked against the timestep)."""
    s = spec.session
    dt = float(s.model.opt.timestep)
    for key, value in periods.items():
        if value is None:
            continue
        if value < dt * (1 - 1e-9):
            raise InvalidInputError(
                f"{key} = {value:g} s is shorter than the model's timestep {dt:g} s; "
                f"use a period of at least {dt:g} s (one physics step)"
            )
        if key == "slow_dt" and s.slow is None:
            raise InvalidInputError(
                f"lab {lab!r} has no slow (planner / target) layer, so it takes no slow_dt"
            )
    if periods.get("control_dt") is not None:
        s.control_dt = periods["control_dt"]
    if periods.get("slow_dt") is not None:
        s.slow_dt = periods["slow_dt"]


def stop_all() -> None:
    """Stop every open lab."""
    with _OPEN_LOCK:
        labs = list(_OPEN.values())
    for lab in labs:
        lab.stop()
