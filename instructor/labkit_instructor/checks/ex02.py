"""Exercise 2, hidden part: the drawers, the judges with their references, the rubrics.

The references are :mod:`labkit_instructor.checks.arm_reference`'s (SVD,
damped least squares and the same full-step tracking loop on labkit's Panda).

Hidden inputs: Jacobians at random configurations within 0.05 rad of the
elbow singularity (``joint4`` = -0.467 rad, the other joints anywhere near the
chapter's pose) with random errors; a random start and a random stretched
target (reachable at the singularity) and the same target 3 cm further out.

The messages name the slip (the largest or squared singular value, the rank-6 ``J^T J``, a
missing, squared or off-diagonal damping); ``sweep`` also calls ``dls_step`` at the start, so
that a table spoilt by a wrong step says to fix the step rather than the loop.
"""

from __future__ import annotations

from functools import lru_cache

import mujoco
import numpy as np

from labkit.grading.checks.ex02 import (
    DAMPINGS,
    EX,
    STEPS,
    sigma_at,
    steps_at,
    sweep,
    table_message,
    table_problems,
)
from labkit.grading.judge import Judge
from labkit.grading.registry import CheckFailed
from labkit.robot import pose_error
from labkit_instructor.checks.arm_reference import dls, dls_track, panda, tool

Q_STRETCHED = np.array([0.0, 0.8, 0.0, -0.467, 0.0, 1.2, 0.785])  # shoulder-elbow-wrist aligned
JOINT4 = 3  # index of "joint4" (the elbow) in the arm's joint order joint1..joint7
BEYOND = 0.03  # the unreachable target: 3 cm beyond the stretched tool, away from the shoulder


# ------------------------------------------------------------------ 1.-2. sigma_min and the step


def draw_near_singular(rng: np.random.Generator) -> dict:
    """Jacobians at four configurations within 0.05 rad of the singularity, and tool errors."""
    jacobians, errors = [], []
    for _ in range(4):
        q = Q_STRETCHED + rng.uniform(-0.4, 0.4, 7)
        q[JOINT4] = Q_STRETCHED[JOINT4] + rng.uniform(-0.05, 0.05)
        jacobians.append(tool(q)[2])
        e = rng.normal(size=6)
        errors.append(0.05 * e / np.linalg.norm(e))
    return {"jacobians": jacobians, "errors": errors}


EX.draw(sigma_at)(draw_near_singular)
EX.draw(steps_at)(draw_near_singular)


@EX.judge("sigma_min")
def sigma_min(j: Judge) -> None:
    """sigma_min(J) is the smallest singular value of the 6 x 7 Jacobian."""
    got = j.array(j.output, "the sigma_min values", (len(j.inputs["jacobians"]),))
    svs = [np.linalg.svd(np.array(J), compute_uv=False) for J in j.inputs["jacobians"]]
    want = np.array([s[-1] for s in svs])
    ok = dict(rtol=1e-6, atol=1e-10)
    if not np.allclose(got, want, **ok):
        # Name the usual confusions (their values come from the student's own J: nothing leaks).
        if np.allclose(got, [s[0] for s in svs], **ok):
            j.fail("sigma_min(J) returns the largest singular value: the smallest is the last")
        if np.allclose(got, want**2, **ok):
            j.fail(
                "sigma_min(J) returns the square of the smallest singular value (an eigenvalue "
                "of J J^T is sigma^2: take its square root)"
            )
        if np.all(np.abs(got) < 1e-6):
            j.fail(
                "sigma_min(J) is zero at every configuration: the 7 x 7 J^T J always has a zero "
                "eigenvalue (rank 6); use the 6 singular values of J"
            )
    j.close("sigma_min(J)", got, want, **ok)


@EX.judge("dls_step")
def dls_step(j: Judge) -> None:
    """dls_step(J, e, damping) = J^T (J J^T + damping I)^-1 e for damping 1e-6 ... 1e-1."""
    steps = j.items(j.output, len(j.inputs["jacobians"]), "the steps per configuration")
    for J, e, got in zip(j.inputs["jacobians"], j.inputs["errors"], steps, strict=True):
        J, e = np.array(J), np.array(e)
        got = j.items(got, len(DAMPINGS), "the steps per damping")
        for d, g in zip(DAMPINGS, got, strict=True):
            g = j.array(g, f"dls_step at damping {d:g}", (J.shape[1],))
            want = dls(J, e, d)
            if not np.allclose(g, want, rtol=1e-5, atol=1e-9):
                _diagnose_dls(j, J, e, [np.asarray(x, float) for x in got])
                j.close(f"dls_step at damping {d:g}", g, want, 1e-5, 1e-9)


def _diagnose_dls(j: Judge, J: np.ndarray, e: np.ndarray, got: list[np.ndarray]) -> None:
    """Fail with the name of a known slip in the damped step if all of ``got`` (one step per
    damping) is that slip."""
    slips = {
        "dls_step squares the damping: here damping is lambda^2, so add damping * I as it "
        "is": lambda d: dls(J, e, d**2),
        "dls_step: the damping term is missing (this is the plain pseudo-inverse step)": lambda d: (
            J.T @ np.linalg.solve(J @ J.T, e)
        ),
        "dls_step adds the damping to every entry of J J^T, not only to the diagonal "
        "(damping * np.eye(6))": lambda d: J.T @ np.linalg.solve(J @ J.T + d, e),
    }
    for message, slip in slips.items():
        if all(
            g.shape == (J.shape[1],) and np.allclose(g, slip(d), rtol=1e-4, atol=1e-9)
            for g, d in zip(got, DAMPINGS, strict=True)
        ):
            j.fail(message)


# ------------------------------------------------------------------ 3. the damping sweep


def _targets(q_goal: np.ndarray) -> dict:
    """The stretched tool pose at ``q_goal`` and the same pose 3 cm further out."""
    model, arm = panda()
    data = mujoco.MjData(model)
    data.qpos[arm.qpos_adr] = q_goal
    mujoco.mj_kinematics(model, data)
    pos, quat, _ = tool(q_goal)
    out = pos - data.xpos[model.body("link2").id]  # shoulder -> tool
    return {"stretched": [pos, quat], "beyond": [pos + BEYOND * out / np.linalg.norm(out), quat]}


def _start_error(q_start: np.ndarray, targets: dict) -> dict:
    """The Jacobian and the pose error at the start (for ``dls_step`` as ``track`` calls it)."""
    pos, quat, J = tool(q_start)
    p, r = targets["beyond"]
    return {"J": J, "e": pose_error(pos, quat, np.asarray(p), np.asarray(r))}


def draw_sweep(rng: np.random.Generator) -> dict:
    """A bent start and a stretched goal, both near the chapter's pose."""
    q_start = Q_STRETCHED + rng.uniform(-0.2, 0.2, 7)
    q_start[JOINT4] = rng.uniform(-1.2, -0.8)
    q_goal = Q_STRETCHED + rng.uniform(-0.2, 0.2, 7)
    q_goal[JOINT4] = Q_STRETCHED[JOINT4]
    targets = _targets(q_goal)
    return {"q_start": q_start, "targets": targets, "first": _start_error(q_start, targets)}


_PUBLIC_TARGETS = _targets(Q_STRETCHED)
_PUBLIC_START = np.array([0.0, 0.8, 0.0, -1.0, 0.0, 1.2, 0.785])
PUBLIC_SWEEP = {
    "q_start": _PUBLIC_START.tolist(),
    "targets": {k: [p.tolist(), r.tolist()] for k, (p, r) in _PUBLIC_TARGETS.items()},
    "first": {k: v.tolist() for k, v in _start_error(_PUBLIC_START, _PUBLIC_TARGETS).items()},
}


EX.draw(sweep, public=PUBLIC_SWEEP)(draw_sweep)


@lru_cache(maxsize=64)
def _reference(q_start: tuple, p: tuple, r: tuple, damping: float) -> tuple[float, float]:
    """The grader's run (cached: the matrix grades many answers on one draw)."""
    return dls_track(np.array(q_start), np.array(p), np.array(r), damping, STEPS)


@EX.judge("table")
def table(j: Judge) -> None:
    """The damping vs steady-error table: track's final error and largest step = the grader's run.

    Compared as :func:`labkit.grading.checks.ex02.table_problems` says, against
    the grader's own runs; a wrong ``dls_step`` at the start is named first.
    """
    q0 = tuple(j.inputs["q_start"])
    targets = j.inputs["targets"]
    problems = table_problems(
        j, lambda name, d: _reference(q0, tuple(targets[name][0]), tuple(targets[name][1]), d)
    )
    if not problems:
        return
    out = j.output if isinstance(j.output, dict) else {}
    first = j.inputs["first"]
    J, e = np.array(first["J"]), np.array(first["e"])
    steps = out.get("first_steps")
    try:
        step_ok = all(
            np.allclose(np.asarray(g, float), dls(J, e, d), rtol=1e-5, atol=1e-9)
            for g, d in zip(j.items(steps, len(DAMPINGS), "dls_step"), DAMPINGS, strict=True)
        )
    except (ValueError, TypeError, CheckFailed):
        step_ok = False
    if not step_ok:
        j.fail(
            "track's table differs from the grader's run, and dls_step is wrong too (see "
            "ex02.dls_step): fix dls_step first"
        )
    j.fail(table_message(problems))


# ------------------------------------------------------------------ written answers

EX.rubric(
    "q1",
    "It solves min |J dq - e|^2 + lambda^2 |dq|^2 (a penalty on joint speed), so "
    "dq = J^T (J J^T + lambda^2 I)^-1 e; in the SVD each gain 1/sigma_i becomes "
    "sigma_i / (sigma_i^2 + lambda^2): unchanged where sigma_i >> lambda, suppressed (-> 0) "
    "where sigma_i << lambda, bounded by 1/(2 lambda). JJ^T + lambda^2 I is always invertible. "
    "Full marks: the regularised least squares or the SVD gain, and the consequence (bounded "
    "speed, a residual error along weak directions).",
)
EX.rubric(
    "q2",
    "Around 1e-3 ... 1e-2 (lambda 3e-2 ... 1e-1), as the public table prints it: beyond reach "
    "the largest joint step is then 0.404 / 0.244 rad per control period, close to the "
    "approach's own step on the reachable target (0.312 / 0.269 rad); 1e-4 is not enough "
    "(still 1.144 rad), 1e-5 and 1e-6 give 5.029 and 26.305 rad (the arm flails). The "
    "stretched target is still reached to 0.0435 / 0.4187 mm after 100 steps. The cost is a "
    "slower, biased approach along the weak direction (3.0862 mm at 1e-1); adaptive damping "
    "raises lambda only when sigma_min is small. Full marks: a choice inside 1e-3 ... 1e-2 "
    "read from the table (both targets), and the accuracy cost.",
)
