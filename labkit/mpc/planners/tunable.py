"""Planner settings a GUI may offer: range, scale, and what a change restarts.

Each planner class lists its :class:`Tunable` settings in ``tunables``; the
``mpc`` lab builds its sliders from these lists, so a new planner needs no
edit to the labs.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Tunable:
    """One planner setting worth a slider.

    Attributes
    ----------
    name
        The key in ``planner.settings``.
    doc
        One line for the GUI.
    low, high
        Slider range (numbers only).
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
    """

    name: str
    doc: str
    low: float | None = None
    high: float | None = None
    log: bool = False
    integer: bool = False
    choices: tuple[str, ...] = ()
    unit: str = ""
    resets: tuple[str, ...] = ()


HORIZON = Tunable("horizon", "planning horizon", 0.1, 3.0, unit="s")
