"""The grader: run each submitted notebook in a real kernel, re-apply labkit's checks.

For a submission ``exNN_*.ipynb`` the grader

1. reads and validates it (a corrupt file is a clear :class:`GradingError`);
2. drops its check cells (tag ``labkit-check`` or a call into
   ``labkit.grading``): editing or deleting them changes nothing;
3. appends its own cells: one that re-imports ``labkit.grading`` fresh (so
   student code cannot have patched it), then one per registered check that
   runs it on the kernel's namespace and prints the result as JSON behind a
   per-run random token;
4. executes the notebook with nbclient in a fresh kernel (cwd = the
   notebook's folder, per-cell timeout, ``LABKIT_FAST`` passed through),
   running on after cells that raise, so the checks that can run still do;
5. reads the results of its own cells only, giving each check's points
   (partial credit per check); a check whose cell produced no result (a
   timeout, a dead kernel) scores 0 with the reason.

Trust model: the checks run inside the student's kernel, so they see the
student's functions. Edited check cells, deleted check cells, faked result
variables (the checks re-run the student's functions and re-simulate their
plans) and patched ``labkit.grading`` modules do not change a grade; code
written to attack the interpreter itself can, so grade untrusted work in a
throw-away container.
"""

from __future__ import annotations

import copy
import csv
import json
import secrets
import sys
from dataclasses import dataclass, field
from pathlib import Path

import nbformat

from labkit.fast import pick
from labkit.grading.generate import is_check_cell, read_notebook
from labkit.grading.kernel import cell_error, execute, stream_text
from labkit.grading.registry import (
    CheckResult,
    GradingError,
    checks_for,
    exercise_id_from_path,
)

#: Default per-cell timeout of a graded notebook, seconds.
DEFAULT_TIMEOUT = 300.0

_PURGE = """\
import sys as _labkit_grader_sys
for _labkit_grader_m in [m for m in list(_labkit_grader_sys.modules)
                         if m == "labkit.grading" or m.startswith("labkit.grading.")]:
    del _labkit_grader_sys.modules[_labkit_grader_m]
import labkit.grading.report as _labkit_grader_report
"""
_RUN = "_labkit_grader_report.report({name!r}, globals(), {token!r})"


@dataclass
class NotebookGrade:
    """The grade of one notebook.

    Attributes
    ----------
    path
        The notebook graded.
    exercise
        Its exercise id (``""`` when it could not be told).
    results
        One :class:`CheckResult` per registered check.
    cell_errors
        ``"cell N: Ename: message"`` for every submitted cell that raised.
    problem
        Why the notebook could not be graded at all (then ``results`` is empty).
    """

    path: Path
    exercise: str
    results: list[CheckResult] = field(default_factory=list)
    cell_errors: list[str] = field(default_factory=list)
    problem: str | None = None

    @property
    def points(self) -> float:
        """Points earned."""
        return round(sum(r.points for r in self.results), 6)

    @property
    def max_points(self) -> float:
        """Points available."""
        return round(sum(r.max_points for r in self.results), 6)


def grading_notebook(
    nb: nbformat.NotebookNode, exercise: str, token: str
) -> tuple[nbformat.NotebookNode, list[int], dict[str, int]]:
    """The notebook the grader runs: submission minus check cells, plus the grader's cells.

    Returns
    -------
    nb, kept, check_cells
        The notebook to execute, the submission's index of each kept cell,
        and the index (in the returned notebook) of each check's cell.
    """
    out = copy.deepcopy(nb)
    kept = [i for i, c in enumerate(nb.cells) if not is_check_cell(c)]
    out.cells = [out.cells[i] for i in kept]
    for cell in out.cells:
        if cell.cell_type == "code":
            cell.outputs = []
            cell.execution_count = None
    purge = nbformat.v4.new_code_cell(_PURGE)
    purge["id"] = "labkit-grader-import"
    out.cells.append(purge)
    check_cells = {}
    for i, chk in enumerate(checks_for(exercise)):
        cell = nbformat.v4.new_code_cell(_RUN.format(name=chk.name, token=token))
        cell["id"] = f"labkit-grader-{i}"
        check_cells[chk.name] = len(out.cells)
        out.cells.append(cell)
    return out, kept, check_cells


def _result(cell: nbformat.NotebookNode, name: str, max_points: float, token: str) -> CheckResult:
    # The last token line is the grader's own (printed after the check returned).
    for line in reversed(stream_text(cell).splitlines()):
        if line.startswith(token):
            return CheckResult.from_dict(json.loads(line[len(token) :]))
    err = cell_error(cell)
    why = f"{err[0]}: {err[1]}" if err else "the check printed no result"
    return CheckResult(name, 0.0, max_points, "error", why)


def grade_notebook(
    path: str | Path,
    *,
    exercise: str | None = None,
    timeout: float | None = None,
    fast: bool | None = None,
) -> NotebookGrade:
    """Execute one submission and grade it with labkit's checks.

    Parameters
    ----------
    path
        The submitted ``.ipynb``.
    exercise
        The exercise id; by default taken from the file name (``exNN_...``).
    timeout
        Per-cell seconds (default 300, 120 in fast mode).
    fast
        Run the kernel with ``LABKIT_FAST`` on/off; ``None`` inherits it.

    Raises
    ------
    GradingError
        For a missing, non-notebook or corrupt file, or a name without an exercise id.
    UnknownNameError
        For an exercise labkit has no checks for.
    """
    path = Path(path)
    nb = read_notebook(path)
    ex = (exercise or exercise_id_from_path(path)).lower()
    checks = checks_for(ex)
    token = f"@@labkit-grade-{secrets.token_hex(8)}@@"
    run, kept, check_cells = grading_notebook(nb, ex, token)
    limit = float(timeout) if timeout is not None else pick(DEFAULT_TIMEOUT, 120.0)
    run, fatal = execute(run, path.parent.resolve(), limit, fast=fast)
    grade = NotebookGrade(path, ex)
    for pos, original in enumerate(kept):
        err = cell_error(run.cells[pos]) if run.cells[pos].cell_type == "code" else None
        if err and err[0] in ("KeyboardInterrupt", "CellTimeoutError"):
            grade.cell_errors.append(f"cell {original}: timed out after {limit:g} s (interrupted)")
        elif err:
            grade.cell_errors.append(f"cell {original}: {err[0]}: {err[1]}".strip().rstrip(":"))
    for chk in checks:
        res = _result(run.cells[check_cells[chk.name]], chk.name, chk.points, token)
        if fatal and res.status == "error" and res.message == "the check printed no result":
            res.message = fatal
        grade.results.append(res)
    if fatal:
        grade.cell_errors.append(fatal)
    return grade


def find_notebooks(paths: list[str | Path]) -> list[Path]:
    """Notebooks under ``paths`` (files as given, folders searched recursively).

    Raises
    ------
    GradingError
        For a path that does not exist or a folder without notebooks.
    """
    found: list[Path] = []
    for p in map(Path, paths):
        if p.is_dir():
            inside = sorted(
                q for q in p.rglob("*.ipynb") if ".ipynb_checkpoints" not in q.parts and q.is_file()
            )
            if not inside:
                raise GradingError(f"{p}: no notebooks (.ipynb) to grade in this folder")
            found += inside
        elif p.exists():
            found.append(p)
        else:
            raise GradingError(f"{p}: no such file or folder")
    return found


def grade(
    paths: str | Path | list[str | Path],
    *,
    exercise: str | None = None,
    timeout: float | None = None,
    fast: bool | None = None,
    progress: bool | None = None,
) -> list[NotebookGrade]:
    """Grade every notebook under ``paths``; a bad notebook gets a ``problem``, not an exception.

    Parameters
    ----------
    paths
        Notebooks and/or folders of submissions.
    exercise, timeout, fast
        As in :func:`grade_notebook`.
    progress
        Show a tqdm bar (default: when grading several notebooks on a terminal).

    Raises
    ------
    GradingError
        When ``paths`` name nothing gradable at all.
    """
    from tqdm.auto import tqdm

    if isinstance(paths, str | Path):
        paths = [paths]
    notebooks = find_notebooks(list(paths))
    show = (len(notebooks) > 1 and sys.stderr.isatty()) if progress is None else progress
    grades = []
    for nb_path in tqdm(notebooks, desc="grading", unit="notebook", disable=not show):
        try:
            grades.append(grade_notebook(nb_path, exercise=exercise, timeout=timeout, fast=fast))
        except GradingError as exc:
            grades.append(NotebookGrade(nb_path, "", problem=str(exc)))
        except KeyError as exc:  # UnknownNameError: no checks for this exercise
            ex = exercise or exercise_id_from_path(nb_path)
            grades.append(NotebookGrade(nb_path, ex, problem=f"{nb_path}: {exc}"))
    return grades


def _rel(path: Path) -> str:
    try:
        return str(path.resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(path)


def _pts(x: float) -> str:
    return f"{x:g}"


def format_table(grades: list[NotebookGrade]) -> str:
    """A plain-text report: one block per notebook, then a summary when there are several."""
    lines: list[str] = []
    for g in grades:
        if g.problem:
            lines += [f"{_rel(g.path)}: NOT GRADED - {g.problem}", ""]
            continue
        lines.append(f"{_rel(g.path)} ({g.exercise}): {_pts(g.points)}/{_pts(g.max_points)} points")
        width = max(len(r.name) for r in g.results)
        lines.append(f"  {'check':<{width}}  points  status   note")
        for r in g.results:
            score = f"{_pts(r.points)}/{_pts(r.max_points)}"
            lines.append(f"  {r.name:<{width}}  {score:<6}  {r.status:<7}  {r.message}".rstrip())
        if g.cell_errors:
            lines.append(f"  cells that raised: {'; '.join(g.cell_errors)}")
        lines.append("")
    if len(grades) > 1:
        width = max(len(_rel(g.path)) for g in grades)
        lines.append(f"{'notebook':<{width}}  exercise  points")
        for g in grades:
            score = "not graded" if g.problem else f"{_pts(g.points)}/{_pts(g.max_points)}"
            lines.append(f"{_rel(g.path):<{width}}  {g.exercise or '-':<8}  {score}")
    return "\n".join(lines).rstrip() + "\n"


def write_csv(grades: list[NotebookGrade], path: str | Path) -> Path:
    """Write a gradebook: one row per notebook, one column per check (points earned).

    Columns: ``notebook, exercise, points, max_points``, then every check
    seen (``exNN.what``), then ``problems`` (why a notebook was not graded,
    or which of its cells raised).
    """
    names: list[str] = []
    for g in grades:
        names += [r.name for r in g.results if r.name not in names]
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(["notebook", "exercise", "points", "max_points", *names, "problems"])
        for g in grades:
            by_name = {r.name: _pts(r.points) for r in g.results}
            problems = g.problem or "; ".join(g.cell_errors)
            w.writerow(
                [
                    _rel(g.path),
                    g.exercise,
                    "" if g.problem else _pts(g.points),
                    "" if g.problem else _pts(g.max_points),
                    *[by_name.get(n, "") for n in names],
                    problems,
                ]
            )
    return path
