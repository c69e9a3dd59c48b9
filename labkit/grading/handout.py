"""The handed-out exercise: the grader's own copy of its check and answer cells.

The grader never trusts a submission's check cells: it finds them by the
cell ids generation wrote and puts back the handout's source
(:mod:`labkit.grading.grader`). The Chinese exercise (``exercises/zh/``) is
generated with the English exercise's code cells and ids, so a Chinese hand-in
matches the same handout (and ``exercises/zh/`` can serve as the handout too).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import nbformat

from labkit.grading.generate import role, untouched
from labkit.grading.registry import GradingError


@dataclass(frozen=True)
class Handout:
    """The grader's own copy of an exercise's check and answer cells (by cell id).

    Attributes
    ----------
    exercise
        ``exNN``.
    checks
        Check-cell id -> its source as handed out.
    answers
        Answer-cell id -> the question name.
    """

    exercise: str
    checks: dict[str, str]
    answers: dict[str, str]

    @classmethod
    def from_notebook(cls, nb: nbformat.NotebookNode, exercise: str) -> Handout:
        """Read the marked cells of a generated exercise."""
        checks = {c["id"]: c.source for c in nb.cells if role(c) == "check"}
        answers = {c["id"]: c.metadata["labkit"]["answer"] for c in nb.cells if role(c) == "answer"}
        return cls(exercise, checks, answers)


def default_exercises_dir() -> Path:
    """``exercises/`` of the labkit checkout, else the copy an installed wheel carries."""
    package = Path(__file__).resolve().parents[1]
    checkout = package.parent / "exercises"
    return checkout if checkout.is_dir() else package / "_exercises"


def find_handout(exercise: str, exercises_dir: str | Path | None = None) -> Handout:
    """The handed-out exercise ``exNN`` from ``exercises_dir`` (a generated, unedited file).

    Raises
    ------
    GradingError
        When no generated exercise for ``exercise`` is there.
    """
    folder = Path(exercises_dir) if exercises_dir else default_exercises_dir()
    for path in sorted(folder.glob(f"{exercise}_*.ipynb")):
        if untouched(path):
            return Handout.from_notebook(nbformat.read(path, as_version=4), exercise)
    raise GradingError(
        f"{folder}: no generated exercise for {exercise} (an unedited {exercise}_*.ipynb); "
        f"run `python -m labkit.grading generate` or pass --exercises DIR"
    )
