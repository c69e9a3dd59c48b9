"""Verdict matrix of exercise 3 (mink vs DLS near the limits): correct answers, real mistakes.

Every variant is graded in-process on the 20 hidden draws (tests/verdicts.py);
the worked answers' and the rubric's numbers are pinned to the solution's printout.
"""

from __future__ import annotations

import nbformat
import numpy as np
import pytest
import scipy.linalg
from verdicts import assert_verdict, chain, correct, edit, mistake, notebook, solution

from labkit.grading import get_exercise

EX = "ex03"
SOLVE = 'solver="daqp", damping=1e-3, limits=limits)'
SPEEDS = "speeds = {name: velocity_scale * v for name, v in zip(arm.joint_names, PANDA_SPEEDS)}"
TARGET = (
    "frame.set_target(mink.SE3.from_rotation_and_translation(mink.SO3(np.asarray(target_quat)),"
    "\n                                                            np.asarray(target_pos)))"
)
DLS = "q = q + 0.5 * dls_step(J, pose_error(pos, quat, target_pos, target_quat), 1e-4)"


def _edit(cell, *edits):
    return edit(EX, cell, *edits)


_both = chain


def _dls_cholesky(J, e, damping):
    c = scipy.linalg.cho_factor(J @ J.T + damping * np.eye(6))
    return J.T @ scipy.linalg.cho_solve(c, e)


def _clipped_dls(ns):
    def constrained_ik(q0, target_pos, target_quat, steps, velocity_scale=None):
        q = np.array(q0, dtype=float)
        qs = [q.copy()]
        for _ in range(steps):
            pos, quat, J = ns["tool"](q)
            e = ns["pose_error"](pos, quat, target_pos, target_quat)
            q = np.clip(q + 0.5 * ns["dls_step"](J, e, 1e-4), ns["lo"], ns["hi"])
            qs.append(q.copy())
        return np.array(qs)

    return {"constrained_ik": constrained_ik}


VARIANTS = [
    correct(
        "quadprog; speeds with dict(zip(...)) of an array",
        _both(
            _edit("ex03-loops", (SOLVE, 'solver="quadprog", damping=1e-3, limits=limits)')),
            _edit(
                "ex03-problem",
                (SPEEDS, "speeds = dict(zip(arm.joint_names, velocity_scale * PANDA_SPEEDS))"),
            ),
        ),
    ),
    correct(
        "the target as SE3(wxyz_xyz); integrate then update; DLS by Cholesky",
        _both(
            lambda ns: {"dls_step": _dls_cholesky},
            _edit(
                "ex03-problem",
                (TARGET, "frame.set_target(mink.SE3(np.concatenate([target_quat, target_pos])))"),
            ),
            _edit(
                "ex03-loops",
                (
                    "configuration.integrate_inplace(v, DT)",
                    "configuration.update(configuration.integrate(v, DT))",
                ),
            ),
        ),
    ),
    correct(
        "speeds by model.joint(i).name; the DLS step by np.linalg.inv",
        _both(
            lambda ns: {
                "dls_step": lambda J, e, d: J.T @ np.linalg.inv(J @ J.T + d * np.eye(6)) @ e
            },
            _edit(
                "ex03-problem",
                (
                    SPEEDS,
                    "speeds = {model.joint(i).name: velocity_scale * PANDA_SPEEDS[i] "
                    "for i in range(7)}",
                ),
            ),
        ),
    ),
    mistake(
        "no ConfigurationLimit in the limits passed to solve_ik",
        _edit("ex03-problem", ("limits = [mink.ConfigurationLimit(model)]", "limits = []")),
        "ex03.within_limits",
        "is the ConfigurationLimit missing",
    ),
    mistake(
        "constrained_ik as mjctrl's loop: the DLS step clipped to the ranges",
        _clipped_dls,
        {"ex03.within_limits", "ex03.velocity"},
        {
            "ex03.within_limits": "the DLS step clipped to the ranges",
            "ex03.velocity": "faster than",
        },
    ),
    mistake(
        "the target quaternion in x, y, z, w order",
        _edit(
            "ex03-problem",
            ("mink.SO3(np.asarray(target_quat))", "mink.SO3(np.roll(target_quat, -1))"),
        ),
        {"ex03.within_limits", "ex03.velocity"},
        {
            "ex03.within_limits": "not the grader's mink run",
            "ex03.velocity": "not the grader's mink run",
        },
    ),
    mistake(
        "velocity_scale ignored (the datasheet speeds at full scale)",
        _edit("ex03-problem", (SPEEDS, SPEEDS.replace("velocity_scale * v", "v"))),
        "ex03.velocity",
        "at velocity_scale=0.5",
    ),
    mistake(
        "the speeds divided by velocity_scale",
        _edit("ex03-problem", (SPEEDS, SPEEDS.replace("velocity_scale * v", "v / velocity_scale"))),
        "ex03.velocity",
        "faster than 50% of the datasheet speed",
    ),
    mistake(
        "unconstrained_ik with gain 1 (the full step)",
        _edit("ex03-loops", (DLS, DLS.replace("0.5 * ", ""))),
        "ex03.unconstrained",
        "unconstrained_ik's trajectory",
    ),
    mistake(
        "unconstrained_ik clipped as mjctrl does",
        _edit("ex03-loops", (DLS, DLS + "\n        q = np.clip(q, lo, hi)")),
        "ex03.unconstrained",
        "without mjctrl's clip",
    ),
]


@pytest.mark.parametrize("variant", VARIANTS, ids=lambda v: v.name)
def test_verdict(variant) -> None:
    assert_verdict(EX, variant)


def test_the_matrix_is_big_enough() -> None:
    assert sum(v.correct for v in VARIANTS) >= 3
    assert sum(not v.correct for v in VARIANTS) >= 5


def test_every_draw_has_a_target_beyond_each_end() -> None:
    """One target past a lower end, one past an upper end, and DLS leaves past that end."""
    from labkit_instructor.checks import ex03  # the hidden part: its drawer and NEAR_STEPS
    from labkit_instructor.checks.arm_reference import dls_trajectory, panda

    _, arm = panda()
    lo, hi = arm.joint_range.T
    for seed in range(101, 121):
        below, above = ex03.near_mink.inputs(seed)["cases"]
        for case, side in ((below, -1), (above, 1)):
            qs = dls_trajectory(
                case["q0"], case["target_pos"], case["target_quat"], ex03.NEAR_STEPS, 0.5, 1e-4
            )
            past = (lo - qs).max() if side < 0 else (qs - hi).max()
            assert past > 0.1, (seed, side)


# ------------------------------------------------------------------ the worked answers' numbers


def _text(cell_id: str, folder: str = "solutions") -> str:
    cells = nbformat.read(notebook(EX, folder), as_version=4).cells
    return next(c.source for c in cells if c.id == cell_id)


def _printout() -> dict[str, str]:
    """The numbers the solution prints, as it prints them."""
    ns = solution(EX)
    err = {
        k: 1e3 * np.linalg.norm(ns["tool"](qs[-1])[0] - ns["target_pos"])
        for k, qs in ns["runs"].items()
    }
    arrival = ns["arrival"]
    return {
        "mink_mm": f"{err['mink (constrained)']:.1f}",
        "clip_mm": f"{err['mjctrl (DLS + clip)']:.1f}",
        "fast_s": f"{arrival[1.0]:.2f}",
        "slow_s": f"{arrival[0.5]:.2f}",
        "ratio": f"{arrival[0.5] / arrival[1.0]:.2f}",
    }


def test_the_clipped_loop_stays_inside_the_ranges() -> None:
    """mjctrl's clip keeps the arm inside: the fact the exercise now states."""
    ns = solution(EX)
    qs = ns["runs"]["mjctrl (DLS + clip)"]
    assert (qs >= ns["lo"] - 1e-12).all() and (qs <= ns["hi"] + 1e-12).all()
    assert (ns["runs"]["DLS (unconstrained)"] < ns["lo"]).any()


@pytest.mark.parametrize("folder", ["solutions", "solutions/zh"])
def test_the_answers_state_the_printout(folder: str) -> None:
    p = _printout()
    q1, q2 = _text("ex03-answer-q1", folder), _text("ex03-answer-q2", folder)
    assert f"{p['clip_mm']} mm" in q1 and f"{p['mink_mm']} mm" in q1, q1
    assert f"{p['fast_s']} s" in q2 and f"{p['slow_s']} s" in q2 and p["ratio"] in q2, q2
    assert "np.clip" in _text("ex03-intro", folder)


def test_the_rubric_states_the_printout() -> None:
    p = _printout()
    questions = get_exercise(EX).questions
    q1, q2 = questions["ex03.q1"].rubric, questions["ex03.q2"].rubric
    assert f"{p['clip_mm']} mm" in q1 and f"{p['mink_mm']} mm" in q1
    assert f"{p['fast_s']} s" in q2 and f"{p['slow_s']} s" in q2 and f"ratio {p['ratio']}" in q2
