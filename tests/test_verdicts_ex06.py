"""Exercise 6's verdict matrix (the LM damping sweep) and its worked answer pinned to the run.

Correct variants solve the LM system other ways (Cholesky, the augmented
least-squares form, an explicit ``diag`` of the squared column norms) or write
the loop another way; mistakes lose exactly the check that names them on all
twenty hidden draws. The sweep's probe runs the student's loop with the
grader's step, so a wrong step costs ``ex06.lm_step`` alone.
"""

from __future__ import annotations

import contextlib
import io
import re

import nbformat
import numpy as np
import pytest
import scipy.linalg
from verdicts import assert_covers, assert_verdict, correct, mistake, notebook, redefine

from labkit.grading import get_exercise

EX = "ex06"


def _cholesky(ns: dict) -> dict:
    def lm_step(J, e, lam):
        J, e = np.asarray(J, float), np.asarray(e, float)
        A = J.T @ J
        A = A + lam * np.diag(np.maximum(np.diag(A), 1e-9))
        return scipy.linalg.cho_solve(scipy.linalg.cho_factor(A), J.T @ e)

    return {"lm_step": lm_step}


def _augmented(ns: dict) -> dict:
    def lm_step(J, e, lam):  # min |J dq - e|^2 + lam dq^T D dq as one least-squares problem
        J, e = np.asarray(J, float), np.asarray(e, float)
        d = np.maximum(np.sum(J * J, axis=0), 1e-9)
        A = np.vstack([J, np.diag(np.sqrt(lam * d))])
        return np.linalg.lstsq(A, np.r_[e, np.zeros(J.shape[1])], rcond=None)[0]

    return {"lm_step": lm_step}


def _while_loop(ns: dict) -> dict:
    def lm_ik(q0, target_pos, target_quat, lam, max_iters=200):
        LO, HI, TOL, DT = ns["LO"], ns["HI"], ns["TOL"], ns["DT"]
        q = np.clip(np.array(q0, dtype=float), LO, HI)
        steps, speeds = 0, [0.0]
        e, J = ns["error_and_jacobian"](q, target_pos, target_quat)
        while np.linalg.norm(e) >= TOL and steps < max_iters:
            q_new = np.clip(q + ns["lm_step"](J, e, lam), LO, HI)
            speeds.append(np.max(np.abs(q_new - q)) / DT)
            q, steps = q_new, steps + 1
            e, J = ns["error_and_jacobian"](q, target_pos, target_quat)
        done = np.linalg.norm(e) < TOL
        return {
            "iterations": steps if done else None,
            "error": float(np.linalg.norm(e)),
            "max_speed": float(max(speeds)),
        }

    def sweep(lams, q0, target_pos, target_quat, max_iters=200):
        rows = []
        for lam in lams:
            rows.append(lm_ik(q0, target_pos, target_quat, lam, max_iters) | {"lam": lam})
        return rows

    return {"lm_ik": lm_ik, "sweep": sweep}


def _loop(*edits: tuple[str, str]):
    return lambda ns: redefine(ns, EX, "ex06-loop", *edits)


def _step(*edits: tuple[str, str]):
    return lambda ns: redefine(ns, EX, "ex06-step", *edits)


VARIANTS = [
    correct("Cholesky factorisation of the normal equations", _cholesky),
    correct("augmented least squares [J; sqrt(lam D)]", _augmented),
    correct("a while loop, speeds kept in a list, rows built with |", _while_loop),
    correct(
        "the inverse instead of solve",
        _step(
            ("np.linalg.solve(JtJ + lam * D, J.T @ e)", "np.linalg.inv(JtJ + lam * D) @ J.T @ e")
        ),
    ),
    mistake(
        "diffIK's lam I instead of Marquardt's lam diag(J^T J)",
        _step(("JtJ + lam * D", "JtJ + lam * np.eye(len(JtJ))")),
        "ex06.lm_step",
        "LM scales the damping by diag(J^T J)",
    ),
    mistake(
        "lam^2 (diffIK's convention) instead of lam",
        _step(("JtJ + lam * D", "JtJ + lam**2 * D")),
        "ex06.lm_step",
        "LM's damping is lam itself",
    ),
    mistake(
        "the step's sign flipped (J^T e with e = current - target)",
        _step(("J.T @ e)", "-J.T @ e)")),
        "ex06.lm_step",
        "has the wrong sign",
    ),
    mistake(
        "speed in rad per iteration (forgot / DT)",
        _loop(("/ DT)", ")")),
        "ex06.sweep",
        "the joint speed is the step / DT",
    ),
    mistake(
        "iterations counted one too many",
        _loop(("iterations = it\n", "iterations = it + 1\n")),
        "ex06.sweep",
        "iterations is one too many",
    ),
    mistake(
        "q0 changed in place (no copy): each damping starts where the last ended",
        _loop(
            ("q = np.clip(np.asarray(q0, float), LO, HI)", "q = np.asarray(q0, float)"),
            (
                "q_new = np.clip(q + lm_step(J, e, lam), LO, HI)",
                "q_old = q.copy()\n        q += lm_step(J, e, lam)\n"
                "        np.clip(q, LO, HI, out=q)\n        q_new = q",
            ),
            ("np.abs(q_new - q)", "np.abs(q_new - q_old)"),
        ),
        ["ex06.sweep", "ex06.trend"],
        {"ex06.sweep": "changed q0 in place", "ex06.trend": "the largest joint speed should"},
    ),
    mistake(
        "the final error taken before the last step",
        _loop(
            ("        q = q_new\n", "        q = q_new\n        e_last = e\n"),
            ('"error": float(np.linalg.norm(e))', '"error": float(np.linalg.norm(e_last))'),
        ),
        "ex06.sweep",
        "at lam = 1e-06 the final error should be below the tolerance",
    ),
]


@pytest.mark.parametrize("variant", VARIANTS, ids=lambda v: v.name)
def test_verdict(variant) -> None:
    assert_verdict(EX, variant)


def test_the_matrix_covers_the_exercise() -> None:
    assert_covers(EX, VARIANTS)


# ------------------------------------------------------------------ the worked answer's numbers


def _printout() -> str:
    """What the solution's code cells print (plots to the Agg backend), self-checks skipped."""
    import matplotlib

    matplotlib.use("Agg")
    out, ns = io.StringIO(), {}
    with contextlib.redirect_stdout(out):
        for cell in nbformat.read(notebook(EX), as_version=4).cells:
            if cell.cell_type == "code" and "labkit-check" not in cell.metadata.get("tags", []):
                exec(compile(cell.source, cell.id, "exec"), ns)
    return out.getvalue()


def _answer(ns_cell: str = "ex06-answer-q1") -> str:
    cells = nbformat.read(notebook(EX), as_version=4).cells
    return next(c.source for c in cells if c.id == ns_cell)


def test_the_worked_answer_and_rubric_quote_the_printed_sweep() -> None:
    """Every number Q1's worked answer and rubric quote is the one the sweep prints."""
    text = _printout()
    table = {
        (m[1], float(m[2])): (m[3], m[5])
        for m in re.finditer(r"^(near|far)\s+(\S+)\s+(\d+|never)\s+(\S+)\s+(\S+)$", text, re.M)
    }
    sigma = dict(re.findall(r"^(near|far): .*sigma_min\(J\) at the start (\S+)$", text, re.M))
    assert len(table) == 14 and set(sigma) == {"near", "far"}
    answer = _answer()
    rubric = get_exercise(EX).questions["ex06.q1"].rubric
    quoted = [
        f"$\\sigma_{{\\min}} = {sigma['near']}$",
        f"$\\sigma_{{\\min}} = {sigma['far']}$",
        f"({table['near', 1e-6][0]} at $10^{{-6}}$)",
        f"overshoots: {table['near', 1e-6][1]} rad/s",
        f"{table['near', 1e-4][1]} rad/s at $10^{{-4}}$",
        f"{table['near', 1e-3][1]} at $10^{{-3}}$",
        f"({table['near', 1e-4][0]}, then {table['near', 1e-3][0]})",
        f"({table['far', 1e-6][1]} to {table['far', 1e-3][1]} rad/s",
        f"({table['far', 1e-6][0]} at $10^{{-6}}$, {table['far', 1e-2][0]} at $10^{{-2}}$, "
        f"{table['far', 1e-1][0]} at $10^{{-1}}$, never at 1)",
        f"converges in {table['far', 1e-6][0]}-{table['far', 1e-3][0]} iterations",
    ]
    for q in quoted:
        assert q in answer, q
    assert all(table["near", lam][0] == "never" for lam in (1e-2, 1e-1, 1.0))
    assert table["far", 1.0][0] == "never"
    for q in (
        f"sigma_min = {sigma['near']}: {table['near', 1e-6][1]} rad/s at 1e-6",
        f"{table['near', 1e-4][1]} at 1e-4, {table['near', 1e-3][1]} at 1e-3",
        f"iterations ({table['near', 1e-4][0]}, {table['near', 1e-3][0]})",
        f"(sigma_min = {sigma['far']})",
        f"({table['far', 1e-6][1]} to {table['far', 1e-3][1]} rad/s)",
        f"(3 at 1e-6, {table['far', 1e-2][0]} at 1e-2, {table['far', 1e-1][0]} at 1e-1)",
    ):
        assert q.replace("\n", " ") in " ".join(rubric.split()), q
    # the effect the question asks about: near the singularity damping cuts the speed steeply,
    # far from it hardly at all, and the near start (same move) is the faster one undamped
    speed = {k: float(v[1]) for k, v in table.items()}
    assert (
        speed["near", 1e-6] > 3 * speed["near", 1e-4] and speed["near", 1e-6] > speed["far", 1e-6]
    )
    assert speed["far", 1e-3] > 0.9 * speed["far", 1e-6]
