"""Fast mode: the single place that reads ``LABKIT_FAST`` and ``LABKIT_LAB_SECONDS``.

The test suite and CI set ``LABKIT_FAST=1`` so that long runs and sweeps
shrink while still computing real results (rule 6 of docs/architecture.md).
They also set ``LABKIT_LAB_SECONDS``: a lab a notebook opens then simulates for
that many wall-clock seconds and stops its physics thread, so that nobody
drags its target and a notebook needs no test-only ``lab.stop()``.
"""

from __future__ import annotations

import os
from typing import TypeVar

T = TypeVar("T")

_TRUE = {"1", "true", "yes", "on"}


def fast_mode() -> bool:
    """Return True when ``LABKIT_FAST`` asks for short runs."""
    return os.environ.get("LABKIT_FAST", "").strip().lower() in _TRUE


def lab_wall_limit() -> float | None:
    """Wall-clock seconds a served lab simulates before it stops, or ``None`` (no limit).

    Read from ``LABKIT_LAB_SECONDS`` (set by the test harness, unset for a student).

    Raises
    ------
    InvalidInputError
        When the variable is not a positive number.
    """
    raw = os.environ.get("LABKIT_LAB_SECONDS", "").strip()
    if not raw:
        return None
    try:
        seconds = float(raw)
    except ValueError:
        seconds = float("nan")
    if not seconds > 0.0 or seconds == float("inf"):
        from labkit.errors import InvalidInputError

        raise InvalidInputError(
            f"LABKIT_LAB_SECONDS must be a positive number of seconds, got {raw!r}; "
            "unset it to let labs run until stopped"
        )
    return seconds


def pick(full: T, fast: T) -> T:
    """Return ``fast`` in fast mode and ``full`` otherwise.

    Examples
    --------
    >>> n_samples = pick(full=1024, fast=64)
    """
    return fast if fast_mode() else full
