"""Checks of exercise 8 (S2.12): mink with the elbow ``joint4`` tightened to [-1, 1] (7 points).

Two probes call the student's functions; three checks judge them against the
grader's own tightened model, mink run and DLS run
(:mod:`labkit.grading.checks.arm_reference`).

| check | points | probe | what |
|---|---|---|---|
| ``ex08.tightened`` | 2 | ``ranges`` | joint4 (by name) in [-1, -0.0698], no other joint changed |
| ``ex08.respects_limit`` | 3 | ``bent_targets`` | mink keeps joint4 >= -1 and gets as close |
| ``ex08.unconstrained_violates`` | 2 | ``bent_targets`` | the DLS run = the grader's; past -1 |

The chapter writes ``model.jnt_range[4]``: 0-based, that row is ``joint5``. Joints are named
here. ``joint4``'s own range is [-3.07, -0.07] rad, so "limited to [-1, 1]" keeps the
intersection [-1, -0.0698]: the upper bound 1 would loosen it.

Hidden inputs: three targets whose exact solution bends the elbow to ``joint4``
in [-2.4, -1.6], each from a start with ``joint4`` in [-0.9, -0.4].
"""

from __future__ import annotations

from functools import lru_cache

import mujoco
import numpy as np

import labkit.models
from labkit.grading.checks.arm_reference import (
    dls_trajectory,
    limit_excess,
    mink_track,
    panda,
    tool,
)
from labkit.grading.judge import Judge
from labkit.grading.probe import Student
from labkit.grading.registry import Exercise
from labkit.robot import joint_id

EX = Exercise("ex08", "mink with a tightened joint4 limit against unconstrained IK")

#: The exercise's constants, restated here so that a student's edits cannot move them.
LIMIT = (-1.0, 1.0)
DT, STEPS = 0.01, 150
DLS_GAIN, DLS_DAMPING = 0.5, 1e-4
JOINT4 = 3  # index of joint4 in the arm's joint order joint1..joint7


@lru_cache(maxsize=1)
def tightened() -> mujoco.MjModel:
    """labkit's Panda with joint4's range intersected with LIMIT."""
    model = labkit.models.load("panda")
    j = joint_id(model, "joint4")
    lo, hi = model.jnt_range[j]
    model.jnt_range[j] = (max(lo, LIMIT[0]), min(hi, LIMIT[1]))
    return model


# ------------------------------------------------------------------ 1. the model


@EX.probe(lambda rng: {})
def ranges(student: Student) -> list:
    """``tighten_joint4(model)`` on a fresh copy of labkit's Panda: its ``jnt_range``."""
    model = labkit.models.load("panda")
    out = student.call("tighten_joint4", model)
    return (out if out is not None else model).jnt_range.copy()


@EX.check("tightened", points=2, probe=ranges)
def tightened_ok(j: Judge) -> None:
    """joint4, found by name, gets the range [-1, -0.0698]; every other joint keeps its own."""
    want = tightened().jnt_range
    got = j.array(j.output, "jnt_range", want.shape)
    original = labkit.models.load("panda").jnt_range
    changed = [
        mujoco.mj_id2name(tightened(), mujoco.mjtObj.mjOBJ_JOINT, i)
        for i in range(len(want))
        if not np.allclose(got[i], original[i]) and not np.allclose(want[i], got[i])
    ]
    if changed:
        j.fail(
            f"tighten_joint4 changed the range of {', '.join(changed)}; find joint4 by name "
            f"(model.joint('joint4').id): jnt_range[4] is joint5"
        )
    j.close(
        "joint4's range",
        got[joint_id(tightened(), "joint4")],
        want[joint_id(tightened(), "joint4")],
        rtol=0,
        atol=1e-9,
    )


# ------------------------------------------------------------------ 2. the two solves


def draw_bent(rng: np.random.Generator) -> dict:
    """Three targets that need the elbow bent past -1 rad, from starts with it straighter."""
    _, arm = panda()
    lo, hi = arm.joint_range.T
    cases = []
    while len(cases) < 3:
        q_goal = np.clip(arm.keyframe_q("home") + rng.uniform(-0.3, 0.3, 7), lo + 0.1, hi - 0.1)
        q_goal[JOINT4] = rng.uniform(-2.4, -1.6)
        q0 = np.clip(q_goal + rng.uniform(-0.3, 0.3, 7), lo + 0.05, hi - 0.05)
        q0[JOINT4] = rng.uniform(-0.9, -0.4)
        pos, quat, _ = tool(q_goal)
        qs = dls_trajectory(q0, pos, quat, STEPS, DLS_GAIN, DLS_DAMPING)
        if qs[:, JOINT4].min() < LIMIT[0] - 0.1:  # the unconstrained answer must break it
            cases.append({"q0": q0, "target_pos": pos, "target_quat": quat})
    return {"cases": cases}


@EX.probe(draw_bent, timeout=300)
def bent_targets(student: Student, cases: list) -> list:
    """``limited_ik`` and ``unconstrained_ik`` on each case."""
    mink_ik, dls_ik = student.function("limited_ik"), student.function("unconstrained_ik")
    out = []
    for c in cases:
        args = (np.array(c["q0"]), np.array(c["target_pos"]), np.array(c["target_quat"]), STEPS)
        out.append({"limited": mink_ik(*args), "unconstrained": dls_ik(*args)})
    return out


def _cases(j: Judge):
    outs = j.items(j.output, len(j.inputs["cases"]), "the probe")
    for k, (case, out) in enumerate(zip(j.inputs["cases"], outs, strict=True)):
        yield k, case, out


@EX.check("respects_limit", points=3, probe=bent_targets)
def respects_limit(j: Judge) -> None:
    """limited_ik keeps joint4 >= -1 (and every joint in range) and gets as close as the
    grader's mink run on the tightened model."""
    model = tightened()
    rng = model.jnt_range[[joint_id(model, f"joint{i}") for i in range(1, 8)]]
    for k, case, out in _cases(j):
        qs = j.array(out.get("limited"), "limited_ik(...)", (STEPS + 1, 7))
        low = float(qs[:, JOINT4].min())
        if low < LIMIT[0] - 1e-6:
            j.fail(
                f"limited_ik bends joint4 to {low:.3f} rad on target {k + 1}, past the "
                f"tightened limit -1: is mink's ConfigurationLimit built on the tightened model?"
            )
        excess = limit_excess(qs, rng)
        if excess > 1e-6:
            j.fail(f"limited_ik leaves a joint range by {excess:.3g} rad on target {k + 1}")
        pos = np.array(case["target_pos"])
        ref = mink_track(model, case["q0"], pos, case["target_quat"], STEPS, DT)
        got_err = np.linalg.norm(tool(qs[-1])[0] - pos)
        want_err = np.linalg.norm(tool(ref[-1])[0] - pos)
        if got_err > want_err + 0.005:
            j.fail(
                f"limited_ik ends {1e3 * (got_err - want_err):.0f} mm further from target "
                f"{k + 1} than the grader's mink run on the tightened model"
            )


@EX.check("unconstrained_violates", points=2, probe=bent_targets)
def unconstrained_violates(j: Judge) -> None:
    """unconstrained_ik is the DLS loop (gain 0.5, damping 1e-4), and it bends joint4 past -1."""
    for k, case, out in _cases(j):
        qs = j.array(out.get("unconstrained"), "unconstrained_ik(...)", (STEPS + 1, 7))
        ref = dls_trajectory(
            case["q0"], case["target_pos"], case["target_quat"], STEPS, DLS_GAIN, DLS_DAMPING
        )
        j.close(f"unconstrained_ik's trajectory (target {k + 1})", qs, ref, rtol=1e-4, atol=1e-4)
        if qs[:, JOINT4].min() >= LIMIT[0]:
            j.fail(f"unconstrained_ik keeps joint4 inside [-1, 1] on target {k + 1}")


# ------------------------------------------------------------------ written answers

EX.written(
    "q1",
    "When the limit is active (joint4 at -1), does the tool error grow? Why?",
    "Yes: the target needs the elbow bent further; the elbow alone sets the shoulder-wrist "
    "distance, so no other joint can make up for it and the QP returns the closest feasible "
    "pose, with a residual error (centimetres here). The QP trades error for feasibility; the "
    "unconstrained solve reaches the target by breaking the limit.",
)
EX.written(
    "q2",
    "How long does one mink solve_ik take here (measured), and is that fast enough?",
    "Of the order of 0.1-1 ms per call on a laptop (the printout; 7 variables, a few dozen rows "
    "with DAQP), well inside a 10 ms (100 Hz) or even a 2 ms control period. Full marks for a "
    "measured number and the comparison with the control period.",
)
