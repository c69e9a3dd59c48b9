"""Grading: checks that instructors can trust, self-checks for students, the grader.

A *check* is a **probe** and a **judge** (see ``docs/grading.md``):

* the probe runs in the student's kernel and only calls the student's own
  functions on inputs the grader sends, returning plain data as JSON;
* the judge runs in the grader's process, computes its own references and
  gives points that come from the grader's registry only.

An exercise's checks live in ``labkit.grading.checks.exNN``::

    EX = Exercise("ex05", "iLQG from scratch")

    @EX.probe(draw_states)                       # inputs drawn at grading time
    def linearize_at(student, points):
        return [student.call("linearize", np.array(x), np.array(u)) for x, u in points]

    @EX.check("linearize", points=2, probe=linearize_at)
    def linearize(j: Judge) -> None:
        ...  # j.inputs, j.output, j.close(...), j.fail(...)

Students run ``self_check("ex05.linearize")`` (public inputs, in their
notebook); instructors run ``labkit grade SUBMISSIONS/ --csv grades.csv``
(hidden inputs, judged in the grader) and regenerate the handed-out
notebooks with ``python -m labkit.grading generate``.
"""

from labkit.grading.judge import CheckResult, Judge
from labkit.grading.probe import ProbeError, Student
from labkit.grading.registry import (
    Check,
    CheckFailed,
    Exercise,
    GradingError,
    Probe,
    Written,
    exercise_id_from_path,
    exercises,
    get_check,
    get_exercise,
)
from labkit.grading.selfcheck import SelfCheckFailed, self_check

__all__ = [
    "Check",
    "CheckFailed",
    "CheckResult",
    "Exercise",
    "GradingError",
    "Judge",
    "Probe",
    "ProbeError",
    "SelfCheckFailed",
    "Student",
    "Written",
    "exercise_id_from_path",
    "exercises",
    "get_check",
    "get_exercise",
    "self_check",
]
