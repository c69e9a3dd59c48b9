"""Exercise 8 (S2.12), public part: mink with the elbow ``joint4`` tightened to [-1, 1] (9 points).

Four probes call the student's functions; four checks judge what comes back.

| check | points | probe | what |
|---|---|---|---|
| ``ex08.tightened`` | 2 | ``ranges`` | joint4 (by name) in [-1, -0.0698], no other joint changed |
| ``ex08.respects_limit`` | 3 | ``bent_mink`` | mink keeps joint4 >= -1: the grader's mink run |
| ``ex08.unconstrained_violates`` | 2 | ``bent_dls`` | the DLS run = the grader's; past -1 |
| ``ex08.velocity`` | 2 | ``capped`` | ``max_speed=0.5``: every joint <= 0.5 rad/s; grader's run |

The chapter writes ``model.jnt_range[4]``: 0-based, that row is ``joint5``. Joints are named
here. ``joint4``'s own range is [-3.07, -0.07] rad, so "limited to [-1, 1]" keeps the
intersection [-1, -0.0698]: the upper bound 1 would loosen it.

The self-checks compare the student's results on the notebook's own cases (the public
inputs) with the worked solution's (``ex08.json``): the mink paths to the 1e-3 rad any exact
QP solver reaches, the DLS path to 1e-4. The grade comes from hidden targets, judged by
``labkit_instructor.checks.ex08`` against the grader's own tightened model, mink runs and
DLS run, whose messages also name the usual slips (the 0-based row, the loosened bound, the
clipped DLS loop, limits built but not passed).
"""

from __future__ import annotations

import labkit.models
from labkit.grading.checks.ik_cases import ik_args, paths
from labkit.grading.judge import whole
from labkit.grading.probe import Student
from labkit.grading.registry import Exercise

EX = Exercise("ex08", "mink with a tightened joint4 limit against unconstrained IK", split=True)

#: The exercise's constants, restated here so that a student's edits cannot move them.
LIMIT = (-1.0, 1.0)
DT, STEPS = 0.01, 150
JOINT4 = 3  # index of joint4 in the arm's joint order joint1..joint7
MAX_SPEED = 0.5  # rad/s, every joint: the chapter's VelocityLimit question
SAME_PATH = 1e-3  # rad: any exact QP solver gives the grader's mink run to this


# ------------------------------------------------------------------ 1. the model


@EX.probe()
def ranges(student: Student) -> list:
    """``tighten_joint4(model)`` on a fresh copy of labkit's Panda: its ``jnt_range``."""
    model = labkit.models.load("panda")
    out = student.call("tighten_joint4", model)
    return (out if out is not None else model).jnt_range.copy()


EX.check(
    "tightened",
    2,
    ranges,
    "joint4, found by name, gets the range [-1, -0.0698]; every other joint keeps its own.",
    compare=whole("jnt_range", rtol=0.0, atol=1e-9),
)


# ------------------------------------------------------------------ 2. the two solves


@EX.probe(timeout=300)
def bent_mink(student: Student, cases: list, steps: int) -> list:
    """``limited_ik`` (no speed limit) on each case."""
    f = student.function("limited_ik")
    return [f(*ik_args(c, steps)) for c in cases]


@EX.probe(timeout=300)
def bent_dls(student: Student, cases: list, steps: int) -> list:
    """``unconstrained_ik`` on each case (the same cases as ``bent_mink``)."""
    f = student.function("unconstrained_ik")
    return [f(*ik_args(c, steps)) for c in cases]


EX.check(
    "respects_limit",
    3,
    bent_mink,
    "limited_ik keeps joint4 >= -1 (and every joint in range) and is the grader's mink run on "
    "the tightened model.",
    compare=paths("limited_ik", atol=SAME_PATH, item="target"),
)
EX.check(
    "unconstrained_violates",
    2,
    bent_dls,
    "unconstrained_ik is the DLS loop (gain 0.5, damping 1e-4), and it bends joint4 past -1.",
    compare=paths("unconstrained_ik", atol=1e-4, rtol=1e-4, item="target"),
)


# ------------------------------------------------------------------ 3. the speed limit


@EX.probe(timeout=300)
def capped(student: Student, cases: list, steps: int) -> list:
    """``limited_ik(..., max_speed=0.5)`` on each case."""
    f = student.function("limited_ik")
    return [f(*ik_args(c, steps), max_speed=MAX_SPEED) for c in cases]


EX.check(
    "velocity",
    2,
    capped,
    "With max_speed=0.5 no joint moves faster than 0.5 rad/s, and the run is the grader's mink "
    "run with that VelocityLimit on every joint.",
    compare=paths("limited_ik(..., max_speed=0.5)", atol=SAME_PATH, item="target"),
)


# ------------------------------------------------------------------ written answers

EX.written("q1", "When the limit is active (joint4 at -1), does the tool error grow? Why?")
EX.written("q2", "How long does one mink solve_ik take here (measured), and is that fast enough?")
EX.written(
    "q3",
    "With the VelocityLimit of 0.5 rad/s on every joint, how does the tracking speed change, "
    "and why by that much?",
)
