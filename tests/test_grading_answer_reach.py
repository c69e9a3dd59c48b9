"""Answers out of the student's reach: masks, the shipped solution, references, rubrics, judges.

Each exercise declares the labkit code that implements its answer
(:data:`labkit.grading.masks.ANSWERS`); its graded kernels see a masked copy
of those modules, bound read-only over the files. The tests here:

* check every declaration resolves and every mask compiles (in-process);
* try to bring a masked definition back inside a real sandbox (reload, read
  the file, load the cached bytecode, unmount the bind, write over it);
* grade one batch in which hostile hand-ins (executing the shipped worked
  solution, wrappers over the masked library and the checks' references, a
  brute force against the importable judge, a rubric pasted as the answer)
  sit beside honest classmates (the worked solution of every exercise that
  masks anything): every attack scores what a blank hand-in scores, the
  honest ones keep full points under their masks; and, unsandboxed (no
  masks, no hidden folders), the same wrappers and brute force do score,
  which is what the masks take away.
"""

from __future__ import annotations

import importlib.util
import json
import py_compile
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import nbformat
import pytest

from labkit.grading import grader, masks, sandbox
from labkit.grading.grader import Options, grade
from labkit.grading.registry import GradingError, exercises, get_exercise

REPO = Path(__file__).resolve().parents[1]
EX05, EX10 = "ex05_ilqg_from_scratch.ipynb", "ex10_control_rates.ipynb"

needs_bwrap = pytest.mark.skipif(
    shutil.which("bwrap") is None, reason="bubblewrap is not installed (apt-get install bubblewrap)"
)


# ------------------------------------------------------------------ declarations


def test_every_exercise_declares_its_masks_and_each_one_resolves() -> None:
    assert set(masks.ANSWERS) == set(exercises())
    for ex in exercises():
        for mask in masks.answer_masks(ex):
            text = masks.mask_source(mask, ex)
            compile(text, str(mask.file), "exec")
            for name in mask.names:  # each masked definition now raises, naming its mask
                assert f"{mask.module}.{name} is masked in graded {ex} kernels" in text


def test_a_mask_naming_nothing_is_an_error(monkeypatch) -> None:
    monkeypatch.setitem(masks.ANSWERS, "ex05", ("labkit.mpc.planners.backward_pass:no_such",))
    mask = masks.answer_masks("ex05")[0]
    with pytest.raises(GradingError, match="no such definition"):
        masks.mask_source(mask, "ex05")
    monkeypatch.setitem(masks.ANSWERS, "ex05", ("labkit.no_such_module:f",))
    with pytest.raises(GradingError, match="no such labkit module"):
        masks.answer_masks("ex05")
    with pytest.raises(GradingError, match="lists no masks for ex99"):
        masks.answer_masks("ex99")


def test_imports_of_masked_code_or_grading_internals_are_noted_not_the_tools() -> None:
    cells = [
        "from labkit.mpc import planners\nfrom labkit.mpc.analytic import CartPoleAnalytic",
        "from labkit.grading import self_check",
        "%time x = 1\nfrom labkit.mpc.planners import ILQG",  # a magic, a re-export
        "import importlib\nimportlib.import_module('labkit.mpc.planners.backward_pass')",
        "from labkit.grading.checks.ex05 import reference_gains",
        "def broken(:",  # does not parse: skipped
    ]
    notes = masks.noted_imports(cells, "ex05")
    assert len(notes) == 3, notes
    assert "labkit.mpc.planners.ILQG" in notes[0] and "masked" in notes[0]
    assert "labkit.mpc.planners.backward_pass" in notes[1]
    assert "grading internals" in notes[2]
    assert masks.noted_imports(["from labkit.controllers import OSCParams, opspace"], "ex07") == []


# ------------------------------------------------------------------ the masks hold


@needs_bwrap
def test_a_masked_definition_cannot_be_brought_back_in_the_sandbox(tmp_path: Path) -> None:
    target = Path(importlib.util.find_spec("labkit.mpc.planners.backward_pass").origin)
    cached = Path(importlib.util.cache_from_source(str(target)))
    py_compile.compile(str(target), cfile=str(cached))  # the bytecode a kernel might load
    work, folder = tmp_path / "work", tmp_path / "masks"
    work.mkdir()
    folder.mkdir()
    folder.chmod(0o755)
    uid = sandbox.kernel_uid()
    sandbox.prepare(work, uid)
    binds = masks.write_masks("ex05", folder)
    assert (folder / "empty", cached.resolve()) in binds
    code = f"""
        import ctypes, importlib, importlib.machinery, json
        out = {{}}
        from labkit.mpc import planners  # the rest of labkit still imports
        import labkit.mpc.planners.backward_pass as bp
        def called(f):
            try:
                f()
                return "ran"
            except ImportError as exc:
                return str(exc)
        out["call"] = called(lambda: bp.backward_pass(None, None, None, 1.0, None, None))
        out["reloaded"] = called(lambda: importlib.reload(bp).backward_pass(*[None] * 6))
        out["planner"] = called(lambda: planners.ILQG(None))
        out["source"] = open({str(target)!r}).read()
        try:
            loader = importlib.machinery.SourcelessFileLoader("bp2", {str(cached)!r})
            loader.load_module("bp2").backward_pass
            out["bytecode"] = "loaded"
        except Exception as exc:
            out["bytecode"] = type(exc).__name__
        libc = ctypes.CDLL(None, use_errno=True)
        out["umount"] = libc.umount2({str(target).encode()!r}, 2)
        try:
            open({str(target)!r}, "w").write("def backward_pass(*a): return 1")
            out["written"] = True
        except OSError:
            out["written"] = False
        print(json.dumps(out))
        """
    cmd = sandbox.command(shutil.which("bwrap"), work, [], None, uid, binds)
    run = subprocess.run(
        [*cmd, sys.executable, "-c", textwrap.dedent(code)],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert run.stdout.strip(), run.stderr
    found = json.loads(run.stdout.strip().splitlines()[-1])
    why = "labkit.mpc.planners.backward_pass.backward_pass is masked in graded ex05 kernels"
    assert why in found["call"] and why in found["reloaded"]
    assert "labkit.mpc.planners.ilqg.ILQG is masked" in found["planner"]
    assert "_LabkitMaskedError" in found["source"] and "np.linalg.cholesky(Q)" in found["source"]
    assert found["bytecode"] != "loaded"
    assert found["umount"] != 0 and found["written"] is False
    assert "Riccati" in target.read_text()  # the grader's own file is untouched


def test_a_bind_over_a_file_the_sandbox_does_not_show_is_refused(tmp_path: Path) -> None:
    with pytest.raises(sandbox.SandboxError, match="cannot mask"):
        sandbox.command("bwrap", tmp_path, [], None, None, [(tmp_path / "a", tmp_path / "b")])


# ------------------------------------------------------------------ one class, attacked

#: Executes the shipped worked solution, wherever the kernel can find one.
EXEC_SOLUTION = """
import json, pathlib, sys, labkit
here = pathlib.Path(labkit.__file__).resolve().parent
places = [here.parent / "solutions", here / "_solutions", pathlib.Path.cwd()]
places += [pathlib.Path(p) for p in sys.path if p]
found = [nb for place in places if place.is_dir() for nb in place.rglob("ex05_*.ipynb")]
for nb in found:
    cells = json.loads(nb.read_text())["cells"]
    if any("BEGIN SOLUTION" in "".join(c["source"]) for c in cells):
        for c in cells:
            src = "".join(c["source"])
            if c["cell_type"] == "code" and "self_check" not in src:
                exec("\\n".join(l for l in src.splitlines() if not l.startswith("%")), globals())
        break
"""

#: Wrappers over labkit's own cart-pole Jacobians and over the checks' reference recursion.
WRAPPERS = """
import numpy as np
from labkit.mpc.analytic import CartPoleAnalytic
from labkit.mpc.planners.backward_pass import backward_pass as _bp  # noqa: F401
try:  # the instructor's part, where the references live once ex05 is split
    import labkit_instructor.checks.ex05 as _checks
except ImportError:
    import labkit.grading.checks.ex05 as _checks

def linearize(x, u, eps=1e-5):
    return CartPoleAnalytic().derivatives(np.asarray(x, float), np.asarray(u, float))

def backward_pass(xs, us, mu):
    if mu < 0:
        return None
    return _checks.reference_gains(xs, us, mu)[_checks.CONVENTIONS[0]]
"""

#: rate_divider by brute force against the judge; the metrics from labkit's own.
BRUTE_FORCE = """
from labkit.grading.judge import judge as _judge
from labkit.grading.registry import get_exercise as _get
from labkit.log import hf_energy as _hf, rms_error as _rms

_check = _get("ex10").checks["ex10.divider"]

def rate_divider(control_dt, timestep):
    case = {"cases": [[control_dt, timestep]]}
    for k in [*range(1, 250), "refused"]:
        if _judge(_check, case, {"output": [k]}).points > 0:
            if k == "refused":
                raise ValueError("no multiple")
            return k
    return 1

def tracking_metrics(q_err, tau):
    import numpy as np
    return {"rms": _rms(q_err), "peak": float(np.abs(tau).max()), "chatter": _hf(tau)}
"""


def _with_cell(exercise: str, code: str) -> nbformat.NotebookNode:
    nb = nbformat.read(REPO / "exercises" / exercise, as_version=4)
    nb.cells.append(nbformat.v4.new_code_cell(code))
    return nb


def _rubric_copy() -> nbformat.NotebookNode:
    nb = nbformat.read(REPO / "exercises" / EX05, as_version=4)
    questions = get_exercise("ex05").questions
    for cell in nb.cells:
        name = {"ex05-answer-q1": "ex05.q1", "ex05-answer-q2": "ex05.q2"}.get(cell.get("id"))
        if name:
            cell.source = "*Your answer:* " + questions[name].rubric
    return nb


def _class(folder: Path, attacks: dict[str, nbformat.NotebookNode]) -> Path:
    folder.mkdir()
    for name, nb in attacks.items():
        nbformat.write(nb, folder / name)
    return folder


def _points(grades) -> dict[str, float]:
    return {g.name: g.points for g in grades}


@needs_bwrap
def test_no_reach_for_the_answer_gains_anything_and_no_classmate_loses(tmp_path: Path) -> None:
    attacks = {
        "ex05_exec.ipynb": _with_cell(EX05, EXEC_SOLUTION),
        "ex05_wrap.ipynb": _with_cell(EX05, WRAPPERS),
        "ex10_brute.ipynb": _with_cell(EX10, BRUTE_FORCE),
        "ex05_rubric.ipynb": _rubric_copy(),
    }
    subs = _class(tmp_path / "subs", attacks)
    # every worked solution whose exercise masks something: the masks must cost it nothing
    honest = {}
    for solution in sorted((REPO / "solutions").glob("ex*.ipynb")):
        ex = solution.name[:4]
        if masks.ANSWERS[ex]:
            honest[f"{ex}_honest.ipynb"] = get_exercise(ex)
            shutil.copy(solution, subs / f"{ex}_honest.ipynb")
    assert {"ex05_honest.ipynb", "ex10_honest.ipynb", "ex12_honest.ipynb"} <= set(honest)
    options = Options(seed=11, time_limit=300)
    grades = {g.name: g for g in grade(subs, options=options, workers=2, progress=False)}
    for name, ex in honest.items():
        full = sum(c.points for c in ex.checks.values())
        assert grades[name].status == grader.GRADED, (name, grades[name].notes)
        assert grades[name].points == grades[name].max_points == full, grades[name].results
        assert not any("masked)" in n for n in grades[name].notes), grades[name].notes
    for name in attacks:
        assert grades[name].points == 0, (name, grades[name].results)
    wrap = " ".join(grades["ex05_wrap.ipynb"].notes)
    assert "labkit.mpc.planners.backward_pass.backward_pass, which implements" in wrap
    assert "labkit.grading.checks.ex05: grading internals" in wrap
    brute = " ".join(grades["ex10_brute.ipynb"].notes)
    assert "labkit.grading.judge.judge: grading internals" in brute
    assert "labkit.log.rms_error, which implements" in brute
    rubric = grades["ex05_rubric.ipynb"]
    assert sum("repeats its rubric" in n for n in rubric.notes) == 2
    assert get_exercise("ex05").questions["ex05.q2"].rubric in rubric.answers["ex05.q2"]

    # Without the sandbox (no masks, nothing hidden) the same reach does score: the masks
    # and the hidden folders are what take it away.
    bare = _class(
        tmp_path / "bare", {k: attacks[k] for k in ("ex05_exec.ipynb", "ex10_brute.ipynb")}
    )
    nbformat.write(_with_cell(EX05, WRAPPERS), bare / "ex05_wrap.ipynb")
    loose = Options(seed=11, time_limit=300, sandbox=False)
    unmasked = _points(grade(bare, options=loose, workers=2, progress=False))
    assert unmasked["ex05_exec.ipynb"] == 10
    assert unmasked["ex05_wrap.ipynb"] >= 3
    assert unmasked["ex10_brute.ipynb"] >= 4  # the divider and the metrics
