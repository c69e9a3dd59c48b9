"""Gradebooks an LMS imports: Canvas and Moodle CSV, through a roster.

A **roster** is a CSV the instructor exports from the LMS and completes, one
row per student, with the columns

``submission`` (required)
    what the student's hand-ins are called in the batch: their folder
    (``alice/ex05_....ipynb``), their file (``ex05_alice.ipynb``) or the file's
    name after the exercise id (``alice``);
``lms_id`` (required)
    the LMS's identifier: Canvas's user ``ID``, Moodle's ``ID number``;
``name``, ``email``, ``section``, ``sis_user_id``, ``sis_login_id`` (optional).

A submission matches a roster row by its batch name, its first folder, its
file name without ``.ipynb``, or that name without its leading ``exNN_``;
nothing is guessed beyond that. Submissions no row matches, rows no
submission matches, and two hand-ins of one exercise matching one student are
reported, never resolved silently.

* Canvas (Gradebook, Import): the columns ``Student``, ``ID``, ``SIS User ID``,
  ``SIS Login ID``, ``Section``, then one column per exercise, with a
  ``Points Possible`` row first.
* Moodle (Grades, Import, CSV file): ``ID number``, ``Email address``, then one
  column per exercise; map ``ID number`` to the user field of the same name.
"""

from __future__ import annotations

import csv
import re
from dataclasses import dataclass, field
from pathlib import Path

from labkit.grading.grader import NotebookGrade
from labkit.grading.registry import GradingError, get_exercise
from labkit.grading.report import csv_cell

_EX_PREFIX = re.compile(r"^ex\d{2}_", re.IGNORECASE)


@dataclass(frozen=True)
class Student:
    """One roster row."""

    submission: str
    lms_id: str
    name: str = ""
    email: str = ""
    section: str = ""
    sis_user_id: str = ""
    sis_login_id: str = ""


@dataclass
class Matched:
    """Grades matched to the roster: ``points[lms_id][exercise]`` and what did not match."""

    students: list[Student]
    points: dict[str, dict[str, float]] = field(default_factory=dict)
    exercises: list[str] = field(default_factory=list)
    unmatched: list[str] = field(default_factory=list)
    missing: list[Student] = field(default_factory=list)


def read_roster(path: str | Path) -> list[Student]:
    """The roster CSV (see the module docstring).

    Raises
    ------
    GradingError
        For a missing file, missing ``submission``/``lms_id`` columns, an empty
        value in them, or one submission name or LMS id listed twice.
    """
    path = Path(path)
    if not path.is_file():
        raise GradingError(f"{path}: no such roster file")
    with path.open(newline="", encoding="utf-8-sig") as f:
        reader = csv.DictReader(f)
        cols = set(reader.fieldnames or [])
        if not {"submission", "lms_id"} <= cols:
            raise GradingError(
                f"{path}: a roster needs the columns 'submission' and 'lms_id' "
                f"(it has {', '.join(sorted(cols)) or 'none'})"
            )
        students = []
        for n, row in enumerate(reader, start=2):
            sub, lms = (row.get("submission") or "").strip(), (row.get("lms_id") or "").strip()
            if not sub or not lms:
                raise GradingError(f"{path}, line {n}: 'submission' and 'lms_id' must not be empty")
            known = {k: (row.get(k) or "").strip() for k in Student.__dataclass_fields__}
            students.append(Student(**{**known, "submission": sub, "lms_id": lms}))
    for key in ("submission", "lms_id"):
        values = [getattr(s, key) for s in students]
        twice = sorted({v for v in values if values.count(v) > 1})
        if twice:
            raise GradingError(f"{path}: {key} listed twice: {', '.join(twice)}")
    return students


def _keys(name: str) -> list[str]:
    """What a batch name may be called in a roster, most specific first."""
    p = Path(name)
    stem = p.name.removesuffix(".ipynb")
    keys = [name, p.parts[0] if len(p.parts) > 1 else "", stem, _EX_PREFIX.sub("", stem)]
    return [k for k in dict.fromkeys(keys) if k]


def match(grades: list[NotebookGrade], students: list[Student]) -> Matched:
    """Each graded submission's points under its student's LMS id (see the module docstring)."""
    by_key = {s.submission: s for s in students}
    out = Matched(students)
    seen: dict[tuple[str, str], str] = {}
    for g in grades:
        name = g.name or g.path.name
        student = next((by_key[k] for k in _keys(name) if k in by_key), None)
        if student is None or not g.exercise:
            out.unmatched.append(name)
            continue
        if (student.lms_id, g.exercise) in seen:
            raise GradingError(
                f"{name} and {seen[student.lms_id, g.exercise]} are both {g.exercise} of "
                f"{student.submission}: keep one hand-in per exercise and student"
            )
        seen[student.lms_id, g.exercise] = name
        out.points.setdefault(student.lms_id, {})[g.exercise] = g.points
        if g.exercise not in out.exercises:
            out.exercises.append(g.exercise)
    out.exercises.sort()
    out.missing = [s for s in students if s.lms_id not in out.points]
    return out


def _column(ex: str) -> str:
    return f"{ex} {get_exercise(ex).title}"


def write_canvas(m: Matched, path: str | Path) -> Path:
    """Canvas's gradebook import CSV (a ``Points Possible`` row, then one row per student)."""
    path = Path(path)
    with path.open("w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(
            ["Student", "ID", "SIS User ID", "SIS Login ID", "Section", *map(_column, m.exercises)]
        )
        w.writerow(
            ["Points Possible", "", "", "", ""]
            + [f"{get_exercise(e).max_points:g}" for e in m.exercises]
        )
        for s in m.students:
            pts = m.points.get(s.lms_id, {})
            row = [s.name, s.lms_id, s.sis_user_id, s.sis_login_id, s.section]
            row += [f"{pts[e]:g}" if e in pts else "" for e in m.exercises]
            w.writerow([csv_cell(c) for c in row])
    return path


def write_moodle(m: Matched, path: str | Path) -> Path:
    """Moodle's grade import CSV (``ID number`` to map, one column per exercise)."""
    path = Path(path)
    with path.open("w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(["ID number", "Email address", *map(_column, m.exercises)])
        for s in m.students:
            pts = m.points.get(s.lms_id, {})
            row = [s.lms_id, s.email, *[f"{pts[e]:g}" if e in pts else "" for e in m.exercises]]
            w.writerow([csv_cell(c) for c in row])
    return path
