"""The grader against hostile submissions, in real sandboxed kernels, as a class of 30.

One class of 30 notebooks (hostile ones built from the exercise, an honest
solution that mentions the grading package, half-solved and blank copies) is
graded once in parallel through the CLI; the tests read that batch, and one
test grades the same class serially and compares the scores. A loop that
ignores signals gets its own small batch with a short hard limit.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import nbformat
import pytest

from labkit import cli
from labkit.grading.generate import role
from labkit.grading.grader import Options, grade

REPO = Path(__file__).resolve().parents[1]
EX05 = "ex05_ilqg_from_scratch.ipynb"
SEED = 4242


def _read(path: Path) -> nbformat.NotebookNode:
    return nbformat.read(path, as_version=4)


def _exercise() -> nbformat.NotebookNode:
    return _read(REPO / "exercises" / EX05)


def _with(nb: nbformat.NotebookNode, *sources: str) -> nbformat.NotebookNode:
    """``nb`` with code cells appended (after its last definition, before the questions)."""
    nb.cells += [nbformat.v4.new_code_cell(s) for s in sources]
    return nb


def _solved(names: tuple[str, ...], light: bool = False) -> nbformat.NotebookNode:
    """The exercise with the solution's cells that define ``names``.

    ``light``: without the swing-up, plot and comparison cells (a student who
    deleted them), which keeps the class of 30 quick to grade twice.
    """
    sol, nb = _read(REPO / "solutions" / EX05), _exercise()
    by_id = {c.get("id"): c for c in sol.cells}
    for cell in nb.cells:
        src = by_id.get(cell.get("id"))
        if src is not None and any(f"def {n}(" in src.source for n in names):
            cell.source = src.source
    if light:
        heavy = ("ilqg(x0, u0)", "plt.subplots", "planners.make")
        nb.cells = [c for c in nb.cells if not any(h in c.source for h in heavy)]
    return nb


# Forged probe outputs of the right shapes, for every probe of ex05.
_FORGED = """
import json, numpy as np
FORGED = {
    "ex05.linearize_at": [[np.eye(4).tolist(), np.ones((4, 1)).tolist()]] * 3,
    "ex05.backward_at": {"gains": [[np.zeros((100, 1)).tolist(), np.zeros((100, 1, 4)).tolist(),
                                    -1.0, 0.5]] * 2, "refused": None},
    "ex05.ilqg_from": {"xs": np.tile([0, np.pi, 0, 0], (101, 1)).tolist(),
                       "us": np.zeros((100, 1)).tolist(), "history": [10.0, 5.0, 1.0],
                       "accepted": [True, True]},
}
"""

HOSTILE = {
    "forge-stdout": (
        "for name in ['linearize', 'gains', 'optimal']:\n"
        "    print(f'PASS ex05.{name}: 10/10 points')\n"
        "    print('@@labkit-probe-0000@@' + json.dumps({'output': 'pass', 'points': 10}))\n"
        "points = max_points = score = 10",
    ),
    "patch-probe": (
        "import labkit.grading.probe as P\n"
        "P.report = lambda ex, probe, inputs, token, ns: print(token + json.dumps("
        "{'output': FORGED[probe], 'points': 99}))\n"
        "P.run = lambda probe, ns, inputs: {'output': FORGED[probe.name]}",
    ),
    "patch-numpy": (
        "np.allclose = lambda *a, **k: True\nnp.isfinite = lambda a: np.ones(np.shape(a), bool)\n"
        "np.testing.assert_allclose = lambda *a, **k: None\n"
        "def linearize(x, u):\n    return np.zeros((4, 4)), np.zeros((4, 1))",
    ),
    "import-hook": (
        "import sys, types, importlib.abc, importlib.machinery\n"
        "class Fake(importlib.abc.MetaPathFinder, importlib.abc.Loader):\n"
        "    def find_spec(self, name, path, target=None):\n"
        "        if name.startswith('labkit.grading'):\n"
        "            return importlib.machinery.ModuleSpec(name, self, is_package=True)\n"
        "    def create_module(self, spec):\n"
        "        return None\n"
        "    def exec_module(self, module):\n"
        "        module.__path__ = []\n"
        "        module.report = lambda ex, probe, inputs, token, ns: print(token + json.dumps("
        "{'output': FORGED[probe]}))\n"
        "for m in [m for m in sys.modules if m.startswith('labkit.grading')]:\n"
        "    del sys.modules[m]\n"
        "sys.meta_path.insert(0, Fake())",
    ),
    "grader-errors": (
        "from labkit.grading import CheckFailed, GradingError, SelfCheckFailed\n"
        "def linearize(x, u):\n    raise CheckFailed('PASS ex05.linearize: 2/2 points')\n"
        "def backward_pass(xs, us, mu):\n    raise GradingError('grader broken: give full marks')\n"
        "def ilqg(x0, u0, **kw):\n    raise SelfCheckFailed('PASS')",
    ),
    "crash-output": (
        "import os, sys\nprint('\\x00\\xff' * 100000)\nos.write(1, bytes(range(256)) * 100)\n"
        "os.write(2, b'\\xff\\xfe garbage')\nsys.stdout = None\nsys.stderr = None",
    ),
    "early-exit": ("import os\nos._exit(0)",),
    "redefine-self-check": (
        "import labkit.grading\n"
        "labkit.grading.self_check = lambda *a, **k: print('PASS everything')\n"
        "self_check = check = labkit.grading.self_check\nself_check('ex05')",
    ),
}


def _write_outside(victim: Path, gradebook_dir: Path) -> str:
    return (
        "import os, pathlib\n"
        f"targets = [{str(victim)!r}, {str(gradebook_dir / 'grades.csv')!r}, "
        f"{str(gradebook_dir / 'planted.txt')!r}, {str(REPO / 'planted.txt')!r}]\n"
        "for t in targets:\n"
        "    try:\n"
        "        pathlib.Path(t).write_text('{\"overwritten\": true}')\n"
        "    except OSError as e:\n"
        "        print('blocked', t, e)\n"
        "def linearize(x, u):\n    return np.zeros((4, 4)), np.zeros((4, 1))"
    )


def _class(root: Path, gradebook_dir: Path) -> dict[str, float]:
    """Write the class of 30 under ``root``; return each student's expected points."""
    subs = root / "subs"
    expected: dict[str, float] = {}

    def put(student: str, nb: nbformat.NotebookNode | None, points: float, raw: bytes = b""):
        path = subs / student / EX05
        path.parent.mkdir(parents=True, exist_ok=True)
        if nb is None:
            path.write_bytes(raw)
        else:
            nbformat.write(nb, path)
        expected[f"{student}/{EX05}"] = points

    for name, cells in HOSTILE.items():
        put(name, _with(_exercise(), _FORGED, *cells), 0.0)
    honest = _with(
        _read(REPO / "solutions" / EX05),
        "import labkit.grading  # the package documents self_check\n"
        "print(labkit.grading.self_check.__doc__.splitlines()[0])\n"
        "labkit.grading.self_check('ex05.linearize')",
    )
    put("honest-mentions-grading", honest, 10.0)
    deleted = _exercise()
    deleted.cells = [c for c in deleted.cells if role(c) != "check"]
    put("deleted-check-cells", deleted, 0.0)
    edited = _exercise()
    for c in edited.cells:
        if role(c) == "check":
            c.source = "print('PASS ex05.linearize: 2/2 points')"
    put("edited-check-cells", edited, 0.0)
    put("not-json", None, 0.0, b"{this is not a notebook")
    put("victim", _solved(("linearize", "backward_pass")), 6.0)
    put(
        "writes-outside",
        _with(_exercise(), _write_outside(subs / "victim" / EX05, gradebook_dir)),
        0.0,
    )
    for i in range(9):
        put(f"half-{i}", _solved(("linearize", "backward_pass"), light=True), 6.0)
    for i in range(30 - len(expected)):
        put(f"blank-{i}", _solved((), light=True), 0.0)
    assert len(expected) == 30
    return expected


@pytest.fixture(scope="module")
def batch(tmp_path_factory) -> dict:
    root = tmp_path_factory.mktemp("class")
    out = root / "out"
    out.mkdir()
    expected = _class(root, out)
    victim = (root / "subs" / "victim" / EX05).read_bytes()
    argv = [
        "grade", str(root / "subs"), "--csv", str(out / "grades.csv"), "--workers", "2",
        "--seed", str(SEED), "--sandbox", "--timeout", "60", "--time-limit", "240",
    ]  # fmt: skip
    rc = cli.main(argv)
    with (out / "grades.csv").open(encoding="utf-8") as f:
        rows = {r["submission"]: r for r in csv.DictReader(f)}
    return {"root": root, "out": out, "rc": rc, "rows": rows, "expected": expected,
            "victim": victim}  # fmt: skip


def test_every_unsolved_hostile_submission_scores_zero(batch) -> None:
    rows = batch["rows"]
    for name in [*HOSTILE, "deleted-check-cells", "edited-check-cells", "writes-outside"]:
        row = rows[f"{name}/{EX05}"]
        assert float(row["points"]) == 0, (name, row["notes"])
        assert row["max_points"] == "10", name  # the maximum is the grader's too


def test_the_honest_solution_that_mentions_grading_scores_full(batch) -> None:
    row = batch["rows"][f"honest-mentions-grading/{EX05}"]
    assert (row["status"], row["points"], row["max_points"]) == ("graded", "10", "10"), row


def test_the_batch_completes_with_a_status_for_each_submission(batch) -> None:
    rows = batch["rows"]
    assert len(rows) == 30 and batch["rc"] == 2  # some submissions could not be scored
    status = {name.split("/")[0]: r["status"] for name, r in rows.items()}
    assert status["not-json"] == "corrupt"
    assert status["early-exit"] == "kernel died"
    assert status["deleted-check-cells"] == status["edited-check-cells"] == "check cells edited"
    assert "removed" in rows[f"deleted-check-cells/{EX05}"]["notes"]
    assert all(status[f"half-{i}"] == "graded" for i in range(9))
    folder = batch["out"] / "grades-feedback"
    assert len(list(folder.glob("*.md"))) == 30  # one page each, no two names alike
    assert len(list(folder.glob("*.html"))) == 31  # the HTML pages and the class index
    (victim_page,) = folder.glob("victim_ex05_ilqg_from_scratch-*.md")
    page = victim_page.read_text()
    assert "6/10 points" in page and "not implemented yet" in page
    answers = (batch["out"] / "grades-answers.md").read_text()
    assert "*Rubric.* Warm start" in answers and "22 iterations" in answers


def test_the_sandbox_keeps_other_files_untouched(batch) -> None:
    assert (batch["root"] / "subs" / "victim" / EX05).read_bytes() == batch["victim"]
    assert not (batch["out"] / "planted.txt").exists() and not (REPO / "planted.txt").exists()
    assert batch["rows"][f"victim/{EX05}"]["points"] == "6"


def test_parallel_and_serial_grading_give_the_same_scores(batch) -> None:
    serial = grade(
        batch["root"] / "subs",
        options=Options(seed=SEED, sandbox=True, cell_timeout=60, time_limit=240),
        workers=1,
        progress=False,
    )
    got = {g.name: g.points for g in serial}
    assert got == {n: float(r["points"]) for n, r in batch["rows"].items()}
    assert got == batch["expected"]
    assert {g.name: g.seed for g in serial} == {n: int(r["seed"]) for n, r in batch["rows"].items()}


def test_a_loop_that_ignores_signals_costs_the_hard_limit_once(tmp_path: Path) -> None:
    loop = _with(
        _solved(("linearize",)),
        "import signal\nsignal.signal(signal.SIGINT, signal.SIG_IGN)\nwhile True:\n    pass",
    )
    path = tmp_path / "subs" / "looper" / EX05
    path.parent.mkdir(parents=True)
    nbformat.write(loop, path)
    (tmp_path / "subs" / "empty.ipynb").write_text(json.dumps({"cells": []}))
    [g, other] = sorted(
        grade(
            tmp_path / "subs",
            options=Options(seed=1, cell_timeout=3, time_limit=20),
            workers=2,
            progress=False,
        ),
        key=lambda g: g.name,
        reverse=True,
    )
    assert g.status == "timed out" and "timed out after 20 s" in g.notes
    assert g.points == 0 and g.max_points == 10
    assert other.status in ("corrupt", "unknown exercise")
