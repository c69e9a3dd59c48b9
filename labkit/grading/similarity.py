"""How much of each submission's code is someone else's: for the instructor to read, never points.

Each submission's code cells are fingerprinted with winnowing (``copydetect``,
the maintained implementation of MOSS's method) and compared with

* the exercise's worked solution (when the course's ``solutions/`` is at hand),
* labkit's own source (a wrapper around ``labkit.grading.checks`` or the
  library's planner is code the student did not write),
* every other submission of the same exercise.

The handed-out exercise's own code (signatures, set-up, stubs) is boilerplate:
copying it is expected and does not count. A pair is reported when the share
of a submission's code found in the other is at least ``threshold``.
"""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass
from pathlib import Path

import nbformat

from labkit.grading.grader import NotebookGrade

#: Tokens per fingerprinted k-gram and the winnowing window (copydetect's defaults).
NOISE, GUARANTEE = 25, 30


@dataclass(frozen=True)
class Pair:
    """One submission's code found elsewhere.

    Attributes
    ----------
    submission
        The submission's batch name.
    other
        ``solution``, ``labkit:<module path>``, or another submission's name.
    share
        Share of the submission's code (tokens) found in ``other``, 0..1.
    """

    submission: str
    other: str
    share: float


def _code(nb: nbformat.NotebookNode) -> str:
    return "\n\n".join(c.source for c in nb.cells if c.cell_type == "code")


def _fingerprint(code: str, boilerplate=None):
    from copydetect import CodeFingerprint

    win = GUARANTEE - NOISE + 1
    return CodeFingerprint("cell.py", NOISE, win, boilerplate, fp=io.StringIO(code))


def _labkit_sources() -> dict[str, str]:
    import labkit

    root = Path(labkit.__file__).resolve().parent
    return {f"labkit:{p.relative_to(root.parent)}": p.read_text() for p in root.rglob("*.py")}


def compare(
    grades: list[NotebookGrade],
    threshold: float = 0.5,
    solutions_dir: str | Path | None = None,
    exercises_dir: str | Path | None = None,
) -> list[Pair]:
    """The pairs over ``threshold`` (see the module docstring), most similar first."""
    from copydetect import compare_files

    from labkit.grading.handout import default_exercises_dir

    ex_dir = Path(exercises_dir) if exercises_dir else default_exercises_dir()
    sol_dir = Path(solutions_dir) if solutions_dir else ex_dir.parent / "solutions"
    library = {name: _fingerprint(code) for name, code in _labkit_sources().items()}
    by_exercise: dict[str, list[tuple[str, object]]] = {}
    references: dict[str, object] = {}
    for g in grades:
        if not g.exercise or not g.path.is_file() or g.path.is_symlink():
            continue
        try:
            nb = nbformat.read(g.path, as_version=4)
        except Exception:  # corrupt: the grade says so already
            continue
        if g.exercise not in references:
            handout = next(iter(sorted(ex_dir.glob(f"{g.exercise}_*.ipynb"))), None)
            base = _fingerprint(_code(nbformat.read(handout, as_version=4))) if handout else None
            boiler = list(base.hashes) if base is not None else []
            solution = next(iter(sorted(sol_dir.glob(f"{g.exercise}_*.ipynb"))), None)
            references[g.exercise] = (
                boiler,
                _fingerprint(_code(nbformat.read(solution, as_version=4)), boiler)
                if solution
                else None,
            )
        boiler = references[g.exercise][0]
        by_exercise.setdefault(g.exercise, []).append(
            (g.name or g.path.name, _fingerprint(_code(nb), boiler))
        )
    pairs = []
    for ex, subs in by_exercise.items():
        solution = references[ex][1]
        fixed = ([("solution", solution)] if solution is not None else []) + list(library.items())
        for i, (name, fp) in enumerate(subs):
            classmates = [s for j, s in enumerate(subs) if j != i]
            for other, ofp in fixed + classmates:
                _, (share, _), _ = compare_files(fp, ofp)
                if share >= threshold:
                    pairs.append(Pair(name, other, float(share)))
    return sorted(pairs, key=lambda p: (-p.share, p.submission, p.other))


def write_report(pairs: list[Pair], path: str | Path) -> Path:
    """The similarity report as CSV: submission, found in, share of its code."""
    from labkit.grading.report import csv_cell

    path = Path(path)
    with path.open("w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(["submission", "found in", "share of its code"])
        for p in pairs:
            w.writerow([csv_cell(p.submission), csv_cell(p.other), f"{p.share:.2f}"])
    return path
