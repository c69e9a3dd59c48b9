"""Seconds per phase of a planner iteration, measured outside the algorithm.

``with clock("backward"): ...`` adds the block's wall time to the phase, so
the algorithm reads as the algorithm and the timing is one line around each
phase instead of ``perf_counter()`` pairs woven through it.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from contextlib import contextmanager


class Stopwatch:
    """Wall-clock seconds per named phase, accumulated; started when created.

    Parameters
    ----------
    names
        The phases reported even when they did not run (as 0 s).
    """

    def __init__(self, *names: str) -> None:
        self.seconds: dict[str, float] = dict.fromkeys(names, 0.0)
        self._start = time.perf_counter()

    @contextmanager
    def __call__(self, name: str) -> Iterator[None]:
        """Time the ``with`` block and add it to phase ``name``."""
        t = time.perf_counter()
        try:
            yield
        finally:
            self.add(name, time.perf_counter() - t)

    def add(self, name: str, seconds: float) -> None:
        """Add seconds measured elsewhere (a rollout's own timing) to phase ``name``."""
        self.seconds[name] = self.seconds.get(name, 0.0) + seconds

    def times(self) -> dict[str, float]:
        """The phases and ``"total"``, the seconds since the stopwatch was created."""
        return {**self.seconds, "total": time.perf_counter() - self._start}
