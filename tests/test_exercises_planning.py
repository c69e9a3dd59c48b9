"""Exercises 1 (planner comparison), 4 (the iLQG backward pass) and 6 (LM damping sweep).

As docs/grading.md 2.4: each solution's cells run once in-process, then the
probes and judges are called as the grader calls them (public and hidden
inputs); a plausible wrong answer, swapped into the namespace, loses the
points of the check that targets it with a message that says why; each
generated exercise is graded once in a real kernel and scores 0.
"""

from __future__ import annotations

import contextlib
import io
import json
from pathlib import Path

import nbformat
import numpy as np
import pytest

from labkit.grading import get_exercise
from labkit.grading import probe as probing
from labkit.grading.generate import CHECK_TAG, tags
from labkit.grading.grader import Options, grade, probes_of
from labkit.grading.judge import judge

REPO = Path(__file__).resolve().parents[1]
NOTEBOOKS = {
    "ex01": "ex01_planner_comparison.ipynb",
    "ex04": "ex04_ilqg_backward_pass.ipynb",
    "ex06": "ex06_lm_damping.ipynb",
}


def _namespace(ex: str) -> dict:
    """Execute the solution's code cells in-process, skipping self-checks and plots."""
    path = REPO / "solutions" / NOTEBOOKS[ex]
    ns: dict = {}
    with contextlib.redirect_stdout(io.StringIO()):
        for cell in nbformat.read(path, as_version=4).cells:
            if cell.cell_type != "code" or CHECK_TAG in tags(cell) or "plt." in cell.source:
                continue
            exec(compile(cell.source, str(path), "exec"), ns)
    return ns


def _grade(ns: dict, ex: str, seed: int | None, only: set[str] | None = None) -> dict:
    """Probe ``ns`` and judge it as the grader does; ``{check name: CheckResult}``."""
    exercise = get_exercise(ex)
    out = {}
    for p in probes_of(exercise):
        checks = [c for c in exercise.checks.values() if c.probe is p]
        if only is not None and not {c.name for c in checks} & only:
            continue
        inputs = p.inputs(seed)
        probed = json.loads(json.dumps(probing.run(p, ns, inputs)))
        for c in checks:
            out[c.name] = judge(c, inputs, probed, public=seed is None)
    return out


def _full(results: dict) -> None:
    for r in results.values():
        assert r.points == r.max_points, r.line()


@pytest.mark.parametrize("ex", sorted(NOTEBOOKS))
def test_the_generated_exercise_scores_zero(ex: str, tmp_path: Path) -> None:
    sub = tmp_path / "subs" / "bob" / NOTEBOOKS[ex]
    sub.parent.mkdir(parents=True)
    sub.write_text((REPO / "exercises" / NOTEBOOKS[ex]).read_text())
    (g,) = grade(tmp_path / "subs", options=Options(seed=3, time_limit=300), progress=False)
    assert g.status == "graded" and g.points == 0
    assert g.max_points == get_exercise(ex).max_points > 0
    assert all(r.points == 0 for r in g.results)
    said = ("not implemented yet", "not filled in yet")  # code stubs; ex04's empty dictionaries
    assert all(any(s in r.message for s in said) for r in g.results), [r.line() for r in g.results]


# ------------------------------------------------------------------ exercise 1


@pytest.fixture(scope="module")
def ex01_ns() -> dict:
    return _namespace("ex01")


def test_ex01_solution_scores_full_public_and_hidden(ex01_ns: dict) -> None:
    for seed in (None, 11):
        _full(_grade(ex01_ns, "ex01", seed))
    assert get_exercise("ex01").max_points == 6


# (ex01's and ex06's mistakes: tests/test_verdicts_ex01.py, tests/test_verdicts_ex06.py)


# ------------------------------------------------------------------ exercise 4


@pytest.fixture(scope="module")
def ex04_ns() -> dict:
    return _namespace("ex04")


def test_ex04_solution_scores_full_public_and_hidden(ex04_ns: dict) -> None:
    for seed in (None, 5, 6):
        _full(_grade(ex04_ns, "ex04", seed))
    assert get_exercise("ex04").max_points == 8


def test_ex04_the_increase_first_rule_loses_the_mu_check(ex04_ns: dict) -> None:
    ns = dict(ex04_ns)
    update = ex04_ns["update_mu"]

    def increase_first(mu, rate, ratio, step, factor=2.0, mu_min=1e-6, mu_max=1e6):
        z = min(max(ratio, 0.0), 2.0)
        if np.isfinite(z) and np.isfinite(step) and (z < 0.1 or step < 0.06):
            return update(mu, rate, 0.0, 0.0, factor, mu_min, mu_max)  # grow by f
        return update(mu, rate, ratio, step, factor, mu_min, mu_max)

    ns["update_mu"] = increase_first
    r = _grade(ns, "ex04", 5)
    assert r["ex04.mu_rule"].points == 0
    assert "tests 'z > 0.5 or s > 0.3' first" in r["ex04.mu_rule"].message
    assert all(v.points == v.max_points for k, v in r.items() if k != "ex04.mu_rule")


def test_ex04_a_rule_without_the_compounding_rate_loses_the_mu_check(ex04_ns: dict) -> None:
    def plain(mu, rate, ratio, step, factor=2.0, mu_min=1e-6, mu_max=1e6):
        new, _ = ex04_ns["update_mu"](mu, 1.0, ratio, step, factor, mu_min, mu_max)
        return new, rate

    r = _grade(dict(ex04_ns, update_mu=plain), "ex04", 6, only={"ex04.mu_rule"})
    assert r["ex04.mu_rule"].points == 0 and "rate is wrong" in r["ex04.mu_rule"].message


def test_ex04_qxu_for_qux_and_the_chapters_pointer_lose_their_checks(ex04_ns: dict) -> None:
    def split_q(Q, ndx, nu):  # Q_xu, the transpose, where Q_ux belongs
        Qxx, Qux, Quu, Qx, Qu = ex04_ns["split_q"](Q, ndx, nu)
        return Qxx, Qux.T, Quu, Qx, Qu

    ns = dict(
        ex04_ns,
        split_q=split_q,
        MJPC_FUNCTIONS=dict(
            ex04_ns["MJPC_FUNCTIONS"], riccati_step="mjpc/planners/ilqg/planner.cc:BackwardPass"
        ),
    )
    r = _grade(ns, "ex04", 5)
    assert r["ex04.labkit_map"].points == 0 and "transposed" in r["ex04.labkit_map"].message
    assert r["ex04.mjpc_functions"].points == 0
    assert "does not exist" in r["ex04.mjpc_functions"].message
    assert r["ex04.mjpc_names"].points == r["ex04.mjpc_names"].max_points
    assert r["ex04.mu_rule"].points == r["ex04.mu_rule"].max_points


# ------------------------------------------------------------------ exercise 6


@pytest.fixture(scope="module")
def ex06_ns() -> dict:
    return _namespace("ex06")


def test_ex06_solution_scores_full_public_and_hidden(ex06_ns: dict) -> None:
    for seed in (None, 8, 9):
        _full(_grade(ex06_ns, "ex06", seed))
    assert get_exercise("ex06").max_points == 6
