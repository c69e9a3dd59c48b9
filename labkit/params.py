"""Declarative lab parameters, bound to viser GUI controls and ipywidgets alike.

A lab declares what a student may tune once; the same declaration drives a
viser slider, an ipywidgets slider, validation and the episode log.

API summary
-----------
``Param(name, default, low=None, high=None, *, log=False, unit="", doc="",
choices=None, step=None)``
    One parameter. The kind (``"float"``, ``"int"``, ``"bool"``, ``"choice"``)
    follows from ``default`` (and ``choices``). Shorthands:
    :func:`float_param`, :func:`int_param`, :func:`bool_param`,
    :func:`choice_param`.
``ParamSet([...])``
    The values. ``params["kp"]`` or ``params.kp`` reads, ``params.set(name,
    value)`` validates and writes (out of range -> ``InvalidInputError``
    naming the range), ``params.validate(name, value)`` checks without
    writing, ``params.observe(fn)`` registers ``fn(name, value)`` called after
    every change (returns an unsubscribe function), ``params.as_dict()``,
    ``params.reset()``.
``bind_viser(params, gui, on_change=None)``
    Builds one viser control per parameter (``gui`` is ``server.gui`` or a
    client's gui) and returns ``{name: handle}``. A log-scale float becomes a
    slider over ``log10(value)``.
``ipywidgets_panel(params, on_change=None)``
    A ``VBox`` of ipywidgets controls, one per parameter.

Both binders stay in sync with the :class:`ParamSet`: a GUI edit calls
``on_change(name, value)``; a change made anywhere (code, the other GUI) is
pushed back into the widget by an observer. With a running
:class:`labkit.sim.Session`, pass ``on_change=session.set_param`` so every edit
goes through the session's command buffer (DESIGN.md rule 2): the simulation
thread applies it between steps, the :class:`ParamSet` notifies its observers
and the change is logged as an event with its sim time. Without a session the
binders write to the :class:`ParamSet` directly.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

from labkit.errors import InvalidInputError, UnknownNameError

Value = float | int | bool | str
Observer = Callable[[str, Any], None]


@dataclass(frozen=True)
class Param:
    """One tunable parameter.

    Parameters
    ----------
    name
        Identifier (used in code, the GUI label and the log).
    default
        Initial value; its type decides the kind unless ``choices`` is given.
    low, high
        Inclusive range for numbers (``None``: unbounded on that side; a GUI
        slider needs both).
    log
        Log-scale slider (needs ``0 < low < high``).
    unit
        Unit shown next to the label, e.g. ``"N m/rad"``.
    doc
        One line shown as the control's hint.
    choices
        Allowed values of a choice parameter.
    step
        Slider step (default: 1 for ints, range/200 for floats).
    """

    name: str
    default: Value
    low: float | None = None
    high: float | None = None
    log: bool = False
    unit: str = ""
    doc: str = ""
    choices: tuple[Any, ...] | None = None
    step: float | None = None
    kind: str = field(init=False)

    def __post_init__(self) -> None:
        if self.choices is not None:
            object.__setattr__(self, "choices", tuple(self.choices))
            kind = "choice"
        elif isinstance(self.default, bool):
            kind = "bool"
        elif isinstance(self.default, int):
            kind = "int"
        elif isinstance(self.default, float):
            kind = "float"
        else:
            raise InvalidInputError(
                f"parameter {self.name!r}: default {self.default!r} is not a float, int or "
                f"bool; give choices=... for a choice parameter"
            )
        object.__setattr__(self, "kind", kind)
        if self.low is not None and self.high is not None and self.low > self.high:
            raise InvalidInputError(f"parameter {self.name!r}: low {self.low} > high {self.high}")
        if self.log and not (self.low is not None and self.high is not None and self.low > 0):
            raise InvalidInputError(
                f"parameter {self.name!r}: a log-scale parameter needs 0 < low < high"
            )
        # The default must itself be valid, or the lab's declaration is wrong.
        self.validate(self.default)

    @property
    def label(self) -> str:
        """GUI label: the name with its unit."""
        return f"{self.name} [{self.unit}]" if self.unit else self.name

    def range_text(self) -> str:
        """The allowed values, in words."""
        if self.kind == "choice":
            return "one of " + ", ".join(repr(c) for c in self.choices or ())
        if self.kind == "bool":
            return "True or False"
        lo = "-inf" if self.low is None else f"{self.low:g}"
        hi = "inf" if self.high is None else f"{self.high:g}"
        return f"[{lo}, {hi}]" + (f" {self.unit}" if self.unit else "")

    def validate(self, value: Any) -> Value:
        """Return ``value`` coerced to this parameter's type, or raise.

        Raises
        ------
        InvalidInputError
            Wrong type, NaN/infinite, out of range (the message names the
            range) or not one of the choices.
        """
        if self.kind == "choice":
            if value not in (self.choices or ()):
                raise InvalidInputError(
                    f"parameter {self.name!r} got {value!r}; allowed: {self.range_text()}"
                )
            return value
        if self.kind == "bool":
            if isinstance(value, bool):
                return value
            if isinstance(value, int | float) and value in (0, 1):
                return bool(value)
            raise InvalidInputError(f"parameter {self.name!r} must be True or False, got {value!r}")
        if isinstance(value, bool) or not isinstance(value, int | float):
            try:  # numpy scalars, strings of numbers from a text box
                value = float(value)
            except (TypeError, ValueError) as exc:
                raise InvalidInputError(
                    f"parameter {self.name!r} must be a number in {self.range_text()}, "
                    f"got {value!r}"
                ) from exc
        if not math.isfinite(float(value)):
            raise InvalidInputError(
                f"parameter {self.name!r} must be finite, got {value!r}; "
                f"allowed range {self.range_text()}"
            )
        if self.kind == "int":
            if float(value) != round(float(value)):
                raise InvalidInputError(f"parameter {self.name!r} must be an integer, got {value}")
            value = int(round(float(value)))
        else:
            value = float(value)
        if (self.low is not None and value < self.low) or (
            self.high is not None and value > self.high
        ):
            raise InvalidInputError(
                f"parameter {self.name!r} = {value:g} is out of range; allowed {self.range_text()}"
            )
        return value

    def slider_step(self) -> float:
        """Step of a GUI slider (in exponent units for log-scale floats)."""
        if self.step is not None:
            return self.step
        if self.kind == "int":
            return 1
        if self.log:
            return 0.01
        if self.low is not None and self.high is not None and self.high > self.low:
            return (self.high - self.low) / 200.0
        return 0.01


def float_param(name: str, default: float, low=None, high=None, **kw) -> Param:
    """A float parameter (``kw``: log, unit, doc, step)."""
    return Param(name, float(default), low, high, **kw)


def int_param(name: str, default: int, low=None, high=None, **kw) -> Param:
    """An integer parameter (``kw``: unit, doc, step)."""
    return Param(name, int(default), low, high, **kw)


def bool_param(name: str, default: bool, **kw) -> Param:
    """A boolean parameter (``kw``: doc)."""
    return Param(name, bool(default), **kw)


def choice_param(name: str, default: Any, choices: Sequence[Any], **kw) -> Param:
    """A parameter that takes one of ``choices`` (``kw``: doc)."""
    return Param(name, default, choices=tuple(choices), **kw)


class ParamSet:
    """The current values of a set of :class:`Param`, with validation and observers.

    Writes are serialised by a lock; observers run in the writer's thread
    (the session's simulation thread when changes go through a Session).
    """

    def __init__(self, params: Iterable[Param] = ()) -> None:
        self._specs: dict[str, Param] = {}
        for p in params:
            if p.name in self._specs:
                raise InvalidInputError(f"parameter {p.name!r} is declared twice")
            self._specs[p.name] = p
        self._values: dict[str, Value] = {n: p.default for n, p in self._specs.items()}
        self._observers: list[Observer] = []
        self._lock = threading.RLock()

    # -- reading ---------------------------------------------------------
    def names(self) -> list[str]:
        """Parameter names, in declaration order."""
        return list(self._specs)

    def spec(self, name: str) -> Param:
        """The declaration of ``name``."""
        try:
            return self._specs[name]
        except KeyError:
            raise UnknownNameError(
                f"no parameter named {name!r}; parameters are: {', '.join(self._specs) or 'none'}"
            ) from None

    def __contains__(self, name: object) -> bool:
        return name in self._specs

    def __iter__(self):
        return iter(self._specs.values())

    def __len__(self) -> int:
        return len(self._specs)

    def __getitem__(self, name: str) -> Value:
        self.spec(name)
        return self._values[name]

    def __getattr__(self, name: str) -> Value:
        # Only called when normal lookup fails: expose values as attributes.
        specs = self.__dict__.get("_specs")
        if specs is not None and name in specs:
            return self.__dict__["_values"][name]
        raise AttributeError(name)

    def get(self, name: str, default: Any = None) -> Any:
        """The value of ``name``, or ``default`` when there is no such parameter."""
        return self._values.get(name, default)

    def as_dict(self) -> dict[str, Value]:
        """A copy of every value (JSON-friendly)."""
        with self._lock:
            return dict(self._values)

    # -- writing ---------------------------------------------------------
    def validate(self, name: str, value: Any) -> Value:
        """Return ``value`` coerced for ``name`` without writing it."""
        return self.spec(name).validate(value)

    def set(self, name: str, value: Any) -> Value:
        """Validate and write a value; observers are told when it changed.

        Returns
        -------
        The coerced value.

        Raises
        ------
        UnknownNameError, InvalidInputError
            The value is left unchanged.
        """
        v = self.validate(name, value)
        with self._lock:
            changed = self._values[name] != v
            self._values[name] = v
            observers = list(self._observers)
        if changed:
            for fn in observers:
                fn(name, v)
        return v

    def update(self, values: dict[str, Any]) -> None:
        """Set several values; all are validated before any is written."""
        checked = {n: self.validate(n, v) for n, v in values.items()}
        for n, v in checked.items():
            self.set(n, v)

    def reset(self) -> None:
        """Put every parameter back to its default."""
        self.update({n: p.default for n, p in self._specs.items()})

    def observe(self, fn: Observer) -> Callable[[], None]:
        """Call ``fn(name, value)`` after every change; return an unsubscribe function."""
        with self._lock:
            self._observers.append(fn)

        def unsubscribe() -> None:
            with self._lock:
                if fn in self._observers:
                    self._observers.remove(fn)

        return unsubscribe

    def __repr__(self) -> str:
        inner = ", ".join(f"{k}={v!r}" for k, v in self._values.items())
        return f"ParamSet({inner})"


def _direct_setter(params: ParamSet) -> Callable[[str, Any], Any]:
    return params.set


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
    submit = on_change or _direct_setter(params)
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


def ipywidgets_panel(params: ParamSet, on_change: Callable[[str, Any], Any] | None = None) -> Any:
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

    submit = on_change or _direct_setter(params)
    controls: dict[str, Any] = {}
    style = {"description_width": "initial"}
    for p in params:
        value = params[p.name]
        tip = p.doc or p.label
        if p.kind == "bool":
            ctl = w.Checkbox(value=bool(value), description=p.label, tooltip=tip)
        elif p.kind == "choice":
            ctl = w.Dropdown(options=list(p.choices or ()), value=value, description=p.label)
        elif p.low is not None and p.high is not None:
            if p.kind == "int":
                ctl = w.IntSlider(
                    value=int(value),
                    min=int(p.low),
                    max=int(p.high),
                    step=int(p.slider_step()),
                    description=p.label,
                )
            elif p.log:
                ctl = w.FloatLogSlider(
                    value=float(value),
                    base=10,
                    min=math.log10(p.low),
                    max=math.log10(p.high),
                    step=p.slider_step(),
                    description=p.label,
                )
            else:
                ctl = w.FloatSlider(
                    value=float(value),
                    min=float(p.low),
                    max=float(p.high),
                    step=p.slider_step(),
                    description=p.label,
                )
        elif p.kind == "int":
            ctl = w.IntText(value=int(value), description=p.label)
        else:
            ctl = w.FloatText(value=float(value), description=p.label)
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
