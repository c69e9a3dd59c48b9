"""The lab registry: a name, a one-line description and a builder per lab.

Lab families register their builders when :mod:`labkit.labs` is imported
(its ``__init__`` imports each family module); this module imports none of
them, so the registry and the labs form no import circle.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

from labkit.errors import UnknownNameError
from labkit.labs.spec import LabSpec


@dataclass(frozen=True)
class LabEntry:
    """A registered lab: its name, one-line description, builder and options."""

    name: str
    doc: str
    build: Callable[..., LabSpec]
    options: tuple[str, ...] = ()


LABS: dict[str, LabEntry] = {}


def register(name: str, doc: str, options: Sequence[str] = ()) -> Callable:
    """Decorator: register ``build(**options) -> LabSpec`` as lab ``name``."""

    def deco(fn: Callable[..., LabSpec]) -> Callable[..., LabSpec]:
        LABS[name] = LabEntry(name, doc, fn, tuple(options))
        return fn

    return deco


def names() -> list[str]:
    """Every registered lab name, sorted."""
    return sorted(LABS)


def entry(name: str) -> LabEntry:
    """The registry entry of ``name`` (raises with the valid names)."""
    if name not in LABS:
        raise UnknownNameError(f"unknown lab {name!r}; labs are: {', '.join(sorted(LABS))}")
    return LABS[name]
