"""Lab parameters as an ipywidgets panel for a notebook, kept in sync with the :class:`ParamSet`.

The notebook twin of :func:`labkit.viewer.param_controls.bind_viser`: edits
go through ``on_change`` (``session.set_param``), changes from anywhere else
come back through a :meth:`ParamSet.observe` observer.

Showing a control must never change a value. ipywidgets' browser sliders
(noUiSlider) snap their value to ``min + k * step`` when they are drawn and
send the snapped value back (300 N/m on a log slider became 301.995, 40 N on a
linear one 40.1). So float sliders have no step (``step=None``: any value in
the range is a slider position, shown as it is), and a value coming back from
the browser that differs from the parameter by no more than the round trip
through the slider's coordinates (:func:`_echo`) is an echo, never an edit.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

from labkit.errors import InvalidInputError
from labkit.params import Param, ParamSet, shown_choice

#: Relative size of what a float's round trip through a browser slider may
#: change (percent of the range, or a power of ten, and back): far below any
#: move a hand can make, far above the rounding of a double.
ECHO_RTOL = 1e-9


def _echo(p: Param, new: Any, current: Any) -> bool:
    """Whether ``new`` from a widget is ``current`` come back (no user edit)."""
    if p.kind != "float" or isinstance(new, bool) or isinstance(current, bool):
        return new == current
    new, current = float(new), float(current)
    if p.log:  # compared in exponent space, where the slider works
        if new <= 0 or current <= 0:
            return new == current
        return abs(math.log10(new) - math.log10(current)) <= ECHO_RTOL
    span = float(p.high - p.low) if p.low is not None and p.high is not None else 0.0
    return abs(new - current) <= ECHO_RTOL * max(abs(current), span, 1.0)


def param_panel(params: ParamSet, on_change: Callable[[str, Any], Any] | None = None) -> Any:
    """Return an ``ipywidgets.VBox`` with one control per parameter, kept in sync.

    Parameters
    ----------
    params
        The parameters.
    on_change
        Called as ``on_change(name, value)`` on a user edit; pass
        ``session.set_param``. Default: write to ``params`` directly.

    Returns
    -------
    ipywidgets.VBox
        Its ``controls`` attribute maps names to widgets; ``unbind()`` stops
        syncing.
    """
    import ipywidgets as w

    submit = on_change or params.set
    controls: dict[str, Any] = {}
    style = {"description_width": "initial"}
    for p in params:
        value = params[p.name]
        label = p.label  # label language, read when the panel is built
        tip = p.hint or label
        if p.kind == "bool":
            ctl = w.Checkbox(value=bool(value), description=label, tooltip=tip)
        elif p.kind == "choice":
            # (label, value) pairs: the label language names the choice, the value stays.
            options = [(shown_choice(p.name, c), c) for c in p.choices or ()]
            ctl = w.Dropdown(options=options, value=value, description=label)
        elif p.low is not None and p.high is not None:
            if p.kind == "int":
                ctl = w.IntSlider(
                    value=int(value),
                    min=int(p.low),
                    max=int(p.high),
                    step=int(p.slider_step()),
                    description=label,
                )
            elif p.log:
                ctl = w.FloatLogSlider(
                    value=float(value),
                    base=10,
                    min=math.log10(p.low),
                    max=math.log10(p.high),
                    step=None,  # no grid to snap to: every value in the range is exact
                    readout_format=".4g",
                    description=label,
                )
            else:
                ctl = w.FloatSlider(
                    value=float(value),
                    min=float(p.low),
                    max=float(p.high),
                    step=None,  # see the module text: a step would snap the value when drawn
                    readout_format=".4g",
                    description=label,
                )
        elif p.kind == "int":
            ctl = w.IntText(value=int(value), description=label)
        else:
            ctl = w.FloatText(value=float(value), description=label)
        ctl.style = style
        ctl.tooltip = tip
        controls[p.name] = ctl

        def callback(change: dict, p: Param = p, ctl: Any = ctl) -> None:
            value = change["new"]
            current = params[p.name]
            if _echo(p, value, current):
                return  # drawn, redrawn or reconnected: the browser sent back what it shows
            try:
                submit(p.name, value)
            except InvalidInputError:
                ctl.value = current

        ctl.observe(callback, names="value")

    def observer(name: str, value: Any) -> None:
        ctl = controls.get(name)
        if ctl is not None and ctl.value != value:
            ctl.value = value  # its echo from the browser is ignored (same value)

    unbind = params.observe(observer)
    box = w.VBox(list(controls.values()))
    box.controls = controls  # type: ignore[attr-defined]
    box.unbind = unbind  # type: ignore[attr-defined]
    return box
