"""Lab parameters as viser GUI controls, kept in sync with the :class:`ParamSet`.

A GUI edit calls ``on_change(name, value)``; pass ``session.set_param`` so
every edit goes through the session's command queue (applied between
steps, logged). A change made anywhere else (code, the notebook panel) is
pushed back into the control by a :meth:`ParamSet.observe` observer.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

from labkit.errors import InvalidInputError
from labkit.params import Param, ParamSet


def bind_viser(
    params: ParamSet,
    gui: Any,
    on_change: Callable[[str, Any], Any] | None = None,
    *,
    folder: str | None = None,
) -> dict[str, Any]:
    """Build one viser GUI control per parameter and keep them in sync.

    Parameters
    ----------
    params
        The parameters.
    gui
        ``server.gui`` (viser 1.x ``GuiApi``) or a client's ``gui``.
    on_change
        Called as ``on_change(name, value)`` when the user edits a control;
        pass ``session.set_param``. Default: write to ``params`` directly.
    folder
        Put the controls in a GUI folder of this name.

    Returns
    -------
    dict
        ``{name: handle}``; call ``handles["_unbind"]()`` to stop syncing.

    Notes
    -----
    Float and int parameters need both ``low`` and ``high`` for a slider;
    unbounded ones become a number box. A log-scale float is a slider over
    ``log10(value)``, labelled ``name (log10)``. Invalid edits are reported on
    the control's hint and the control snaps back to the current value.
    """
    submit = on_change or params.set
    handles: dict[str, Any] = {}
    ctx = gui.add_folder(folder) if folder else None
    if ctx is not None:
        ctx.__enter__()
    try:
        for p in params:
            handles[p.name] = _viser_control(p, params[p.name], gui)
    finally:
        if ctx is not None:
            ctx.__exit__(None, None, None)

    def to_widget(p: Param, v: Any) -> Any:
        if p.kind == "choice":
            return str(v)  # viser dropdowns hold strings
        return math.log10(v) if (p.kind == "float" and p.log) else v

    def from_widget(p: Param, w: Any) -> Any:
        if p.kind == "float" and p.log:
            return float(10.0 ** float(w))
        if p.kind == "int":
            return int(round(float(w)))
        if p.kind == "choice":
            return {str(c): c for c in p.choices or ()}.get(w, w)
        return w

    for p in params:
        handle = handles[p.name]

        def callback(event: Any, p: Param = p, handle: Any = handle) -> None:
            value = from_widget(p, handle.value)
            current = params[p.name]
            if p.kind == "float" and p.log:
                # The slider holds an exponent: compare in exponent space so
                # an echo of our own update does not post a spurious change.
                if abs(math.log10(current) - float(handle.value)) < 1e-12:
                    return
            elif value == current:
                return
            try:
                submit(p.name, value)
            except InvalidInputError as exc:
                handle.hint = str(exc)
                handle.value = to_widget(p, current)

        handle.on_update(callback)

    def observer(name: str, value: Any) -> None:
        h = handles.get(name)
        if h is not None:
            h.value = to_widget(params.spec(name), value)

    handles["_unbind"] = params.observe(observer)
    return handles


def _viser_control(p: Param, value: Any, gui: Any) -> Any:
    hint = p.doc or None
    if p.kind == "bool":
        return gui.add_checkbox(p.label, bool(value), hint=hint)
    if p.kind == "choice":
        # Dropdowns hold strings; the binder maps them back to the choice objects.
        options = [str(c) for c in p.choices or ()]
        if len(set(options)) != len(options):
            raise InvalidInputError(
                f"parameter {p.name!r}: choices must have distinct string forms for a dropdown"
            )
        return gui.add_dropdown(p.label, options, initial_value=str(value), hint=hint)
    bounded = p.low is not None and p.high is not None
    if p.kind == "float" and p.log:
        lo, hi = math.log10(p.low), math.log10(p.high)  # type: ignore[arg-type]
        return gui.add_slider(
            f"{p.label} (log10)", lo, hi, p.slider_step(), math.log10(value), hint=hint
        )
    if bounded:
        if p.kind == "int":
            return gui.add_slider(
                p.label, int(p.low), int(p.high), int(p.slider_step()), int(value), hint=hint
            )
        return gui.add_slider(
            p.label, float(p.low), float(p.high), float(p.slider_step()), float(value), hint=hint
        )
    return gui.add_number(p.label, value, hint=hint)
