"""Wall-clock pacing: how many steps the running loop takes now (no physics here).

Sim time drives control; wall time only paces (rule 3 of
docs/architecture.md). The :class:`Pacer` only decides *how many* steps to
take; the steps themselves are the same whatever the wall clock does.
:class:`SimulatedClock` is a wall clock whose costs and delays are given, so
a pacing rule can be tested to the microsecond (exercise 9 runs on it).
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable

PACE_LEAD_S = 0.004  # run this far ahead of wall time, then sleep
PACE_BATCH_S = 0.05  # most sim time stepped in one turn (at speed 1)
CATCH_UP_S = 0.5  # a larger debt to wall time is given up, not made up
CATCH_UP_RATE = 2.0  # while behind, run at most this many times real time
FREE_RUN_BATCH = 64  # steps per turn when not paced (between command checks)


class Pacer:
    """Match sim time to wall time, and measure the real-time factor.

    The loop runs up to :data:`PACE_LEAD_S` ahead of wall time and then
    sleeps, so it wakes a few hundred times a second rather than once per
    step. After a stall (another thread held the GIL, the OS descheduled the
    process) it makes the lost time up at no more than
    :data:`CATCH_UP_RATE` times real time, a batch of at most
    :data:`PACE_BATCH_S` per turn; only a debt over :data:`CATCH_UP_S` is
    given up (added to :attr:`lost`), so a slow policy lowers the real-time
    factor instead of freezing the GUI.

    Parameters
    ----------
    timestep
        Physics step in seconds.
    speed
        Sim seconds per wall second wanted (0.25: quarter speed).
    paced
        ``False``: free-running, :data:`FREE_RUN_BATCH` steps per turn.
    clock
        Wall clock in seconds (a fake one in tests).

    Attributes
    ----------
    rtf
        Sim seconds per wall second over the last second.
    lost
        Wall seconds given up after stalls longer than :data:`CATCH_UP_S`.
    """

    def __init__(
        self,
        timestep: float,
        speed: float = 1.0,
        *,
        paced: bool = True,
        clock: Callable[[], float] = time.perf_counter,
    ) -> None:
        self.timestep = float(timestep)
        self.speed = float(speed)
        self.paced = bool(paced)
        self.clock = clock
        self.rtf = 0.0
        self.lost = 0.0
        self._wall0: float | None = None  # None: anchor at the next turn
        self._sim0 = 0.0
        self._last = 0.0  # wall time of the previous turn
        self._window: deque[tuple[float, float]] = deque()  # (wall, sim) over the last second

    def reanchor(self) -> None:
        """Forget the wall/sim anchor (after a reset, a resume or a speed change)."""
        self._wall0 = None

    def idle(self) -> None:
        """The loop holds still: no real-time factor, anchor again when it runs."""
        self.rtf = 0.0
        self._wall0 = None

    def steps_due(self, sim_time: float) -> int:
        """How many steps to take in this turn, starting at ``sim_time``."""
        now = self.clock()
        if self._wall0 is None:
            self._wall0, self._sim0, self._last = now, sim_time, now
            self._window.clear()
        if not self.paced:
            self._last = now
            return FREE_RUN_BATCH
        speed, dt = self.speed, self.timestep
        owed = (now - self._wall0) * speed - (sim_time - self._sim0)  # sim seconds
        if owed > CATCH_UP_S * speed:
            self._wall0, self._sim0 = now, sim_time  # give up on lost time
            self.lost += owed / speed
            owed = 0.0
        want = owed + PACE_LEAD_S * speed
        n = int(want / dt) + (1 if want > 0 else 0)
        cap = max(1, int(PACE_BATCH_S * speed / dt))
        if owed > dt:  # behind: catch up, but not in a burst
            cap = min(cap, int((now - self._last) * speed * CATCH_UP_RATE / dt) + 1)
        self._last = now
        return min(n, cap)

    def measure(self, sim_time: float) -> None:
        """Record where sim time stands now (after a turn's steps) for :attr:`rtf`."""
        now = self.clock()
        win = self._window
        win.append((now, sim_time))
        while len(win) > 2 and now - win[0][0] > 1.0:
            win.popleft()
        (w0, s0), (w1, s1) = win[0], win[-1]
        if w1 - w0 > 0.2 and s1 >= s0:  # s1 < s0 right after a reset
            self.rtf = (s1 - s0) / (w1 - w0)

    def ahead(self, sim_time: float) -> float:
        """Wall seconds until wall time catches up with ``sim_time`` (<= 0: none)."""
        if not self.paced or self._wall0 is None:
            return 0.0
        return (sim_time - self._sim0) / self.speed - (self.clock() - self._wall0)


class SimulatedClock:
    """A wall clock for tests: steps cost ``step_cost`` s, sleeps wake ``late`` s late.

    ``late`` and ``step_cost`` are sequences used in turn (cycled), so a run is
    repeatable exactly.
    """

    def __init__(self, step_cost: list[float], late: list[float]) -> None:
        self.t = 0.0
        self._cost, self._late = list(step_cost), list(late)
        self._i = self._j = 0

    def now(self) -> float:
        """The wall time, s."""
        return self.t

    def sleep(self, seconds: float) -> None:
        """Sleep ``seconds`` (>= 0); wake a little late, as a real scheduler does."""
        if seconds > 0:
            self.t += seconds + self._late[self._j % len(self._late)]
            self._j += 1

    def work(self) -> None:
        """One physics step's wall time."""
        self.t += self._cost[self._i % len(self._cost)]
        self._i += 1
