"""Exercise 6, public part: the Levenberg-Marquardt damping sweep (6 points).

| check | points | probe | what |
|---|---|---|---|
| ``ex06.lm_step`` | 3 | ``step_at`` | the LM step = labkit's (``diag(J^T J)`` scaling) |
| ``ex06.sweep`` | 2 | ``sweep_at`` | per damping: iterations, final error, largest joint speed |
| ``ex06.trend`` | 1 | ``sweep_at`` | the rows' trend across the dampings = the grader's |

The sweep's probe runs the student's ``sweep`` with labkit's LM step
(:func:`labkit.controllers.iterative_ik.lm_step`, the library's) in place of
the notebook's ``lm_step`` (restored afterwards), so the two sweep checks
judge the loop and a wrong step costs ``lm_step`` alone.

The self-checks compare with the worked solution's results on the notebook's
own inputs (``ex06.json``), row by row as the grader does (:func:`rows_agree`,
:func:`trend_agrees`); the grade comes from hidden inputs, judged by
``labkit_instructor.checks.ex06`` against labkit's own solver.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np

from labkit.grading.judge import Judge
from labkit.grading.probe import Student
from labkit.grading.registry import Exercise

EX = Exercise("ex06", "The Levenberg-Marquardt damping sweep", split=True)

#: The exercise's constants, restated so that a student's edits cannot move them.
LAMS = [1e-6, 1e-5, 1e-4, 1e-3, 1e-2, 1e-1, 1.0]
TOL, DT, MAX_ITERS, FLOOR = 1e-6, 0.01, 80, 1e-9


def library_step(J: np.ndarray, e: np.ndarray, lam: float) -> np.ndarray:
    """labkit's LM step (the library's, which the sweep's probe runs in the student's loop)."""
    from labkit.controllers.iterative_ik import lm_step

    return lm_step(J, e, lam, FLOOR)


# ------------------------------------------------------------------ 1. the step


@EX.probe()
def step_at(student: Student, problems: list) -> list:
    """``lm_step(J, e, lam)`` on each problem."""
    f = student.function("lm_step")
    return [f(np.array(p["J"]), np.array(p["e"]), p["lam"]) for p in problems]


def _lm_step(j: Judge, expected: list) -> None:
    probs = j.inputs["problems"]
    outs = j.items(j.output, len(probs), "the steps")
    for p, got, want in zip(probs, outs, expected, strict=True):
        want = np.asarray(want, float)
        j.close(f"lm_step at lam = {p['lam']:.3g}", got, want, 1e-5, 1e-9 * np.abs(want).max())


EX.check(
    "lm_step",
    3,
    step_at,
    "lm_step solves (J^T J + lam diag(J^T J)) dq = J^T e.",
    compare=_lm_step,
)


# ------------------------------------------------------------------ 2. the sweep


@contextmanager
def _library_step(student: Student) -> Iterator[None]:
    """labkit's LM step in place of the notebook's ``lm_step`` while the sweep runs."""
    g = getattr(student.function("lm_ik"), "__globals__", None)
    if g is None or "lm_step" not in g:  # a loop that does not call lm_step: its own step
        yield
        return
    theirs = g["lm_step"]
    g["lm_step"] = lambda J, e, lam: library_step(np.asarray(J, float), np.asarray(e, float), lam)
    try:
        yield
    finally:
        g["lm_step"] = theirs


@EX.probe()
def sweep_at(student: Student, q0: list, target_pos: list, target_quat: list) -> list:
    """``sweep(LAMS, q0, target_pos, target_quat, MAX_ITERS)`` with labkit's ``lm_step``."""
    with _library_step(student):
        return student.call(
            "sweep",
            list(LAMS),
            np.array(q0),
            np.array(target_pos),
            np.array(target_quat),
            MAX_ITERS,
        )


def rows_of(j: Judge) -> list[dict]:
    """The student's rows, checked for form (one dict per damping)."""
    rows = j.items(j.output, len(LAMS), "sweep's rows (one per damping)")
    for r in rows:
        if not isinstance(r, dict) or not {"iterations", "error", "max_speed"} <= set(r):
            j.fail("each row should be a dict with iterations, error and max_speed")
        for k in ("error", "max_speed"):
            j.array(r[k], k, ())
    return rows


def rows_agree(j: Judge, rows: list[dict], ref: list[dict]) -> None:
    """Each row agrees with the reference row (iterations, final error, largest speed)."""
    for lam, r, w in zip(LAMS, rows, ref, strict=True):
        where = f"at lam = {lam:.0e}"
        if (r["iterations"] is None) != (w["iterations"] is None):
            j.fail(
                f"{where} the run should {'not ' if w['iterations'] is None else ''}converge "
                f"(|e| < {TOL:g}) within {MAX_ITERS} iterations"
            )
        if w["iterations"] is not None and int(r["iterations"]) != w["iterations"]:
            off = int(r["iterations"]) - w["iterations"]
            how = f"one {'too many' if off > 0 else 'too few'}" if abs(off) == 1 else "off"
            j.fail(
                f"{where} iterations is {how}: count the steps taken until |e| < {TOL:g} "
                f"(0 if the start already is)"
            )
        if w["iterations"] is None:
            j.close(f"the final error {where}", r["error"], w["error"], rtol=1e-3, atol=1e-9)
        elif not float(r["error"]) < TOL:
            j.fail(f"{where} the final error should be below the tolerance {TOL:g}")
        j.close(
            f"max_speed {where} (rad/s: step / DT)",
            r["max_speed"],
            w["max_speed"],
            rtol=1e-3,
            atol=1e-9,
        )


def trend_agrees(j: Judge, rows: list[dict], ref: list[dict]) -> None:
    """Across the dampings, speeds and iterations rise and fall where the reference's do."""

    def its(rs):
        return np.array(
            [MAX_ITERS + 1 if r["iterations"] is None else r["iterations"] for r in rs], float
        )

    for what, got, want in (
        ("the largest joint speed", [r["max_speed"] for r in rows], [r["max_speed"] for r in ref]),
        ("the iterations", its(rows), its(ref)),
    ):
        dg, dw = np.diff(np.log(np.maximum(got, 1e-12))), np.diff(np.log(np.maximum(want, 1e-12)))
        clear = np.abs(dw) > 0.05  # changes the reference shows clearly
        bad = np.flatnonzero(clear & (np.sign(dg) != np.sign(dw)))
        if len(bad):
            i = int(bad[0])
            j.fail(
                f"{what} should {'rise' if dw[i] > 0 else 'fall'} from lam = {LAMS[i]:.0e} "
                f"to {LAMS[i + 1]:.0e}"
            )


EX.check(
    "sweep",
    2,
    sweep_at,
    "Each row agrees with labkit's fixed-damping LM from the same start on the same target.",
    compare=lambda j, expected: rows_agree(j, rows_of(j), expected),
)
EX.check(
    "trend",
    1,
    sweep_at,
    "Across the dampings, speeds, errors and iterations rise and fall where the grader's do.",
    compare=lambda j, expected: trend_agrees(j, rows_of(j), expected),
)


# ------------------------------------------------------------------ written answers

EX.written(
    "q1",
    "Where is the best fixed damping, and why? Does it move for a target far from singularities?",
)
EX.written("q2", "What is the core advantage of adaptive damping (LM) over fixed damping (diffIK)?")
