"""labkit.grading: the check API (probe + judge), self-checks, generation and the grader.

In-process tests run the solution's cells once (module fixture) and call
probes and judges directly; the kernel-backed test grades the solution and
the unmodified exercise in real kernels, as an instructor would.
"""

from __future__ import annotations

import contextlib
import copy
import io
import json
from pathlib import Path

import nbformat
import numpy as np
import pytest

from labkit.errors import UnknownNameError
from labkit.grading import (
    CheckFailed,
    Exercise,
    GradingError,
    Judge,
    SelfCheckFailed,
    exercise_id_from_path,
    get_check,
    get_exercise,
    self_check,
)
from labkit.grading import probe as probing
from labkit.grading.generate import (
    ANSWER_PLACEHOLDER,
    CHECK_TAG,
    RAISES_TAG,
    generate,
    role,
    student_notebook,
    tags,
    untouched,
    with_checksum,
)
from labkit.grading.grader import Options, grade, grading_notebook, probes_of
from labkit.grading.handout import Handout
from labkit.grading.judge import judge
from labkit.grading.report import write_csv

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


def _namespace(path: Path) -> dict:
    """Execute a notebook's code cells in-process (no kernel), skipping self-checks and plots."""
    ns: dict = {}
    with contextlib.redirect_stdout(io.StringIO()):
        for cell in _read(path).cells:
            if cell.cell_type != "code" or CHECK_TAG in tags(cell) or "plt." in cell.source:
                continue
            exec(compile(cell.source, str(path), "exec"), ns)
    return ns


@pytest.fixture(scope="module")
def solution_ns() -> dict:
    return _namespace(SOLUTIONS / EX05)


def _grade_in_process(ns: dict, seed: int | None) -> dict[str, float]:
    """Probe ``ns`` and judge it as the grader does (hidden inputs for ``seed``)."""
    ex = get_exercise("ex05")
    out = {}
    for p in probes_of(ex):
        inputs = p.inputs(seed)
        probed = json.loads(json.dumps(probing.run(p, ns, inputs)))
        for c in ex.checks.values():
            if c.probe is p:
                out[c.name] = judge(c, inputs, probed, public=seed is None)
    return out


# ------------------------------------------------------------------ the check API


def test_registry_holds_the_points_and_the_probes() -> None:
    ex = get_exercise("ex05")
    assert (
        ex.max_points == EX05_POINTS == sum(c.points for c in get_exercise("ex05").checks.values())
    )
    assert get_check("ex05.gains").points == 2
    assert [p.name for p in probes_of(ex)] == [
        "ex05.linearize_at",
        "ex05.backward_at",
        "ex05.ilqg_from",
    ]
    assert set(ex.questions) == {"ex05.q1", "ex05.q2"} and ex.questions["ex05.q2"].rubric
    with pytest.raises(UnknownNameError, match="ex99"):
        get_exercise("ex99")
    with pytest.raises(UnknownNameError, match="ex05.nope"):
        get_check("ex05.nope")


def test_registration_errors_name_what_is_wrong() -> None:
    with pytest.raises(GradingError, match="ex05"):
        Exercise("exercise five", "bad id")
    with pytest.raises(GradingError, match="twice"):
        Exercise("ex05", "again")
    toy = Exercise("ex98", "toy")
    with pytest.raises(GradingError, match="lower_case"):
        toy.probe()(lambda student: 1)  # a probe is named after its function

    def square_at(student, x):
        return student.call("square", x)

    p = toy.probe(lambda rng: {"x": float(rng.normal())})(square_at)
    with pytest.raises(GradingError, match="points"):
        toy.check("zero", points=0, probe=p)
    with pytest.raises(GradingError, match="probe"):
        toy.check("other", points=1, probe=get_exercise("ex05").probes["ex05.linearize_at"])
    with pytest.raises(GradingError, match="lower_case"):
        toy.check("Bad Name", points=1, probe=p)


def test_hidden_inputs_depend_on_the_seed_and_public_ones_do_not() -> None:
    p = get_exercise("ex05").probes["ex05.linearize_at"]
    assert p.inputs(None) == p.inputs(None)
    assert p.inputs(1) == p.inputs(1) and p.inputs(1) != p.inputs(2)
    assert p.inputs(1) != p.inputs(None)
    json.dumps(p.inputs(3))  # plain data only
    start = get_exercise("ex05").probes["ex05.ilqg_from"]
    assert start.inputs(None) == {"x0": [0.0, 0.0, 0.0, 0.0]}  # the notebook's own problem


def test_probe_results_are_plain_data_or_an_error() -> None:
    toy = get_exercise("ex05")
    lin = toy.probes["ex05.linearize_at"]
    inputs = lin.inputs(0)
    assert probing.run(lin, {}, inputs) == {
        "error": "the notebook defines no `linearize`; run the cells above it (they must not raise)"
    }
    assert "should be a function" in probing.run(lin, {"linearize": 3}, inputs)["error"]

    def boom(x, u):
        raise ValueError("bad")

    assert probing.run(lin, {"linearize": boom}, inputs)["error"].startswith("ValueError (in boom")
    got = probing.run(lin, {"linearize": lambda x, u: object()}, inputs)["error"]
    assert "object" in got and "numbers" in got

    def leave(x, u):
        raise SystemExit(0)

    assert "SystemExit" in probing.run(lin, {"linearize": leave}, inputs)["error"]


def test_solution_passes_every_check_public_and_hidden(solution_ns: dict) -> None:
    for seed in (None, 11):
        results = _grade_in_process(solution_ns, seed)
        assert {n: r.status for n, r in results.items()} == {n: "pass" for n in results}, [
            r.line() for r in results.values()
        ]
        assert sum(r.points for r in results.values()) == EX05_POINTS


def test_self_check_prints_passes_and_raises_with_the_reason(solution_ns: dict, capsys) -> None:
    results = self_check("ex05.linearize", namespace=solution_ns)
    assert [r.points for r in results] == [2]
    assert "PASS ex05.linearize on the public inputs (2 points when graded)" in (
        capsys.readouterr().out
    )
    ns = dict(solution_ns)
    good = ns["linearize"]
    ns["linearize"] = lambda x, u: (good(x, u)[0].T, good(x, u)[1])
    with pytest.raises(SelfCheckFailed, match="FAIL ex05.linearize: A is transposed"):
        self_check("ex05.linearize", namespace=ns)
    with pytest.raises(UnknownNameError):
        self_check("ex05.nope", namespace=ns)


@pytest.mark.parametrize(
    ("name", "wrong", "message"),
    [
        ("linearize", lambda g: lambda x, u: (-g(x, u)[0], g(x, u)[1]), "A has the wrong sign"),
        (
            "linearize",
            lambda g: lambda x, u: (g(x, u)[0], 2 * g(x, u)[1]),
            "B is the right value times a constant factor",
        ),
        ("linearize", lambda g: lambda x, u: (g(x, u)[0], g(x, u)[1].ravel()), "shape (4, 1)"),
        (
            "linearize",
            lambda g: lambda x, u: (g(x, u)[0] + 0.01 * np.eye(4), g(x, u)[1]),
            "A is ",  # public: "off by up to 0.01 ...", hidden: "wrong at index ..."
        ),
    ],
    ids=["sign", "factor", "shape", "off-by"],
)
def test_a_plausible_wrong_answer_loses_that_check_with_a_helpful_message(
    solution_ns: dict, name, wrong, message
) -> None:
    ns = dict(solution_ns)
    ns[name] = wrong(solution_ns[name])
    for seed in (None, 5):  # the self-check and the hidden grade agree
        results = _grade_in_process(ns, seed)
        assert results[f"ex05.{name}"].points == 0
        assert message in results[f"ex05.{name}"].message
        assert all(r.status == "pass" for n, r in results.items() if n != f"ex05.{name}")


def test_a_backward_pass_without_regularisation_or_gains_loses_those_checks(
    solution_ns: dict,
) -> None:
    ns = dict(solution_ns)
    ns["backward_pass"] = lambda xs, us, mu: (np.zeros((100, 1)), np.zeros((100, 1, 4)), 0.0, 0.0)
    r = _grade_in_process(ns, 3)  # zeros of the right shapes: nothing
    shape = r["ex05.gains_shape"]
    assert shape.points == 0 and "does not point like" in shape.message
    assert r["ex05.gains"].points == 0 and "ks (mu = 1) is wrong" in r["ex05.gains"].message
    assert r["ex05.regularisation"].points == 0  # it never refuses either
    assert "should return None" in r["ex05.regularisation"].message
    good = solution_ns["backward_pass"]
    ns["backward_pass"] = lambda xs, us, mu: good(xs, us, abs(mu))  # never refuses
    r = _grade_in_process(ns, 3)
    assert r["ex05.gains"].status == r["ex05.gains_shape"].status == "pass"
    assert r["ex05.regularisation"].points == 0
    assert "should return None" in r["ex05.regularisation"].message


def test_an_ilqg_that_accepts_a_rising_cost_loses_cost_decreases(solution_ns: dict) -> None:
    ns = dict(solution_ns)
    good = solution_ns["ilqg"]

    def rising(x0, u_init, **kw):
        xs, us, h, acc = good(x0, u_init, **kw)
        return xs, us, np.concatenate([h, [h[-1] + 1.0]]), np.concatenate([acc, [True]])

    ns["ilqg"] = rising
    r = _grade_in_process(ns, None)
    assert r["ex05.cost_decreases"].points == 0 and "rose" in r["ex05.cost_decreases"].message
    assert r["ex05.converges"].status == "pass"

    def faked(x0, u_init, **kw):  # upright states that the controls do not produce
        xs, us, h, acc = good(x0, u_init, **kw)
        return np.tile(ns["GOAL"], (101, 1)), us, h, acc

    ns["ilqg"] = faked
    r = _grade_in_process(ns, None)
    assert all(r[n].points == 0 for n in ("ex05.cost_decreases", "ex05.converges"))
    assert "not the rollout" in r["ex05.converges"].message


def test_judge_helpers_diagnose_shape_sign_transpose_and_size() -> None:
    public, hidden = Judge({}, None, public=True), Judge({}, None)
    want = np.arange(6.0).reshape(2, 3) + 1
    for j in (public, hidden):
        with pytest.raises(CheckFailed, match=r"shape \(2, 3\), it has \(3, 2\) \(transposed\?\)"):
            j.close("M", want.T, want)
        with pytest.raises(CheckFailed, match="wrong sign"):
            j.close("M", -want, want)
        with pytest.raises(CheckFailed, match="times a constant factor"):
            j.close("M", 0.5 * want, want)
    with pytest.raises(CheckFailed, match=r"factor \(0.5 times\)"):
        public.close("M", 0.5 * want, want)
    off = want.copy()
    off[1, 2] += 0.25
    with pytest.raises(CheckFailed, match=r"off by up to 0.25 .* at index \(1, 2\)"):
        public.close("M", off, want)
    with pytest.raises(
        CheckFailed, match=r"^M is wrong at index \(1, 2\): off the reference clearly$"
    ):
        hidden.close("M", off, want)
    with pytest.raises(CheckFailed, match="NaN"):
        hidden.array([np.nan], "v")
    with pytest.raises(CheckFailed, match="numbers"):
        hidden.array({"a": 1}, "v")
    with pytest.raises(CheckFailed, match="2 values"):
        hidden.items([1, 2], 3, "f(x)")


def test_a_hidden_scalar_verdict_gives_no_number_to_work_the_reference_out_from() -> None:
    """A scalar is always some factor of the reference: saying which would reveal it."""
    hidden = Judge({}, None)
    for got in (0.5 * 3.7, 3.7 + 1e-3, -12.0, 0.0):
        with pytest.raises(CheckFailed) as caught:
            hidden.close("x", got, 3.7)
        message = str(caught.value)
        assert "factor" not in message and not any(ch.isdigit() for ch in message), message


def test_a_judge_that_chokes_on_hostile_output_gives_zero_not_an_exception() -> None:
    chk = get_check("ex05.gains")
    inputs = chk.probe.inputs(0)
    for output in ({"gains": "x"}, [], {"gains": [[1, 2, 3, 4]] * 2, "refused": None}, 7):
        r = judge(chk, inputs, {"output": output})
        assert r.points == 0 and r.status in ("fail", "error")
    assert judge(chk, inputs, {"points": 99}).points == 0  # not a probe result at all
    assert judge(chk, inputs, "forged").status == "error"


# ------------------------------------------------------------------ generation


_SOLVED = "<!-- BEGIN SOLUTION -->\n{}\n<!-- END SOLUTION -->"


def _toy_solution() -> nbformat.NotebookNode:
    nb = nbformat.v4.new_notebook()
    nb.cells = [
        nbformat.v4.new_markdown_cell("Question 1: why?"),
        nbformat.v4.new_markdown_cell(_SOLVED.format("Because.")),
        nbformat.v4.new_code_cell(
            "def f(x):\n    y = 1\n    if x:\n        # BEGIN SOLUTION\n        y = x * 2\n"
            "        # END SOLUTION\n    return y"
        ),
        nbformat.v4.new_code_cell("print('worked-answer notes')"),
        nbformat.v4.new_code_cell(
            'from labkit.grading import self_check\nself_check("ex05.gains")'
        ),
        nbformat.v4.new_markdown_cell(
            "<!-- BEGIN SOLUTION -->\nWarm start.\n<!-- END SOLUTION -->"
        ),
    ]
    nb.cells[1].metadata["tags"] = ["labkit-answer:q1"]
    nb.cells[3].metadata["tags"] = ["solution-only"]
    nb.cells[4].metadata["tags"] = [CHECK_TAG]
    nb.cells[4]["id"] = "ex05-check-toy"
    nb.cells[5].metadata["tags"] = ["labkit-answer:q2"]
    return nb


def test_generation_stubs_code_and_marks_check_and_answer_cells_by_id() -> None:
    ex = student_notebook(_toy_solution(), "ex05", "toy.ipynb")
    header, question, answer, code, check_cell, answer2 = ex.cells
    assert "Exercise notebook" in header.source
    assert answer.source == ANSWER_PLACEHOLDER and answer["id"] == "ex05-answer-q1"
    assert answer.metadata["labkit"] == {"role": "answer", "answer": "ex05.q1"}
    assert code.source == (
        "def f(x):\n    y = 1\n    if x:\n"
        '        raise NotImplementedError("ex05: write this part")\n    return y'
    )
    assert check_cell["id"] == "ex05-check-toy" and role(check_cell) == "check"
    assert check_cell.source == _toy_solution().cells[4].source
    assert all("worked-answer notes" not in c.source for c in ex.cells)
    assert "Warm start" not in answer2.source and role(answer2) == "answer"
    # The grader's copy finds them by id, whatever the text says.
    handout = Handout.from_notebook(ex, "ex05")
    assert handout.checks == {"ex05-check-toy": check_cell.source}
    assert handout.answers == {"ex05-answer-q1": "ex05.q1", "ex05-answer-q2": "ex05.q2"}


@pytest.mark.parametrize(
    ("edit", "match"),
    [
        (lambda nb: setattr(nb.cells[2], "source", "# BEGIN SOLUTION\nx = 1"), "without"),
        (lambda nb: setattr(nb.cells[4], "source", "print(1)"), "should call self_check"),
        (lambda nb: setattr(nb.cells[4], "source", 'self_check("ex05.nope")'), "ex05.nope"),
        (lambda nb: nb.cells[5].metadata.update(tags=["labkit-answer:q7"]), "ex05.q7"),
        (lambda nb: nb.cells.pop(5), "no answer cell"),
        (
            lambda nb: nb.cells[1].update(cell_type="code", outputs=[], execution_count=None),
            "markdown",
        ),
    ],
    ids=[
        "markers",
        "check-calls-nothing",
        "unknown-check",
        "unknown-question",
        "no-answer",
        "answer-in-code",
    ],
)
def test_authoring_mistakes_are_clear_errors(edit, match) -> None:
    nb = _toy_solution()
    edit(nb)
    with pytest.raises((GradingError, UnknownNameError), match=match):
        student_notebook(nb, "ex05", "toy.ipynb")


def test_committed_exercise_hides_the_solution_and_carries_its_checksum() -> None:
    sol, ex = _read(SOLUTIONS / EX05), _read(EXERCISES / EX05)
    text = "\n".join(c.source for c in ex.cells)
    code = "\n".join(c.source for c in ex.cells if c.cell_type == "code")
    assert "BEGIN SOLUTION" not in code and "<!-- BEGIN SOLUTION" not in text
    assert "Vxx = Qxx + KK.T" not in text
    assert "warm start" not in text.lower()
    assert text.count('raise NotImplementedError("ex05: write this part")') == 3
    sol_checks = {c["id"]: c.source for c in sol.cells if CHECK_TAG in tags(c)}
    assert Handout.from_notebook(ex, "ex05").checks == sol_checks
    assert all(RAISES_TAG in tags(c) for c in ex.cells if role(c) == "check")
    assert untouched(EXERCISES / EX05)


#: Two exercises are enough to show what generation touches (each costs a kernel run).
GEN_SAMPLE = (EX05, "ex09_loop_modes.ipynb")


def _gen_copy(tmp_path: Path) -> tuple[Path, Path]:
    """``solutions/`` and ``exercises/`` with :data:`GEN_SAMPLE`, both editions, up to date."""
    sol, out = tmp_path / "solutions", tmp_path / "exercises"
    for folder in (sol / "zh", out / "zh"):
        folder.mkdir(parents=True)
    for name in GEN_SAMPLE:
        for rel in (Path(name), Path("zh") / name):
            (sol / rel).write_bytes((SOLUTIONS / rel).read_bytes())
            (out / rel).write_bytes((EXERCISES / rel).read_bytes())
    return sol, out


def test_generate_leaves_edited_renamed_and_foreign_notebooks_alone(tmp_path: Path) -> None:
    from labkit.grading.cli import main as grading_main

    sol, out = _gen_copy(tmp_path)
    renamed = out / "ex05_ilqg_from_scratch-alice.ipynb"
    renamed.write_bytes((EXERCISES / EX05).read_bytes())  # a student's copy, not yet edited
    orphan_nb = copy.deepcopy(_read(EXERCISES / EX05))
    (out / "ex99_gone.ipynb").write_text(with_checksum(orphan_nb, "ex99_gone.ipynb"))
    (out / "zh" / "ex99_gone.ipynb").write_text(with_checksum(orphan_nb, "ex99_gone.ipynb"))
    notes = out / "notes.ipynb"
    _write(nbformat.v4.new_notebook(), notes)
    edited = (out / EX05).read_text().replace("write this part", "my attempt")
    (out / EX05).write_text(edited)
    before = {p.relative_to(out): p.read_bytes() for p in out.rglob("*.ipynb")}

    done = generate(sol, out)
    # the Chinese edition is generated too (its ex05 although the English one is left alone)
    assert done.written == []
    assert {p.relative_to(out) for p in done.removed} == {
        Path("ex99_gone.ipynb"),
        Path("zh/ex99_gone.ipynb"),
    }
    assert {p.name for p, _ in done.left_alone} == {EX05, renamed.name, notes.name}
    for name, data in before.items():
        if name.name != "ex99_gone.ipynb":
            assert (out / name).read_bytes() == data, name
    argv = ["generate", "--check", "--solutions", str(sol), "--exercises", str(out)]
    assert grading_main(argv) == 1  # the edited exercise is stale
    # --force rewrites the generated exercise (never the copies), and then it is up to date.
    done = generate(sol, out, force=True)
    assert done.written == [out / EX05]
    assert (out / EX05).read_bytes() == (EXERCISES / EX05).read_bytes()
    assert renamed.read_bytes() == before[Path(renamed.name)] and notes.exists()
    assert grading_main(argv) == 0


@pytest.mark.parametrize(
    "solution", sorted(SOLUTIONS.glob("ex[0-9][0-9]_*.ipynb")), ids=lambda p: p.stem
)
def test_each_committed_exercise_is_what_generation_gives_now(solution: Path) -> None:
    """The stubbed solution is the committed exercise (the kernel-run tags taken from it).

    Which cells raise is proved by nbmake running the exercise; this proves the rest
    without a kernel per exercise.
    """
    committed_path = EXERCISES / solution.name
    committed = _read(committed_path)
    raising = {c.get("id") for c in committed.cells if RAISES_TAG in tags(c)}
    ex = exercise_id_from_path(solution)
    nb = student_notebook(_read(solution), ex, f"solutions/{solution.name}")
    for cell in nb.cells:
        if cell.get("id") in raising:
            cell.metadata["tags"] = [*tags(cell), RAISES_TAG]
    assert with_checksum(nb, solution.name) == committed_path.read_text(encoding="utf-8"), (
        "exercises/ is stale: run `python -m labkit.grading generate`"
    )


def test_generate_without_solutions_is_an_error(tmp_path: Path) -> None:
    with pytest.raises(GradingError, match="no solution notebooks"):
        generate(tmp_path, tmp_path / "ex")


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
    for bad in ("homework.ipynb", "index05.ipynb", "ex5_x.ipynb"):
        with pytest.raises(GradingError, match="exNN"):
            exercise_id_from_path(bad)


# ------------------------------------------------------------------ the grader (real kernels)


def test_grading_notebook_drops_check_cells_by_id_and_appends_probes() -> None:
    ex = _read(EXERCISES / EX05)
    handout = Handout.from_notebook(ex, "ex05")
    sub = copy.deepcopy(ex)
    first = next(c for c in sub.cells if role(c) == "check")
    first.source = "print('I edited this')"
    sub.cells.remove(next(c for c in sub.cells if c["id"] == "ex05-check-run"))
    honest = nbformat.v4.new_code_cell("import labkit.grading  # I read the docs\nmine = 1")
    sub.cells.append(honest)
    probes = [(p, p.inputs(1)) for p in probes_of(get_exercise("ex05"))]
    run, cells, notes, answers = grading_notebook(sub, handout, probes, "@@tok@@")
    assert all(c["id"] not in handout.checks for c in run.cells)
    assert any(c.source == honest.source for c in run.cells)  # a student's cell is kept
    assert any("edited" in n and first["id"] in n for n in notes)
    assert any("removed" in n and "ex05-check-run" in n for n in notes)
    assert list(cells) == [p.name for p, _ in probes]
    assert all("@@tok@@" in run.cells[i].source for i in cells.values())
    assert answers == {"ex05.q1": ANSWER_PLACEHOLDER, "ex05.q2": ANSWER_PLACEHOLDER}


def test_solution_scores_full_and_the_exercise_zero(tmp_path: Path) -> None:
    subs = tmp_path / "subs"
    _write(_read(SOLUTIONS / EX05), subs / "alice" / EX05)
    _write(_read(EXERCISES / EX05), subs / "bob" / EX05)
    grades = grade(subs, options=Options(seed=7, time_limit=300), workers=2, progress=False)
    by = {g.name.split("/")[0]: g for g in grades}
    assert by["alice"].status == "graded" and by["alice"].points == EX05_POINTS, [
        r.line() for r in by["alice"].results
    ]
    assert by["bob"].status == "graded" and by["bob"].points == 0
    assert by["bob"].max_points == EX05_POINTS
    assert "not implemented" in by["bob"].results[0].message
    assert "22 iterations" in by["alice"].answers["ex05.q1"]  # the worked answer, collected
    rows = write_csv(grades, tmp_path / "g.csv").read_text().splitlines()
    assert rows[0].startswith("submission,exercise,status,points,max_points,ex05.linearize")


def test_cli_rejects_bad_limits_and_missing_paths(tmp_path: Path, capsys) -> None:
    from labkit import cli

    assert cli.main(["grade", str(EXERCISES / EX05), "--timeout", "0"]) == 2
    assert "--timeout must be > 0" in capsys.readouterr().err
    assert cli.main(["grade", str(tmp_path / "missing")]) == 2
    assert "no such file or folder" in capsys.readouterr().err
    (tmp_path / "empty").mkdir()
    assert cli.main(["grade", str(tmp_path / "empty")]) == 2
    assert "no notebooks" in capsys.readouterr().err


def test_course_map_names_every_graded_exercise() -> None:
    index = _read(REPO / "notebooks" / "00_index.ipynb")
    text = "\n".join(c.source for c in index.cells)
    assert "labkit grade" in text and "python -m labkit.grading generate" in text
    for master in sorted(SOLUTIONS.glob("ex[0-9][0-9]_*.ipynb")):
        assert f"solutions/{master.name}" in text and f"exercises/{master.name}" in text
