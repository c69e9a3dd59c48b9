"""The arm exercises 2, 3, 7 and 8: the solutions score full, the exercises 0, mistakes lose points.

In-process, as docs/grading.md 2.4 describes: each solution's cells run once
(module fixture, no kernel), then the probes and judges are called directly
as the grader calls them, on the public inputs and on hidden draws. One real
kernel grades the unmodified exercises (every check "not implemented").
"""

from __future__ import annotations

import contextlib
import io
import json
import types
from pathlib import Path

import matplotlib
import nbformat
import pytest

from labkit.grading import get_exercise
from labkit.grading import probe as probing
from labkit.grading.generate import CHECK_TAG, tags
from labkit.grading.grader import Options, grade, probes_of
from labkit.grading.judge import CheckResult, judge

matplotlib.use("Agg")

REPO = Path(__file__).resolve().parents[1]
NOTEBOOKS = {
    "ex02": "ex02_singularity.ipynb",
    "ex03": "ex03_constrained_ik.ipynb",
    "ex07": "ex07_osc_nullspace.ipynb",
    "ex08": "ex08_joint_limit_ik.ipynb",
}
POINTS = {"ex02": 8.0, "ex03": 8.0, "ex07": 8.0, "ex08": 9.0}


def _namespace(name: str) -> dict:
    """Execute a solution's code cells in-process, skipping self-checks and plots."""
    ns: dict = {}
    path = REPO / "solutions" / NOTEBOOKS[name]
    with contextlib.redirect_stdout(io.StringIO()):
        for cell in nbformat.read(path, as_version=4).cells:
            if cell.cell_type != "code" or CHECK_TAG in tags(cell) or "plt." in cell.source:
                continue
            exec(compile(cell.source, str(path), "exec"), ns)
    return ns


_CACHE: dict[str, dict] = {}


def solution(name: str) -> dict:
    """A fresh copy of the solution's namespace (its cells run once per test session).

    The notebook's functions are rebound to the copy, so that replacing one function by a
    mistake reaches the functions that call it (``track`` calls ``dls_step``).
    """
    if name not in _CACHE:
        _CACHE[name] = _namespace(name)
    base = _CACHE[name]
    ns = dict(base)
    for key, value in base.items():
        if isinstance(value, types.FunctionType) and value.__globals__ is base:
            ns[key] = types.FunctionType(
                value.__code__, ns, value.__name__, value.__defaults__, value.__closure__
            )
    return ns


def grade_in_process(ex: str, ns: dict, seed: int | None) -> dict[str, CheckResult]:
    """Probe ``ns`` and judge it as the grader does (hidden inputs for ``seed``)."""
    exercise = get_exercise(ex)
    out = {}
    for p in probes_of(exercise):
        inputs = p.inputs(seed)
        probed = json.loads(json.dumps(probing.run(p, ns, inputs)))
        for c in exercise.checks.values():
            if c.probe is p:
                out[c.name] = judge(c, inputs, probed, public=seed is None)
    return out


def assert_full(ex: str, results: dict[str, CheckResult]) -> None:
    assert {n: r.status for n, r in results.items()} == {n: "pass" for n in results}, [
        r.line() for r in results.values()
    ]
    assert sum(r.points for r in results.values()) == POINTS[ex] == get_exercise(ex).max_points


def assert_loses_only(results: dict[str, CheckResult], lost: set[str], message: str) -> None:
    for name in lost:
        assert results[name].points == 0, results[name].line()
        assert message in results[name].message, results[name].line()
    assert all(r.status == "pass" for n, r in results.items() if n not in lost), [
        r.line() for r in results.values()
    ]


# ------------------------------------------------------------------ every exercise


@pytest.mark.parametrize("ex", sorted(NOTEBOOKS))
@pytest.mark.parametrize("seed", [None, 3, 17])
def test_solution_passes_every_check_public_and_hidden(ex: str, seed: int | None) -> None:
    assert_full(ex, grade_in_process(ex, solution(ex), seed))


def test_the_exercises_score_zero_in_a_real_kernel(tmp_path: Path) -> None:
    subs = tmp_path / "subs"
    for ex, name in NOTEBOOKS.items():
        nb = nbformat.read(REPO / "exercises" / name, as_version=4)
        (subs / ex).mkdir(parents=True)
        nbformat.write(nb, subs / ex / name)
    grades = grade(subs, options=Options(seed=5, time_limit=300), workers=2, progress=False)
    assert len(grades) == len(NOTEBOOKS)
    for g in grades:
        assert g.status == "graded" and g.points == 0, g.name
        assert g.max_points == POINTS[g.exercise]
        assert all("not implemented" in r.message for r in g.results), [r.line() for r in g.results]


# (ex02, ex03, ex07 and ex08's mistakes: tests/test_verdicts_exNN.py)
