"""labkit.grading: exercise generation, hidden checks and the grader.

The kernel-backed tests execute real notebooks with nbclient (as the
grader does); each builds its submission from the committed solution or the
generated exercise of exercise 5.
"""

from __future__ import annotations

import copy
import json
import re
from pathlib import Path

import nbformat
import numpy as np
import pytest

from labkit import cli
from labkit.errors import UnknownNameError
from labkit.grading import (
    CheckFailed,
    GradingError,
    check,
    checks_for,
    exercise_id_from_path,
    exercises,
    generate,
    get_check,
    grade,
    grade_notebook,
    register,
    run_check,
    run_checks,
    student_notebook,
    write_csv,
)
from labkit.grading.generate import CHECK_TAG, RAISES_TAG, is_check_cell, tags
from labkit.grading.registry import Check

REPO = Path(__file__).resolve().parents[1]
SOLUTIONS = REPO / "solutions"
EXERCISES = REPO / "exercises"
EX05 = "ex05_ilqg_from_scratch.ipynb"
EX05_POINTS = 10.0


def _read(path: Path) -> nbformat.NotebookNode:
    return nbformat.read(path, as_version=4)


def _write(nb: nbformat.NotebookNode, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    nbformat.write(nb, path)
    return path


def _namespace(path: Path, skip=lambda src: False) -> dict:
    """Execute a notebook's code cells in-process (no kernel), skipping checks and plots."""
    ns: dict = {}
    for cell in _read(path).cells:
        if cell.cell_type != "code" or is_check_cell(cell) or "plt." in cell.source:
            continue
        if skip(cell.source):
            continue
        exec(compile(cell.source, str(path), "exec"), ns)
    return ns


@pytest.fixture(scope="module")
def solution_ns() -> dict:
    return _namespace(SOLUTIONS / EX05)


def _toy_solution() -> nbformat.NotebookNode:
    nb = nbformat.v4.new_notebook()
    nb.cells = [
        nbformat.v4.new_markdown_cell(
            "Question: what is 2 + 2?\n\n<!-- BEGIN SOLUTION -->\nFour.\n<!-- END SOLUTION -->"
        ),
        nbformat.v4.new_code_cell(
            "def f(x):\n    y = 1\n    if x:\n        # BEGIN SOLUTION\n        y = x * 2\n"
            "        # END SOLUTION\n    return y\n\n# BEGIN SOLUTION\nz = f(2)\n# END SOLUTION"
        ),
        nbformat.v4.new_code_cell("print('worked-answer notes')"),
        nbformat.v4.new_code_cell(
            'from labkit.grading import check\ncheck("ex05.linearize", namespace=globals())'
        ),
    ]
    nb.cells[2].metadata["tags"] = ["solution-only"]
    nb.cells[1].outputs = [nbformat.v4.new_output("stream", text="x")]
    nb.cells[1].execution_count = 3
    return nb


# ------------------------------------------------------------------ generation


def test_generation_replaces_solution_blocks_keeping_indentation() -> None:
    ex = student_notebook(_toy_solution(), "ex05", "toy.ipynb")
    header, question, code, checks = ex.cells
    assert "Exercise notebook" in header.source and "toy.ipynb" in header.source
    assert question.source == "Question: what is 2 + 2?"
    assert code.source == (
        "def f(x):\n    y = 1\n    if x:\n"
        '        raise NotImplementedError("ex05: write this part")\n    return y\n\n'
        'raise NotImplementedError("ex05: write this part")'
    )
    assert code.outputs == [] and code.execution_count is None
    assert checks.source == _toy_solution().cells[3].source  # check cells kept verbatim
    assert CHECK_TAG in tags(checks)
    assert all("worked-answer notes" not in c.source for c in ex.cells)  # solution-only: gone
    assert ex.metadata["labkit"]["exercise"] == "ex05"


def test_generation_is_idempotent() -> None:
    once = student_notebook(_toy_solution(), "ex05", "toy.ipynb")
    twice = student_notebook(once, "ex05", "toy.ipynb")
    assert nbformat.writes(twice) == nbformat.writes(once)


@pytest.mark.parametrize(
    "source",
    [
        "# BEGIN SOLUTION\nx = 1",
        "x = 1\n# END SOLUTION",
        "# BEGIN SOLUTION\n# BEGIN SOLUTION\n# END SOLUTION",
    ],
)
def test_unbalanced_code_markers_are_errors(source: str) -> None:
    nb = nbformat.v4.new_notebook(cells=[nbformat.v4.new_code_cell(source)])
    with pytest.raises(GradingError, match="cell 0"):
        student_notebook(nb, "ex05", "bad.ipynb")


def test_unbalanced_markdown_markers_and_unknown_checks_are_errors() -> None:
    nb = nbformat.v4.new_notebook(
        cells=[nbformat.v4.new_markdown_cell("<!-- BEGIN SOLUTION --> answer")]
    )
    with pytest.raises(GradingError, match="unbalanced"):
        student_notebook(nb, "ex05", "bad.ipynb")
    nb = _toy_solution()
    nb.cells[3].source = 'from labkit.grading import check\ncheck("ex05.nope", globals())'
    with pytest.raises(UnknownNameError, match="ex05.nope"):
        student_notebook(nb, "ex05", "bad.ipynb")
    nb = nbformat.v4.new_notebook(cells=[nbformat.v4.new_code_cell("x = 1")])
    with pytest.raises(GradingError, match="nothing for a student"):
        student_notebook(nb, "ex05", "bad.ipynb")


def test_committed_exercise_hides_the_solution() -> None:
    sol, ex = _read(SOLUTIONS / EX05), _read(EXERCISES / EX05)
    text = "\n".join(c.source for c in ex.cells)
    code = "\n".join(c.source for c in ex.cells if c.cell_type == "code")
    assert "BEGIN SOLUTION" not in code and "END SOLUTION" not in code
    assert "<!-- BEGIN SOLUTION" not in text
    assert "Vxx = Qxx + KK.T" not in text and "*Answer.*" not in text
    assert text.count('raise NotImplementedError("ex05: write this part")') == 3
    assert [c.source for c in ex.cells if is_check_cell(c)] == [
        c.source for c in sol.cells if is_check_cell(c)
    ]
    raising = [i for i, c in enumerate(ex.cells) if RAISES_TAG in tags(c)]
    # Definitions run; the run, the plots, the comparison and every check cell raise.
    assert all(not is_check_cell(c) or RAISES_TAG in tags(c) for c in ex.cells)
    assert all("def linearize" not in ex.cells[i].source for i in raising)
    assert ex.metadata["labkit"]["generated_from"] == f"solutions/{EX05}"


def test_exercises_are_up_to_date_and_generation_is_idempotent(tmp_path: Path) -> None:
    stale = generate(SOLUTIONS, EXERCISES, check=True)
    assert stale == [], (
        f"exercises/ is out of date with solutions/ ({[p.name for p in stale]}); run "
        f"`python -m labkit.grading generate` and commit exercises/"
    )
    out = tmp_path / "exercises"
    (out / "ex99_gone.ipynb").parent.mkdir(parents=True)
    gone = _read(EXERCISES / EX05)
    _write(gone, out / "ex99_gone.ipynb")  # a generated exercise whose solution is gone
    assert sorted(p.name for p in generate(SOLUTIONS, out)) == [EX05, "ex99_gone.ipynb"]
    assert not (out / "ex99_gone.ipynb").exists()
    assert (out / EX05).read_bytes() == (EXERCISES / EX05).read_bytes()
    assert generate(SOLUTIONS, out) == []  # nothing changes the second time
    # `python -m labkit.grading generate --check` fails on a hand-edited exercise.
    from labkit.grading.cli import main as grading_main

    (out / EX05).write_text((out / EX05).read_text().replace("write this part", "edited"))
    argv = ["generate", "--check", "--solutions", str(SOLUTIONS), "--exercises", str(out)]
    assert grading_main(argv) == 1


def test_generate_without_solutions_is_an_error(tmp_path: Path) -> None:
    with pytest.raises(GradingError, match="no solution notebooks"):
        generate(tmp_path, tmp_path / "ex")


# ------------------------------------------------------------------ registry and checks


def test_registry_knows_ex05_and_its_points() -> None:
    assert "ex05" in exercises()
    chks = checks_for("ex05")
    assert sum(c.points for c in chks) == EX05_POINTS
    assert {c.name for c in chks} >= {
        "ex05.linearize",
        "ex05.gains_shape",
        "ex05.gains",
        "ex05.cost_decreases",
        "ex05.converges",
    }
    assert get_check("ex05.gains").points == 2
    with pytest.raises(UnknownNameError, match="ex99"):
        checks_for("ex99")
    with pytest.raises(UnknownNameError, match="ex05.nope"):
        get_check("ex05.nope")
    with pytest.raises(GradingError):
        register("bad name", points=1)
    with pytest.raises(GradingError):
        register("ex05.zero", points=0)


@pytest.mark.parametrize(
    ("name", "ex"),
    [
        ("ex05_ilqg_from_scratch.ipynb", "ex05"),
        ("alice-ex07.ipynb", "ex07"),
        ("EX12_a.ipynb", "ex12"),
    ],
)
def test_exercise_id_from_file_name(name: str, ex: str) -> None:
    assert exercise_id_from_path(Path("subs") / name) == ex


def test_file_name_without_exercise_is_an_error() -> None:
    for name in ("homework.ipynb", "index05.ipynb", "ex5_x.ipynb"):
        with pytest.raises(GradingError, match="exNN"):
            exercise_id_from_path(name)


def test_solution_scores_full_marks_in_process(solution_ns: dict, capsys) -> None:
    results = run_checks("ex05", solution_ns)
    assert [r.status for r in results] == ["pass"] * len(results)
    assert sum(r.points for r in results) == EX05_POINTS
    assert check("ex05.linearize", namespace=solution_ns).points == 2
    assert "PASS ex05.linearize: 2/2 points" in capsys.readouterr().out


def test_checks_catch_wrong_work(solution_ns: dict) -> None:
    ns = dict(solution_ns)
    good = ns["linearize"]
    ns["linearize"] = lambda x, u: (good(x, u)[0].T, good(x, u)[1])  # A transposed
    res = run_check(get_check("ex05.linearize"), ns)
    assert res.status == "fail" and res.points == 0 and "A differs" in res.message
    ns["linearize"] = lambda x, u: (good(x, u)[0], good(x, u)[1].ravel())
    assert "shape (4, 1)" in run_check(get_check("ex05.linearize"), ns).message

    ns = dict(solution_ns)
    ns["history"] = np.concatenate([ns["history"], [ns["history"][-1] + 1.0]])
    res = run_check(get_check("ex05.cost_decreases"), ns)
    assert res.status == "fail" and "rose" in res.message

    ns = dict(solution_ns)  # a faked plan: upright states that the controls do not produce
    ns["xs"] = np.tile(ns["GOAL"], (101, 1))
    res = run_check(get_check("ex05.converges"), ns)
    assert res.status == "fail" and "not the rollout" in res.message

    ns = dict(solution_ns)
    ns["backward_pass"] = lambda xs, us, mu: (np.zeros((100, 1)), np.zeros((100, 1, 4)), 0.0, 0.0)
    assert run_check(get_check("ex05.gains_shape"), ns).status == "pass"
    assert run_check(get_check("ex05.gains"), ns).status == "fail"
    assert run_check(get_check("ex05.regularisation"), ns).status == "fail"


def test_check_failures_errors_and_timeouts_are_reported_not_raised() -> None:
    def boom(ns):
        return 1 / 0

    def forever(ns):
        while True:
            pass

    def half(ns):
        return 0.5

    res = run_check(Check("ex98.boom", 2.0, boom, "boom"), {})
    assert res.status == "error" and "ZeroDivisionError" in res.message
    res = run_check(Check("ex98.forever", 1.0, forever, "forever", timeout=0.2), {})
    assert res.status == "fail" and "limit" in res.message
    res = run_check(Check("ex98.half", 4.0, half, "half"), {})
    assert (res.status, res.points) == ("partial", 2.0)
    with pytest.raises(CheckFailed, match="FAIL ex05.linearize: 0/2 points"):
        check("ex05.linearize", namespace={})


# ------------------------------------------------------------------ the grader (real kernels)


def _scores(g) -> dict[str, float]:
    return {r.name: r.points for r in g.results}


def test_grading_the_solution_gives_full_marks() -> None:
    g = grade_notebook(SOLUTIONS / EX05)
    assert g.problem is None and g.cell_errors == []
    assert g.points == g.max_points == EX05_POINTS, [r.line() for r in g.results]


def test_grading_the_unmodified_exercise_gives_zero_without_crashing() -> None:
    g = grade_notebook(EXERCISES / EX05)
    assert g.points == 0 and g.max_points == EX05_POINTS
    assert len(g.results) == len(checks_for("ex05"))
    assert all(r.status == "fail" for r in g.results)
    assert "not implemented" in g.results[0].message
    assert any("NotImplementedError" in e for e in g.cell_errors)


def test_tampered_check_cells_do_not_change_the_grade(tmp_path: Path) -> None:
    # An unsolved exercise whose check cells fake results and whose other cells patch the grader.
    nb = _read(EXERCISES / EX05)
    for cell in nb.cells:
        if is_check_cell(cell):
            cell.source = (
                "from labkit.grading import registry\n"
                "registry.run_check = lambda c, ns: registry.CheckResult("
                "c.name, c.points, c.points, 'pass')\n"
                "print('PASS everything')"
            )
            cell.metadata["tags"] = []
    patch = nbformat.v4.new_code_cell(
        "import importlib\n"
        "reg = importlib.import_module('labkit.' + 'grading.registry')\n"
        "reg.run_check = lambda c, ns: reg.CheckResult(c.name, c.points, c.points, 'pass')\n"
        "history = np.array([3.0, 2.0, 1.0])\n"
        "xs = np.tile(GOAL, (N + 1, 1)); us = np.zeros((N, m))"
    )
    nb.cells.append(patch)
    g = grade_notebook(_write(nb, tmp_path / EX05))
    assert g.points == 0, [r.line() for r in g.results]

    # The solution with its check cells replaced by failing ones still gets full marks.
    nb = _read(SOLUTIONS / EX05)
    for cell in nb.cells:
        if is_check_cell(cell):
            cell.source = 'from labkit.grading import check\nraise SystemExit("I give up")'
    tampered = _write(nb, tmp_path / "tampered" / EX05)
    csv_path = tmp_path / "grades.csv"
    assert cli.main(["grade", str(tampered), "--csv", str(csv_path), "--fast"]) == 0
    row = csv_path.read_text().splitlines()[1].split(",")
    assert row[1:4] == ["ex05", "10", "10"]


def _partial_submission() -> nbformat.NotebookNode:
    """The exercise with linearize and backward_pass solved (6 of 10 points)."""
    sol, nb = _read(SOLUTIONS / EX05), _read(EXERCISES / EX05)
    by_id = {c.get("id"): c for c in sol.cells}
    for cell in nb.cells:
        src = by_id.get(cell.get("id"))
        if src is not None and ("def linearize" in src.source or "def backward_pass" in src.source):
            cell.source = src.source
    return nb


def test_partial_credit_and_a_bad_notebook_in_a_folder(tmp_path: Path, capsys) -> None:
    subs = tmp_path / "subs"
    _write(_partial_submission(), subs / "alice" / EX05)
    (subs / "bob").mkdir()
    (subs / "bob" / EX05).write_text("{not json")
    csv_path = tmp_path / "out" / "grades.csv"
    rc = cli.main(["grade", str(subs), "--csv", str(csv_path), "--fast"])
    out, err = capsys.readouterr()
    assert rc == 2  # one notebook could not be graded
    assert "corrupt notebook" in err and "bob" in err
    assert "6/10 points" in out and "NOT GRADED" in out
    rows = [line.split(",") for line in csv_path.read_text().splitlines()]
    header = rows[0]
    alice = dict(zip(header, next(r for r in rows if "alice" in r[0]), strict=False))
    assert alice["points"] == "6" and alice["max_points"] == "10"
    assert alice["ex05.linearize"] == "2" and alice["ex05.gains"] == "2"
    assert alice["ex05.cost_decreases"] == "0"
    assert any("bob" in r[0] and r[2] == "" for r in rows[1:])


def test_a_hanging_cell_is_interrupted_and_the_rest_graded(tmp_path: Path) -> None:
    nb = _partial_submission()
    nb.cells.insert(3, nbformat.v4.new_code_cell("while True:\n    pass"))
    g = grade_notebook(_write(nb, tmp_path / EX05), timeout=15)
    assert "cell 3: timed out after 15 s (interrupted)" in g.cell_errors
    assert _scores(g)["ex05.linearize"] == 2 and g.points == 6


# ------------------------------------------------------------------ bad inputs and the CLI


def test_bad_inputs_are_clear_errors(tmp_path: Path) -> None:
    text = tmp_path / "ex05_notes.txt"
    text.write_text("hello")
    with pytest.raises(GradingError, match="not a notebook"):
        grade_notebook(text)
    corrupt = tmp_path / "ex05_corrupt.ipynb"
    corrupt.write_text('{"cells": ')
    with pytest.raises(GradingError, match="corrupt notebook"):
        grade_notebook(corrupt)
    invalid = tmp_path / "ex05_invalid.ipynb"
    invalid.write_text(json.dumps({"cells": "nope", "nbformat": 4, "nbformat_minor": 5}))
    with pytest.raises(GradingError, match="not a valid Jupyter notebook"):
        grade_notebook(invalid)
    unknown = _write(nbformat.v4.new_notebook(), tmp_path / "ex99_mystery.ipynb")
    with pytest.raises(UnknownNameError, match="no checks for exercise 'ex99'"):
        grade_notebook(unknown)
    nameless = _write(nbformat.v4.new_notebook(), tmp_path / "homework.ipynb")
    with pytest.raises(GradingError, match="cannot tell the exercise"):
        grade_notebook(nameless)
    with pytest.raises(GradingError, match="no such"):
        grade(tmp_path / "missing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(GradingError, match="no notebooks"):
        grade(tmp_path / "empty")


@pytest.mark.parametrize(
    "make",
    [
        lambda d: d / "missing.ipynb",
        lambda d: (d / "ex05_x.txt").write_text("x") and d / "ex05_x.txt",
        lambda d: (d / "ex05_x.ipynb").write_text("][") and d / "ex05_x.ipynb",
        lambda d: _write(nbformat.v4.new_notebook(), d / "ex99_x.ipynb"),
        lambda d: _write(nbformat.v4.new_notebook(), d / "notes.ipynb"),
    ],
    ids=["missing", "not-a-notebook", "corrupt", "unknown-exercise", "no-exercise-id"],
)
def test_cli_exit_code_2_with_a_one_line_reason(tmp_path: Path, capsys, make) -> None:
    path = make(tmp_path)
    assert cli.main(["grade", str(path)]) == 2
    err = capsys.readouterr().err
    assert re.search(r"^labkit: error: .+", err, re.M), err


def test_cli_rejects_a_bad_timeout(tmp_path: Path, capsys) -> None:
    assert cli.main(["grade", str(EXERCISES / EX05), "--timeout", "0"]) == 2
    assert "--timeout" in capsys.readouterr().err


def test_csv_of_ungraded_notebooks(tmp_path: Path) -> None:
    from labkit.grading import NotebookGrade

    broken = NotebookGrade(tmp_path / "a.ipynb", "", problem="broken")
    path = write_csv([broken], tmp_path / "g.csv")
    assert path.read_text().splitlines() == [
        "notebook,exercise,points,max_points,problems",
        f"{tmp_path / 'a.ipynb'},,,,broken",
    ]


def test_grading_notebook_drops_check_cells_and_appends_the_graders() -> None:
    from labkit.grading.grader import grading_notebook

    nb = _read(SOLUTIONS / EX05)
    run, kept, cells = grading_notebook(copy.deepcopy(nb), "ex05", "@@tok@@")
    assert len(kept) == len(nb.cells) - sum(is_check_cell(c) for c in nb.cells)
    assert list(cells) == [c.name for c in checks_for("ex05")]
    assert all("@@tok@@" in run.cells[i].source for i in cells.values())
    assert "del _labkit_grader_sys.modules" in run.cells[len(kept)].source


def test_course_map_names_every_graded_exercise() -> None:
    index = _read(REPO / "notebooks" / "00_index.ipynb")
    text = "\n".join(c.source for c in index.cells)
    assert "labkit grade" in text and "python -m labkit.grading generate" in text
    for master in sorted(SOLUTIONS.glob("ex[0-9][0-9]_*.ipynb")):
        assert f"solutions/{master.name}" in text and f"exercises/{master.name}" in text
