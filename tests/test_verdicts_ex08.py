"""Verdict matrix of exercise 8 (tightened joint4): correct answers written other ways, mistakes.

Every variant is graded in-process on the 20 hidden draws (tests/verdicts.py);
the worked answers' and the rubric's numbers are pinned to the solution's printout.
"""

from __future__ import annotations

import re

import nbformat
import numpy as np
import pytest
from verdicts import assert_verdict, chain, correct, edit, mistake, notebook, solution

from labkit.grading import get_exercise

EX = "ex08"
SOLVE = 'solver="daqp", damping=1e-3,\n                          limits=limits)'
CAP = "limits.append(mink.VelocityLimit(tight, {name: max_speed for name in arm.joint_names}))"
DLS = "q = q + 0.5 * dls_step(J, pose_error(pos, quat, target_pos, target_quat), 1e-4)"


def _edit(cell, *edits):
    return edit(EX, cell, *edits)


_both = chain


TIGHTEN_BY_ID = (
    """j = model.joint("joint4").id
    lo, hi = model.jnt_range[j]
    model.jnt_range[j] = (max(lo, -1.0), min(hi, 1.0))""",
    """j = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, "joint4")
    model.jnt_range[j] = np.clip(model.jnt_range[j], -1.0, 1.0)""",
)
TIGHTEN_VIEW = (
    """j = model.joint("joint4").id
    lo, hi = model.jnt_range[j]
    model.jnt_range[j] = (max(lo, -1.0), min(hi, 1.0))""",
    """r = model.joint("joint4").range  # a view into model.jnt_range
    r[:] = np.maximum(r, -1.0).clip(max=1.0)""",
)

VARIANTS = [
    correct(
        "tighten by mj_name2id and np.clip; no limits= without a speed cap (mink's default)",
        _both(
            _edit("ex08-tighten", TIGHTEN_BY_ID),
            _edit(
                "ex08-loops",
                (
                    SOLVE,
                    'solver="daqp", damping=1e-3,\n'
                    "                          limits=limits if max_speed is not None else None)",
                ),
            ),
        ),
    ),
    correct(
        "tighten through the joint's range view; quadprog; speeds by model.joint(i).name",
        _both(
            _edit("ex08-tighten", TIGHTEN_VIEW),
            _edit(
                "ex08-loops",
                (
                    SOLVE,
                    'solver="quadprog", damping=1e-3,\n                          limits=limits)',
                ),
                (
                    CAP,
                    "limits.append(mink.VelocityLimit(tight, {tight.joint(i).name: max_speed "
                    "for i in range(7)}))",
                ),
            ),
        ),
    ),
    correct(
        "integrate then update; the DLS step as stacked least squares",
        _edit(
            "ex08-loops",
            (
                "configuration.integrate_inplace(v, DT)",
                "configuration.update(configuration.integrate(v, DT))",
            ),
            (
                DLS,
                "A = np.vstack([J, 1e-2 * np.eye(7)])\n"
                "        q = q + 0.5 * np.linalg.lstsq(A, np.r_[pose_error(pos, quat, target_pos, "
                "target_quat), np.zeros(7)], rcond=None)[0]",
            ),
        ),
    ),
    mistake(
        "the chapter's model.jnt_range[4] = [-1, 1] (that row is joint5)",
        lambda ns: {
            "tighten_joint4": lambda model: (model.jnt_range.__setitem__(4, [-1.0, 1.0]), model)[1]
        },
        {"ex08.tightened", "ex08.respects_limit"},
        {
            "ex08.tightened": "jnt_range[4] is joint5",
            "ex08.respects_limit": "past the tightened limit -1",
        },
    ),
    mistake(
        "joint4 set to [-1, 1], not intersected with its own range",
        _edit("ex08-tighten", ("(max(lo, -1.0), min(hi, 1.0))", "(-1.0, 1.0)")),
        "ex08.tightened",
        "the upper bound 1 loosens it",
    ),
    mistake(
        "the ConfigurationLimit built on the untightened model",
        _edit("ex08-loops", ("mink.ConfigurationLimit(tight)", "mink.ConfigurationLimit(model)")),
        "ex08.respects_limit",
        "past the tightened limit -1",
    ),
    mistake(
        "limits built but not passed to solve_ik (mink's default keeps only the range)",
        _edit("ex08-loops", (SOLVE, 'solver="daqp", damping=1e-3)')),
        "ex08.velocity",
        "faster than 0.5 rad/s",
    ),
    mistake(
        "the VelocityLimit on joint4 only",
        _edit(
            "ex08-loops", (CAP, 'limits.append(mink.VelocityLimit(tight, {"joint4": max_speed}))')
        ),
        "ex08.velocity",
        "faster than 0.5 rad/s",
    ),
    mistake(
        "the VelocityLimit in degrees per second (np.deg2rad of rad/s)",
        _edit("ex08-loops", ("{name: max_speed for", "{name: np.deg2rad(max_speed) for")),
        "ex08.velocity",
        "not the grader's mink run",
    ),
    mistake(
        "limited_ik as mjctrl's loop: the DLS step clipped to the tightened ranges",
        lambda ns: {"limited_ik": _clipped_dls(ns)},
        {"ex08.respects_limit", "ex08.velocity"},
        {
            "ex08.respects_limit": "the DLS step clipped to the ranges",
            "ex08.velocity": "faster than 0.5 rad/s",
        },
    ),
    mistake(
        "unconstrained_ik with gain 1 (the full step)",
        _edit("ex08-loops", (DLS, DLS.replace("0.5 * ", ""))),
        "ex08.unconstrained_violates",
        "unconstrained_ik's trajectory",
    ),
    mistake(
        "unconstrained_ik clipped to the tightened range (mjctrl's np.clip)",
        _edit("ex08-loops", (DLS, DLS + "\n        q = np.clip(q, *limited.jnt_range[:7].T)")),
        "ex08.unconstrained_violates",
        "keeps joint4 inside [-1, 1]",
    ),
]


def _clipped_dls(ns):
    def limited_ik(q0, target_pos, target_quat, steps, max_speed=None):
        lo, hi = ns["limited"].jnt_range[:7].T
        q = np.array(q0, dtype=float)
        qs = [q.copy()]
        for _ in range(steps):
            pos, quat, J = ns["tool"](q)
            e = ns["pose_error"](pos, quat, target_pos, target_quat)
            q = np.clip(q + 0.5 * ns["dls_step"](J, e, 1e-4), lo, hi)
            qs.append(q.copy())
        return np.array(qs)

    return limited_ik


@pytest.mark.parametrize("variant", VARIANTS, ids=lambda v: v.name)
def test_verdict(variant) -> None:
    assert_verdict(EX, variant)


def test_the_matrix_is_big_enough() -> None:
    assert sum(v.correct for v in VARIANTS) >= 3
    assert sum(not v.correct for v in VARIANTS) >= 5


def test_minks_default_limits_are_the_configuration_limit() -> None:
    """Why leaving limits= out is not caught by respects_limit: mink's solve_ik builds
    ConfigurationLimit(configuration.model) itself when limits is None."""
    import mink

    model = solution(EX)["limited"]
    cfg = mink.Configuration(model, solution(EX)["q_start"])
    task = mink.FrameTask("attachment_site", "site", position_cost=1.0, orientation_cost=1.0)
    task.set_target(
        mink.SE3.from_rotation_and_translation(mink.SO3(np.array([0, 1.0, 0, 0])), np.zeros(3))
    )
    default = mink.build_ik(cfg, [task], 0.01)
    explicit = mink.build_ik(cfg, [task], 0.01, limits=[mink.ConfigurationLimit(model)])
    np.testing.assert_array_equal(default.G, explicit.G)
    np.testing.assert_array_equal(default.h, explicit.h)


# ------------------------------------------------------------------ the worked answers' numbers


def _text(cell_id: str, folder: str = "solutions") -> str:
    cells = nbformat.read(notebook(EX, folder), as_version=4).cells
    return next(c.source for c in cells if c.id == cell_id)


def _printout() -> dict[str, str]:
    """The numbers the solution prints, as it prints them."""
    ns = solution(EX)
    errors, runs = ns["errors"], ns["runs"]
    (mink_label, dls_label) = runs
    arrival = ns["arrival"]
    out = {
        "mink_error": f"{1e3 * errors[mink_label][-1]:.1f}",
        "dls_error": f"{1e3 * errors[dls_label][-1]:.1f}",
        "dls_joint4": f"{runs[dls_label][:, 3].min():+.3f}".lstrip("+"),
        "free_arrival": f"{arrival[None]:.2f}",
        "capped_arrival": f"{arrival[0.5]:.2f}",
        "ratio": f"{arrival[0.5] / arrival[None]:.0f}",
        "move_time": f"{0.4 / 0.5:.2f}",
    }
    qs = ns["limited_ik"](ns["q_near"], ns["reach_pos"], ns["reach_quat"], ns["STEPS"])
    out["fastest"] = f"{np.abs(np.diff(qs, axis=0)).max() / ns['DT']:.2f}"
    return out


@pytest.mark.parametrize("folder", ["solutions", "solutions/zh"])
def test_q3s_answer_states_the_printout(folder: str) -> None:
    p = _printout()
    text = _text("ex08-answer-q3", folder)
    for key in ("fastest", "free_arrival", "capped_arrival", "move_time"):
        assert re.search(rf"(?<![\d.]){re.escape(p[key])} (rad/s|s)\b", text), (key, p[key], text)
    assert f"{p['ratio']} " in text
    # the arithmetic the answer makes: 0.4 rad of joint1 at 0.5 rad/s, reached a little before
    assert float(p["capped_arrival"]) < float(p["move_time"])


@pytest.mark.parametrize("folder", ["solutions", "solutions/zh"])
def test_q1s_answer_states_the_printout(folder: str) -> None:
    p = _printout()
    text = _text("ex08-answer-q1", folder)
    assert f"{p['mink_error']} mm" in text and f"{p['dls_joint4']} rad" in text, text
    assert float(p["mink_error"]) > 100 and float(p["dls_error"]) < 0.1


def test_the_rubric_states_the_printout() -> None:
    p = _printout()
    questions = get_exercise(EX).questions
    q1, q3 = questions["ex08.q1"].rubric, questions["ex08.q3"].rubric
    assert f"{p['mink_error']} mm" in q1 and f"{p['dls_error']} mm" in q1
    assert f"{p['dls_joint4']} rad" in q1
    for key in ("fastest", "free_arrival", "capped_arrival", "move_time"):
        assert p[key] in q3, key
    assert f"{p['ratio']} times" in q3
