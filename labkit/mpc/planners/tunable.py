"""A planner's settings, declared once: default, accepted values, slider, doc, resets.

Each planner class lists its :class:`Setting` objects in ``declared``; from
that one list :class:`~labkit.mpc.planners.base.Planner` derives the class's
``defaults`` (name -> default), its ``tunables`` (the settings a GUI may put
on sliders, which the ``mpc`` lab reads, so a new planner needs no edit to
the labs) and the validation of every :meth:`Planner.set`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

from labkit.errors import InvalidInputError


@dataclass(frozen=True)
class Setting:
    """One planner setting.

    Attributes
    ----------
    name
        The key in ``planner.settings``.
    default
        Its value unless the task or the caller sets one (``None``: chosen
        at run time, e.g. CEM's ``n_elite``; the horizon comes from the task).
    doc
        One line for the GUI and the docs.
    low, high
        Slider range (numbers only); a setting with neither a slider range nor
        ``choices`` is not put on a slider.
    log
        Logarithmic slider scale.
    integer
        An integer setting.
    choices
        The allowed values of a choice setting (then no range).
    unit
        Unit shown next to the value.
    resets
        Planner state a change restarts: each named attribute is set to
        ``None`` and recomputed at the next iteration (CEM's ``exploration``
        restarts its adapted ``std``). A restart to a value is the planner's
        own ``set`` (iLQG's ``mu_init`` restarts ``mu`` there).
    minimum, maximum
        Accepted values (``None``: unbounded), whatever the slider offers.
    open_min, open_max
        Exclude ``minimum`` / ``maximum`` themselves.
    optional
        ``None`` is accepted.
    gui
        False keeps a choice setting off the GUI (code and tasks still set it).
    """

    name: str
    default: Any
    doc: str
    low: float | None = None
    high: float | None = None
    log: bool = False
    integer: bool = False
    choices: tuple[str, ...] = ()
    unit: str = ""
    resets: tuple[str, ...] = ()
    minimum: float | None = 0.0
    maximum: float | None = None
    open_min: bool = False
    open_max: bool = False
    optional: bool = False
    gui: bool = True

    @property
    def tunable(self) -> bool:
        """Whether a GUI offers it (a slider range or choices)."""
        return self.gui and (self.low is not None or bool(self.choices))

    def accepted(self) -> str:
        """The accepted values, in words."""
        if self.choices:
            return "one of " + ", ".join(self.choices)
        lo = "-inf" if self.minimum is None else f"{self.minimum:g}"
        hi = "inf" if self.maximum is None else f"{self.maximum:g}"
        kind = "an integer" if self.integer else "a number"
        text = f"{kind} in " + ("(" if self.open_min else "[") + f"{lo}, {hi}"
        return text + (")" if self.open_max else "]") + (" or None" if self.optional else "")

    def check(self, value: Any) -> Any:
        """``value`` coerced (int, float or a choice), or raise naming what is accepted."""
        if value is None and self.optional:
            return None
        if self.choices:
            if value not in self.choices:
                raise InvalidInputError(f"{self.name} got {value!r}; allowed {self.accepted()}")
            return value
        try:
            v = float(value)
        except (TypeError, ValueError) as exc:
            raise InvalidInputError(
                f"{self.name} must be {self.accepted()}, got {value!r}"
            ) from exc
        if self.integer:
            if isinstance(value, bool) or v != round(v):
                raise InvalidInputError(f"{self.name} must be {self.accepted()}, got {value!r}")
            v = int(round(v))
        lo, hi = self.minimum, self.maximum
        bad = not math.isfinite(v)
        bad = bad or (lo is not None and (v < lo or (self.open_min and v == lo)))
        bad = bad or (hi is not None and (v > hi or (self.open_max and v == hi)))
        if bad:
            raise InvalidInputError(f"{self.name} must be {self.accepted()}, got {value!r}")
        return v

    def but(self, **changes: Any) -> Setting:
        """The same setting with some fields changed (a subclass's own default)."""
        return replace(self, **changes)


def markdown_table(declared: tuple[Setting, ...]) -> str:
    """The docs' table of a planner's settings, one row per :class:`Setting`."""
    rows = [
        "| setting | default | accepted | slider | unit | meaning | restarts |",
        "|---|---|---|---|---|---|---|",
    ]
    for s in declared:
        slider = ""
        if s.tunable:
            slider = "menu" if s.choices else f"{s.low:g} .. {s.high:g}" + " log" * s.log
        default = "task" if s.name == "horizon" else f"`{s.default!r}`"
        cells = [f"`{s.name}`", default, s.accepted(), slider, s.unit, s.doc, ", ".join(s.resets)]
        rows.append("| " + " | ".join(cells) + " |")
    return "\n".join(rows)


#: The older name of :class:`Setting` (a planner setting worth a slider).
Tunable = Setting

HORIZON = Setting(
    "horizon", None, "planning horizon", 0.1, 3.0, unit="s", minimum=0.0, open_min=True
)
