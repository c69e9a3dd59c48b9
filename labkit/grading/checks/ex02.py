"""Exercise 2 (S2.2), public part: the singularity of the stretched Panda (8 points).

Two probes call the student's functions; three checks judge what comes back.

| check | points | probe | what |
|---|---|---|---|
| ``ex02.sigma_min`` | 2 | ``sigma_at`` | ``sigma_min(J)`` = smallest singular value |
| ``ex02.dls_step`` | 3 | ``steps_at`` | ``dls_step(J, e, d)`` = ``J^T (J J^T + d I)^-1 e`` |
| ``ex02.table`` | 3 | ``sweep`` | final errors and largest steps = the grader's run |

The self-checks compare the student's results on the public inputs with the
worked solution's (``ex02.json``); the grade comes from hidden inputs (near
the elbow singularity), judged by ``labkit_instructor.checks.ex02``, whose
messages also name the usual slips. Beyond reach, the runs with damping below
1e-3 end chaotically: there the self-check compares what is reproducible (the
largest step at 1e-4 to 5 %, and that it grows below 1e-4), as the grader does.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from labkit.grading.judge import Judge
from labkit.grading.probe import Student
from labkit.grading.registry import Exercise

EX = Exercise(
    "ex02", "Singularity: sigma_min and damped least squares on the stretched Panda", split=True
)

#: The exercise's constants, restated here so that a student's edits cannot move them.
DAMPINGS = (1e-6, 1e-5, 1e-4, 1e-3, 1e-2, 1e-1)  # lambda^2, as mjctrl's and labkit's `damping`
STEPS = 100


# ------------------------------------------------------------------ 1.-2. sigma_min and the step


@EX.probe()
def sigma_at(student: Student, jacobians: list, errors: list) -> list:
    """``sigma_min(J)`` at each configuration."""
    f = student.function("sigma_min")
    return [f(np.array(J)) for J in jacobians]


@EX.probe()
def steps_at(student: Student, jacobians: list, errors: list) -> list:
    """``dls_step(J, e, damping)`` for every damping, at each configuration."""
    f = student.function("dls_step")
    return [
        [f(np.array(J), np.array(e), d) for d in DAMPINGS]
        for J, e in zip(jacobians, errors, strict=True)
    ]


def _sigma_min(j: Judge, expected: list) -> None:
    got = j.array(j.output, "the sigma_min values", (len(expected),))
    j.close("sigma_min(J)", got, expected, rtol=1e-6, atol=1e-10)


def steps_compare(j: Judge, got: list, expected: list, what: str = "dls_step") -> None:
    """Each step of ``got`` (one per damping) = ``expected``'s, named by its damping."""
    got = j.items(got, len(DAMPINGS), "the steps per damping")
    for d, g, want in zip(DAMPINGS, got, expected, strict=True):
        j.close(f"{what} at damping {d:g}", g, want, 1e-5, 1e-9)


def _dls_step(j: Judge, expected: list) -> None:
    steps = j.items(j.output, len(expected), "the steps per configuration")
    for i, (got, want) in enumerate(zip(steps, expected, strict=True)):
        steps_compare(j, got, want, f"dls_step (configuration {i})")


EX.check(
    "sigma_min",
    2,
    sigma_at,
    "sigma_min(J) is the smallest singular value of the 6 x 7 Jacobian.",
    compare=_sigma_min,
)
EX.check(
    "dls_step",
    3,
    steps_at,
    "dls_step(J, e, damping) = J^T (J J^T + damping I)^-1 e for damping 1e-6 ... 1e-1.",
    compare=_dls_step,
)


# ------------------------------------------------------------------ 3. the damping sweep


@EX.probe()
def sweep(student: Student, q_start: list, targets: dict, first: dict) -> dict:
    """``track(q_start, target_pos, target_quat, damping, STEPS)`` for every damping and target,
    and ``dls_step`` at the start (to tell a wrong loop from a wrong step)."""
    f = student.function("track")
    out = {
        name: [f(np.array(q_start), np.array(p), np.array(r), d, STEPS) for d in DAMPINGS]
        for name, (p, r) in targets.items()
    }
    step = student.function("dls_step")
    out["first_steps"] = [step(np.array(first["J"]), np.array(first["e"]), d) for d in DAMPINGS]
    return out


def same(got: float, want: float, rtol: float) -> bool:
    """Whether ``got`` is within ``rtol`` (or 1e-8 absolute) of the reference run."""
    return abs(got - want) <= rtol * abs(want) + 1e-8


def table_problems(j: Judge, run: Callable[[str, float], tuple[float, float]]) -> list[str]:
    """What differs in the student's damping table from ``run(name, damping) -> (err, peak)``.

    On the stretched (reachable) target every run is compared to 0.1 %; beyond
    reach the runs with damping below 1e-3 end chaotically, so there only the
    largest step is compared: to 5 % at 1e-4, and at 1e-5 and 1e-6 it must
    exceed the one at 1e-4 (it explodes). The grader's judge passes its own
    runs, the self-check the worked solution's.
    """
    out = j.output if isinstance(j.output, dict) else {}
    problems = []
    for name in j.inputs["targets"]:
        rows = j.items(out.get(name), len(DAMPINGS), f"the {name} sweep")
        for d, row in zip(DAMPINGS, rows, strict=True):
            err, peak = j.array(row, f"track(..., damping={d:g}) on the {name} target", (2,))
            want_err, want_peak = run(name, d)
            if name == "stretched" or d >= 1e-3:
                if not same(err, want_err, 1e-3):
                    problems.append(f"the final error ({name} target, damping {d:g})")
                if not same(peak, want_peak, 1e-3):
                    problems.append(f"the largest joint step ({name} target, damping {d:g})")
            elif d >= 1e-4:  # beyond reach: the end point is chaotic, the largest step is not
                if not same(peak, want_peak, 0.05):
                    problems.append(f"the largest joint step ({name} target, damping {d:g})")
            elif peak < run(name, 1e-4)[1]:
                problems.append(
                    f"the largest joint step beyond reach at damping {d:g} (far too small: "
                    f"without enough damping the step along the weakest direction explodes)"
                )
    return problems


def table_message(problems: list[str]) -> str:
    """The failure message of a damping table with ``problems`` (the final errors first)."""
    problems = sorted(problems, key=lambda p: not p.startswith("the final error"))
    return (
        f"{problems[0]} differs from the grader's run of the same loop"
        + (f" (and {len(problems) - 1} more)" if len(problems) > 1 else "")
        + ": full steps q <- q + dls_step(J(q), e(q), damping), `steps` of them from q_start; "
        "the largest |dq_i| over steps and joints; the final tool position error"
    )


def _table(j: Judge, expected: dict) -> None:
    problems = table_problems(j, lambda name, d: expected[name][DAMPINGS.index(d)])
    if problems:
        steps_compare(j, j.output.get("first_steps"), expected["first_steps"])
        j.fail(table_message(problems))


EX.check(
    "table",
    3,
    sweep,
    "The damping vs steady-error table: track's final error and largest step = the grader's run.",
    compare=_table,
)


# ------------------------------------------------------------------ written answers

EX.written("q1", "What does the damping term do, mathematically?")
EX.written(
    "q2", "Read your table: which damping would you choose for this arm, and what does it cost?"
)
