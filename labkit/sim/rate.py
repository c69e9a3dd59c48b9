"""When a periodic task runs, counted on simulation steps (rule 3 of docs/architecture.md)."""

from __future__ import annotations


class Rate:
    """When a periodic task runs, counted on simulation steps.

    A period that is an integer multiple of the timestep becomes a step
    divider (``step % k == 0``); any other period uses an accumulator on sim
    time (a call at the first step that starts at or after each multiple of
    the period), so the average rate is exact with no drift.

    Parameters
    ----------
    period
        Task period in seconds of sim time; ``None`` or ``<= timestep`` means
        every step.
    timestep
        Physics step.

    Attributes
    ----------
    divider
        Steps per call when the period is an integer multiple of the
        timestep, else ``None`` (accumulator mode).
    """

    def __init__(self, period: float | None, timestep: float) -> None:
        self.timestep = float(timestep)
        if period is None or period <= self.timestep * (1 + 1e-9):
            self.period = self.timestep
            self.divider: int | None = 1
        else:
            self.period = float(period)
            ratio = self.period / self.timestep
            k = round(ratio)
            self.divider = k if abs(ratio - k) < 1e-9 * max(1.0, ratio) else None
        self._next_k = 0

    def reset(self) -> None:
        """Restart the schedule (after a reset of the simulation)."""
        self._next_k = 0

    def checkpoint(self) -> int:
        """The schedule's position, for :meth:`restore` when a step is retried."""
        return self._next_k

    def restore(self, checkpoint: int) -> None:
        """Go back to a :meth:`checkpoint` (the step that consulted it failed)."""
        self._next_k = checkpoint

    def due(self, step: int) -> bool:
        """True when the task runs at ``step`` (steps since the last reset).

        Call it once per step, in order.
        """
        if self.divider is not None:
            return step % self.divider == 0
        # Accumulator: fire at the first step starting at or after k * period.
        t = step * self.timestep
        if t + 1e-9 * self.timestep >= self._next_k * self.period:
            while self._next_k * self.period <= t + 1e-9 * self.timestep:
                self._next_k += 1
            return True
        return False
