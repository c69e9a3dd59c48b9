"""Exercise 5's verdict matrix: correct solvers written other ways score full, mistakes lose
exactly their checks with the message that names them, on each of 20 hidden draws.

Every row that changes a function the swing-up calls re-runs the student's whole
swing-up on each draw (that is what the grader judges), so this matrix is the
slowest of the exercises'. The rows are in docs/grading.md section 6 (ex05).
"""

from __future__ import annotations

import re

import nbformat
import numpy as np
import pytest
from verdicts import HIDDEN_SEEDS, assert_verdict, correct, mistake, notebook, redefine, solution

from labkit.grading import get_exercise

EX = "ex05"


def hidden_part():
    """The hidden part (drawers, references), imported only by the tests that read it."""
    from labkit_instructor.checks import ex05

    return ex05


LINEARIZE, BACKWARD, ILQG = "d01b6732", "5cee2239", "89262556"  # the solution's cell ids

VX = "Vx = Qx + KK.T @ Quu @ kk + KK.T @ Qu + Qux.T @ kk"
VXX = "Vxx = Qxx + KK.T @ Quu @ KK + KK.T @ Qux + Qux.T @ KK"
DV2 = "dV2 += 0.5 * kk @ Quu @ kk"
A_COL = "A[:, j] = (dynamics(x + dx, u) - dynamics(x - dx, u)) / (2.0 * eps)"
B_COL = "B[:, 0] = (dynamics(x, u + du) - dynamics(x, u - du)) / (2.0 * eps)"
SOLVE = """        if np.any(np.linalg.eigvalsh(Quu_reg) <= 0):
            return None
        kk = -np.linalg.solve(Quu_reg, Qu)
        KK = -np.linalg.solve(Quu_reg, Qux)"""
CHOLESKY = """        try:
            L = np.linalg.cholesky(Quu_reg)  # fails exactly when Quu_reg is not PD
        except np.linalg.LinAlgError:
            return None
        kk = -np.linalg.solve(L.T, np.linalg.solve(L, Qu))
        KK = -np.linalg.solve(L.T, np.linalg.solve(L, Qux))"""


def _cell(cell_id: str, *edits: tuple[str, str]):
    return lambda ns: redefine(ns, EX, cell_id, *edits)


VARIANTS = [
    # ---- correct, written otherwise
    correct(
        "Schur complement with Quu + mu I, and dV2 with it (the regularised convention)",
        _cell(
            BACKWARD,
            (VX, "Vx = Qx + KK.T @ Qu"),
            (VXX, "Vxx = Qxx + KK.T @ Qux"),
            (DV2, "dV2 += 0.5 * kk @ Quu_reg @ kk"),
        ),
    ),
    correct(
        "Cholesky solves, Quu in the value update, Quu + mu I in dV2 (mixed)",
        _cell(BACKWARD, (SOLVE, CHOLESKY), (DV2, "dV2 += 0.5 * kk @ Quu_reg @ kk")),
    ),
    correct(
        "one-sided differences in linearize",
        _cell(
            LINEARIZE,
            (A_COL, "A[:, j] = (dynamics(x + dx, u) - dynamics(x, u)) / eps"),
            (B_COL, "B[:, 0] = (dynamics(x, u + du) - dynamics(x, u)) / eps"),
        ),
    ),
    correct(
        "a backtracking line search (the first step that lowers the cost)",
        _cell(
            ILQG,
            (
                "best = (cand_cost, cand_xs, cand_us)",
                "best = (cand_cost, cand_xs, cand_us)\n                break",
            ),
        ),
    ),
    # ---- mistakes
    mistake(
        "dV2 without the 1/2",
        _cell(BACKWARD, (DV2, "dV2 += kk @ Quu @ kk")),
        "ex05.gains",
        "dV2 (mu = 1) is wrong",
    ),
    mistake(
        "dV1 accumulated with the wrong sign",
        _cell(BACKWARD, ("dV1 += kk @ Qu", "dV1 -= kk @ Qu")),
        "ex05.gains",
        "dV1 (mu = 1) has the wrong sign",
    ),
    mistake(
        "positive definiteness tested on Quu, not Quu + mu I",
        _cell(BACKWARD, ("np.linalg.eigvalsh(Quu_reg)", "np.linalg.eigvalsh(Quu)")),
        "ex05.regularisation",
        "should return None",
    ),
    mistake(
        "B's central difference with a one-sided numerator (half of B)",
        _cell(LINEARIZE, (B_COL, B_COL.replace("dynamics(x, u - du)", "dynamics(x, u)"))),
        "ex05.linearize",
        "B is the right value times a constant factor",
    ),
    mistake(
        "linearize returns A transposed",
        _cell(LINEARIZE, ("    return A, B", "    return A.T, B")),
        {"ex05.linearize", "ex05.converges", "ex05.optimal"},
        {
            "ex05.linearize": "A is transposed",
            "ex05.converges": "the pole ends",
            "ex05.optimal": "above labkit's iLQG optimum",
        },
    ),
    mistake(
        "mu grows after an accepted step (the schedule inverted)",
        _cell(ILQG, ("mu = max(mu / mu_factor, 1e-6)", "mu = min(mu * mu_factor, 1e10)")),
        {"ex05.converges", "ex05.optimal"},
        {"ex05.converges": "the pole ends", "ex05.optimal": "above labkit's iLQG optimum"},
    ),
]


@pytest.mark.parametrize("variant", VARIANTS, ids=[v.name for v in VARIANTS])
def test_verdict(variant) -> None:
    assert_verdict(EX, variant, seeds=HIDDEN_SEEDS)


def test_the_matrix_has_its_rows() -> None:
    assert sum(v.correct for v in VARIANTS) >= 3
    assert sum(not v.correct for v in VARIANTS) >= 5
    assert len(HIDDEN_SEEDS) >= 20


def test_the_four_conventions_differ_where_the_checks_compare_them() -> None:
    """At mu = 1 the value-update conventions give different gains: accepting both is a choice."""
    inputs = hidden_part().EX.probes["ex05.backward_at"].inputs(HIDDEN_SEEDS[0])
    xs, us = np.array(inputs["xs"]), np.array(inputs["us"])
    refs = hidden_part().reference_gains(xs, us, 1.0)
    k_plain, k_schur = refs[hidden_part().CONVENTIONS[0]][0], refs[hidden_part().CONVENTIONS[2]][0]
    assert not np.allclose(k_plain, k_schur, rtol=1e-4, atol=1e-6)
    # The regularised convention is the Schur complement written with Quu + mu I.
    ns = solution(EX)
    schur = VARIANTS[0].make(ns)["backward_pass"]
    np.testing.assert_allclose(schur(xs, us, 1.0)[0], k_schur, rtol=1e-6, atol=1e-9)


def test_hidden_messages_hold_no_reference_number() -> None:
    """The optimum's margin would give labkit's optimum away: hidden, it is only 'more than 5 %'."""
    from labkit.grading.judge import judge

    check = get_exercise(EX).checks["ex05.optimal"]
    inputs = check.probe.inputs(HIDDEN_SEEDS[0])
    ns = solution(EX)
    ns.update(VARIANTS[-1].make(ns))
    from labkit.grading import probe as probing

    r = judge(check, inputs, probing.run(check.probe, ns, inputs), public=False)
    assert r.points == 0 and "more than 5 %" in r.message
    assert not re.search(r"\d+\.\d", r.message), r.message


def _swing_up_numbers() -> tuple[int, int]:
    """(iterations run, iterations to within 1 % of the final cost) of the solution's printout."""
    history = solution(EX)["history"]
    return len(history) - 1, int(np.argmax(history <= history[-1] * 1.01))


def test_the_worked_answer_and_rubric_state_the_printed_iteration_counts() -> None:
    run, within = _swing_up_numbers()
    rubric = get_exercise(EX).questions["ex05.q1"].rubric
    assert f"{run} iterations run, within 1 % of the final cost after {within}" in rubric
    for folder in ("solutions", "solutions/zh"):
        cells = nbformat.read(notebook(EX, folder), as_version=4).cells
        (answer,) = [c.source for c in cells if c.id == "ex05-answer-q1"]
        numbers = re.findall(r"\d+", answer.replace("10^{-7}", "").replace("1 %", ""))
        assert sorted(numbers) == sorted([str(run), str(within)]), (folder, answer)
