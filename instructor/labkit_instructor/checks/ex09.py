"""Exercise 9, hidden part: the drawers, the rule's reference and diagnosis, the rubric.

Hidden draws use speeds other than 1 (0.25, 0.5, 2, 4 for the rule; 0.5, 2 for
the loop), anchors and a clock start away from zero, and loop states both ahead
of and behind wall time, so ignoring ``speed`` or the anchors shows on every draw.
"""

from __future__ import annotations

import numpy as np

from labkit.grading.checks.ex09 import EX, drift_problems, run_on_clock, sleep_at
from labkit.grading.judge import Judge


def reference_sleep(sim, sim_anchor, wall, wall_anchor, speed) -> float:
    """Sleep until wall time has caught up with sim time (from the anchors, at ``speed``)."""
    return max(0.0, (sim - sim_anchor) / speed - (wall - wall_anchor))


# ------------------------------------------------------------------ 1. the rule


@EX.draw(sleep_at)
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


@EX.judge("sleep")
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


@EX.draw(run_on_clock)
def draw_clock(rng: np.random.Generator) -> dict:
    """A clock (step costs, sleep lateness, start time), a speed other than 1, a length."""
    return {
        "step_cost": rng.uniform(0.0001, 0.0006, 7).round(6).tolist(),
        "late": rng.uniform(0.00005, 0.0008, 5).round(6).tolist(),
        "start": round(float(rng.uniform(10.0, 1000.0)), 3),
        "speed": float(rng.choice([0.5, 2.0])),
        "steps": int(rng.integers(1500, 2500)),
    }


@EX.judge("no_drift")
def no_drift(j: Judge) -> None:
    """paced_run takes each step on the clock and keeps sim time within a step of speed x wall."""
    drift_problems(j)


# ------------------------------------------------------------------ rubric

EX.rubric(
    "q1",
    "Paused: sim stops, wall runs on; on resume the loop re-anchors instead of catching up. "
    "Single step: sim jumps by n * timestep per command, independent of wall time. Real time: "
    "the step's own compute time, sleeps that wake late (scheduler granularity), the snapshot "
    "being published only every render period, and descheduling / the GIL on a shared CPU; with "
    "anchored pacing this error stays bounded (a few ms), with per-step sleeps it accumulates "
    "(drift). Full marks: the three modes and at least two real-time sources, and bounded vs "
    "accumulating.",
)
