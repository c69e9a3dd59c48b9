"""Export the exercises as an nbgrader course: ``python -m labkit.grading export-nbgrader DIR``.

For instructors who already run nbgrader. Each ``solutions/exNN_name.ipynb``
becomes ``DIR/source/exNN/exNN_name.ipynb`` with nbgrader's cell metadata:

* code cells with ``# BEGIN SOLUTION`` blocks become *autograded answer* cells
  (nbgrader replaces the blocks by its own stub in the release);
* one *autograder tests* cell per check, worth the check's points, whose body
  is a hidden test (``### BEGIN HIDDEN TESTS``) calling :func:`hidden_check`
  with a seed drawn at export time;
* worked answers in markdown are removed (written answers are marked outside
  nbgrader, as in ``labkit grade``'s CSV); cells tagged ``solution-only`` are
  left out; the self-check cells stay for the students.

nbgrader runs these tests *in the student's kernel*, so a submission can
tamper with them (patch labkit, fake the judge); ``labkit grade`` judges in the
grader's own process and is the one to use when the grade's integrity matters.
"""

from __future__ import annotations

import copy
import re
import secrets
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import nbformat

from labkit.grading.generate import (
    CHECK_TAG,
    CODE_BEGIN,
    MD_BLOCK,
    SOLUTION_ONLY_TAG,
    read_notebook,
    tags,
)
from labkit.grading.registry import GradingError, exercise_id_from_path, get_check, get_exercise

_CONFIG = """\
# nbgrader course written by `python -m labkit.grading export-nbgrader`.
c = get_config()  # noqa: F821 (nbgrader's config loader defines it)
c.CourseDirectory.root = {root!r}
c.CourseDirectory.db_url = "sqlite:///" + {db!r}
# labkit's exercises run real planners: allow a cell more than nbgrader's default 30 s.
c.ExecutePreprocessor.timeout = 600
"""

_TEST = """\
# Hidden test of {name} ({points:g} points), judged on inputs drawn when the course was exported.
### BEGIN HIDDEN TESTS
from labkit.grading.nbgrader import hidden_check

hidden_check({name!r}, seed={seed})
### END HIDDEN TESTS"""


_PROBED: dict[tuple[str, int], dict] = {}


def hidden_check(name: str, seed: int, namespace: Mapping[str, Any] | None = None) -> None:
    """Run check ``name`` on the inputs of ``seed`` in this kernel (nbgrader's model).

    Raises
    ------
    AssertionError
        Unless the check passes fully, with what is wrong.
    """
    from labkit.grading import probe
    from labkit.grading.judge import judge

    chk = get_check(name)
    ns = sys._getframe(1).f_globals if namespace is None else namespace
    inputs = chk.probe.inputs(seed)
    key = (chk.probe.name, seed)
    if key not in _PROBED:  # the checks that share a probe run the student's code once
        _PROBED[key] = probe.run(chk.probe, ns, inputs)
    result = judge(chk, inputs, _PROBED[key])
    if result.status != "pass":
        raise AssertionError(result.line())
    print(result.line())


def _meta(cell: nbformat.NotebookNode, grade_id: str, **kind: Any) -> None:
    base = {"grade": False, "solution": False, "locked": False}
    cell.metadata["nbgrader"] = {**base, **kind, "grade_id": grade_id, "schema_version": 3}


def _no_markers(text: str) -> str:
    """Markdown that talks *about* the markers, made invisible to nbgrader's marker search."""
    return re.sub(r"(BEGIN|END) SOLUTION", r"\1&nbsp;SOLUTION", text)


def nbgrader_notebook(solution: nbformat.NotebookNode, exercise: str, seed: int):
    """The nbgrader source version of a solution notebook."""
    ex = get_exercise(exercise)
    nb = copy.deepcopy(solution)
    cells = []
    for cell in nb.cells:
        if SOLUTION_ONLY_TAG in tags(cell):
            continue
        cell.metadata.pop("nbgrader", None)
        if cell.cell_type == "markdown":
            cell.source = _no_markers(MD_BLOCK.sub("", cell.source)).strip("\n") or "*Your answer:*"
        elif cell.cell_type == "code":
            cell.outputs, cell.execution_count = [], None
            if any(CODE_BEGIN.match(line) for line in cell.source.split("\n")):
                _meta(cell, f"answer-{cell['id']}", solution=True)
            elif CHECK_TAG in tags(cell):
                _meta(cell, f"self-check-{cell['id']}", locked=True)
        cells.append(cell)
    for chk in ex.checks.values():
        test = nbformat.v4.new_code_cell(_TEST.format(name=chk.name, points=chk.points, seed=seed))
        test["id"] = f"test-{chk.name.replace('.', '-')}"
        _meta(test, chk.name.replace(".", "-"), grade=True, locked=True, points=chk.points)
        cells.append(test)
    nb.cells = cells
    return nb


def export(
    course_dir: str | Path, solutions_dir: str | Path = "solutions", seed: int | None = None
) -> Path:
    """Write an nbgrader course (``nbgrader_config.py``, ``source/exNN/``) from the solutions.

    Parameters
    ----------
    course_dir
        The course folder (created; existing ``source/exNN/`` notebooks are replaced).
    solutions_dir
        The master notebooks.
    seed
        Seed of the hidden tests' inputs (default: random, kept in the tests).

    Raises
    ------
    GradingError
        When there are no solution notebooks.
    """
    root = Path(course_dir).resolve()
    masters = sorted(Path(solutions_dir).glob("ex[0-9][0-9]_*.ipynb"))
    if not masters:
        raise GradingError(f"{solutions_dir}: no solution notebooks (exNN_*.ipynb) to export")
    seed = secrets.randbits(31) if seed is None else int(seed)
    root.mkdir(parents=True, exist_ok=True)
    config = _CONFIG.format(root=str(root), db=str(root / "gradebook.db"))
    (root / "nbgrader_config.py").write_text(config, encoding="utf-8")
    for master in masters:
        ex = exercise_id_from_path(master)
        nb = nbgrader_notebook(read_notebook(master), ex, seed)
        target = root / "source" / ex / master.name
        target.parent.mkdir(parents=True, exist_ok=True)
        nbformat.write(nb, target)
    return root
