"""Exercise 9, public part: pacing a loop to wall time (chapter-end exercise 1, S2.4) (5 points).

Wall time is made deterministic: the loop runs on a
:class:`labkit.sim.pacing.SimulatedClock`
whose physics steps cost drawn wall time and whose sleeps wake drawn amounts
late, so the pacing error is a property of the student's pacing rule alone.
The probe hands the student's loop a clock that also notes every call the
loop makes (each ``sleep`` and ``work``); the check replays those calls on
its own clock with the same costs, so it knows when each step really began
and what the clock showed, and judges that, not the returned arrays alone.

| check | points | what |
|---|---|---|
| ``ex09.sleep`` | 2 | ``pacing_sleep`` = the anchored rule on hidden states |
| ``ex09.no_drift`` | 3 | ``paced_run`` on a hidden clock: one ``work`` per step, the \
returned times are the clock's, the error stays bounded, no drift |

The self-checks compare ``pacing_sleep`` on the public states with the worked solution's
(``ex09.json``) and judge ``paced_run`` on the public clock by the same invariant the grader
uses (:func:`drift_problems`: it needs no reference run). The hidden states and clocks, the
rule's reference and the diagnosis of the usual slips are in ``labkit_instructor.checks.ex09``.
"""

from __future__ import annotations

import numpy as np

from labkit.grading.judge import Judge, each
from labkit.grading.probe import Student
from labkit.grading.registry import Exercise
from labkit.sim.pacing import SimulatedClock

EX = Exercise("ex09", "Pacing a loop: sim time vs wall time", split=True)

TIMESTEP = 0.002


# ------------------------------------------------------------------ 1. the rule


@EX.probe()
def sleep_at(student: Student, cases: list) -> list:
    """``pacing_sleep(sim, sim_anchor, wall, wall_anchor, speed)`` for each case."""
    f = student.function("pacing_sleep")
    return [f(*c) for c in cases]


EX.check(
    "sleep",
    2,
    sleep_at,
    "pacing_sleep: how long until wall time catches up with sim time, never negative.",
    compare=each("pacing_sleep of case", rtol=1e-9, atol=1e-12),
)


# ------------------------------------------------------------------ 2. the loop


class RecordingClock(SimulatedClock):
    """A :class:`SimulatedClock` that notes every ``sleep`` and ``work`` call, in order.

    The judge replays :attr:`calls` on its own clock, so the wall times it
    judges are those the calls produce, whatever the loop returns.
    """

    def __init__(self, step_cost: list[float], late: list[float], start: float) -> None:
        super().__init__(step_cost, late)
        self.t = float(start)
        self.calls: list[list] = []

    def sleep(self, seconds: float) -> None:
        """Sleep (see :class:`SimulatedClock`), and note the request."""
        seconds = float(seconds)
        self.calls.append(["sleep", seconds])
        super().sleep(seconds)

    def work(self) -> None:
        """One physics step (see :class:`SimulatedClock`), and note it."""
        self.calls.append(["work", 0.0])
        super().work()


def replay_clock(step_cost: list, late: list, start: float, calls: list) -> tuple:
    """When each step began and ended, and the clock's time before each next step.

    Returns ``(begin, end, until)``: step ``k`` ran from ``begin[k]`` to
    ``end[k]``; the clock read ``end[k]`` up to ``until[k]`` (when the next step
    began, or after the last call), which brackets every ``now()`` between them.
    """
    clock = SimulatedClock(step_cost, late)
    clock.t = float(start)
    begin, end, until = [], [], []
    for kind, value in calls:
        if kind == "work":
            if end:
                until.append(clock.now())
            begin.append(clock.now())
            clock.work()
            end.append(clock.now())
        elif kind == "sleep":
            clock.sleep(float(value))
    if end:
        until.append(clock.now())
    return np.array(begin), np.array(end), np.array(until)


@EX.probe()
def run_on_clock(
    student: Student, step_cost: list, late: list, start: float, speed: float, steps: int
) -> dict:
    """``paced_run(clock, TIMESTEP, steps, speed)`` on a recording clock; its calls too."""
    clock = RecordingClock(step_cost, late, start)
    wall, sim = student.call("paced_run", clock, TIMESTEP, steps, speed)
    return {"wall": wall, "sim": sim, "calls": clock.calls}


def _bound(inputs: dict) -> float:
    """The error an anchored loop can have: a step, plus one step's cost and one late wake-up."""
    return TIMESTEP + inputs["speed"] * (max(inputs["late"]) + max(inputs["step_cost"]))


def drift_problems(j: Judge) -> None:
    """Fail unless paced_run took each step on the clock, returned what the clock showed and
    kept sim time within a step of speed x wall time (the error an anchored loop can have).

    An invariant of every right loop, not a reference run: the grader's judge and the
    self-check both call it (the self-check on the public clock).
    """
    inp = j.inputs
    speed, steps = inp["speed"], inp["steps"]
    wall = j.array(j.output["wall"], "wall", (steps,))
    sim = j.array(j.output["sim"], "sim", (steps,))
    calls = j.output["calls"]
    if not isinstance(calls, list) or not all(
        isinstance(c, list) and len(c) == 2 and c[0] in ("sleep", "work") for c in calls
    ):
        j.fail("the clock's record of calls came back damaged: leave the clock object alone")
    begin, end, until = replay_clock(inp["step_cost"], inp["late"], inp["start"], calls)
    if len(begin) != steps:
        j.fail(
            "paced_run should take every physics step on the clock it is given: one "
            "clock.work() per step (a loop that computes its times without the clock measures "
            "nothing)"
        )
    if not np.allclose(sim, TIMESTEP * np.arange(1, steps + 1), rtol=0, atol=1e-9):
        j.fail("sim should be the sim time after each step: one timestep more per sample")
    if np.any(wall < end - 1e-9) or np.any(wall > until + 1e-9):
        j.fail(
            "wall should be clock.now() read after each step (before the next one): the "
            "returned wall times are not what the clock showed then"
        )
    # The pacing error when each step began: sim time then against speed x elapsed wall time.
    err = TIMESTEP * np.arange(steps) - speed * (begin - inp["start"])
    bound = _bound(inp)
    ms = (lambda x: f" ({1e3 * x:.1f} ms)") if j.public else (lambda x: "")
    if err.min() < -bound - 1e-12 or err.max() > bound + 1e-12:
        rate = TIMESTEP * steps / (end[-1] - inp["start"])  # sim seconds per wall second
        if abs(rate - 1.0) < 0.1 * abs(speed - 1.0):
            j.fail("the loop runs at speed 1 whatever speed it is given: pace with speed")
        if abs(rate - 1.0 / speed) < 0.1 * abs(speed - 1.0 / speed):
            j.fail("the loop runs at 1 / speed: speed is applied the wrong way round")
    if err.min() < -bound - 1e-12:
        j.fail(
            f"sim time falls behind speed x wall time{ms(-err.min())} and does not catch up: "
            f"each sleep's lateness adds up (sleep against the anchors, not per step)"
        )
    if err.max() > bound + 1e-12:
        j.fail(
            f"sim time runs ahead of speed x wall time{ms(err.max())}: before each step, sleep "
            f"until wall time has caught up"
        )


def _no_drift(j: Judge, expected: dict) -> None:
    """The public comparison: the invariant itself (any right loop, whatever its sleeps)."""
    drift_problems(j)


EX.check(
    "no_drift",
    3,
    run_on_clock,
    "paced_run takes each step on the clock and keeps sim time within a step of speed x wall.",
    compare=_no_drift,
)


# ------------------------------------------------------------------ written answers

EX.written("q1", "Where does the error between data.time and wall time come from, in each mode?")
