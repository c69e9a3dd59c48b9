"""Declarative parameters: name, range, scale, unit, doc; validation and observers.

A controller declares its parameters once, as fields of its frozen
``*Params`` dataclass (:mod:`labkit.params.declared`: default, the bounds
the law accepts, the slider range, scale, unit, symbol, doc); the same
fields become :class:`Param` objects for a lab. A lab with
parameters of its own declares them directly (:class:`Param`, or the
shorthands :func:`float_param`, :func:`int_param`, :func:`bool_param`,
:func:`choice_param`). A :class:`ParamSet` holds the values, validates
writes (out of range -> ``InvalidInputError`` naming the range) and tells
its observers about every change. The same declaration drives the viewer's
controls (:func:`labkit.viewer.param_controls.bind_viser`), the notebook
panel (:func:`labkit.viewer.widgets.param_panel`), the episode log and the
parameter tables of docs/parameters.md.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

from labkit.errors import InvalidInputError, UnknownNameError
from labkit.observers import Observers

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
    symbol
        The chapter's symbol for it (``λ²``, ``K_p``, ``ζ``), for the docs' tables.
    origin
        ``"<Class>.<field>"`` when the declaration is a controller's
        (:func:`labkit.params.declared.sliders`); empty for a lab's own parameter.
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
    symbol: str = ""
    origin: str = ""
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
        """GUI label: the name with its unit, in the label language.

        English shows the name itself (``kp [N m/rad]``); Chinese (with a CJK
        font, see :func:`labkit.i18n.fonts.tl`) shows the catalogue's name for
        it (``刚度 Kp [N·m/rad]``) while :attr:`name` stays the key code uses.
        Read when a GUI is built, so it follows the language at that time.
        """
        name, unit = shown_name(self.name), shown_unit(self.unit)
        return f"{name} [{unit}]" if unit else name

    @property
    def hint(self) -> str:
        """The control's tooltip: :attr:`doc` in the label language.

        In Chinese it starts with the key (``kp: 关节刚度``) so that a student
        reading the label knows what to pass to ``set_param``.
        """
        from labkit.i18n.fonts import label_language, tl

        doc = tl(self.doc) if self.doc else ""
        if label_language() == "en":
            return doc
        return f"{self.name}: {doc}" if doc else self.name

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


def shown_name(name: str) -> str:
    """A parameter's name as a GUI shows it (label language; the key in English).

    The catalogue holds the fixed names; an MPC cost weight ``w_<term>`` and a
    task parameter ``p_<name>`` are named after their term; any other name
    without a translation is shown as it is.
    """
    from labkit.i18n import catalogue
    from labkit.i18n.fonts import label_language, tl

    lang = label_language()
    if lang == "en":
        return name
    known = catalogue(lang)
    if name in known:
        return known[name]
    if name.startswith("w_"):
        return tl("weight: {term}", term=known.get(name[2:], name[2:]))
    if name.startswith("p_"):
        return tl("task parameter: {name}", name=known.get(name[2:], name[2:]))
    return name


def shown_choice(name: str, value: Any) -> str:
    """A choice of parameter ``name`` as a GUI shows it (label language; the value stays).

    The catalogue key is ``"<name> = <value>"`` (``"form = bias"``): the same
    word may be two different things in two parameters. A Chinese label keeps
    the value in it (``偏置项 bias``), since code sets the value by its name.
    """
    from labkit.i18n import catalogue
    from labkit.i18n.fonts import label_language

    text = str(value)
    lang = label_language()
    if lang == "en":
        return text
    return catalogue(lang).get(f"{name} = {text}", text)


def shown_unit(unit: str) -> str:
    """A unit as a GUI shows it (``N m/rad`` is ``N·m/rad`` in Chinese)."""
    from labkit.i18n.fonts import tl

    return tl(unit) if unit else ""


def float_param(
    name: str, default: float, low: float | None = None, high: float | None = None, **kw: Any
) -> Param:
    """A float parameter (``kw``: log, unit, doc, step)."""
    return Param(name, float(default), low, high, **kw)


def int_param(
    name: str, default: int, low: float | None = None, high: float | None = None, **kw: Any
) -> Param:
    """An integer parameter (``kw``: unit, doc, step)."""
    return Param(name, int(default), low, high, **kw)


def bool_param(name: str, default: bool, **kw: Any) -> Param:
    """A boolean parameter (``kw``: doc)."""
    return Param(name, bool(default), **kw)


def choice_param(name: str, default: Any, choices: Sequence[Any], **kw: Any) -> Param:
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
        self._observers = Observers()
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
        if changed:
            for fn in self._observers.current():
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
        return self._observers.add(fn)

    def __repr__(self) -> str:
        inner = ", ".join(f"{k}={v!r}" for k, v in self._values.items())
        return f"ParamSet({inner})"
