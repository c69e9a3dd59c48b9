"""Checks of exercise 6: the Levenberg-Marquardt damping sweep (6 points).

| check | points | probe | what |
|---|---|---|---|
| ``ex06.lm_step`` | 3 | ``step_at`` | the LM step = labkit's (``diag(J^T J)`` scaling) |
| ``ex06.sweep`` | 2 | ``sweep_at`` | per damping: iterations, final error, largest joint speed |
| ``ex06.trend`` | 1 | ``sweep_at`` | the rows' trend across the dampings = the grader's |

References: labkit's LM step (``labkit.controllers.iterative_ik.lm_step``)
and its fixed-damping solver, ``solve_ik(method="lm", IKParams(lm_adaptive=
False, step_tol=0, ...))``, on the Panda's tool site (``panda_position_scene``),
which takes every step, clips to the joint limits and stops at ``|e| < TOL``.

Hidden inputs: Jacobians with a drawn smallest singular value, errors and
dampings; a reachable target near the stretched-elbow singularity (elbow angle
drawn) and a start, both perturbed.
"""

from __future__ import annotations

from functools import lru_cache

import mujoco
import numpy as np

from labkit.grading.judge import Judge
from labkit.grading.probe import Student
from labkit.grading.registry import Exercise

EX = Exercise("ex06", "The Levenberg-Marquardt damping sweep")

#: The exercise's constants, restated so that a student's edits cannot move them.
LAMS = [1e-6, 1e-5, 1e-4, 1e-3, 1e-2, 1e-1, 1.0]
TOL, DT, MAX_ITERS, FLOOR = 1e-6, 0.01, 80, 1e-9
Q_STRAIGHT = np.array([0.0, 0.8, 0.0, -0.467, 0.0, 1.2, 0.785])
Q_START = np.array([0.0, 0.8, 0.0, -1.0, 0.0, 1.2, 0.785])


@lru_cache(maxsize=1)
def _panda():
    import labkit.models
    from labkit.robot import Arm

    model = labkit.models.load("panda_position_scene")
    return model, Arm(model)


def reference_step(J: np.ndarray, e: np.ndarray, lam: float) -> np.ndarray:
    """labkit's LM step."""
    from labkit.controllers.iterative_ik import lm_step

    return lm_step(J, e, lam, FLOOR)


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


@EX.probe(draw_problems)
def step_at(student: Student, problems: list) -> list:
    """``lm_step(J, e, lam)`` on each problem."""
    f = student.function("lm_step")
    return [f(np.array(p["J"]), np.array(p["e"]), p["lam"]) for p in problems]


@EX.check("lm_step", points=3, probe=step_at)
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
            j.close(f"lm_step at lam = {lam:.3g}", dq, want, rtol=1e-5, atol=1e-9)


# ------------------------------------------------------------------ 2. the sweep


def draw_target(rng: np.random.Generator) -> dict:
    """A reachable target near the stretched elbow and a perturbed start."""
    from labkit.robot import site_pose

    model, arm = _panda()
    q = Q_STRAIGHT + rng.uniform(-0.05, 0.05, 7)
    q[3] = rng.uniform(-0.75, -0.5)  # elbow almost straight
    data = mujoco.MjData(model)
    data.qpos[arm.qpos_adr] = q
    mujoco.mj_kinematics(model, data)
    pos, quat = site_pose(model, data, arm.site)
    return {"q0": Q_START + rng.uniform(-0.05, 0.05, 7), "target_pos": pos, "target_quat": quat}


@EX.probe(draw_target)
def sweep_at(student: Student, q0: list, target_pos: list, target_quat: list) -> list:
    """``sweep(LAMS, q0, target_pos, target_quat, MAX_ITERS)``."""
    return student.call(
        "sweep", list(LAMS), np.array(q0), np.array(target_pos), np.array(target_quat), MAX_ITERS
    )


@lru_cache(maxsize=4)
def _reference(key: str) -> list[dict]:
    import json

    inputs = json.loads(key)
    return reference_sweep(inputs["q0"], inputs["target_pos"], inputs["target_quat"])


def _rows(j: Judge) -> tuple[list[dict], list[dict]]:
    import json

    rows = j.items(j.output, len(LAMS), "sweep's rows (one per damping)")
    for r in rows:
        if not isinstance(r, dict) or not {"iterations", "error", "max_speed"} <= set(r):
            j.fail("each row should be a dict with iterations, error and max_speed")
        for k in ("error", "max_speed"):
            j.array(r[k], k, ())
    key = json.dumps({k: j.inputs[k] for k in ("q0", "target_pos", "target_quat")})
    return rows, _reference(key)


@EX.check("sweep", points=2, probe=sweep_at)
def sweep(j: Judge) -> None:
    """Each row agrees with labkit's fixed-damping LM from the same start on the same target."""
    rows, ref = _rows(j)
    for lam, r, w in zip(LAMS, rows, ref, strict=True):
        where = f"at lam = {lam:.0e}"
        if (r["iterations"] is None) != (w["iterations"] is None):
            j.fail(
                f"{where} the run should {'not ' if w['iterations'] is None else ''}converge "
                f"(|e| < {TOL:g}) within {MAX_ITERS} iterations"
            )
        if w["iterations"] is not None and abs(int(r["iterations"]) - w["iterations"]) > 1:
            j.fail(f"{where} iterations is off: count the steps taken until |e| < {TOL:g}")
        if w["iterations"] is None:
            j.close(f"the final error {where}", r["error"], w["error"], rtol=1e-3, atol=1e-9)
        elif not float(r["error"]) < TOL:
            j.fail(f"{where} the final error should be below the tolerance {TOL:g}")
        j.close(
            f"max_speed {where} (rad/s: step / DT)",
            r["max_speed"],
            w["max_speed"],
            rtol=1e-3,
            atol=1e-9,
        )


@EX.check("trend", points=1, probe=sweep_at)
def trend(j: Judge) -> None:
    """Across the dampings, speeds, errors and iterations rise and fall where the grader's do."""
    rows, ref = _rows(j)

    def its(rs):
        return np.array(
            [MAX_ITERS + 1 if r["iterations"] is None else r["iterations"] for r in rs], float
        )

    for what, got, want in (
        ("the largest joint speed", [r["max_speed"] for r in rows], [r["max_speed"] for r in ref]),
        ("the iterations", its(rows), its(ref)),
    ):
        dg, dw = np.diff(np.log(np.maximum(got, 1e-12))), np.diff(np.log(np.maximum(want, 1e-12)))
        clear = np.abs(dw) > 0.05  # changes the reference shows clearly
        bad = np.flatnonzero(clear & (np.sign(dg) != np.sign(dw)))
        if len(bad):
            i = int(bad[0])
            j.fail(
                f"{what} should {'rise' if dw[i] > 0 else 'fall'} from lam = {LAMS[i]:.0e} "
                f"to {LAMS[i + 1]:.0e}"
            )


# ------------------------------------------------------------------ written answers

EX.written(
    "q1",
    "Where is the best fixed damping, and why? Does it move for a target far from singularities?",
    "Small lam (<= 1e-3) is Gauss-Newton: fast, largest joint speeds near the singularity "
    "(gain 1/sigma_min); large lam (>= 1e-2) keeps 1/(1 + rho) of the step along the weak "
    "direction, so it stalls near the singularity and slows far from it. Best: the smallest lam "
    "with acceptable speeds (about 1e-4 - 1e-3 near); far from singularities any small lam works, "
    "so the best value moves down. Full marks need numbers from the student's table.",
)
EX.written(
    "q2",
    "What is the core advantage of adaptive damping (LM) over fixed damping (diffIK)?",
    "lam adapts per iteration to whether the step lowered the error (shrink on success towards "
    "Gauss-Newton, grow and undo on failure towards a short gradient step): it never keeps a "
    "worsening step and needs no per-target tuning; a fixed lam is slow far away or unsafe near "
    "singularities.",
)
