"""Exercise 8, hidden part: the drawers, the judges with their references, the rubrics.

The judges compare with the grader's own tightened model, mink runs and DLS run
(:mod:`labkit_instructor.checks.arm_reference`).

mink's ``solve_ik`` adds ``ConfigurationLimit(configuration.model)`` when ``limits`` is left
out (``mink/solve_ik.py``), so on the tightened model leaving ``limits=`` out is the
configuration limit itself: ``respects_limit`` cannot and does not tell it apart. The
velocity limit can: without ``limits=`` it is lost, and ``velocity`` catches that.

Hidden inputs: two targets whose exact solution bends the elbow to ``joint4`` in
[-2.4, -1.6], each from a start with ``joint4`` in [-0.9, -0.4] (60 control periods); and a
reachable target 0.3-0.5 rad away in every joint but joint7, inside every range with a margin
(the configuration rows stay inactive, so ``velocity`` does not depend on ``tightened``).
"""

from __future__ import annotations

from functools import lru_cache

import mujoco
import numpy as np

import labkit.models
from labkit.grading.checks.ex08 import (
    DT,
    EX,
    JOINT4,
    LIMIT,
    MAX_SPEED,
    SAME_PATH,
    STEPS,
    bent_dls,
    bent_mink,
    capped,
    ranges,
)
from labkit.grading.judge import Judge
from labkit.robot import joint_id
from labkit_instructor.checks.arm_reference import (
    clipped_dls_trajectory,
    dls_trajectory,
    limit_excess,
    mink_track,
    panda,
    tool,
    trajectories,
)

HIDDEN_STEPS = 60  # the hidden runs: long enough for joint4 to reach -1, cheap to grade
DLS_GAIN, DLS_DAMPING = 0.5, 1e-4


@lru_cache(maxsize=1)
def tightened() -> mujoco.MjModel:
    """labkit's Panda with joint4's range intersected with LIMIT."""
    model = labkit.models.load("panda")
    j = joint_id(model, "joint4")
    lo, hi = model.jnt_range[j]
    model.jnt_range[j] = (max(lo, LIMIT[0]), min(hi, LIMIT[1]))
    return model


# ------------------------------------------------------------------ 1. the model


EX.draw(ranges)(lambda rng: {})


def _name(i: int) -> str:
    return mujoco.mj_id2name(tightened(), mujoco.mjtObj.mjOBJ_JOINT, i)


@EX.judge("tightened")
def tightened_ok(j: Judge) -> None:
    """joint4, found by name, gets the range [-1, -0.0698]; every other joint keeps its own."""
    want = tightened().jnt_range
    got = j.array(j.output, "jnt_range", want.shape)
    original = labkit.models.load("panda").jnt_range
    j4 = joint_id(tightened(), "joint4")
    others = [
        _name(i) for i in range(len(want)) if i != j4 and not np.allclose(got[i], original[i])
    ]
    if others:
        untouched = np.allclose(got[j4], original[j4])
        hint = (
            " and left joint4 as it was: rows of jnt_range are 0-based, so jnt_range[4] is "
            "joint5; look joint4 up by name (model.joint('joint4').id)"
            if untouched
            else ": change joint4's row only"
        )
        j.fail(f"tighten_joint4 changed the range of {', '.join(others)}{hint}")
    if np.allclose(got[j4], original[j4]):
        j.fail("tighten_joint4 left joint4's range as it was")
    if np.allclose(got[j4], LIMIT):
        j.fail(
            "joint4's range is set to [-1, 1]: its own range ends at -0.07 rad, so the upper bound "
            "1 loosens it; keep the intersection of the two ranges"
        )
    j.close("joint4's range", got[j4], want[j4], rtol=0, atol=1e-9)


# ------------------------------------------------------------------ 2. the two solves


def draw_bent(rng: np.random.Generator) -> dict:
    """Two targets that need the elbow bent past -1 rad, from starts with it straighter."""
    _, arm = panda()
    lo, hi = arm.joint_range.T
    cases = []
    while len(cases) < 2:
        q_goal = np.clip(arm.keyframe_q("home") + rng.uniform(-0.3, 0.3, 7), lo + 0.1, hi - 0.1)
        q_goal[JOINT4] = rng.uniform(-2.4, -1.6)
        q0 = np.clip(q_goal + rng.uniform(-0.3, 0.3, 7), lo + 0.05, hi - 0.05)
        q0[JOINT4] = rng.uniform(-0.9, -0.4)
        pos, quat, _ = tool(q_goal)
        qs = dls_trajectory(q0, pos, quat, HIDDEN_STEPS, DLS_GAIN, DLS_DAMPING)
        if qs[:, JOINT4].min() < LIMIT[0] - 0.1:  # the unconstrained answer must break it
            cases.append({"q0": q0, "target_pos": pos, "target_quat": quat})
    return {"cases": cases, "steps": HIDDEN_STEPS}


def _public_bent() -> dict:
    """The notebook's own case: home with joint4 at -0.6 towards home with joint4 at -2."""
    _, arm = panda()
    q0, q_goal = arm.keyframe_q("home"), arm.keyframe_q("home")
    q0[JOINT4], q_goal[JOINT4] = -0.6, -2.0
    pos, quat, _ = tool(q_goal)
    return {"cases": [{"q0": q0, "target_pos": pos, "target_quat": quat}], "steps": STEPS}


EX.draw(bent_mink, public=_public_bent())(draw_bent)
EX.draw(bent_dls, public=_public_bent())(draw_bent)


@lru_cache(maxsize=256)
def _mink_run(q0: tuple, pos: tuple, quat: tuple, steps: int, speed: float | None) -> np.ndarray:
    """The grader's mink run on the tightened model (cached: many answers share a draw)."""
    _, arm = panda()
    speeds = None if speed is None else dict.fromkeys(arm.joint_names, speed)
    return mink_track(tightened(), np.array(q0), np.array(pos), np.array(quat), steps, DT, speeds)


def _ref(case: dict, steps: int, speed: float | None = None) -> np.ndarray:
    key = (tuple(case["q0"]), tuple(case["target_pos"]), tuple(case["target_quat"]))
    return _mink_run(*key, steps, speed)


@EX.judge("respects_limit")
def respects_limit(j: Judge) -> None:
    """limited_ik keeps joint4 >= -1 (and every joint in range) and is the grader's mink run on
    the tightened model."""
    model = tightened()
    rng = model.jnt_range[[joint_id(model, f"joint{i}") for i in range(1, 8)]]
    steps = j.inputs["steps"]
    for k, case, qs in trajectories(j, "limited_ik(...)"):
        if qs[:, JOINT4].min() < LIMIT[0] - 1e-6:
            j.fail(
                f"limited_ik bends joint4 past the tightened limit -1 on target {k + 1}: is "
                f"mink's ConfigurationLimit built on the tightened model and passed to solve_ik?"
            )
        if limit_excess(qs, rng) > 1e-6:
            i = int(
                np.argmax(
                    np.maximum(rng[:, 0] - qs, 0).max(0) + np.maximum(qs - rng[:, 1], 0).max(0)
                )
            )
            j.fail(f"limited_ik takes {_name(i)} out of its range on target {k + 1}")
        ref = _ref(case, steps)
        if np.abs(qs - ref).max() > SAME_PATH:
            clipped = clipped_dls_trajectory(
                case["q0"],
                case["target_pos"],
                case["target_quat"],
                steps,
                DLS_GAIN,
                DLS_DAMPING,
                rng,
            )
            if np.abs(qs - clipped).max() < 1e-3:
                j.fail(
                    f"limited_ik on target {k + 1} is the DLS step clipped to the ranges "
                    f"(mjctrl's loop), not mink's QP"
                )
            j.fail(
                f"limited_ik's path to target {k + 1} is not the grader's mink run of the task "
                f"set (frame task costs 1, lm_damping 1; posture towards q0, cost 1e-2; "
                f"solve_ik with damping 1e-3; integrate v over DT)"
            )


@EX.judge("unconstrained_violates")
def unconstrained_violates(j: Judge) -> None:
    """unconstrained_ik is the DLS loop (gain 0.5, damping 1e-4), and it bends joint4 past -1."""
    steps = j.inputs["steps"]
    for k, case, qs in trajectories(j, "unconstrained_ik(...)"):
        if qs[:, JOINT4].min() >= LIMIT[0]:
            j.fail(
                f"unconstrained_ik keeps joint4 inside [-1, 1] on target {k + 1}: the DLS loop "
                f"has no limits (no clip, no tightened model)"
            )
        ref = dls_trajectory(
            case["q0"], case["target_pos"], case["target_quat"], steps, DLS_GAIN, DLS_DAMPING
        )
        j.close(f"unconstrained_ik's trajectory (target {k + 1})", qs, ref, rtol=1e-4, atol=1e-4)


# ------------------------------------------------------------------ 3. the speed limit


def draw_capped(rng: np.random.Generator) -> dict:
    """A reachable target 0.3-0.5 rad away in joints 1-6, far from every (tightened) limit."""
    _, arm = panda()
    lo, hi = tightened().jnt_range[[joint_id(tightened(), n) for n in arm.joint_names]].T
    lo, hi = np.maximum(lo, -1.0) + 0.15, np.minimum(hi, 1.0) - 0.15  # joint5 too in [-1, 1]
    while True:
        q0 = np.clip(arm.keyframe_q("home") + rng.uniform(-0.2, 0.2, 7), lo, hi)
        q0[JOINT4] = rng.uniform(-0.75, -0.55)
        q_goal = q0.copy()
        q_goal[:6] += rng.choice([-1, 1], 6) * rng.uniform(0.3, 0.5, 6)
        if np.all((q_goal >= lo) & (q_goal <= hi)):
            break
    pos, quat, _ = tool(q_goal)
    return {"cases": [{"q0": q0, "target_pos": pos, "target_quat": quat}], "steps": HIDDEN_STEPS}


def _public_capped() -> dict:
    """The notebook's own case (section 4)."""
    _, arm = panda()
    q0 = arm.keyframe_q("home")
    q0[JOINT4] = -0.6
    q_goal = q0.copy()
    q_goal[[0, 1, 3]] += [0.4, 0.3, -0.3]
    pos, quat, _ = tool(q_goal)
    return {"cases": [{"q0": q0, "target_pos": pos, "target_quat": quat}], "steps": STEPS}


EX.draw(capped, public=_public_capped())(draw_capped)


@EX.judge("velocity")
def velocity(j: Judge) -> None:
    """With max_speed=0.5 no joint moves faster than 0.5 rad/s, and the run is the grader's mink
    run with that VelocityLimit on every joint."""
    steps = j.inputs["steps"]
    _, arm = panda()
    for k, case, qs in trajectories(j, "limited_ik(..., max_speed=0.5)"):
        speed = np.abs(np.diff(qs, axis=0)).max(axis=0) / DT
        if speed.max() > MAX_SPEED * (1 + 1e-4):
            fast = [
                n for n, v in zip(arm.joint_names, speed, strict=True) if v > MAX_SPEED * (1 + 1e-4)
            ]
            j.fail(
                f"with max_speed=0.5, {', '.join(fast)} move{'s' if len(fast) == 1 else ''} "
                f"faster than 0.5 rad/s: is the VelocityLimit (every joint, by name, in rad/s) "
                f"in the limits passed to solve_ik (limits=...)?"
            )
        if np.abs(qs - _ref(case, steps, MAX_SPEED)).max() > SAME_PATH:
            j.fail(
                f"with max_speed=0.5 the path to target {k + 1} is not the grader's mink run "
                f"(the task set, ConfigurationLimit and a 0.5 rad/s VelocityLimit on every joint)"
            )


# ------------------------------------------------------------------ written answers


# ------------------------------------------------------------------ rubrics

EX.rubric(
    "q1",
    "Yes: the target needs the elbow bent further; the elbow alone sets the shoulder-wrist "
    "distance, so no other joint can make up for it and the QP returns the closest feasible "
    "pose, with a residual error (167.2 mm on the notebook's target, where DLS ends at 0.0 mm by "
    "bending joint4 to -5.217 rad). The QP trades error for feasibility; the unconstrained "
    "solve reaches the target by breaking the limit.",
)
EX.rubric(
    "q2",
    "Of the order of 0.1-1 ms per call on a laptop (the printout; 7 variables, a few dozen rows "
    "with DAQP), well inside a 10 ms (100 Hz) or even a 2 ms control period. Full marks for a "
    "measured number and the comparison with the control period.",
)
EX.rubric(
    "q3",
    "Much slower (the section 4 printout): without the limit the fastest joint reaches "
    "21.83 rad/s and the tool is within 1 cm after 0.03 s; with 0.5 rad/s only after 0.69 s, "
    "23 times later. While a joint runs at its limit the time is distance / speed limit: the "
    "largest move (0.4 rad, joint1) takes 0.80 s at 0.5 rad/s, and 1 cm is reached a little "
    "before it ends. Full marks: the two times from the run and the distance / speed argument.",
)
