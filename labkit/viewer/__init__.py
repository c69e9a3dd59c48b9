"""The viser viewer: scene bridge, overlays, GUI panels, live plots, embedding.

API summary
-----------
``Viewer(session, *, host=None, port=None, title="labkit", render_hz=60,
target="auto", sites=None, contacts=True, traces=False, panels=True,
push=None, gain_param=None, groups_visible=..., reset_keyframe=None,
start=True)``
    A viser server (127.0.0.1 / ``LABKIT_HOST``, a free port) mirroring a
    :class:`labkit.sim.Session`. A render thread waits for the session's
    snapshots (never live ``MjData``) and draws them at most ``render_hz``
    times a second. GUI callbacks only post session commands. Panels:
    readout (sim time, real-time factor, planner ms/iteration from the
    snapshot quantity ``planner_ms``), Pause/Step/Reset/Push buttons,
    parameter sliders (:func:`labkit.params.bind_viser`), geom-group,
    contact and site-frame toggles; hotkeys space / R / P / arrow right /
    arrow up-down (viser's experimental command palette).
    ``viewer.url``, ``viewer.port``, ``viewer.stop()``, ``viewer.show(height,
    mode)``, ``viewer.add_plot(title, names) -> LivePlot``,
    ``viewer.on_frame(hook)`` (``hook(viewer, snapshot)`` on the render
    thread), ``viewer.push()``, ``viewer.scale_gain(f)``,
    ``viewer.start_recording()`` / ``stop_recording() -> html`` /
    ``record(seconds)``, ``viewer.frame_stats()``; attributes ``server``,
    ``bridge``, ``gizmo``, ``traces``, ``contacts``, ``site_frames``,
    ``controls`` (the GUI handles by name).
``SceneBridge(server, model, root="/mujoco", groups_visible=...)``
    Mirrors any ``MjModel`` in a viser scene (every geom type, materials,
    geom-group visibility). ``bridge.update(xpos, xquat, mocap_pos=None,
    mocap_quat=None)`` moves every body in one atomic batched update (one
    message per moving shape; unchanged shapes send nothing).
    ``bridge.set_group_visible(group, visible)``, ``bridge.n_handles``.
Overlays (:mod:`labkit.viewer.overlays`)
    ``TargetGizmo`` (drag a mocap body; posts ``session.set_mocap``),
    ``Traces.update(best (T,3), samples [(T,3), ...])`` (magenta / white),
    ``Contacts.update(snapshot)`` (points + force arrows when the snapshot
    has ``contact_force``, else normals), ``SiteFrames``.
``LivePlot(gui, title, names, window=300, hz=5)``: ``append(t, values)``,
``flush()``, ``clear()`` (uPlot).
Embedding (:mod:`labkit.viewer.embed`)
    ``embed_mode()`` -> ``"local"`` | ``"proxy"`` (JupyterHub/Binder via
    jupyter-server-proxy, ``<prefix>proxy/PORT/``) | ``"static"``;
    ``LABKIT_EMBED`` forces one. ``notebook_url(host, port)``.
``replay_log(log, *, control=False, host=None, port=None, allow_mismatch=False,
block=True)``
    ``labkit replay LOG``: plays an episode log in the same viewer
    (:class:`~labkit.viewer.replay.ReplaySource` looks like a session:
    Pause/Step/Reset, ``speed``, a ``t`` timeline slider to seek, ``loop``);
    ``block=False`` returns the running viewer.
``stop_all()`` stops every viewer.
"""

from labkit.viewer.app import Viewer, stop_all
from labkit.viewer.plots import LivePlot
from labkit.viewer.replay import ReplaySource, replay_log
from labkit.viewer.scene import SceneBridge

__all__ = ["LivePlot", "ReplaySource", "SceneBridge", "Viewer", "replay_log", "stop_all"]
