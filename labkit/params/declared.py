"""A controller's parameters declared once, as fields of its frozen ``*Params`` dataclass.

Each field made with :func:`declared` carries a :class:`Declared`: the
bounds the law accepts, the range a lab's slider offers, its scale, unit,
the chapter's symbol and a one-line doc. Everything else reads it:

* validation: the dataclass's ``__post_init__`` calls :func:`check_declared`;
* a lab's sliders: :func:`sliders` makes one :class:`~labkit.params.Param`
  per declared field, named as the field, so the value a slider sends is
  passed to the law unchanged (``dataclasses.replace(preset, **values)``);
* the log's parameter record: the lab's :class:`~labkit.params.ParamSet`
  holds exactly these names and values;
* the docs' tables: :func:`markdown_table` (docs/parameters.md is tested
  against it);
* the Chinese labels: the catalogue is keyed by the same names
  (``tests/test_i18n_labs.py`` checks every slider has one).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from labkit.errors import InvalidInputError
from labkit.params import Param

#: The key of a declared field's :class:`Declared` in ``dataclasses.Field.metadata``.
DECLARED = "labkit.param"


@dataclass(frozen=True)
class Declared:
    """What :func:`declared` stores on a field.

    Attributes
    ----------
    kind
        ``"number"``, ``"bool"`` or ``"choice"`` (from the default and ``choices``).
    low, high
        Inclusive bounds the law accepts (``None``: unbounded); ``strict``
        excludes ``low`` itself. Sequences (one gain per joint) are checked
        entry by entry.
    optional
        ``None`` is accepted (it switches the term off).
    slider
        ``(low, high)`` of a lab's slider, inside the bounds; ``None``: no slider.
    log, unit, doc, symbol
        Slider scale, unit, one line for the hint, the chapter's symbol.
    choices
        The values of a choice parameter.
    """

    kind: str
    low: float | None
    high: float | None
    strict: bool
    optional: bool
    slider: tuple[float, float] | None
    log: bool
    unit: str
    doc: str
    symbol: str
    choices: tuple[Any, ...] | None

    def bound_text(self) -> str:
        """The accepted values, in words."""
        if self.kind == "choice":
            text = "one of " + ", ".join(repr(c) for c in self.choices or ())
        elif self.kind == "bool":
            text = "True or False"
        else:
            lo = "-inf" if self.low is None else f"{self.low:g}"
            hi = "inf" if self.high is None else f"{self.high:g}"
            text = ("(" if self.strict else "[") + f"{lo}, {hi}]"
        return text + (" or None" if self.optional else "")

    def check(self, name: str, value: Any) -> Any:
        """``value`` coerced (bool, float, tuple of floats), or raise naming the bounds."""
        if value is None and self.optional:
            return None
        if self.kind == "choice":
            if value not in (self.choices or ()):
                raise InvalidInputError(f"{name} got {value!r}; allowed {self.bound_text()}")
            return value
        if self.kind == "bool":
            if not isinstance(value, bool | int) or value not in (0, 1):
                raise InvalidInputError(f"{name} must be True or False, got {value!r}")
            return bool(value)
        if getattr(value, "ndim", None) == 0:  # a NumPy scalar or 0-d array is one number
            value = value.item()
        seq = isinstance(value, Sequence) or hasattr(value, "__len__")
        try:
            arr = [float(v) for v in value] if seq else [float(value)]
        except (TypeError, ValueError) as exc:
            raise InvalidInputError(
                f"{name} must be a number (or one per joint) in {self.bound_text()}, got {value!r}"
            ) from exc
        for v in arr:
            low_ok = self.low is None or v > self.low or (v == self.low and not self.strict)
            if not (math.isfinite(v) and low_ok and (self.high is None or v <= self.high)):
                raise InvalidInputError(
                    f"{name} = {value!r} is outside {self.bound_text()}; pass a value in range"
                )
        return tuple(arr) if seq else arr[0]


def declared(
    default: Any,
    low: float | None = 0.0,
    high: float | None = None,
    *,
    strict: bool = False,
    optional: bool = False,
    slider: tuple[float, float] | None = None,
    log: bool = False,
    unit: str = "",
    doc: str = "",
    symbol: str = "",
    choices: Sequence[Any] | None = None,
) -> Any:
    """A dataclass field that carries its own declaration (see :class:`Declared`).

    The bounds default to ``[0, inf)``, the common case of a gain.
    """
    kind = "choice" if choices is not None else "bool" if isinstance(default, bool) else "number"
    spec = Declared(
        kind=kind,
        low=None if kind != "number" else low,
        high=None if kind != "number" else high,
        strict=strict,
        optional=optional,
        slider=None if slider is None else (float(slider[0]), float(slider[1])),
        log=log,
        unit=unit,
        doc=doc,
        symbol=symbol,
        choices=None if choices is None else tuple(choices),
    )
    return field(default=default, metadata={DECLARED: spec})


def declarations(cls: Any) -> dict[str, Declared]:
    """The declared fields of a ``*Params`` dataclass (or instance), in field order."""
    return dict(_declared_fields(cls if isinstance(cls, type) else type(cls)))


@functools.cache
def _declared_fields(cls: type) -> tuple[tuple[str, Declared], ...]:
    # Read once per class: a dataclass's fields never change after it is made.
    return tuple(
        (f.name, f.metadata[DECLARED]) for f in dataclasses.fields(cls) if DECLARED in f.metadata
    )


def check_declared(obj: Any) -> None:
    """Validate and coerce every declared field of a frozen dataclass (its ``__post_init__``).

    Raises
    ------
    InvalidInputError
        Naming the field and the values it accepts.
    """
    for name, spec in _declared_fields(type(obj)):
        object.__setattr__(obj, name, spec.check(name, getattr(obj, name)))


def has_slider(spec: Declared) -> bool:
    """Whether a lab may put the field on a control (a slider range, a switch or a menu)."""
    return spec.slider is not None or spec.kind in ("bool", "choice")


def sliders(preset: Any, names: Sequence[str]) -> list[Param]:
    """:class:`Param` objects for a lab, one per named declared field.

    Each is named as the field, starts at ``preset``'s value (a ``*Params``
    instance: the class's defaults or one of its presets) and spans the
    declared slider range, so the value a slider sends is the law's own
    parameter, passed through unchanged.

    Raises
    ------
    InvalidInputError
        A named field is not declared, has no slider range, or its preset
        value is not a single number (a per-joint vector cannot be a slider).
    """
    specs = declarations(preset)
    cls = type(preset).__name__
    out = []
    for name in names:
        spec = specs.get(name)
        if spec is None or not has_slider(spec):
            offered = ", ".join(n for n, s in specs.items() if has_slider(s))
            raise InvalidInputError(
                f"{cls}.{name} declares no slider; the ones it declares: {offered or 'none'}"
            )
        value = getattr(preset, name)
        if value is None or isinstance(value, tuple):
            raise InvalidInputError(
                f"{cls}.{name} = {value!r} is not one value; give the preset a single "
                f"{name} to put it on a slider"
            )
        common = {"doc": spec.doc, "symbol": spec.symbol, "origin": f"{cls}.{name}"}
        if spec.kind == "choice":
            out.append(Param(name, value, choices=spec.choices, **common))
        elif spec.kind == "bool":
            out.append(Param(name, bool(value), **common))
        else:
            lo, hi = spec.slider or (None, None)
            out.append(Param(name, float(value), lo, hi, log=spec.log, unit=spec.unit, **common))
    return out


def markdown_table(cls: Any) -> str:
    """The docs' table of a ``*Params`` class, one row per declared field."""
    rows = [
        "| parameter | symbol | default | accepted | slider | unit | meaning |",
        "|---|---|---|---|---|---|---|",
    ]
    for f in dataclasses.fields(cls):
        spec = f.metadata.get(DECLARED)
        if spec is None:
            continue
        slider = ""
        if spec.slider:
            slider = f"{spec.slider[0]:g} .. {spec.slider[1]:g}" + (" log" if spec.log else "")
        elif spec.kind in ("bool", "choice"):
            slider = "switch" if spec.kind == "bool" else "menu"
        default = "" if f.default is dataclasses.MISSING else f"`{f.default!r}`"
        cells = [f"`{f.name}`", spec.symbol, default, spec.bound_text(), slider, spec.unit]
        rows.append("| " + " | ".join([*cells, spec.doc]) + " |")
    return "\n".join(rows)
