"""The viewer's GUI panel: simulation buttons, parameter sliders, visual toggles, hotkeys.

Every control only posts a command to the session (see :mod:`labkit.viewer.app`);
labels are in the label language (:func:`labkit.i18n.fonts.tl`), chosen when
the panel is built.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from labkit.i18n.fonts import tl
from labkit.viewer.keyguard import add_key_guard
from labkit.viewer.param_controls import bind_viser


def build_panels(viewer: Any) -> None:
    """Add a :class:`labkit.viewer.app.Viewer`'s GUI: buttons, parameters, toggles, hotkeys."""
    # Labels in the label language, chosen now (not at import): Chinese
    # where a CJK font can draw them, else English (with a one-line hint).
    viewer._words = {
        "pause": tl("Pause"),
        "resume": tl("Resume"),
        "paused": tl("paused"),
        "planner": tl("**planner** {ms:6.2f} ms/iteration"),
        "error": tl("**error:**"),
        "status": tl("**t** = {t:7.3f} s &nbsp; **RTF** = {rtf:4.2f}"),
    }
    gui = viewer.server.gui
    gui.add_markdown(f"### {viewer.title}")
    viewer.readout = gui.add_markdown(viewer._words["status"].format(t=0.0, rtf=0.0))
    s = viewer.session
    with gui.add_folder(tl("Simulation")):
        pause = gui.add_button(viewer._words["pause"], hint=tl("space: pause / resume"))
        step = gui.add_button(tl("Step"), hint=tl("arrow right: one physics step"))
        reset = gui.add_button(tl("Reset"), hint=tl("R: reset to the initial state"))
        pause.on_click(lambda _: s.toggle_pause())
        step.on_click(lambda _: s.step_once(1))
        reset.on_click(lambda _: viewer.reset())
        viewer.controls.update(pause=pause, step=step, reset=reset)
        if viewer.push_spec is not None:
            push = gui.add_button(tl("Push"), hint=tl("P: a short push on the robot"))
            push.on_click(lambda _: viewer.push())
            viewer.controls["push"] = push
    if len(s.params):
        with gui.add_folder(tl("Parameters")):
            handles = bind_viser(s.params, gui, on_change=s.set_param)
        viewer._unbind = handles.pop("_unbind", None)
        viewer.controls.update({f"param:{k}": h for k, h in handles.items()})
    lines = legend_lines(viewer)
    if lines:
        with gui.add_folder(tl("In the scene")):
            viewer.controls["legend"] = gui.add_markdown("\n".join(f"* {x}" for x in lines))
    with gui.add_folder(tl("Visual"), expand_by_default=False):
        for g in range(6):
            cb = gui.add_checkbox(tl("geom group {g}", g=g), viewer.bridge.groups_visible[g])
            cb.on_update(lambda _, g=g, cb=cb: viewer.bridge.set_group_visible(g, cb.value))
            viewer.controls[f"group{g}"] = cb
        if viewer.contacts is not None:
            cc = gui.add_checkbox(tl("contacts"), True)
            cc.on_update(lambda _: setattr(viewer.contacts, "enabled", cc.value))
            viewer.controls["contacts"] = cc
        if viewer.traces is not None:
            tr = gui.add_checkbox(
                tl("planner traces"), True, hint=tl("best: magenta, samples: white")
            )
            tr.on_update(lambda _: setattr(viewer.traces, "visible", tr.value))
            viewer.controls["traces"] = tr
        if viewer.site_frames is not None:
            sf = gui.add_checkbox(tl("site frames"), True)
            sf.on_update(lambda _: setattr(viewer.site_frames.handle, "visible", sf.value))
            viewer.controls["site_frames"] = sf
    add_hotkeys(viewer)


def legend_lines(viewer: Any) -> list[str]:
    """What the scene shows besides the model, one line each: the overlays, then the lab's."""
    lines = []
    if viewer.gizmo is not None:
        lines.append(
            tl(
                "orange ball and arrows on the target: drag the ball (it moves in the "
                "plane facing you) or an arrow or ring of the gizmo"
            )
        )
    if viewer.param_gizmo is not None:
        name = viewer.param_gizmo.param
        lines.append(tl("green ball: {name}; drag it along its line", name=f"`{name}`"))
    if viewer.site_frames is not None:
        lines.append(tl("red, green, blue axes: the x, y, z axes of the tool frame"))
    if viewer.traces is not None:
        lines.append(tl("magenta line: the planner's best plan; white lines: sampled rollouts"))
    if viewer.contacts is not None:
        lines.append(
            tl(
                "orange dots and red lines: contact points and contact forces ({mm:g} mm per N)",
                mm=1e3 * viewer.contacts.force_scale,
            )
        )
    if viewer.push_spec is not None:
        lines.append(
            tl(
                "yellow arrow: a push on a body while it lasts ({cm:g} cm per N)",
                cm=1e2 * viewer.applied.scale,
            )
        )
    return lines + list(viewer.legend)


def add_hotkeys(viewer: Any) -> None:
    """Bind the hotkeys :mod:`labkit.viewer.app` lists; they never fire from a focused input."""
    s = viewer.session
    viewer.controls["key_guard"] = add_key_guard(viewer.server.gui)  # not from focused inputs
    keys: list[tuple[str, str, Callable[[], Any]]] = [
        (tl("Pause / resume"), "space", s.toggle_pause),
        (tl("Reset"), "R", viewer.reset),
        (tl("Single step"), "arrowright", lambda: s.step_once(1)),
    ]
    if viewer.push_spec is not None:
        keys.append((tl("Push"), "P", viewer.push))
    if viewer.gain_param is not None:
        keys.append((tl("Gain x1.1"), "arrowup", lambda: viewer.scale_gain(1.1)))
        keys.append((tl("Gain /1.1"), "arrowdown", lambda: viewer.scale_gain(1 / 1.1)))
    for label, key, fn in keys:
        try:  # experimental viser API: hotkeys are a convenience, buttons remain
            cmd = viewer.server.gui.add_command(label, hotkey=key)
        except Exception:
            return
        cmd.on_trigger(lambda _, fn=fn: fn())
        viewer.controls[f"key:{key}"] = cmd
