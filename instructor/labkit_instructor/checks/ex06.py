"""Exercise 6, hidden part: drawers, judges, references and rubrics.

References: labkit's LM step (``labkit.controllers.iterative_ik.lm_step``)
and its fixed-damping solver, ``solve_ik(method="lm", IKParams(lm_adaptive=
False, step_tol=0, ...))``, on the Panda's tool site (``panda_position_scene``),
which takes every step, clips to the joint limits and stops at ``|e| < TOL``.

Hidden inputs: Jacobians with a drawn smallest singular value, errors and
dampings; the notebook's near-singular move (the elbow, almost straight,
bent by about 0.1 rad), with the start's elbow angle, the move and the other
joints drawn.
"""

from __future__ import annotations

import json
from functools import lru_cache

import mujoco
import numpy as np

from labkit.grading.checks.ex06 import (
    DT,
    EX,
    LAMS,
    MAX_ITERS,
    TOL,
    library_step,
    rows_agree,
    rows_of,
    step_at,
    sweep_at,
    trend_agrees,
)
from labkit.grading.judge import Judge

Q_STRAIGHT = np.array([0.0, 0.8, 0.0, -0.467, 0.0, 1.2, 0.785])
#: The notebook's near start: the elbow 0.033 rad from straight; the target bends it 0.1 rad.
Q_START = Q_STRAIGHT + np.array([0.0, 0.0, 0.0, -0.033, 0.0, 0.0, 0.0])
#: labkit's LM step: the reference of ``ex06.lm_step``.
reference_step = library_step


@lru_cache(maxsize=1)
def _panda():
    import labkit.models
    from labkit.robot import Arm

    model = labkit.models.load("panda_position_scene")
    return model, Arm(model)


def reference_sweep(q0, target_pos, target_quat) -> list[dict]:
    """labkit's fixed-damping LM for every damping: iterations (or None), error, max speed."""
    from labkit.controllers import IKParams, solve_ik

    model, arm = _panda()
    data = mujoco.MjData(model)
    rows = []
    for lam in LAMS:
        p = IKParams(
            lm_lambda=lam, lm_adaptive=False, max_iters=MAX_ITERS, tol=TOL, dt=DT, step_tol=0.0
        )
        r = solve_ik(
            arm, data, np.array(target_pos), np.array(target_quat), "lm", p, q0=np.array(q0)
        )
        rows.append(
            {
                "iterations": r.iterations if r.converged else None,
                "error": r.error_norm,
                "max_speed": r.max_joint_velocity,
            }
        )
    return rows


# ------------------------------------------------------------------ 1. the step


def draw_problems(rng: np.random.Generator) -> dict:
    """Four 6 x 7 Jacobians with a small smallest singular value, errors and dampings."""
    problems = []
    for lam in (1e-6, float(10 ** rng.uniform(-5, -2)), float(10 ** rng.uniform(-2, 0)), 1.0):
        U, _ = np.linalg.qr(rng.normal(size=(6, 6)))
        V, _ = np.linalg.qr(rng.normal(size=(7, 7)))
        s = np.sort(rng.uniform(0.2, 1.5, 6))[::-1]
        s[-1] = 10 ** rng.uniform(-3, -1.5)  # near singular
        J = U @ np.diag(s) @ V[:6] * rng.uniform(0.5, 2.0, 7)  # uneven joint scales
        problems.append({"J": J, "e": rng.normal(0, 0.1, 6), "lam": lam})
    return {"problems": problems}


EX.draw(step_at)(draw_problems)


@EX.judge("lm_step")
def lm_step(j: Judge) -> None:
    """lm_step solves (J^T J + lam diag(J^T J)) dq = J^T e."""
    probs = j.inputs["problems"]
    for p, got in zip(probs, j.items(j.output, len(probs), "the steps"), strict=True):
        J, e, lam = np.array(p["J"]), np.array(p["e"]), p["lam"]
        dq = j.array(got, f"lm_step at lam = {lam:.3g}", (J.shape[1],))
        want = reference_step(J, e, lam)
        if not np.allclose(dq, want, rtol=1e-5, atol=1e-9 * np.abs(want).max()):
            plain = np.linalg.solve(J.T @ J + lam * np.eye(J.shape[1]), J.T @ e)
            if np.allclose(dq, plain, rtol=1e-5, atol=1e-12):
                j.fail(
                    f"at lam = {lam:.3g} this is the lam I damping of Gauss-Newton / diffIK: "
                    f"LM scales the damping by diag(J^T J)"
                )
            if lam != 1.0 and np.allclose(dq, reference_step(J, e, lam**2), rtol=1e-5, atol=1e-12):
                j.fail(
                    f"at lam = {lam:.3g} the damping is lam^2 diag(J^T J): LM's damping is "
                    f"lam itself (diffIK's lam^2 is another convention)"
                )
            j.close(f"lm_step at lam = {lam:.3g}", dq, want, rtol=1e-5, atol=1e-9)


# ------------------------------------------------------------------ 2. the sweep


def draw_target(rng: np.random.Generator) -> dict:
    """The notebook's near-singular move, drawn: elbow almost straight, bent by about 0.1 rad."""
    from labkit.robot import site_pose

    model, arm = _panda()
    q0 = Q_STRAIGHT + rng.uniform(-0.05, 0.05, 7)
    q0[3] = Q_STRAIGHT[3] - rng.uniform(0.02, 0.05)  # sigma_min small at the start
    q = q0.copy()
    q[3] -= rng.uniform(0.08, 0.12)
    data = mujoco.MjData(model)
    data.qpos[arm.qpos_adr] = q
    mujoco.mj_kinematics(model, data)
    pos, quat = site_pose(model, data, arm.site)
    return {"q0": q0, "target_pos": pos, "target_quat": quat}


EX.draw(sweep_at)(draw_target)


@lru_cache(maxsize=32)  # a batch, or a test, grades many submissions on the same draws
def _reference(key: str) -> list[dict]:
    inputs = json.loads(key)
    return reference_sweep(inputs["q0"], inputs["target_pos"], inputs["target_quat"])


def _rows(j: Judge) -> tuple[list[dict], list[dict]]:
    key = json.dumps({k: j.inputs[k] for k in ("q0", "target_pos", "target_quat")})
    return rows_of(j), _reference(key)


@EX.judge("sweep")
def sweep(j: Judge) -> None:
    """Each row agrees with labkit's fixed-damping LM from the same start on the same target."""
    rows, ref = _rows(j)
    if any(r["iterations"] == 0 for r in rows[1:]):
        j.fail(
            "a run after the first starts at the target (0 iterations): the loop changed q0 in "
            "place, so each damping starts where the previous one ended (copy q0)"
        )
    speeds = np.array([float(r["max_speed"]) for r in rows])
    want = np.array([w["max_speed"] for w in ref])
    if np.allclose(speeds, want * DT, rtol=1e-3):
        j.fail("max_speed is the step in rad per iteration: the joint speed is the step / DT")
    rows_agree(j, rows, ref)


@EX.judge("trend")
def trend(j: Judge) -> None:
    """Across the dampings, speeds, errors and iterations rise and fall where the grader's do."""
    trend_agrees(j, *_rows(j))


# ------------------------------------------------------------------ written answers

EX.rubric(
    "q1",
    "Near the singularity small lam is Gauss-Newton: few iterations but the weak direction gets "
    "the gain 1/sigma_min and overshoots (the worked run, sigma_min = 0.0047: 36.79 rad/s at "
    "1e-6 for a 10 rad/s move); damping cuts the speed (8.92 at 1e-4, 4.22 at 1e-3) for more "
    "iterations (6, 33), and from 1e-2 it stalls (keeps 1/(1 + rho) of the weak step). Best near: "
    "about 1e-4. Far (sigma_min = 0.1377) the speed hardly changes for lam <= 1e-3 (11.07 to "
    "10.59 rad/s) and damping only costs iterations (3 at 1e-6, 10 at 1e-2, 60 at 1e-1), so the "
    "best value moves down (anything up to 1e-3). Full marks need the student's own table and "
    "the amplification argument.",
)
EX.rubric(
    "q2",
    "lam adapts per iteration to whether the step lowered the error (shrink on success towards "
    "Gauss-Newton, grow and undo on failure towards a short gradient step): it never keeps a "
    "worsening step and needs no per-target tuning; a fixed lam is slow far away or unsafe near "
    "singularities.",
)
