"""The browser viewer: a viser server showing a session (docs/architecture.md, layer 6).

==========================  ====================================================
:mod:`.app`                 :class:`Viewer`: render thread, panels, hotkeys
:mod:`.geometry`            meshes of a compiled ``MjModel`` (no viser)
:mod:`.scene`               :class:`SceneBridge`: those meshes in a viser scene
:mod:`.viser_fastpath`      viser's private one-message pose update + fallback
:mod:`.overlays`            target gizmo, planner traces, contacts, site frames
:mod:`.param_controls`      lab parameters as viser controls
:mod:`.widgets`             lab parameters as an ipywidgets panel (notebooks)
:mod:`.plots`               :class:`LivePlot` (uPlot)
:mod:`.embed`               how a notebook shows the viewer (local, proxy, static)
:mod:`.replay`              :func:`replay_log`: an episode log in the same viewer
==========================  ====================================================

The viewer reads only snapshots (copies published by the simulation thread)
and talks to the session only by posting commands, through the
:class:`labkit.sim.ViewedSession` protocol.
"""

from labkit.viewer.app import Viewer, stop_all
from labkit.viewer.plots import LivePlot
from labkit.viewer.replay import ReplaySource, replay_log
from labkit.viewer.scene import SceneBridge

__all__ = ["LivePlot", "ReplaySource", "SceneBridge", "Viewer", "replay_log", "stop_all"]
