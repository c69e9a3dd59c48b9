"""Checks of exercise 9: pacing a loop to wall time (chapter-end exercise 1, S2.4) (5 points).

Wall time is made deterministic: the loop runs on a
:class:`labkit.sim.pacing.SimulatedClock`
whose physics steps cost drawn wall time and whose sleeps wake drawn amounts
late, so the pacing error is a property of the student's pacing rule alone.
The probe hands the student's loop a clock that also notes every call the
loop makes (each ``sleep`` and ``work``); the judge replays those calls on
its own clock with the same costs, so it knows when each step really began
and what the clock showed, and judges that, not the returned arrays alone.

| check | points | what |
|---|---|---|
| ``ex09.sleep`` | 2 | ``pacing_sleep`` = the anchored rule on hidden states |
| ``ex09.no_drift`` | 3 | ``paced_run`` on a hidden clock: one ``work`` per step, the \
returned times are the clock's, the error stays bounded, no drift |

Hidden draws use speeds other than 1 (0.25, 0.5, 2, 4 for the rule; 0.5, 2 for
the loop), anchors and a clock start away from zero, and loop states both ahead
of and behind wall time, so ignoring ``speed`` or the anchors shows on every draw.
"""

from __future__ import annotations

import numpy as np

from labkit.grading.judge import Judge
from labkit.grading.probe import Student
from labkit.grading.registry import Exercise
from labkit.sim.pacing import SimulatedClock

EX = Exercise("ex09", "Pacing a loop: sim time vs wall time")

TIMESTEP = 0.002


def reference_sleep(
    sim: float, sim_anchor: float, wall: float, wall_anchor: float, speed: float
) -> float:
    """Sleep until wall time has caught up with sim time (from the anchors, at ``speed``)."""
    return max(0.0, (sim - sim_anchor) / speed - (wall - wall_anchor))


# ------------------------------------------------------------------ 1. the rule


def draw_states(rng: np.random.Generator) -> dict:
    """Loop states ahead of and behind wall time, at speeds other than 1, anchors away from 0."""
    cases = []
    for i in range(8):
        speed = float(rng.choice([0.25, 0.5, 2.0, 4.0]))
        sim_anchor, wall_anchor = float(rng.uniform(1, 5)), float(rng.uniform(10, 100))
        sim = sim_anchor + float(rng.uniform(0.2, 2))
        # Even cases ahead of wall time (a sleep is due), odd ones behind (sleep 0).
        lag = float(rng.uniform(0.005, 0.05)) * (1 if i % 2 else -1)
        cases.append(
            [sim, sim_anchor, wall_anchor + (sim - sim_anchor) / speed + lag, wall_anchor, speed]
        )
    order = rng.permutation(len(cases))
    return {"cases": [cases[i] for i in order]}


@EX.probe(draw_states)
def sleep_at(student: Student, cases: list) -> list:
    """``pacing_sleep(sim, sim_anchor, wall, wall_anchor, speed)`` for each case."""
    f = student.function("pacing_sleep")
    return [f(*c) for c in cases]


def _sleep_diagnosis(cases: list, got: np.ndarray) -> str:
    """What the wrong sleeps are, named by the rule they match (no formula, no number)."""

    def rule(f) -> np.ndarray:
        return np.array([max(0.0, f(*c)) for c in cases])

    wrong = {
        "pacing_sleep ignores speed: at a speed other than 1 it sleeps as if the speed were 1": (
            lambda s, sa, w, wa, v: (s - sa) - (w - wa)
        ),
        "pacing_sleep applies speed the wrong way round: at speed 2 sim time runs twice as fast "
        "as wall time, so a sim interval takes half as long in wall time": (
            lambda s, sa, w, wa, v: (s - sa) * v - (w - wa)
        ),
        "pacing_sleep should measure both times from their anchors (sim_anchor, wall_anchor), "
        "not from zero": lambda s, sa, w, wa, v: s / v - w,
    }
    for message, f in wrong.items():
        if np.allclose(got, rule(f), rtol=1e-9, atol=1e-12):
            return message
    want = np.array([reference_sleep(*c) for c in cases])
    behind = want == 0
    if np.allclose(got[behind], 0.0, atol=1e-12):
        return "pacing_sleep is wrong when the loop is ahead of wall time (a sleep is due)"
    if np.allclose(got[~behind], want[~behind], rtol=1e-9, atol=1e-12):
        return "pacing_sleep should be 0 when the loop is behind wall time"
    return "pacing_sleep is wrong both when the loop is ahead of and behind wall time"


@EX.check("sleep", points=2, probe=sleep_at)
def sleep(j: Judge) -> None:
    """pacing_sleep: how long until wall time catches up with sim time, never negative."""
    cases = j.inputs["cases"]
    outs = j.items(j.output, len(cases), "the cases")
    got = np.array([float(j.array(g, "pacing_sleep", ())) for g in outs])
    if np.any(got < 0):
        j.fail("pacing_sleep returned a negative time: when the loop is behind, sleep 0")
    want = np.array([reference_sleep(*c) for c in cases])
    if not np.allclose(got, want, rtol=1e-9, atol=1e-12):
        j.fail(_sleep_diagnosis(cases, got))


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


def draw_clock(rng: np.random.Generator) -> dict:
    """A clock (step costs, sleep lateness, start time), a speed other than 1, a length."""
    return {
        "step_cost": rng.uniform(0.0001, 0.0006, 7).round(6).tolist(),
        "late": rng.uniform(0.00005, 0.0008, 5).round(6).tolist(),
        "start": round(float(rng.uniform(10.0, 1000.0)), 3),
        "speed": float(rng.choice([0.5, 2.0])),
        "steps": int(rng.integers(1500, 2500)),
    }


@EX.probe(draw_clock)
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


@EX.check("no_drift", points=3, probe=run_on_clock)
def no_drift(j: Judge) -> None:
    """paced_run takes each step on the clock and keeps sim time within a step of speed x wall."""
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


EX.written(
    "q1",
    "Where does the error between data.time and wall time come from, in each mode?",
    "Paused: sim stops, wall runs on; on resume the loop re-anchors instead of catching up. "
    "Single step: sim jumps by n * timestep per command, independent of wall time. Real time: "
    "the step's own compute time, sleeps that wake late (scheduler granularity), the snapshot "
    "being published only every render period, and descheduling / the GIL on a shared CPU; with "
    "anchored pacing this error stays bounded (a few ms), with per-step sleeps it accumulates "
    "(drift). Full marks: the three modes and at least two real-time sources, and bounded vs "
    "accumulating.",
)
