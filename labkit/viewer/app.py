"""The interactive viewer: a viser server mirroring a running Session.

The viewer is an input/output device of the control loop (chapter S2.4):

* **output** -- a render thread waits for the session's snapshots (copies
  published by the simulation thread; the viewer never reads live
  ``MjData``) and pushes them to the browser in one atomic update per frame,
  throttled to ``render_hz``;
* **input** -- GUI callbacks (viser runs them on its own threads) only post
  commands to the session (``pause``, ``step_once``, ``reset``, ``push``,
  ``set_param``, ``set_mocap``); the simulation thread applies them between
  steps and logs each one.

Hotkeys (viser's experimental command palette; ``[``, ``]`` and ``.`` are not
among the keys it can bind, so the arrows stand in for them):

=============  ===========================  ===================
key            action                       chapter key
=============  ===========================  ===================
space          pause / resume               space
R              reset                        r
P              push the robot               p
arrow right    single step (pauses)         .
arrow up/down  gain scale x1.1 / /1.1       ] / [
=============  ===========================  ===================

``labkit lab NAME --native`` uses MuJoCo's own viewer with the chapter's
exact keys.
"""

from __future__ import annotations

import contextlib
import os
import threading
import time
import weakref
from collections import deque
from collections.abc import Callable, Sequence
from typing import Any

import mujoco
import numpy as np
import viser

from labkit.i18n.fonts import tl
from labkit.viewer import embed, playback
from labkit.viewer.geometry import DEFAULT_GROUPS_VISIBLE, moving_bounds
from labkit.viewer.gizmos import ParamGizmo, TargetGizmo
from labkit.viewer.overlays import AppliedForces, Contacts, SiteFrames, Traces
from labkit.viewer.panels import build_panels
from labkit.viewer.plots import LivePlot
from labkit.viewer.recording import Recording
from labkit.viewer.scene import SceneBridge

FrameHook = Callable[["Viewer", Any], None]
_VIEWERS: weakref.WeakSet[Viewer] = weakref.WeakSet()


def stop_all() -> None:
    """Stop every live viewer (frees their ports and threads)."""
    for v in list(_VIEWERS):
        with contextlib.suppress(Exception):
            v.stop()


#: Width in CSS pixels of the control panel, docked on the right of the scene.
PANEL_WIDTH = 300


class Viewer:
    """A viser server showing one :class:`labkit.sim.Session`.

    Parameters
    ----------
    session
        The session to show and command.
    host, port
        Address to bind; default ``LABKIT_HOST`` or 127.0.0.1 and a free port.
    title
        Shown at the top of the control panel.
    render_hz
        Maximum frames per second pushed to browsers (30-60 is plenty).
    target
        Name of a mocap body to drag with a gizmo; ``"auto"`` picks a body
        named ``target`` when the model has one; ``None``: no gizmo.
    sites
        Sites to draw frames at (``None``: none; ``"all"``: every site).
    contacts
        Draw contact points and arrows.
    traces
        Create planner-trace lines (see :attr:`traces`).
    panels
        Build the GUI (simulation buttons, parameters, visual toggles).
    push
        ``dict(body=..., magnitude=..., direction=..., duration=...)`` for
        the Push button and the P key; ``None`` hides it.
    gain_param
        Parameter scaled by the gain hotkeys (arrow up / down).
    groups_visible
        Geom groups shown at start.
    reset_keyframe
        Keyframe the Reset button and the R key return to (``None``: qpos0).
    hidden_bodies
        Bodies not drawn (scene props a lab does not use, such as the Panda
        scene's obstacle sphere outside the obstacle exercises).
    param_target
        ``(param, body, axis)``: draw a draggable marker for the scalar
        parameter ``param`` in place of the mocap body ``body``, moved along
        world axis ``axis`` (the cart-pole's goal, ``("p_goal", "goal", 0)``).
    legend
        Lines, in the label language, that explain what else the scene shows
        (the lab's props); the viewer adds its own overlays' lines.
    start
        Start the render thread now.
    """

    def __init__(
        self,
        session: Any,
        *,
        host: str | None = None,
        port: int | None = None,
        title: str = "labkit",
        render_hz: float = 60.0,
        target: str | None = "auto",
        sites: Sequence[str] | str | None = None,
        contacts: bool = True,
        traces: bool = False,
        panels: bool = True,
        push: dict[str, Any] | None = None,
        gain_param: str | None = None,
        groups_visible: Sequence[bool] = DEFAULT_GROUPS_VISIBLE,
        reset_keyframe: str | None = None,
        hidden_bodies: Sequence[str] = (),
        param_target: tuple[str, str, int] | None = None,
        legend: Sequence[str] = (),
        start: bool = True,
    ) -> None:
        self.session = session
        self.model: mujoco.MjModel = session.model
        self.host = embed.default_host(host)
        self.render_hz = float(render_hz)
        self.title = title
        # The lab's own dict, not a copy: a push slider that edits it edits the button.
        self.push_spec = push or None
        self.gain_param = gain_param
        self.reset_keyframe = reset_keyframe
        self.legend = list(legend)
        self.error: str | None = None
        self.frames = 0
        self.frame_times: deque[float] = deque(maxlen=600)
        self.hooks: list[FrameHook] = []
        self.plots: list[LivePlot] = []
        self.controls: dict[str, Any] = {}
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._recording: Recording | None = None
        self._last_text = 0.0
        self._unbind: Callable[[], None] | None = None
        self._unsubscribe: Callable[[], None] | None = None
        embed.check_bindable(self.host, port)
        with embed.quiet():  # viser prints a banner; labkit prints the URL itself
            self.server = viser.ViserServer(
                host=self.host, port=0 if port is None else port, verbose=False
            )
        try:
            self.port = int(self.server.get_port())
            self.server.gui.configure_theme(control_width="medium", show_logo=False)
            hidden = list(hidden_bodies)
            if param_target is not None:
                hidden.append(param_target[1])  # the marker takes the body's place
            self.bridge = SceneBridge(
                self.server, self.model, groups_visible=groups_visible, hidden_bodies=hidden
            )
            self._init_camera()
            self.gizmo = self._make_gizmo(target)
            self.param_gizmo = self._make_param_gizmo(param_target)
            self.traces = Traces(self.server) if traces else None
            self.applied = AppliedForces(self.server)
            self.contacts = Contacts(self.server) if contacts else None
            if self.contacts is not None:
                self._unsubscribe = session.subscribe(self.contacts.subscriber(session))
            site_list = None if sites is None else (None if sites == "all" else list(sites))
            self.site_frames = (
                SiteFrames(self.server, self.model, site_list) if sites is not None else None
            )
            self.readout = None
            if panels:
                build_panels(self)
                self._dock_panel()
            self.render(session.snapshot())
        except BaseException:
            self.stop()  # frees the port and the session subscription
            raise
        _VIEWERS.add(self)
        if start:
            self.start()

    # -- lifecycle ----------------------------------------------------------

    @property
    def url(self) -> str:
        """The URL to open in a browser on this machine."""
        return embed.browser_url(self.host, self.port)

    @property
    def running(self) -> bool:
        """True while the render thread is alive."""
        return self._thread is not None and self._thread.is_alive()

    def start(self) -> Viewer:
        """Start the render thread (idempotent)."""
        if not self.running:
            self._stop.clear()
            self._thread = threading.Thread(target=self._loop, name="labkit-viewer", daemon=True)
            self._thread.start()
        return self

    def stop(self) -> None:
        """Stop the render thread and the server; the port is free afterwards."""
        playback.finish(self)  # a book playback records its full length first
        self._stop.set()
        t = self._thread
        if t is not None and t is not threading.current_thread():
            t.join(5.0)
        self._thread = None
        for name in ("_unbind", "_unsubscribe"):
            fn = getattr(self, name)
            if fn is not None:
                with contextlib.suppress(Exception):
                    fn()
                setattr(self, name, None)
        with contextlib.suppress(Exception), embed.quiet():
            self.server.stop()
        _VIEWERS.discard(self)

    def __enter__(self) -> Viewer:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.stop()

    # -- frames -------------------------------------------------------------

    def _loop(self) -> None:
        version = -1
        period = 1.0 / self.render_hz
        next_frame = time.perf_counter()
        while not self._stop.is_set():
            snap = self.session.wait_snapshot(version, timeout=0.25)
            if self._stop.is_set():
                break
            if snap.version == version:
                self._refresh_text(snap)
                continue
            version = snap.version
            t0 = time.perf_counter()
            try:
                self.render(snap)
            except Exception as exc:  # keep drawing; show what went wrong
                self.error = f"{type(exc).__name__}: {exc}"
            self.frame_times.append(time.perf_counter() - t0)
            self.frames += 1
            next_frame = max(next_frame + period, t0)
            delay = next_frame - time.perf_counter()
            if delay > 0:
                self._stop.wait(delay)

    def render(self, snap: Any) -> None:
        """Draw one snapshot: scene, overlays, hooks, readouts, plots.

        Everything of one frame goes out in one atomic window, flushed at once.
        """
        with self.server.atomic():
            self.bridge.update(snap.xpos, snap.xquat, flush=False)
            if self.gizmo is not None:
                self.gizmo.sync(snap)
            if self.param_gizmo is not None:
                self.param_gizmo.sync(snap)
            if self.contacts is not None:
                self.contacts.update(snap)
            self.applied.update(snap)
            if self.site_frames is not None:
                self.site_frames.update(snap.site_xpos, snap.site_xmat)
            for hook in list(self.hooks):
                hook(self, snap)
        with self.server.atomic():  # a plot's new x/y ranges and data land together
            for plot in self.plots:
                plot.flush()
        self.server.flush()
        self._refresh_text(snap)
        if self._recording is not None:
            self._recording.frame()

    def _refresh_text(self, snap: Any) -> None:
        now = time.perf_counter()
        if self.readout is None or now - self._last_text < 0.2:
            return
        self._last_text = now
        words = self._words
        lines = [words["status"].format(t=snap.time, rtf=snap.rtf)]
        if snap.paused:
            lines[0] += f" &nbsp; *{words['paused']}*"
        q = snap.quantities or {}
        if "planner_ms" in q:
            lines.append(words["planner"].format(ms=float(q["planner_ms"])))
        err = snap.error or self.error
        if err:
            lines.append(f"{words['error']} {err}")
        self.readout.content = "  \n".join(lines)
        btn = self.controls.get("pause")
        if btn is not None:
            label = words["resume"] if snap.paused else words["pause"]
            if btn.label != label:
                btn.label = label

    # -- building blocks ----------------------------------------------------

    def _init_camera(self) -> None:
        # Frame what moves (the sphere its joints keep it in, swings and slides included),
        # seen from the front-right and a little above; z is up. MuJoCo's
        # stat.extent, used when nothing moves, also covers floors and rails.
        snap = self.session.snapshot()
        bounds = moving_bounds(self.model, snap.xpos, snap.geom_xpos, snap.qpos)
        if bounds is None:
            bounds = (np.asarray(self.model.stat.center), 0.5 * (self.model.stat.extent or 1.0))
        center, radius = bounds
        self.frame_radius = float(radius)
        with contextlib.suppress(Exception):
            self.server.scene.set_up_direction("+z")
            cam = self.server.initial_camera
            # The sphere fills the vertical field of view with a small margin.
            distance = 1.1 * radius / np.sin(0.5 * float(cam.fov))
            view = np.array([0.9, -0.9, 0.55]) / np.linalg.norm([0.9, -0.9, 0.55])
            cam.position = tuple(center + distance * view)
            cam.look_at = tuple(center)

    def _dock_panel(self) -> None:
        # Docked, the panel sits beside the scene: the canvas is what is left of
        # the page, so nothing the panel shows covers what moves (a floating
        # panel covered the right third of the notebook's frame, where the
        # cart goes and the hand is pushed), and it starts open in every frame.
        main = self.server.gui.main_panel
        main.dock_right()
        main.set_width(PANEL_WIDTH)
        main.expand()
        self.server.gui.set_panel_label(tl("Controls"))  # its title bar; viser's "Connected"
        self.server.on_client_connect(self._fit_camera)

    def _fit_camera(self, client: Any) -> None:
        # The initial camera fills the frame's height with what moves; a canvas
        # narrower than it is high (a narrow notebook, a phone) would cut it at
        # the sides, so step back until its width holds the same sphere.
        seen = threading.Event()

        def first_camera(camera: Any) -> None:
            if seen.is_set() or camera.image_width <= 0 or camera.image_height <= 0:
                return
            seen.set()
            aspect = camera.image_width / camera.image_height
            if aspect >= 1.0:
                return
            half_h = 0.5 * float(camera.fov)
            half_w = np.arctan(np.tan(half_h) * aspect)
            look = np.asarray(camera.look_at, dtype=float)
            pos = np.asarray(camera.position, dtype=float)
            camera.position = tuple(look + (pos - look) * np.sin(half_h) / np.sin(half_w))

        client.camera.on_update(first_camera)

    def _make_gizmo(self, target: str | None) -> TargetGizmo | None:
        if target is None:
            return None
        if target == "auto":
            bid = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, "target")
            if bid < 0 or self.model.body_mocapid[bid] < 0:
                return None
            target = "target"
        # Handles of a fixed screen size; a grab ball a tenth of the framed scene:
        # as easy to grab on the particle as on the arm.
        return TargetGizmo(self.server, self.session, target, grab_radius=self.frame_radius / 10.0)

    def _make_param_gizmo(self, spec: tuple[str, str, int] | None) -> ParamGizmo | None:
        if spec is None:
            return None
        param, body, axis = spec
        bid = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, body)
        if bid < 0:
            from labkit.errors import UnknownNameError

            raise UnknownNameError(f"param_target names no body {body!r} of this model")
        # The marker's line goes through where the model puts the body.
        origin = np.array(self.model.body_pos[bid], dtype=float)
        origin[axis] = 0.0
        return ParamGizmo(
            self.server, self.session, param, origin, axis, radius=self.frame_radius / 16.0
        )

    # -- actions (any thread; they only post commands) -----------------------

    def reset(self) -> None:
        """Reset the session to the lab's keyframe and clear the live plots."""
        self.session.reset(self.reset_keyframe)
        for p in self.plots:
            p.clear()

    def push(self) -> None:
        """Post the configured push to the session."""
        if self.push_spec is None:
            return
        spec = dict(self.push_spec)
        body = spec.pop("body")
        self.session.push(body, **spec)

    def scale_gain(self, factor: float) -> None:
        """Multiply the gain parameter by ``factor`` (clipped to its range)."""
        if self.gain_param is None:
            return
        p = self.session.params.spec(self.gain_param)
        v = float(self.session.params[self.gain_param]) * factor
        if p.low is not None:
            v = max(v, p.low)
        if p.high is not None:
            v = min(v, p.high)
        self.session.set_param(self.gain_param, v)

    # -- plots, hooks -------------------------------------------------------

    def add_plot(self, title: str, names: Sequence[str], **kw: Any) -> LivePlot:
        """Add a live plot to the GUI (append samples from a frame hook)."""
        with self.server.gui.add_folder(title, expand_by_default=True):
            plot = LivePlot(self.server.gui, title, names, **kw)
        self.plots.append(plot)
        return plot

    def on_frame(self, hook: FrameHook) -> FrameHook:
        """Register ``hook(viewer, snapshot)``, called on the render thread each frame."""
        self.hooks.append(hook)
        return hook

    # -- timing -------------------------------------------------------------

    def frame_stats(self) -> dict[str, float]:
        """Median and 95th-percentile render time (s) and its share of the frame period."""
        if not self.frame_times:
            return {"median_s": float("nan"), "p95_s": float("nan"), "fraction": float("nan")}
        a = np.asarray(self.frame_times)
        med = float(np.median(a))
        return {
            "median_s": med,
            "p95_s": float(np.percentile(a, 95)),
            "fraction": med * self.render_hz,
            "frames": float(self.frames),
        }

    # -- notebooks and export -------------------------------------------------

    def start_recording(self) -> None:
        """Record what the browser sees from now on, for a static playback."""
        self._recording = Recording(self.server, self.plots)

    def stop_recording(self) -> str:
        """Stop recording; return the playback as one self-contained HTML page."""
        rec, self._recording = self._recording, None
        return self.server.scene.as_html() if rec is None else rec.finish()

    def show(self, height: int = 520, mode: str | None = None) -> Any:
        """A notebook display object for this viewer (returned; never blocks).

        Parameters
        ----------
        height
            Height in pixels.
        mode
            ``"auto"`` (the browser picks the proxy path or the direct
            address), ``"local"``, ``"proxy"`` or ``"static"``; default
            :func:`labkit.viewer.embed.embed_mode`.
        """
        if os.environ.get(playback.BOOK_ENV):  # run for the static edition (labkit.book)
            return playback.playback_frame(self, height)
        mode = mode or embed.embed_mode()
        if mode == "static":
            page = self.stop_recording() if self._recording is not None else None
            return embed.static_html(page or self.server.scene.as_html(), height)
        return embed.live_frame(self.host, self.port, mode, height)

    def _repr_html_(self) -> str:
        return self.show()._repr_html_()
