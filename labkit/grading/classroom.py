"""Points for GitHub Classroom: the result its autograding reporter reads.

GitHub Classroom's reporter action (``education/autograding-grading-reporter``)
reads, for each runner id ``R`` it is given, the environment variable
``R_RESULTS``: base64 of a JSON object ``{"version": 1, "status": ..., "max_score":
..., "tests": [{"name", "status", "score", "message", ...}]}``, which a grading
step writes as its output ``result``. :func:`classroom_result` builds that
object from the grader's checks, one test per check with its points;
:func:`write_output` appends ``result=...`` to the file ``$GITHUB_OUTPUT``
names. The template in ``deploy/github-classroom/`` wires it up.
"""

from __future__ import annotations

import base64
import json
import os
from pathlib import Path

from labkit.errors import LabkitError
from labkit.grading.grader import SCORED, NotebookGrade


def classroom_result(grades: list[NotebookGrade]) -> dict:
    """The reporter's result object: one test per check of every submission."""
    tests = []
    for g in grades:
        prefix = f"{g.name or g.path.name}: " if len(grades) > 1 else ""
        for r in g.results:
            tests.append(
                {
                    "name": prefix + r.name,
                    "status": "pass" if r.points == r.max_points else "fail",
                    "score": r.points,
                    "message": r.message or None,
                    "line_no": None,
                    "execution_time": f"{r.seconds * 1000:.0f}ms",
                }
            )
        if g.status not in SCORED:
            tests.append({"name": prefix + "notebook", "status": "error", "score": 0,
                          "message": f"{g.status}: {'; '.join(g.notes)}"[:500]})  # fmt: skip
    status = "pass" if all(t["status"] == "pass" for t in tests) else "fail"
    if any(t["status"] == "error" for t in tests):
        status = "error"
    return {
        "version": 1,
        "status": status,
        "max_score": sum(g.max_points for g in grades),
        "tests": tests,
    }


def write_output(grades: list[NotebookGrade], path: str | Path | None = None) -> Path:
    """Append ``result=<base64 JSON>`` to ``$GITHUB_OUTPUT`` (or ``path``); return the file.

    Raises
    ------
    LabkitError
        Outside GitHub Actions (no ``$GITHUB_OUTPUT``) when no ``path`` is given.
    """
    target = path or os.environ.get("GITHUB_OUTPUT")
    if not target:
        raise LabkitError(
            "--github-classroom writes the step output in GitHub Actions: $GITHUB_OUTPUT is not "
            "set here (set it to a file to try it locally)"
        )
    encoded = base64.b64encode(json.dumps(classroom_result(grades)).encode()).decode()
    with Path(target).open("a", encoding="utf-8") as f:
        f.write(f"result={encoded}\n")
    return Path(target)
