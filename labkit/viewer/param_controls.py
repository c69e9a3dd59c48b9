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
from labkit.i18n.fonts import tl
from labkit.params import Param, ParamSet, shown_choice, shown_name, shown_unit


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
    unbounded ones become a number box. A log-scale float is a number box
    showing the value in its unit (``handles[name]``) and, below it, a slider
    over ``log10(value)`` marked at each decade in that unit
    (``handles[log_slider_key(name)]``). Invalid edits are reported on the
    control's hint and the control snaps back to the current value.
    """
    submit = on_change or params.set
    handles: dict[str, Any] = {}
    ctx = gui.add_folder(folder) if folder else None
    if ctx is not None:
        ctx.__enter__()
    try:
        for p in params:
            handles[p.name] = _viser_control(p, params[p.name], gui)
            if p.kind == "float" and p.log:
                handles[log_slider_key(p.name)] = _log_slider(p, params[p.name], gui)
    finally:
        if ctx is not None:
            ctx.__exit__(None, None, None)

    def to_widget(p: Param, v: Any) -> Any:
        # viser dropdowns hold strings: the choice's label in the label language
        return shown_choice(p.name, v) if p.kind == "choice" else v

    def from_widget(p: Param, w: Any) -> Any:
        if p.kind == "int":
            return int(round(float(w)))
        if p.kind == "choice":
            return {shown_choice(p.name, c): c for c in p.choices or ()}.get(w, w)
        return w

    def edited(p: Param, handle: Any, value: Any, shown: Any) -> None:
        try:
            submit(p.name, value)
        except InvalidInputError as exc:
            handle.hint = str(exc)
            handle.value = shown

    for p in params:
        handle = handles[p.name]

        def callback(event: Any, p: Param = p, handle: Any = handle) -> None:
            value = from_widget(p, handle.value)
            if value != params[p.name]:
                edited(p, handle, value, to_widget(p, params[p.name]))

        handle.on_update(callback)
        slider = handles.get(log_slider_key(p.name))
        if slider is not None:

            def slid(event: Any, p: Param = p, slider: Any = slider) -> None:
                # The slider holds an exponent: compare in exponent space so an
                # echo of our own update does not post a spurious change.
                current = params[p.name]
                if abs(math.log10(current) - float(slider.value)) >= 1e-9:
                    edited(p, slider, float(10.0 ** float(slider.value)), math.log10(current))

            slider.on_update(slid)

    def observer(name: str, value: Any) -> None:
        h = handles.get(name)
        if h is not None:
            h.value = to_widget(params.spec(name), value)
        slider = handles.get(log_slider_key(name))
        if slider is not None:
            slider.value = math.log10(value)

    handles["_unbind"] = params.observe(observer)
    return handles


def log_slider_key(name: str) -> str:
    """The key of a log-scale parameter's slider in :func:`bind_viser`'s handles."""
    return f"{name}:log"


def _log_slider(p: Param, value: float, gui: Any) -> Any:
    """A slider over ``log10(value)``, marked at each decade in the parameter's unit."""
    lo, hi = math.log10(p.low), math.log10(p.high)  # type: ignore[arg-type]
    decades = range(math.ceil(lo - 1e-9), math.floor(hi + 1e-9) + 1)
    marks = tuple((float(k), f"{10.0**k:g}") for k in decades)
    unit = shown_unit(p.unit) or tl("its unit")
    return gui.add_slider(
        tl("{name} (log scale)", name=shown_name(p.name)),
        lo,
        hi,
        p.slider_step(),
        math.log10(value),
        marks=marks or None,
        hint=tl("drag on a log scale; the value in {unit} is in the box above", unit=unit),
    )


def _viser_control(p: Param, value: Any, gui: Any) -> Any:
    hint = p.hint or None  # label language, read now: the GUI is being built
    if p.kind == "bool":
        return gui.add_checkbox(p.label, bool(value), hint=hint)
    if p.kind == "choice":
        # Dropdowns hold strings (each choice's label in the label language); the
        # binder maps them back to the choice objects.
        options = [shown_choice(p.name, c) for c in p.choices or ()]
        if len(set(options)) != len(options):
            raise InvalidInputError(
                f"parameter {p.name!r}: choices must have distinct string forms for a dropdown"
            )
        return gui.add_dropdown(
            p.label, options, initial_value=shown_choice(p.name, value), hint=hint
        )
    bounded = p.low is not None and p.high is not None
    if p.kind == "float" and p.log:  # the value in its unit; a log slider follows below
        return gui.add_number(p.label, float(value), min=p.low, max=p.high, hint=hint)
    if bounded:
        if p.kind == "int":
            return gui.add_slider(
                p.label, int(p.low), int(p.high), int(p.slider_step()), int(value), hint=hint
            )
        return gui.add_slider(
            p.label, float(p.low), float(p.high), float(p.slider_step()), float(value), hint=hint
        )
    return gui.add_number(p.label, value, hint=hint)
