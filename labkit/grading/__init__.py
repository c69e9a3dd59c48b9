"""Grading: hidden checks, exercise generation from solutions, and the grader.

* **Checks** live here, not in notebooks: ``labkit.grading.checks.exNN``
  registers functions of a notebook's namespace with their points
  (:func:`register`). A notebook's check cell only *calls* one::

      from labkit.grading import check
      check("ex05.linearize", namespace=globals())

* **Generation**: :func:`generate` turns ``solutions/exNN_*.ipynb`` (with
  ``# BEGIN SOLUTION`` / ``# END SOLUTION`` markers) into the student
  notebooks in ``exercises/``; run ``python -m labkit.grading generate``
  after editing a solution (``--check`` tells whether exercises/ is stale).
* **Grading**: :func:`grade` (``labkit grade PATH [--csv FILE]``) executes
  each submission in a fresh kernel, ignores its check cells, re-applies the
  registered checks and gives points per check.
"""

from labkit.grading.generate import generate, student_notebook
from labkit.grading.grader import (
    NotebookGrade,
    format_table,
    grade,
    grade_notebook,
    write_csv,
)
from labkit.grading.registry import (
    Check,
    CheckFailed,
    CheckResult,
    GradingError,
    Namespace,
    check,
    checks_for,
    exercise_id_from_path,
    exercises,
    get_check,
    register,
    run_check,
    run_checks,
)

__all__ = [
    "Check",
    "CheckFailed",
    "CheckResult",
    "GradingError",
    "Namespace",
    "NotebookGrade",
    "check",
    "checks_for",
    "exercise_id_from_path",
    "exercises",
    "format_table",
    "generate",
    "get_check",
    "grade",
    "grade_notebook",
    "register",
    "run_check",
    "run_checks",
    "student_notebook",
    "write_csv",
]
