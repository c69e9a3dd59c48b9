"""Lab parameters as an ipywidgets panel for a notebook, kept in sync with the :class:`ParamSet`.

The notebook twin of :func:`labkit.viewer.param_controls.bind_viser`: edits
go through ``on_change`` (``session.set_param``), changes from anywhere else
come back through a :meth:`ParamSet.observe` observer.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

from labkit.errors import InvalidInputError
from labkit.params import Param, ParamSet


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
            ctl = w.Dropdown(options=list(p.choices or ()), value=value, description=label)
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
                    step=p.slider_step(),
                    description=label,
                )
            else:
                ctl = w.FloatSlider(
                    value=float(value),
                    min=float(p.low),
                    max=float(p.high),
                    step=p.slider_step(),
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
            if p.kind == "float" and p.log:
                if math.isclose(float(value), float(current), rel_tol=1e-9):
                    return
            elif value == current:
                return
            try:
                submit(p.name, value)
            except InvalidInputError:
                ctl.value = current

        ctl.observe(callback, names="value")

    def observer(name: str, value: Any) -> None:
        ctl = controls.get(name)
        if ctl is not None and ctl.value != value:
            ctl.value = value

    unbind = params.observe(observer)
    box = w.VBox(list(controls.values()))
    box.controls = controls  # type: ignore[attr-defined]
    box.unbind = unbind  # type: ignore[attr-defined]
    return box
