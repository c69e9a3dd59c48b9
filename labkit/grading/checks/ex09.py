"""Checks of exercise 9: pacing a loop to wall time (chapter-end exercise 1, S2.4) (5 points).

Wall time is made deterministic: the loop runs on a
:class:`labkit.sim.pacing.SimulatedClock`
whose physics steps cost drawn wall time and whose sleeps wake drawn amounts
late, so the pacing error is a property of the student's pacing rule alone.

| check | points | what |
|---|---|---|
| ``ex09.sleep`` | 2 | ``pacing_sleep`` = the anchored rule on hidden states |
| ``ex09.no_drift`` | 3 | ``paced_run`` on a hidden clock: the error stays bounded, no drift |
"""

from __future__ import annotations

import numpy as np

from labkit.grading.judge import Judge
from labkit.grading.probe import Student
from labkit.grading.registry import Exercise
from labkit.sim.pacing import SimulatedClock

EX = Exercise("ex09", "Pacing a loop: sim time vs wall time")


def reference_sleep(sim, sim_anchor, wall, wall_anchor, speed) -> float:
    """Sleep until wall time has caught up with sim time (from the anchors, at ``speed``)."""
    return max(0.0, (sim - sim_anchor) / speed - (wall - wall_anchor))


def draw_states(rng: np.random.Generator) -> dict:
    """Loop states ahead of and behind wall time, at several speeds."""
    cases = []
    for _ in range(8):
        speed = float(rng.choice([0.25, 0.5, 1.0, 2.0]))
        sim_anchor, wall_anchor = float(rng.uniform(0, 5)), float(rng.uniform(0, 100))
        sim = sim_anchor + float(rng.uniform(0, 2))
        wall = wall_anchor + (sim - sim_anchor) / speed + float(rng.uniform(-0.05, 0.05))
        cases.append([sim, sim_anchor, wall, wall_anchor, speed])
    return {"cases": cases}


@EX.probe(draw_states)
def sleep_at(student: Student, cases: list) -> list:
    """``pacing_sleep(sim, sim_anchor, wall, wall_anchor, speed)`` for each case."""
    f = student.function("pacing_sleep")
    return [f(*c) for c in cases]


@EX.check("sleep", points=2, probe=sleep_at)
def sleep(j: Judge) -> None:
    """pacing_sleep: how long until wall time catches up with sim time, never negative."""
    outs = j.items(j.output, len(j.inputs["cases"]), "the cases")
    for c, got in zip(j.inputs["cases"], outs, strict=True):
        want = reference_sleep(*c)
        got = float(j.array(got, "pacing_sleep", ()))
        if got < 0:
            j.fail("pacing_sleep returned a negative time: when the loop is behind, sleep 0")
        if not np.isclose(got, want, rtol=1e-9, atol=1e-12):
            j.fail(
                "pacing_sleep should measure from the anchors: (sim - sim_anchor) / speed - "
                "(wall - wall_anchor), not from the last step"
            )


def draw_clock(rng: np.random.Generator) -> dict:
    """A clock with drawn step costs and sleep lateness, a speed and a length."""
    return {
        "step_cost": rng.uniform(0.0001, 0.0006, 7).round(6).tolist(),
        "late": rng.uniform(0.00005, 0.0008, 5).round(6).tolist(),
        "speed": float(rng.choice([0.5, 1.0])),
        "steps": int(rng.integers(1500, 2500)),
    }


TIMESTEP = 0.002


@EX.probe(draw_clock)
def run_on_clock(student: Student, step_cost: list, late: list, speed: float, steps: int) -> dict:
    """``paced_run(clock, TIMESTEP, steps, speed)`` on a simulated clock."""
    clock = SimulatedClock(step_cost, late)
    wall, sim = student.call("paced_run", clock, TIMESTEP, steps, speed)
    return {"wall": wall, "sim": sim}


@EX.check("no_drift", points=3, probe=run_on_clock)
def no_drift(j: Judge) -> None:
    """paced_run keeps sim time within a step of speed x wall time, with no drift."""
    speed, steps = j.inputs["speed"], j.inputs["steps"]
    wall = j.array(j.output["wall"], "wall", (steps,))
    sim = j.array(j.output["sim"], "sim", (steps,))
    if not np.allclose(np.diff(sim), TIMESTEP, atol=1e-12):
        j.fail("sim should advance by one timestep per sample (record after each step)")
    err = sim - sim[0] - speed * (wall - wall[0])
    bound = TIMESTEP + speed * (max(j.inputs["late"]) + max(j.inputs["step_cost"]))
    if err.min() < -bound - 1e-12:
        j.fail(
            f"sim time falls behind wall time by {-err.min() * 1e3:.1f} ms and does not catch "
            f"up: each sleep's lateness adds up (sleep against the anchors, not per step)"
        )
    if err.max() > bound + 1e-12:
        j.fail(f"sim time runs {err.max() * 1e3:.1f} ms ahead of wall time: sleep before each step")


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
