"""The nbgrader export, round-tripped through real nbgrader (generate_assignment, autograde).

Two submissions: the solution (full marks) and the released blank notebook (zero).
"""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import nbformat

from labkit.grading import get_exercise
from labkit.grading.cli import main as grading_main

REPO = Path(__file__).resolve().parents[1]
NB = "ex05_ilqg_from_scratch.ipynb"


def _nbgrader(course: Path, *args: str) -> None:
    cmd = [sys.executable, "-m", "nbgrader", *args]
    done = subprocess.run(cmd, cwd=course, capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]


def test_export_nbgrader_round_trip_scores_solution_full_and_blank_zero(tmp_path: Path) -> None:
    from nbgrader.api import Gradebook

    course = tmp_path / "course"
    assert (
        grading_main(["export-nbgrader", str(course), "--solutions", str(REPO / "solutions")]) == 0
    )
    source = nbformat.read(course / "source" / "ex05" / NB, as_version=4)
    tests = [c for c in source.cells if c.metadata.get("nbgrader", {}).get("grade")]
    assert [c.metadata["nbgrader"]["points"] for c in tests] == [
        c.points for c in get_exercise("ex05").checks.values()
    ]
    assert all("### BEGIN HIDDEN TESTS" in c.source for c in tests)

    _nbgrader(course, "generate_assignment", "ex05", "--force")
    released = (course / "release" / "ex05" / NB).read_text()
    assert "hidden_check" not in released and "Vxx = Qxx + KK.T" not in released
    for student, src in (("solved", course / "source"), ("blank", course / "release")):
        (course / "submitted" / student / "ex05").mkdir(parents=True)
        shutil.copy(src / "ex05" / NB, course / "submitted" / student / "ex05" / NB)
    _nbgrader(course, "autograde", "ex05", "--create", "--force")
    with Gradebook(f"sqlite:///{course / 'gradebook.db'}") as gb:
        solved = gb.find_submission("ex05", "solved")
        blank = gb.find_submission("ex05", "blank")
        assert solved.max_score == blank.max_score == get_exercise("ex05").max_points
        assert solved.score == solved.max_score
        assert blank.score == 0
