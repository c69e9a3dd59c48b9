"""Verdict matrix of exercise 2 (singularity): correct answers written other ways, real mistakes.

Every variant is graded in-process on the 20 hidden draws (tests/verdicts.py);
the worked answer's and the rubric's numbers are pinned to the solution's table.
"""

from __future__ import annotations

import re

import nbformat
import numpy as np
import pytest
import scipy.linalg
from verdicts import assert_verdict, correct, edit, mistake, notebook, solution

from labkit.grading import get_exercise

EX = "ex02"


def _dls_inv(J, e, damping):
    return J.T @ np.linalg.inv(J @ J.T + damping * np.eye(J.shape[0])) @ e


def _dls_cholesky(J, e, damping):
    # The 7 x 7 form (J^T J + d I)^-1 J^T e: the same step (push-through identity), by Cholesky.
    return scipy.linalg.cho_solve(scipy.linalg.cho_factor(J.T @ J + damping * np.eye(7)), J.T @ e)


def _dls_svd(J, e, damping):
    U, s, Vt = np.linalg.svd(J, full_matrices=False)
    return Vt.T @ ((s / (s**2 + damping)) * (U.T @ e))


def _track_while(ns):
    def track(q_start, target_pos, target_quat, damping, steps):
        tool, dls_step, pose_error = ns["tool"], ns["dls_step"], ns["pose_error"]
        q, k, steps_taken = np.array(q_start, dtype=float), 0, []
        while k < steps:
            pos, quat, J = tool(q)
            dq = dls_step(J, pose_error(pos, quat, target_pos, target_quat), damping)
            steps_taken.append(np.max(np.abs(dq)))
            q += dq
            k += 1
        return float(np.linalg.norm(tool(q)[0] - target_pos)), float(max(steps_taken))

    return {"track": track}


def _edit(cell, *edits):
    return edit(EX, cell, *edits)


SOLVE = "np.linalg.solve(J @ J.T + damping * np.eye(J.shape[0]), e)"

VARIANTS = [
    correct(
        "sigma_min from the eigenvalues of J J^T, dls_step by inv, track as a while loop",
        lambda ns: {
            "sigma_min": lambda J: float(np.sqrt(np.linalg.eigvalsh(J @ J.T)[0])),
            "dls_step": _dls_inv,
            **_track_while(ns),
        },
    ),
    correct(
        "sigma_min as the matrix -2 norm, dls_step by Cholesky of the 7 x 7 form",
        lambda ns: {"sigma_min": lambda J: np.linalg.norm(J, -2), "dls_step": _dls_cholesky},
    ),
    correct(
        "sigma_min of J^T, dls_step by the SVD gains s / (s^2 + d)",
        lambda ns: {
            "sigma_min": lambda J: min(np.linalg.svd(J.T, compute_uv=False)),
            "dls_step": _dls_svd,
        },
    ),
    mistake(
        "sigma_min returns the largest singular value",
        _edit("ex02-sigma", ("[-1]", "[0]")),
        "ex02.sigma_min",
        "the largest singular value",
    ),
    mistake(
        "sigma_min from the eigenvalues of J J^T without the square root",
        lambda ns: {"sigma_min": lambda J: float(np.linalg.eigvalsh(J @ J.T)[0])},
        "ex02.sigma_min",
        "the square of",
    ),
    mistake(
        "sigma_min from the 7 x 7 J^T J (always rank 6)",
        lambda ns: {"sigma_min": lambda J: float(np.sqrt(abs(np.linalg.eigvalsh(J.T @ J)[0])))},
        "ex02.sigma_min",
        "J^T J",
    ),
    mistake(
        "dls_step without damping (the pseudo-inverse)",
        lambda ns: {"dls_step": lambda J, e, damping: np.linalg.pinv(J) @ e},
        {"ex02.dls_step", "ex02.table"},
        {"ex02.dls_step": "the damping term is missing", "ex02.table": "fix dls_step first"},
    ),
    mistake(
        "dls_step squares the damping (reads it as lambda)",
        _edit("ex02-dls", ("damping * np.eye", "damping**2 * np.eye")),
        {"ex02.dls_step", "ex02.table"},
        {"ex02.dls_step": "squares the damping", "ex02.table": "fix dls_step first"},
    ),
    mistake(
        "dls_step adds the damping to every entry, not the diagonal",
        _edit("ex02-dls", ("damping * np.eye(J.shape[0])", "damping")),
        {"ex02.dls_step", "ex02.table"},
        {"ex02.dls_step": "not only to the diagonal", "ex02.table": "fix dls_step first"},
    ),
    mistake(
        "track takes half steps (mjctrl's gain read as 0.5)",
        _edit("ex02-track", ("q = q + dq", "q = q + 0.5 * dq")),
        "ex02.table",
        "the final error",
    ),
    mistake(
        "track records the norm of the step, not its largest joint",
        _edit("ex02-track", ("float(np.abs(dq).max())", "float(np.linalg.norm(dq))")),
        "ex02.table",
        "the largest joint step",
    ),
    mistake(
        "track runs one step short (off by one)",
        _edit("ex02-track", ("range(steps)", "range(steps - 1)")),
        "ex02.table",
        "the final error",
    ),
]


@pytest.mark.parametrize("variant", VARIANTS, ids=lambda v: v.name)
def test_verdict(variant) -> None:
    assert_verdict(EX, variant)


def test_the_matrix_is_big_enough() -> None:
    assert sum(v.correct for v in VARIANTS) >= 3
    assert sum(not v.correct for v in VARIANTS) >= 5


# ------------------------------------------------------------------ the worked answer's numbers


def _text(cell_id: str, folder: str = "solutions") -> str:
    cells = nbformat.read(notebook(EX, folder), as_version=4).cells
    return next(c.source for c in cells if c.id == cell_id)


def _table() -> dict[float, tuple[float, float, float, float]]:
    """The solution's public sweep: {damping: (stretched mm, step rad, beyond mm, step rad)}."""
    ns = solution(EX)
    rows = {}
    for i, d in enumerate(ns["DAMPINGS"]):
        (e1, s1), (e2, s2) = ns["table"]["stretched"][i], ns["table"]["beyond"][i]
        rows[d] = (1e3 * e1, s1, 1e3 * e2, s2)
    return rows


def _printed() -> dict[str, set[str]]:
    """Each number as the sweep cell prints it (its formats: .4f, .3f, .1f, .3f)."""
    out: dict[str, set[str]] = {"mm": set(), "rad": set()}
    for e1, s1, e2, s2 in _table().values():
        out["mm"] |= {f"{e1:.4f}", f"{e2:.1f}"}
        out["rad"] |= {f"{s1:.3f}", f"{s2:.3f}"}
    return out


def _stated(text: str) -> list[tuple[str, str]]:
    """``(number, unit)`` for each ``0.404 rad`` / ``27.1 to 31.1 mm`` / ``0.404 and 0.244 rad``."""
    out = []
    for numbers, unit in re.findall(r"((?:\d+\.\d+(?:,? (?:and |to |/ )?)?)+) (mm|rad)", text):
        out += [(x, unit) for x in re.findall(r"\d+\.\d+", numbers)]
    return out


@pytest.mark.parametrize("folder", ["solutions", "solutions/zh"])
def test_the_worked_answer_states_the_tables_numbers(folder: str) -> None:
    """Every number in the reading and in Q2's answer is the solution's printout, as printed."""
    printed = _printed()
    for cell in ("ex02-reading", "ex02-answer-q2"):
        stated = _stated(_text(cell, folder))
        assert len(stated) >= 8, (cell, stated)
        for value, unit in stated:
            assert value in printed[unit], f"{cell}: {value} {unit} is not in the printed table"
    rows = _table()
    assert round(2 * rows[1e-4][3] / rows[1e-4][1]) / 2 == 3.5  # "three and a half times"
    assert f"{np.sqrt(1e-3):.0e}" == "3e-02"  # lambda at 1e-3, as the table prints it


@pytest.mark.parametrize("folder", ["solutions", "solutions/zh"])
def test_the_recommended_range_bounds_the_steps_beyond_reach(folder: str) -> None:
    """Q2 recommends 1e-3 ... 1e-2: beyond reach 1e-4 still steps several times the approach's
    own step, from 1e-3 up the step stays that size."""
    rows = _table()
    approach = max(r[1] for r in rows.values())  # the largest step on the reachable target
    assert rows[1e-4][3] > 3 * approach
    assert rows[1e-3][3] < 1.5 * approach and rows[1e-2][3] < approach
    answer = _text("ex02-answer-q2", folder)
    assert re.search(r"10\^\{-3\}\$\D+10\^\{-2\}\$", answer.split("(")[0]), answer


def test_the_rubric_states_the_tables_numbers() -> None:
    rubric = get_exercise(EX).questions["ex02.q2"].rubric
    assert "Around 1e-3 ... 1e-2" in rubric
    stated = _stated(rubric)
    assert len(stated) >= 8, stated
    printed = _printed()
    assert all(v in printed[u] for v, u in stated), stated
