"""Exercise 3, hidden part: the drawers, the judges with their references, the rubrics.

The judges compare with the grader's own runs of the same problems
(:mod:`labkit_instructor.checks.arm_reference`: mink with the exercise's task
set, NumPy damped least squares).

A clip to the ranges after the DLS step (mjctrl's ``diffik.py`` does that: ``np.clip(q,
*model.jnt_range.T)``) also stays inside, so staying inside proves nothing: ``within_limits``
compares the path with the grader's mink run (and names the clipped DLS loop when it sees it).

Hidden inputs: two targets, one whose exact solution puts ``joint2``, ``joint4`` or
``joint6`` 0.2-0.4 rad below its range, one above it, each with a start inside the ranges
near it (60 control periods); and a target 0.3-0.5 rad away in joint1, joint2 and joint4 for
the speed test (80 control periods).
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from labkit.grading.checks.ex03 import (
    DT,
    EX,
    SAME_PATH,
    SCALES,
    STEPS,
    near_dls,
    near_mink,
    speed_limited,
)
from labkit.grading.checks.ik_cases import ik_args
from labkit.grading.judge import Judge
from labkit_instructor.checks.arm_reference import (
    PANDA_SPEEDS,
    clipped_dls_trajectory,
    dls_trajectory,
    limit_excess,
    mink_track,
    panda,
    tool,
    trajectories,
)

NEAR_STEPS, FAR_STEPS = 60, 80  # the hidden runs: long enough to show it, cheap to grade
DLS_GAIN, DLS_DAMPING = 0.5, 1e-4
LIMIT_TOL = 1e-6  # rad; mink's limit rows keep the configuration inside to rounding


def _speeds(scale: float) -> dict[str, float]:
    _, arm = panda()
    return {n: scale * v for n, v in zip(arm.joint_names, PANDA_SPEEDS, strict=True)}


@lru_cache(maxsize=256)
def _mink_run(q0: tuple, pos: tuple, quat: tuple, steps: int, scale: float | None) -> np.ndarray:
    """The grader's mink run (cached: the verdict matrix grades many answers on one draw)."""
    model, _ = panda()
    speeds = None if scale is None else _speeds(scale)
    return mink_track(model, np.array(q0), np.array(pos), np.array(quat), steps, DT, speeds)


def _ref(case: dict, steps: int, scale: float | None = None) -> np.ndarray:
    key = (tuple(case["q0"]), tuple(case["target_pos"]), tuple(case["target_quat"]))
    return _mink_run(*key, steps, scale)


# ------------------------------------------------------------------ 1.-2. near the limits


def _near_case(rng: np.random.Generator, below: bool) -> dict | None:
    """A target that needs joint2, joint4 or joint6 beyond one end of its range (or None)."""
    _, arm = panda()
    lo, hi = arm.joint_range.T
    home = arm.keyframe_q("home")
    i = int(rng.choice([1, 3, 5]))
    q_goal = np.clip(home + rng.uniform(-0.3, 0.3, 7), lo + 0.1, hi - 0.1)
    q_goal[i] = lo[i] - rng.uniform(0.2, 0.4) if below else hi[i] + rng.uniform(0.2, 0.4)
    q0 = q_goal.copy()
    q0[i] = np.clip(q_goal[i], lo[i] + 0.2, hi[i] - 0.2)
    q0 = np.clip(q0 + rng.uniform(-0.3, 0.3, 7), lo + 0.05, hi - 0.05)
    pos, quat, _ = tool(q_goal)
    qs = dls_trajectory(q0, pos, quat, NEAR_STEPS, DLS_GAIN, DLS_DAMPING)
    # The unconstrained answer must leave, past the end the target is beyond.
    beyond = lo[i] - qs[:, i].min() if below else qs[:, i].max() - hi[i]
    if beyond < 0.1:
        return None
    return {"q0": q0, "target_pos": pos, "target_quat": quat}


def draw_near_limits(rng: np.random.Generator) -> dict:
    """Two targets: one beyond a lower end of joint2/4/6, one beyond an upper end."""
    cases = []
    for below in (True, False):
        case = None
        while case is None:
            case = _near_case(rng, below)
        cases.append(case)
    return {"cases": cases, "steps": NEAR_STEPS}


def _public_near() -> dict:
    """The notebook's own case: joint6 at -0.3 rad (below its range), from joint6 = 0.3."""
    _, arm = panda()
    q_goal, q0 = arm.keyframe_q("home"), arm.keyframe_q("home")
    q_goal[5], q0[5] = -0.3, 0.3
    pos, quat, _ = tool(q_goal)
    return {"cases": [{"q0": q0, "target_pos": pos, "target_quat": quat}], "steps": STEPS}


EX.draw(near_mink, public=_public_near())(draw_near_limits)
EX.draw(near_dls, public=_public_near())(draw_near_limits)


@EX.judge("within_limits")
def within_limits(j: Judge) -> None:
    """constrained_ik never leaves the joint ranges (either end) and is the grader's mink run."""
    _, arm = panda()
    steps = j.inputs["steps"]
    for k, case, qs in trajectories(j, "constrained_ik(...)"):
        if limit_excess(qs, arm.joint_range) > LIMIT_TOL:
            lo, hi = arm.joint_range.T
            out = np.maximum(lo - qs, 0).max(0) + np.maximum(qs - hi, 0).max(0)
            name = arm.joint_names[int(np.argmax(out))]
            end = "below" if (lo - qs).max(0)[int(np.argmax(out))] > 0 else "above"
            j.fail(
                f"constrained_ik takes {name} {end} its range on target {k + 1}: is the "
                f"ConfigurationLimit missing from the limits passed to solve_ik?"
            )
        if np.abs(qs - _ref(case, steps)).max() > SAME_PATH:
            clipped = clipped_dls_trajectory(
                *ik_args(case, steps), DLS_GAIN, DLS_DAMPING, arm.joint_range
            )
            if np.abs(qs - clipped).max() < 1e-3:
                j.fail(
                    f"constrained_ik on target {k + 1} is the DLS step clipped to the ranges "
                    f"(mjctrl's loop): it stays inside, but it is not mink's QP"
                )
            j.fail(
                f"constrained_ik's path to target {k + 1} is not the grader's mink run of the "
                f"task set (frame task costs 1, lm_damping 1, target pose as SE3 with the "
                f"quaternion w, x, y, z; posture towards q0, cost 1e-2; ConfigurationLimit; "
                f"solve_ik with damping 1e-3; integrate v over DT)"
            )


@EX.judge("unconstrained")
def unconstrained(j: Judge) -> None:
    """unconstrained_ik is the DLS loop (gain 0.5, damping 1e-4, no clip) and leaves the ranges."""
    _, arm = panda()
    steps = j.inputs["steps"]
    for k, case, qs in trajectories(j, "unconstrained_ik(...)"):
        if limit_excess(qs, arm.joint_range) < 0.05:
            j.fail(
                f"unconstrained_ik stays inside the joint ranges on target {k + 1}: it is the DLS "
                f"step alone, without mjctrl's clip to the ranges"
            )
        ref = dls_trajectory(*ik_args(case, steps), DLS_GAIN, DLS_DAMPING)
        j.close(f"unconstrained_ik's trajectory (target {k + 1})", qs, ref, rtol=1e-4, atol=1e-4)


# ------------------------------------------------------------------ 3. the velocity limit


def _far(q0: np.ndarray, move: np.ndarray) -> dict:
    _, arm = panda()
    lo, hi = arm.joint_range.T
    q_goal = q0.copy()
    q_goal[[0, 1, 3]] += move
    q_goal = np.clip(q_goal, lo + 0.2, hi - 0.2)
    pos, quat, _ = tool(q_goal)
    return {"q0": q0, "target_pos": pos, "target_quat": quat}


def draw_far(rng: np.random.Generator) -> dict:
    """A start near home and a reachable target 0.3-0.5 rad away in joint1, joint2 and joint4."""
    _, arm = panda()
    q0 = arm.keyframe_q("home") + rng.uniform(-0.2, 0.2, 7)
    case = _far(q0, rng.choice([-1, 1], 3) * rng.uniform(0.3, 0.5, 3))
    return {"cases": [case], "steps": FAR_STEPS}


def _public_far() -> dict:
    """The notebook's own case (section 4)."""
    _, arm = panda()
    return {
        "cases": [_far(arm.keyframe_q("home"), np.array([0.9, -0.6, 0.8]))],
        "steps": STEPS,
    }


EX.draw(speed_limited, public=_public_far())(draw_far)


@EX.judge("velocity")
def velocity(j: Judge) -> None:
    """Joint speeds stay within 100 % and 50 % of the datasheet, and each run is the grader's
    mink run with that VelocityLimit."""
    _, arm = panda()
    case, steps = j.inputs["cases"][0], j.inputs["steps"]
    runs = j.items(j.output, len(SCALES), "the probe")
    for s, out in zip(SCALES, runs, strict=True):
        what = f"constrained_ik(..., velocity_scale={s:g})"
        qs = j.array(out, what, (steps + 1, 7))
        speed = np.abs(np.diff(qs, axis=0)).max(axis=0) / DT
        over = speed / (s * PANDA_SPEEDS)
        if over.max() > 1.0 + 1e-4:
            fast = [n for n, o in zip(arm.joint_names, over, strict=True) if o > 1.0 + 1e-4]
            j.fail(
                f"at velocity_scale={s:g}, {', '.join(fast)} move{'s' if len(fast) == 1 else ''} "
                f"faster than {s:.0%} of the datasheet speed: is the VelocityLimit scaled by "
                f"velocity_scale and passed to solve_ik?"
            )
        if np.abs(qs - _ref(case, steps, s)).max() > SAME_PATH:
            j.fail(
                f"at velocity_scale={s:g} the path is not the grader's mink run of the same task "
                f"set with that VelocityLimit (is it velocity_scale times PANDA_SPEEDS, by name?)"
            )


# ------------------------------------------------------------------ written answers

EX.rubric(
    "q1",
    "DLS is the minimiser of an unconstrained least-squares cost: a formula with no place for "
    "inequalities. mjctrl clips the commanded q to the ranges afterwards (np.clip in diffik.py "
    "and diffik_nullspace.py), so its arm stays inside, but each clipped step was computed as if "
    "the blocked joint moved; the notebook's clipped loop ends 24.8 mm from the target, mink "
    "103.3 mm (out of reach inside the ranges; mink's posture task pulls towards the start). "
    "mink keeps the same cost but solves a QP with the limits as linear inequalities "
    "(ConfigurationLimit: q + v dt within the range, with a gain; VelocityLimit: |v| <= v_max), "
    "so every step is the best feasible one, and it takes limits a clip cannot express (speeds, "
    "collisions). Full marks: no inequality in the closed form; a clip is not a constrained "
    "step (it does not say mjctrl violates the limits); what the QP adds.",
)
EX.rubric(
    "q2",
    "Twice as slow while the speed limit binds: the printout gives 0.39 s at 100 % and 0.78 s "
    "at 50 % to come within 1 cm (ratio 2.00), the fastest joint at 100 % of its limit in "
    "both. The largest joint motion divided by its speed limit sets the time, so halving the "
    "limit doubles it; only the end of the approach, where the task gain and not the limit "
    "sets the speed, would not scale (here it comes after the 1 cm mark).",
)
