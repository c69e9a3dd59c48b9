"""Exercise 1, public part: planner comparison on the cart-pole swing-up (6 points).

One probe runs the student's ``compare`` harness on three planners (iLQG,
predictive sampling and MPPI, with given settings, seed and start); a second
calls ``roughness`` on control sequences, a third ``flicker`` on pairs of
successive plans.

| check | points | probe | what |
|---|---|---|---|
| ``ex01.curves`` | 3 | ``compare_at`` | each cost curve = the grader's run (plan costs) |
| ``ex01.plan`` | 1 | ``compare_at`` | each final plan = the grader's |
| ``ex01.roughness`` | 1 | ``roughness_at`` | RMS of the step-to-step change |
| ``ex01.flicker`` | 1 | ``flicker_at`` | RMS of the change between successive plans |

The self-checks compare the student's results on the public inputs with the
worked solution's (``ex01.json``, written by ``python -m labkit.grading
generate``); the grade comes from hidden inputs, judged by the instructor's
part (``labkit_instructor.checks.ex01``). The planning times are recorded
for the notebook's printout and checked by nothing: a wall time cannot be
verified, so no point depends on it.
"""

from __future__ import annotations

import numpy as np

from labkit.grading.judge import Judge, each
from labkit.grading.probe import Student
from labkit.grading.registry import Exercise

EX = Exercise("ex01", "Planner comparison on the cart-pole swing-up", split=True)

#: Kept small so the probe and the grader's rerun take a few seconds each.
ITERATIONS = 4
HORIZON = 1.0
TASK = "cartpole-swingup"


# ------------------------------------------------------------------ 1. the harness


@EX.probe(timeout=180)
def compare_at(student: Student, configs: dict, x0: list, seed: int) -> dict:
    """``compare(configs, x0, ITERATIONS, seed, HORIZON)``."""
    configs = {k: (name, dict(s)) for k, (name, s) in configs.items()}
    out = student.call("compare", configs, np.array(x0), ITERATIONS, seed, HORIZON)
    return {label: out[label] for label in configs} if isinstance(out, dict) else out


def runs(j: Judge, expected: dict | None = None):
    """``(label, run)`` of each config in the student's ``compare`` result, checked for form.

    ``expected`` (the worked solution's result) is passed through beside each
    run when given: ``(label, run, expected[label])``.
    """
    if not isinstance(j.output, dict):
        j.fail("compare should return a dict: label -> run_planner's dict")
    for label in j.inputs["configs"]:
        got = j.output.get(label)
        if not isinstance(got, dict) or not {"costs", "plan"} <= set(got):
            j.fail(f"compare(...)[{label!r}] should be a dict with costs, times and plan")
        yield (label, got) if expected is None else (label, got, expected[label])


def _curves(j: Judge, expected: dict) -> None:
    for label, got, want in runs(j, expected):
        c = j.array(got["costs"], f"{label} costs", (ITERATIONS + 1,))
        j.close(f"{label} costs", c, want["costs"], rtol=1e-6, atol=1e-9)


def _plan(j: Judge, expected: dict) -> None:
    for label, got, want in runs(j, expected):
        j.close(f"{label} plan", got["plan"], want["plan"], rtol=1e-6, atol=1e-8)


EX.check(
    "curves",
    3,
    compare_at,
    "Every cost curve equals the grader's run of the same planner, settings and seed.",
    compare=_curves,
)
EX.check(
    "plan",
    1,
    compare_at,
    "Every final plan equals the grader's (same planner, settings and seed).",
    compare=_plan,
)


# ------------------------------------------------------------------ 2. roughness


@EX.probe()
def roughness_at(student: Student, sequences: list) -> list:
    """``roughness(u)`` of each sequence."""
    f = student.function("roughness")
    return [f(np.array(u)) for u in sequences]


EX.check(
    "roughness",
    1,
    roughness_at,
    "roughness(u) is the RMS of the step-to-step change (row norm for several controls).",
    compare=each("roughness of sequence", rtol=1e-9, atol=1e-12),
)


# ------------------------------------------------------------------ 3. flicker


@EX.probe()
def flicker_at(student: Student, pairs: list) -> list:
    """``flicker(before, after)`` of each pair."""
    f = student.function("flicker")
    return [f(np.array(p["before"]), np.array(p["after"])) for p in pairs]


EX.check(
    "flicker",
    1,
    flicker_at,
    "flicker(before, after) = sqrt(mean over re-plans k and window steps w of "
    "|after[k, w] - before[k, w]|^2).",
    compare=each("flicker of pair", rtol=1e-9, atol=1e-12),
)


# ------------------------------------------------------------------ written answers

EX.written(
    "q1",
    "In closed loop, why do the sampling planners' successive plans flicker more than iLQG's, "
    "and what do 128 samples and lambda = 0.01 change?",
)
