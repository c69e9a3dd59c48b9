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
import numpy as np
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
POINTS = {"ex02": 8.0, "ex03": 8.0, "ex07": 8.0, "ex08": 7.0}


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


# ------------------------------------------------------------------ ex02: singularity


def test_ex02_a_pseudo_inverse_without_damping_loses_dls_step() -> None:
    ns = solution("ex02")
    ns["dls_step"] = lambda J, e, damping: np.linalg.pinv(J) @ e
    for seed in (None, 8):
        r = grade_in_process("ex02", ns, seed)
        assert r["ex02.dls_step"].points == 0
        assert "dls_step at damping 1e-06 is off by" in r["ex02.dls_step"].message


def test_ex02_damping_squared_twice_loses_dls_step_and_the_table() -> None:
    ns = solution("ex02")
    # damping is already lambda^2: squaring it again is the chapter's other convention
    ns["dls_step"] = lambda J, e, d: J.T @ np.linalg.solve(J @ J.T + d**2 * np.eye(6), e)
    r = grade_in_process("ex02", ns, None)
    assert_loses_only(r, {"ex02.dls_step", "ex02.table"}, "damping")
    assert "dls_step at damping 1e-06 is off by" in r["ex02.dls_step"].message
    assert "differs from the grader's run" in r["ex02.table"].message


def test_ex02_the_largest_singular_value_loses_sigma_min() -> None:
    ns = solution("ex02")
    ns["sigma_min"] = lambda J: float(np.linalg.svd(J, compute_uv=False)[0])
    r = grade_in_process("ex02", ns, 4)
    assert_loses_only(r, {"ex02.sigma_min"}, "sigma_min(J) is off by")


def test_ex02_a_half_step_loop_loses_the_table() -> None:
    ns = solution("ex02")
    good_step, good_track = ns["dls_step"], ns["track"]

    def half_track(q_start, target_pos, target_quat, damping, steps):
        ns["dls_step"] = lambda J, e, d: 0.5 * good_step(J, e, d)  # gain 0.5, not a full step
        try:
            return good_track(q_start, target_pos, target_quat, damping, steps)
        finally:
            ns["dls_step"] = good_step

    ns["track"] = half_track
    r = grade_in_process("ex02", ns, None)
    assert_loses_only(r, {"ex02.table"}, "differs from the grader's run of the same loop")


# ------------------------------------------------------------------ ex03: constrained vs DLS


def test_ex03_mink_without_the_configuration_limit_loses_within_limits() -> None:
    ns = solution("ex03")
    good = ns["ik_problem"]

    def no_range(q0, target_pos, target_quat, velocity_scale=None):
        tasks, limits = good(q0, target_pos, target_quat, velocity_scale)
        return tasks, [lim for lim in limits if not isinstance(lim, ns["mink"].ConfigurationLimit)]

    ns["ik_problem"] = no_range
    r = grade_in_process("ex03", ns, 2)
    assert r["ex03.within_limits"].points == 0
    assert "the ConfigurationLimit is missing" in r["ex03.within_limits"].message
    assert r["ex03.unconstrained"].status == "pass"


def test_ex03_an_unscaled_velocity_limit_loses_velocity() -> None:
    ns = solution("ex03")
    good = ns["ik_problem"]
    ns["ik_problem"] = lambda q0, p, r, velocity_scale=None: good(
        q0,
        p,
        r,
        None if velocity_scale is None else 1.0,  # forgot to scale the speeds
    )
    r = grade_in_process("ex03", ns, None)
    assert_loses_only(r, {"ex03.velocity"}, "at velocity_scale=0.5, joint")


# ------------------------------------------------------------------ ex07: OSC nullspace


# (ex07's mistakes: tests/test_verdicts_ex07.py)


# ------------------------------------------------------------------ ex08: tightened joint4


def test_ex08_the_chapters_jnt_range_index_tightens_joint5_and_loses_both_mink_checks() -> None:
    ns = solution("ex08")

    def by_index(model):  # the chapter's model.jnt_range[4]: that row is joint5
        model.jnt_range[4] = [-1.0, 1.0]
        return model

    ns["tighten_joint4"] = by_index  # limited_ik tightens its own copy with it
    r = grade_in_process("ex08", ns, 12)
    assert r["ex08.tightened"].points == 0
    assert "changed the range of joint5" in r["ex08.tightened"].message
    assert "jnt_range[4] is joint5" in r["ex08.tightened"].message
    assert r["ex08.respects_limit"].points == 0
    assert "past the tightened limit -1" in r["ex08.respects_limit"].message
    assert r["ex08.unconstrained_violates"].status == "pass"
