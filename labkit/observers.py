"""A list of callbacks with thread-safe add / remove: the one observer helper.

:class:`labkit.params.ParamSet` (parameter changes) and
:class:`labkit.sim.SnapshotPublisher` (new snapshots) both keep their
listeners in an :class:`Observers`.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any


class Observers:
    """Callbacks registered from any thread; the owner calls them."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._fns: list[Callable[..., Any]] = []

    def add(self, fn: Callable[..., Any]) -> Callable[[], None]:
        """Register ``fn``; return a function that removes it (safe to call twice)."""
        with self._lock:
            self._fns.append(fn)

        def remove() -> None:
            with self._lock:
                if fn in self._fns:
                    self._fns.remove(fn)

        return remove

    def current(self) -> list[Callable[..., Any]]:
        """A copy of the callbacks now registered (call them outside any lock)."""
        with self._lock:
            return list(self._fns)

    def __len__(self) -> int:
        return len(self._fns)
