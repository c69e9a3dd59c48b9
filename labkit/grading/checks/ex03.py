"""Exercise 3 (S2.3), public part: constrained (mink) versus unconstrained IK (8 points).

Three probes run the student's two IK loops; three checks judge them.

| check | points | probe | what |
|---|---|---|---|
| ``ex03.within_limits`` | 3 | ``near_mink`` | mink stays in the ranges on the grader's mink path |
| ``ex03.unconstrained`` | 2 | ``near_dls`` | the DLS run = the grader's, no clip; it leaves them |
| ``ex03.velocity`` | 3 | ``speed_limited`` | speeds within 100 % / 50 %; the grader's path |

The self-checks compare the student's paths on the notebook's own cases with
the worked solution's (``ex03.json``): a mink path to 1e-3 rad (any exact QP
solver gives it: the right answers differ only by the solver's rounding), the
DLS path to 1e-4. The grade comes from hidden targets beyond the joint
ranges, judged by ``labkit_instructor.checks.ex03``.
"""

from __future__ import annotations

from labkit.grading.checks.ik_cases import ik_args, paths
from labkit.grading.judge import Judge
from labkit.grading.probe import Student
from labkit.grading.registry import Exercise

EX = Exercise(
    "ex03", "Constrained (mink) versus unconstrained IK near the joint limits", split=True
)

#: The exercise's constants, restated here so that a student's edits cannot move them.
DT = 0.01  # control period [s]
STEPS = 150  # 1.5 s (the public runs)
SCALES = (1.0, 0.5)  # velocity limits: 100 % and 50 % of the datasheet speeds
SAME_PATH = 1e-3  # rad: any exact QP solver gives the grader's mink run to this


# ------------------------------------------------------------------ 1.-2. near the limits


@EX.probe(timeout=300)
def near_mink(student: Student, cases: list, steps: int) -> list:
    """``constrained_ik`` (no speed limit) on each case."""
    f = student.function("constrained_ik")
    return [f(*ik_args(c, steps)) for c in cases]


@EX.probe(timeout=300)
def near_dls(student: Student, cases: list, steps: int) -> list:
    """``unconstrained_ik`` on each case (the same cases as ``near_mink``)."""
    f = student.function("unconstrained_ik")
    return [f(*ik_args(c, steps)) for c in cases]


EX.check(
    "within_limits",
    3,
    near_mink,
    "constrained_ik never leaves the joint ranges (either end) and is the grader's mink run.",
    compare=paths("constrained_ik", atol=SAME_PATH),
)
EX.check(
    "unconstrained",
    2,
    near_dls,
    "unconstrained_ik is the DLS loop (gain 0.5, damping 1e-4, no clip) and leaves the ranges.",
    compare=paths("unconstrained_ik", atol=1e-4, rtol=1e-4),
)


# ------------------------------------------------------------------ 3. the velocity limit


@EX.probe(timeout=300)
def speed_limited(student: Student, cases: list, steps: int) -> list:
    """``constrained_ik(..., velocity_scale=s)`` for s = 1 and 0.5 (one case)."""
    f = student.function("constrained_ik")
    return [f(*ik_args(cases[0], steps), velocity_scale=s) for s in SCALES]


def _velocity(j: Judge, expected: list) -> None:
    runs = j.items(j.output, len(SCALES), "the probe")
    for s, qs, want in zip(SCALES, runs, expected, strict=True):
        j.close(f"constrained_ik(..., velocity_scale={s:g})'s path", qs, want, 0.0, SAME_PATH)


EX.check(
    "velocity",
    3,
    speed_limited,
    "Joint speeds stay within 100 % and 50 % of the datasheet, and each run is the grader's "
    "mink run with that VelocityLimit.",
    compare=_velocity,
)


# ------------------------------------------------------------------ written answers

EX.written(
    "q1", "Why can the closed-form DLS step not respect a joint limit, and what does mink add?"
)
EX.written(
    "q2", "How much slower is tracking at 50 % of the joint speeds, and why exactly that much?"
)
