"""Fast mode: the single place that reads ``LABKIT_FAST``.

The test suite and CI set ``LABKIT_FAST=1`` so that long runs and sweeps
shrink while still computing real results (rule 6 of docs/architecture.md).
"""

from __future__ import annotations

import os
from typing import TypeVar

T = TypeVar("T")

_TRUE = {"1", "true", "yes", "on"}


def fast_mode() -> bool:
    """Return True when ``LABKIT_FAST`` asks for short runs."""
    return os.environ.get("LABKIT_FAST", "").strip().lower() in _TRUE


def pick(full: T, fast: T) -> T:
    """Return ``fast`` in fast mode and ``full`` otherwise.

    Examples
    --------
    >>> n_samples = pick(full=1024, fast=64)
    """
    return fast if fast_mode() else full
