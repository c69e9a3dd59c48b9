"""Exercise 14's verdict matrix and the acceptance suite's own tests.

The solution writes its package with ``%%writefile`` cells, so the namespace the
grader probes is built here by writing those cells' files into a temporary folder
and importing the package from there (:func:`package`). A variant is the same
package with one cell's text edited: the worked testbed written another way
(full points), or one capability removed (it loses exactly that item's check,
and the message names the item), on hidden draws.
"""

from __future__ import annotations

import importlib
import os
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path

import nbformat
import pytest

from labkit import acceptance
from tests import verdicts
from tests.verdicts import HIDDEN_SEEDS, assert_covers, assert_verdict, correct, mistake, notebook

EX = "ex14"
PACKAGE = "interactive_control_lab"
#: The public draw and two hidden ones per variant: the probes run real episodes (CPU budget).
SEEDS = (None, *HIDDEN_SEEDS[:2])
_ROOT = Path(tempfile.mkdtemp(prefix="labkit_ex14_"))
#: Which entry point a cell's file reaches (a variant replaces only that one).
ENTRY = {"ex14-diagnose": "diagnose", "ex14-replay": "tool_path"}


def _files(edits: dict[str, tuple[tuple[str, str], ...]]) -> dict[str, str]:
    """The package's files from the solution's ``%%writefile`` cells, with ``edits`` made."""
    out = {}
    for cell in nbformat.read(notebook(EX), as_version=4).cells:
        if cell.cell_type != "code" or not cell.source.startswith("%%writefile"):
            continue
        head, body = cell.source.split("\n", 1)
        for old, new in edits.get(cell.id, ()):
            assert old in body, f"{old!r} is not in cell {cell.id}"
            body = body.replace(old, new, 1)
        out[head.split()[1]] = body + "\n"
    return out


def package(edits: dict[str, tuple[tuple[str, str], ...]] | None = None) -> dict:
    """The package written with ``edits`` into a fresh folder and imported: its entry points."""
    folder = Path(tempfile.mkdtemp(dir=_ROOT))
    for rel, text in _files(edits or {}).items():
        path = folder / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text, encoding="utf-8")
    for sub in ("controllers", "tools"):
        (folder / PACKAGE / sub / "__init__.py").touch()

    def purge() -> None:
        for name in [n for n in sys.modules if n.split(".")[0] == PACKAGE]:
            del sys.modules[name]

    purge()
    sys.path.insert(0, str(folder))
    try:
        pkg = importlib.import_module(PACKAGE)
    finally:
        sys.path.remove(str(folder))
        purge()  # the functions keep their modules; the next variant imports its own
    return {"build": pkg.build, "tool_path": pkg.tool_path, "diagnose": pkg.diagnose}


def _solution() -> dict:
    if EX not in verdicts._BASE:
        verdicts._BASE[EX] = package()
    return verdicts._BASE[EX]


def edit(cell_id: str, *edits: tuple[str, str]) -> Callable[[dict], dict]:
    """A variant's ``make``: the package with one cell edited; only its entry point replaced."""

    def make(ns: dict) -> dict:
        name = ENTRY.get(cell_id, "build")
        return {name: package({cell_id: edits})[name]}

    return make


VARIANTS = [
    correct("another bracket factor", edit("ex14-testbed", ("STEP = 1.1", "STEP = 1.25"))),
    correct(
        "state replay through mj_forward with velocities",
        edit(
            "ex14-replay",
            ("mujoco.mj_kinematics(model, data)", "mujoco.mj_forward(model, data)"),
            (
                "        data.qpos[:] = log.qpos[i]\n",
                "        data.qpos[:] = log.qpos[i]\n        data.qvel[:] = log.qvel[i]\n",
            ),
        ),
    ),
    correct(
        "keys as a table of actions",
        edit(
            "ex14-testbed",
            (
                '        if k == " ":\n            return s.toggle_pause()\n'
                '        if k == ".":\n            return s.step_once()\n'
                '        if k == "r":\n            return s.reset(self.keyframe)\n',
                '        simple = {" ": s.toggle_pause, ".": s.step_once,\n'
                '                  "r": lambda: s.reset(self.keyframe)}\n'
                "        if k in simple:\n            return simple[k]()\n",
            ),
        ),
    ),
    mistake(
        "space does nothing",
        edit("ex14-testbed", ("return s.toggle_pause()", "return 0")),
        "ex14.pause",
        "acceptance item 1 (pause / single step / reset): space did not pause",
    ),
    mistake(
        "reset to qpos0",
        edit("ex14-testbed", ("return s.reset(self.keyframe)", "return s.reset()")),
        "ex14.pause",
        "acceptance item 1 (pause / single step / reset): 'r' does not go back to the run's start",
    ),
    mistake(
        "stiffness written past the session",
        edit(
            "ex14-testbed",
            (
                "return s.set_param(self.stiffness, min(max(value, spec.low), spec.high))",
                "s.params.set(self.stiffness, min(max(value, spec.low), spec.high))\n"
                "            return 0",
            ),
        ),
        "ex14.stiffness",
        "acceptance item 2 (stiffness keys [ and ], logged)",
    ),
    mistake(
        "IK aims at the target's pose in the model",
        edit(
            "ex14-mink",
            (
                "[data.mocap_quat[m], data.mocap_pos[m]]",
                '[model.body("target").quat, model.body("target").pos]',
            ),
        ),
        "ex14.drag",
        "acceptance item 3 (mocap drag moves the end effector)",
    ),
    mistake(
        "render period not passed on",
        edit(
            "ex14-testbed",
            (
                "lab = Lab(run, spec, log=True, render_dt=render_dt)",
                "lab = Lab(run, spec, log=True)",
            ),
        ),
        "ex14.rates",
        "acceptance item 4 (control and render rates independent)",
    ),
    mistake(
        "push duration ignored",
        edit(
            "ex14-testbed",
            ("(0.0, 1.0, 0.0), duration=push_duration", "(0.0, 1.0, 0.0), duration=0.1"),
        ),
        "ex14.push",
        "acceptance item 5 (push key: a short pulse, its window logged): the pulse lasts",
    ),
    mistake(
        "mode not logged",
        edit("ex14-logger", (', "mode": float(MODES[self.mode])', "")),
        "ex14.log",
        "acceptance item 6 (log holds time/qpos/qvel/ctrl/target/mode): the log has no q_mode",
    ),
    mistake(
        "state replay without kinematics",
        edit("ex14-replay", ("        mujoco.mj_kinematics(model, data)\n", "")),
        "ex14.replay",
        "acceptance item 7 (state replay reproduces the run)",
    ),
    mistake(
        "constraint force left out",
        edit("ex14-diagnose", ('        "constraint": data.qfrc_constraint.copy(),\n', "")),
        "ex14.diagnose",
        "no constraint term",
    ),
    mistake(
        "bias force with the wrong sign",
        edit("ex14-diagnose", ('"bias": -data.qfrc_bias,', '"bias": data.qfrc_bias.copy(),')),
        "ex14.diagnose",
        "wrong sign",
    ),
]


@pytest.mark.parametrize("variant", VARIANTS, ids=[v.name for v in VARIANTS])
def test_verdict(variant) -> None:
    _solution()
    assert_verdict(EX, variant, SEEDS)


def test_the_matrix_covers_every_check() -> None:
    assert_covers(EX, VARIANTS)


def test_the_public_suite_passes_on_the_worked_testbed() -> None:
    """run_suite: every item holds on the solution's package (the notebook's printout)."""
    from types import SimpleNamespace

    pkg = SimpleNamespace(**_solution())
    assert acceptance.run_suite(pkg) == dict.fromkeys(acceptance.ITEMS)


def test_the_pytest_form_fails_naming_the_item(tmp_path: Path, capsys) -> None:
    """``pytest_suite`` on a testbed that logs no mode: exit 1, item 6 named, the other six pass."""
    for rel, text in _files({"ex14-logger": ((', "mode": float(MODES[self.mode])', ""),)}).items():
        path = tmp_path / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text, encoding="utf-8")
    for sub in ("controllers", "tools"):
        (tmp_path / PACKAGE / sub / "__init__.py").touch()
    assert acceptance.pytest_suite(PACKAGE, cwd=str(tmp_path)) == 1
    out = capsys.readouterr().out
    assert "6-log" in out and "acceptance item 6" in out and "1 failed, 6 passed" in out, out


def test_every_hidden_push_window_differs_from_the_mistaken_default() -> None:
    """The 'push duration ignored' row can only fail when no draw is the 0.1 s default."""
    import numpy as np

    from labkit.grading.checks import ex14

    for seed in HIDDEN_SEEDS[:2]:
        assert ex14.draw_push(np.random.default_rng(seed))["push_duration"] != 0.1


def test_the_module_is_a_pytest_suite() -> None:
    """``test_acceptance`` is parametrized over the seven items (what pytest collects)."""
    from labkit.acceptance import suite

    marks = suite.test_acceptance.pytestmark
    (param,) = [m for m in marks if m.name == "parametrize"]
    assert [p.id for p in param.args[1]] == [f"{i.number}-{k}" for k, i in acceptance.ITEMS.items()]
    assert os.path.basename(suite.__file__) == "suite.py"


def test_the_points_in_prose_are_the_registry_s() -> None:
    """The notebook's "(8 points)", one per check but diagnose's too, and the course maps' rows."""
    from labkit.grading import get_exercise

    exercise = get_exercise(EX)
    assert exercise.max_points == 8
    assert {c.points for c in exercise.checks.values()} == {1}
    cells = nbformat.read(notebook(EX), as_version=4).cells
    assert "**Grading** (8 points)" in cells[0].source
    for index, row in (
        ("notebooks/00_index.ipynb", "| Ex 14 The interactive-control testbed"),
        ("notebooks/zh/00_index.ipynb", "| 练习 14 交互式控制实验台"),
    ):
        text = "\n".join(c.source for c in nbformat.read(verdicts.REPO / index, as_version=4).cells)
        line = next(ln for ln in text.splitlines() if ln.startswith(row))
        assert line.split("|")[3].strip() == "8", line
