"""Exercise 7's verdict matrix (the OSC nullspace push) and its worked answers pinned to the run.

Correct variants build the projector other ways (an explicit inverse of M,
Lambda by solve, the torque as tau_e - J^T Jbar^T tau_e without forming N, the
field written as k (d0 - d) / (d d0)); mistakes lose exactly the check that
names them on all twenty hidden draws. The circle's judge re-simulates the
loop, so a run that only looks right (zeros, the run without the push, terms
frozen at the start) loses ``ex07.tracking``.
"""

from __future__ import annotations

import contextlib
import io
import re

import matplotlib
import nbformat
import numpy as np
import pytest
from verdicts import assert_covers, assert_verdict, correct, mistake, notebook, redefine

from labkit.grading import get_exercise

matplotlib.use("Agg")
EX = "ex07"


def _funcs(*edits: tuple[str, str]):
    return lambda ns: redefine(ns, EX, "ex07-funcs", *edits)


def _loop(*edits: tuple[str, str]):
    """The circle cell re-run with edits (its 2 s experiment cut short: only the function
    matters)."""
    return lambda ns: redefine(ns, EX, "ex07-run", *edits, ("SECONDS = 2.0", "SECONDS = 0.504"))


def _torque_without_n(ns: dict) -> dict:
    def null_space_torque(J, M, J_elbow, elbow_pos, obstacle_pos):
        tau = J_elbow.T @ ns["elbow_repulsion"](elbow_pos, obstacle_pos)
        Minv_Jt = np.linalg.solve(M, J.T)
        Jbar = Minv_Jt @ np.linalg.solve(J @ Minv_Jt, np.eye(J.shape[0]))
        return tau - J.T @ (Jbar.T @ tau)

    return {"null_space_torque": null_space_torque}


def _field_other_form(ns: dict) -> dict:
    k, d0 = ns["K_REP"], ns["INFLUENCE"]

    def elbow_repulsion(elbow_pos, obstacle_pos):
        diff = np.subtract(elbow_pos, obstacle_pos)
        d = np.sqrt(diff @ diff)
        return k * (d0 - d) / (d * d0) * diff / d if 0 < d < d0 else np.zeros(3)

    return {"elbow_repulsion": elbow_repulsion}


VARIANTS = [
    correct(
        "explicit inverses of M and of J M^-1 J^T",
        _funcs(
            ("Minv_Jt = np.linalg.solve(M, J.T)", "Minv_Jt = np.linalg.inv(M) @ J.T"),
            (
                "return np.eye(M.shape[0]) - J.T @ (Minv_Jt @ Lam).T",
                "Jbar = Minv_Jt @ Lam\n    return np.eye(len(M)) - J.T @ Jbar.T",
            ),
        ),
    ),
    correct("tau_e - J^T Jbar^T tau_e without forming N (Lambda by solve)", _torque_without_n),
    correct("the field as k (d0 - d) / (d d0), the norm by hand", _field_other_form),
    correct(
        "the terms read straight from arm and data in the loop",
        _loop(
            (
                "J, M, J_elbow, elbow = arm_terms(data)",
                "J, M = arm.jacobian(data), arm.mass_matrix(data)\n"
                "            J_elbow = arm.jacobian(data, 'elbow_site', rows=3)\n"
                "            elbow = data.site('elbow_site').xpos",
            ),
        ),
    ),
    mistake(
        "the kinematic projector I - J^+ J",
        _funcs(
            (
                "return np.eye(M.shape[0]) - J.T @ (Minv_Jt @ Lam).T",
                "return np.eye(M.shape[0]) - np.linalg.pinv(J) @ J",
            )
        ),
        "ex07.no_task_acceleration",
        "the kinematic projector I - J^+ J (the pseudo-inverse of J)",
    ),
    mistake(
        "Jbar right, projector transposed (I - Jbar J)",
        _funcs(
            (
                "return np.eye(M.shape[0]) - J.T @ (Minv_Jt @ Lam).T",
                "return np.eye(M.shape[0]) - (Minv_Jt @ Lam) @ J",
            )
        ),
        "ex07.no_task_acceleration",
        "the projector is transposed",
    ),
    mistake(
        "Lambda not inverted",
        _funcs(("Lam = np.linalg.inv(J @ Minv_Jt)", "Lam = J @ Minv_Jt")),
        "ex07.no_task_acceleration",
        "Lambda is the inverse (J M^-1 J^T)^-1",
    ),
    mistake(
        "the repulsion's sign flipped (o - x)",
        _funcs(("diff = elbow_pos - obstacle_pos", "diff = obstacle_pos - elbow_pos")),
        "ex07.elbow_away",
        "pulls the elbow towards the obstacle",
    ),
    mistake(
        "the direction not normalised (x - o instead of (x - o)/d)",
        _funcs(("* diff / dist", "* diff")),
        "ex07.elbow_away",
        "must be a unit vector",
    ),
    mistake(
        "no cut-off at the influence distance",
        _funcs(("if dist >= INFLUENCE or dist == 0.0:", "if dist == 0.0:")),
        "ex07.elbow_away",
        "should be zero at configuration 5",
    ),
    mistake(
        "the torque never added in the loop",
        _loop(("tau = tau + null_space_torque(J, M, J_elbow, elbow, obstacle)", "pass")),
        "ex07.tracking",
        "those of the run without the nullspace torque",
    ),
    mistake(
        "the torque replaces opspace's command",
        _loop(("tau = tau + null_space_torque(", "tau = null_space_torque(")),
        "ex07.tracking",
        "not replace it",
    ),
    mistake(
        "the terms computed once at the start (stale)",
        _loop(
            (
                "    params = OSCParams(",
                "    J, M, J_elbow, elbow = arm_terms(data)\n    params = OSCParams(",
            ),
            ("            J, M, J_elbow, elbow = arm_terms(data)\n", ""),
        ),
        "ex07.tracking",
        "from the current state at every step",
    ),
    mistake(
        "forged numbers: zero tool errors and constant distances",
        lambda ns: {
            "circle_run": lambda offset, seconds, repel: (
                np.zeros(round(seconds / 0.002)),
                np.full(round(seconds / 0.002), 0.15),
            )
        },
        "ex07.tracking",
        "differ from the grader's re-simulation of the loop from step 1 on",
    ),
]


@pytest.mark.parametrize("variant", VARIANTS, ids=lambda v: v.name)
def test_verdict(variant) -> None:
    assert_verdict(EX, variant)


def test_the_matrix_covers_the_exercise() -> None:
    assert_covers(EX, VARIANTS)


# ------------------------------------------------------------------ the worked answers' numbers


def _printout() -> str:
    out, ns = io.StringIO(), {}
    with contextlib.redirect_stdout(out):
        for cell in nbformat.read(notebook(EX), as_version=4).cells:
            if cell.cell_type == "code" and "labkit-check" not in cell.metadata.get("tags", []):
                exec(compile(cell.source, cell.id, "exec"), ns)
    return out.getvalue()


def test_the_worked_answers_and_rubrics_quote_the_printout() -> None:
    text = _printout()
    acc = dict(re.findall(r"^(\S.*?)\s*: tool acceleration (\S+)$", text, re.M))
    runs = {
        m[1]: m.groups()[1:]
        for m in re.finditer(
            r"^(with|without) the nullspace term\s*: tool RMS error after 0.5 s (\S+) mm; "
            r"elbow-obstacle distance mean (\S+) cm, smallest (\S+) cm$",
            text,
            re.M,
        )
    }
    assert set(runs) == {"with", "without"}, text
    raw, kin, dyn = (
        acc["unprojected"],
        acc["kinematic (I - J+J)^T"],
        acc["dynamically consistent N"],
    )
    assert float(dyn) < 1e-12 < float(kin)
    cells = {c.id: c.source for c in nbformat.read(notebook(EX), as_version=4).cells}
    q1, q2 = cells["ex07-answer-q1"], " ".join(cells["ex07-answer-q2"].split())
    questions = get_exercise(EX).questions
    r1, r2 = (" ".join(questions[f"ex07.{q}"].rubric.split()) for q in ("q1", "q2"))
    assert (
        f"tool acceleration of {raw}" in q1 and f"leaves\n{kin}" in q1 and "less than\n1e-12" in q1
    )
    assert f"{raw} unprojected, {kin} after I - J^+ J, below 1e-12 after N" in r1
    (e_with, m_with, s_with), (e_wo, m_wo, s_wo) = runs["with"], runs["without"]
    for text_ in (q2, r2):
        assert f"{m_with} cm against {m_wo} cm" in text_
        assert f"smallest {s_with} cm against {s_wo} cm" in text_
        assert f"{e_with} mm with" in text_ and f"{e_wo} mm without" in text_
    # "millimetres": the mean distance gained is between 1 and 10 mm
    assert 0.1 < float(m_with) - float(m_wo) < 1.0
