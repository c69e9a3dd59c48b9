"""The student's wheel holds no answers (issue 19; the split of /docs/grading.md, "Two parts").

Builds the student distribution (``labkit``, the repository root) with
hatchling's own builder into a temporary folder and reads the wheel:

* no worked solution: no ``_solutions/`` folder, no notebook with a solution
  marker (``# BEGIN SOLUTION`` / ``<!-- BEGIN SOLUTION -->`` opening a line);
* no instructor module: nothing of ``labkit_instructor`` (hidden drawers,
  judges, references, rubrics), no ``arm_reference.py``;
* no rubric: the text of no split exercise's rubric, in any file;

then installs it with pip into a fresh virtual environment (no system
site-packages, no dependencies) and asks that interpreter's import system:
``importlib.util.find_spec`` of the instructor's modules is ``None`` there.

Exercises not split yet still carry their rubrics in the public module: the
rubric scan covers the split ones (``Exercise.split``), which grow to all.
"""

from __future__ import annotations

import importlib.util
import json
import re
import subprocess
import sys
import venv
import zipfile
from pathlib import Path

import pytest

from labkit.grading.registry import exercises, get_exercise

REPO = Path(__file__).resolve().parents[1]
MARKER = re.compile(r"^\s*(#|<!--)\s*BEGIN SOLUTION", re.MULTILINE)
#: The instructor's modules a student's interpreter must not find.
HIDDEN_MODULES = ("labkit_instructor", "labkit_instructor.checks", "labkit_instructor.expected")

hatchling = pytest.importorskip("hatchling.builders.wheel", reason="hatchling builds the wheel")


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("wheel")
    built = hatchling.WheelBuilder(str(REPO)).build(directory=str(out), versions=["standard"])
    return Path(next(iter(built)))


def _split() -> list[str]:
    return [ex for ex in exercises() if get_exercise(ex, hidden=False).split]


def test_the_wheel_holds_no_solution_instructor_module_or_rubric(wheel: Path) -> None:
    rubrics = {
        (ex, q.name): q.rubric.strip()[:80]
        for ex in _split()
        for q in get_exercise(ex).questions.values()
        if len(q.rubric.strip()) >= 30
    }
    assert rubrics, "no rubric to look for: is the instructor's part installed?"
    with zipfile.ZipFile(wheel) as zf:
        names = zf.namelist()
        assert any(n.startswith("labkit/_exercises/") for n in names)  # the read is real
        assert not [n for n in names if "_solutions/" in n]
        assert not [n for n in names if n.startswith("labkit_instructor")]
        assert not [n for n in names if n.endswith("arm_reference.py")]
        marked, rubric_in = [], []
        for name in names:
            text = zf.read(name).decode("utf-8", errors="replace")
            if name.endswith(".ipynb"):
                text = "\n".join("".join(c["source"]) for c in json.loads(text)["cells"])
            if MARKER.search(text):
                marked.append(name)
            rubric_in += [(name, key) for key, r in rubrics.items() if r in text]
    assert marked == [] and rubric_in == []


def test_a_fresh_environment_with_the_wheel_finds_no_instructor_module(
    wheel: Path, tmp_path: Path
) -> None:
    env = tmp_path / "venv"
    venv.EnvBuilder(with_pip=False, system_site_packages=False).create(env)
    python = env / "bin" / "python"
    pip = [sys.executable, "-m", "pip", "--python", str(python), "install"]
    run = subprocess.run(
        [*pip, "--no-deps", "--no-index", "-q", str(wheel)],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert run.returncode == 0, run.stderr[-2000:]
    probe = f"""
import importlib.machinery, importlib.util, json, pathlib, sysconfig
site = pathlib.Path(sysconfig.get_paths()["purelib"])
checks = site / "labkit" / "grading" / "checks"
def found(module):
    try:
        return importlib.util.find_spec(module) is not None
    except ModuleNotFoundError:  # its parent package is not there either
        return False
print(json.dumps({{
    "labkit": str(importlib.util.find_spec("labkit").origin),
    "hidden": [m for m in {list(HIDDEN_MODULES)!r} if found(m)],
    # found by the path finder, without importing labkit's parents (no dependencies here)
    "arm_reference": importlib.machinery.PathFinder.find_spec("arm_reference", [str(checks)])
    is not None,
    "checks": sorted(p.name for p in checks.glob("ex*.py")),
    "solutions": sorted(str(p) for p in site.rglob("*") if "_solutions" in p.parts),
}}))
"""
    found = subprocess.run(
        [str(python), "-I", "-c", probe], capture_output=True, text=True, timeout=60, check=False
    )
    assert found.returncode == 0, found.stderr
    seen = json.loads(found.stdout)
    assert seen["labkit"].startswith(str(env))  # the wheel's labkit, not the checkout's
    assert seen["checks"], "the public checks are in the wheel"
    assert seen["hidden"] == [] and seen["arm_reference"] is False and seen["solutions"] == []
    # the same question asked of this (the instructor's) environment does find them
    assert importlib.util.find_spec(HIDDEN_MODULES[0]) is not None
