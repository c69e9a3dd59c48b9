"""Checks of exercise 3 (S2.3): constrained (mink) versus unconstrained IK (8 points).

Two probes run the student's two IK loops; three checks judge them against
the grader's own runs of the same problems (:mod:`labkit.grading.checks.arm_reference`:
mink with the exercise's task set, NumPy damped least squares).

| check | points | probe | what |
|---|---|---|---|
| ``ex03.within_limits`` | 3 | ``near_limits`` | mink stays in the ranges, ends as close |
| ``ex03.unconstrained`` | 2 | ``near_limits`` | the DLS run = the grader's; it leaves them |
| ``ex03.velocity`` | 3 | ``speed_limited`` | speeds within 100 % / 50 %; about 2x slower |

Hidden inputs: three targets whose exact solution puts ``joint2``, ``joint4``
or ``joint6`` 0.2-0.4 rad outside its range, each with a start inside the
ranges near it; and a target about a radian per joint away for the speed test.
"""

from __future__ import annotations

import numpy as np

from labkit.grading.checks.arm_reference import (
    PANDA_SPEEDS,
    dls_trajectory,
    limit_excess,
    mink_track,
    panda,
    tool,
)
from labkit.grading.judge import Judge
from labkit.grading.probe import Student
from labkit.grading.registry import Exercise

EX = Exercise("ex03", "Constrained (mink) versus unconstrained IK near the joint limits")

#: The exercise's constants, restated here so that a student's edits cannot move them.
DT = 0.01  # control period [s]
STEPS = 150  # 1.5 s
DLS_GAIN, DLS_DAMPING = 0.5, 1e-4
SCALES = (1.0, 0.5)  # velocity limits: 100 % and 50 % of the datasheet speeds
NEAR = 0.01  # "reached": the tool within 1 cm of the target
LIMIT_TOL = 1e-6  # rad; mink's limit rows keep the configuration inside to rounding


def _speeds(scale: float) -> dict[str, float]:
    _, arm = panda()
    return {n: scale * v for n, v in zip(arm.joint_names, PANDA_SPEEDS, strict=True)}


def _trajectory(j: Judge, value, what: str) -> np.ndarray:
    return j.array(value, what, (STEPS + 1, 7))


# ------------------------------------------------------------------ 1.-2. near the limits


def draw_near_limits(rng: np.random.Generator) -> dict:
    """Three targets that need joint2, joint4 or joint6 beyond its range, and starts inside."""
    model, arm = panda()
    lo, hi = arm.joint_range.T
    home = arm.keyframe_q("home")
    cases = []
    while len(cases) < 3:
        i = int(rng.choice([1, 3, 5]))
        q_goal = np.clip(home + rng.uniform(-0.3, 0.3, 7), lo + 0.1, hi - 0.1)
        q_goal[i] = lo[i] - rng.uniform(0.2, 0.4) if rng.random() < 0.5 else hi[i] + 0.2
        q0 = q_goal.copy()
        q0[i] = np.clip(q_goal[i], lo[i] + 0.2, hi[i] - 0.2)
        q0 = np.clip(q0 + rng.uniform(-0.3, 0.3, 7), lo + 0.05, hi - 0.05)
        pos, quat, _ = tool(q_goal)
        qs = dls_trajectory(q0, pos, quat, STEPS, DLS_GAIN, DLS_DAMPING)
        if limit_excess(qs, arm.joint_range) > 0.1:  # the unconstrained answer must leave
            cases.append({"q0": q0, "target_pos": pos, "target_quat": quat})
    return {"cases": cases}


@EX.probe(draw_near_limits, timeout=300)
def near_limits(student: Student, cases: list) -> list:
    """``constrained_ik`` (no speed limit) and ``unconstrained_ik`` on each case."""
    mink_ik, dls_ik = student.function("constrained_ik"), student.function("unconstrained_ik")
    out = []
    for c in cases:
        args = (np.array(c["q0"]), np.array(c["target_pos"]), np.array(c["target_quat"]), STEPS)
        out.append({"constrained": mink_ik(*args), "unconstrained": dls_ik(*args)})
    return out


def _cases(j: Judge) -> list:
    return j.items(j.output, len(j.inputs["cases"]), "the probe")


@EX.check("within_limits", points=3, probe=near_limits)
def within_limits(j: Judge) -> None:
    """constrained_ik never leaves the joint ranges and ends as close as the grader's mink run."""
    model, arm = panda()
    for k, (case, out) in enumerate(zip(j.inputs["cases"], _cases(j), strict=True)):
        qs = _trajectory(j, out.get("constrained"), "constrained_ik(...)")
        if not np.allclose(qs[0], case["q0"], atol=1e-9):
            j.fail("constrained_ik's first row should be the start q0")
        excess = limit_excess(qs, arm.joint_range)
        if excess > LIMIT_TOL:
            j.fail(
                f"constrained_ik leaves the joint ranges by {excess:.3g} rad on target {k + 1}: "
                f"the ConfigurationLimit is missing or not passed to solve_ik"
            )
        pos = np.array(case["target_pos"])
        ref = mink_track(model, case["q0"], pos, case["target_quat"], STEPS, DT)
        got_err = np.linalg.norm(tool(qs[-1])[0] - pos)
        want_err = np.linalg.norm(tool(ref[-1])[0] - pos)
        if got_err > want_err + 0.005:
            j.fail(
                f"constrained_ik ends {1e3 * (got_err - want_err):.0f} mm further from target "
                f"{k + 1} than the grader's mink run of the same task set"
            )


@EX.check("unconstrained", points=2, probe=near_limits)
def unconstrained(j: Judge) -> None:
    """unconstrained_ik is the DLS loop (gain 0.5, damping 1e-4) and leaves the joint ranges."""
    _, arm = panda()
    for k, (case, out) in enumerate(zip(j.inputs["cases"], _cases(j), strict=True)):
        qs = _trajectory(j, out.get("unconstrained"), "unconstrained_ik(...)")
        ref = dls_trajectory(
            case["q0"], case["target_pos"], case["target_quat"], STEPS, DLS_GAIN, DLS_DAMPING
        )
        j.close(f"unconstrained_ik's trajectory (target {k + 1})", qs, ref, rtol=1e-4, atol=1e-4)
        if limit_excess(qs, arm.joint_range) < 0.1:
            j.fail(f"unconstrained_ik stays inside the joint ranges on target {k + 1}")


# ------------------------------------------------------------------ 3. the velocity limit


def draw_far(rng: np.random.Generator) -> dict:
    """A start near home and a reachable target 0.6-1 rad away in joint1, joint2 and joint4."""
    _, arm = panda()
    lo, hi = arm.joint_range.T
    q0 = arm.keyframe_q("home") + rng.uniform(-0.2, 0.2, 7)
    q_goal = q0.copy()
    q_goal[[0, 1, 3]] += rng.choice([-1, 1], 3) * rng.uniform(0.6, 1.0, 3)
    q_goal = np.clip(q_goal, lo + 0.2, hi - 0.2)
    pos, quat, _ = tool(q_goal)
    return {"q0": q0, "target_pos": pos, "target_quat": quat}


@EX.probe(draw_far, timeout=300)
def speed_limited(student: Student, q0: list, target_pos: list, target_quat: list) -> list:
    """``constrained_ik(..., velocity_scale=s)`` for s = 1 and 0.5."""
    f = student.function("constrained_ik")
    args = (np.array(q0), np.array(target_pos), np.array(target_quat), STEPS)
    return [f(*args, velocity_scale=s) for s in SCALES]


def _reach_time(qs: np.ndarray, pos: np.ndarray) -> float:
    """Seconds until the tool is first within NEAR of ``pos`` (inf: never)."""
    errs = np.array([np.linalg.norm(tool(q)[0] - pos) for q in qs])
    hit = np.flatnonzero(errs < NEAR)
    return float(hit[0] * DT) if len(hit) else np.inf


@EX.check("velocity", points=3, probe=speed_limited)
def velocity(j: Judge) -> None:
    """Joint speeds stay within 100 % and 50 % of the datasheet; at 50 % the tool arrives later,
    as the grader's run of the same task set predicts (about twice as late)."""
    model, _ = panda()
    pos = np.array(j.inputs["target_pos"])
    runs = j.items(j.output, len(SCALES), "the probe")
    times = []
    for s, out in zip(SCALES, runs, strict=True):
        qs = _trajectory(j, out, f"constrained_ik(..., velocity_scale={s:g})")
        speed = np.abs(np.diff(qs, axis=0)).max(axis=0) / DT
        over = speed / (s * PANDA_SPEEDS)
        if over.max() > 1.0 + 1e-4:
            i = int(np.argmax(over))
            j.fail(
                f"at velocity_scale={s:g}, joint{i + 1} moves at {speed[i]:.2f} rad/s, above its "
                f"limit {s * PANDA_SPEEDS[i]:.2f} rad/s: is the VelocityLimit scaled and passed?"
            )
        ref = mink_track(model, j.inputs["q0"], pos, j.inputs["target_quat"], STEPS, DT, _speeds(s))
        got, want = _reach_time(qs, pos), _reach_time(ref, pos)
        if not abs(got - want) <= 3 * DT:
            j.fail(
                f"at velocity_scale={s:g} the tool reaches 1 cm of the target after "
                f"{got:.2f} s; the grader's mink run of the same task set predicts a different time"
            )
        times.append(got)
    if not times[1] >= 1.5 * times[0]:
        j.fail("with half the joint speed the tool should arrive about twice as late")


# ------------------------------------------------------------------ written answers

EX.written(
    "q1",
    "Why can the closed-form DLS step not respect a joint limit, and what does mink add?",
    "DLS is the minimiser of an unconstrained least-squares cost: a formula with no place for "
    "inequalities; clipping afterwards breaks the tool motion the other joints were computed "
    "for. mink keeps the same cost but solves a QP with the limits as linear inequalities "
    "(ConfigurationLimit: q + v dt within the range, with a gain; VelocityLimit: |v| <= v_max), "
    "so every step is feasible; near a limit the tool error grows instead (the target is out "
    "of reach inside the range).",
)
EX.written(
    "q2",
    "How much slower is tracking at 50 % of the joint speeds, and why exactly that much?",
    "About twice as slow while the speed limit binds: the largest joint motion divided by its "
    "speed limit sets the time, so halving the limit doubles it (the printout: ~2x). Near the "
    "end the motion is no longer speed-saturated (the task gain sets it), so the ratio is a "
    "little below 2.",
)
