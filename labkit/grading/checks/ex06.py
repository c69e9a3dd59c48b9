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

The sweep's probe runs the student's ``sweep`` with the grader's LM step in
place of the notebook's ``lm_step`` (restored afterwards), so the two sweep
checks judge the loop and a wrong step costs ``lm_step`` alone.

Hidden inputs: Jacobians with a drawn smallest singular value, errors and
dampings; the notebook's near-singular move (the elbow, almost straight,
bent by about 0.1 rad), with the start's elbow angle, the move and the other
joints drawn.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from functools import lru_cache

import mujoco
import numpy as np
from numpy.typing import ArrayLike

from labkit.grading.judge import Judge
from labkit.grading.probe import Student
from labkit.grading.registry import Exercise

EX = Exercise("ex06", "The Levenberg-Marquardt damping sweep")

#: The exercise's constants, restated so that a student's edits cannot move them.
LAMS = [1e-6, 1e-5, 1e-4, 1e-3, 1e-2, 1e-1, 1.0]
TOL, DT, MAX_ITERS, FLOOR = 1e-6, 0.01, 80, 1e-9
Q_STRAIGHT = np.array([0.0, 0.8, 0.0, -0.467, 0.0, 1.2, 0.785])
#: The notebook's near start: the elbow 0.033 rad from straight; the target bends it 0.1 rad.
Q_START = Q_STRAIGHT + np.array([0.0, 0.0, 0.0, -0.033, 0.0, 0.0, 0.0])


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


def reference_sweep(q0: ArrayLike, target_pos: ArrayLike, target_quat: ArrayLike) -> list[dict]:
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


@contextmanager
def _reference_step(student: Student) -> Iterator[None]:
    """The grader's LM step in place of the notebook's ``lm_step`` while the sweep runs."""
    g = getattr(student.function("lm_ik"), "__globals__", None)
    if g is None or "lm_step" not in g:  # a loop that does not call lm_step: its own step
        yield
        return
    theirs = g["lm_step"]
    g["lm_step"] = lambda J, e, lam: reference_step(np.asarray(J, float), np.asarray(e, float), lam)
    try:
        yield
    finally:
        g["lm_step"] = theirs


@EX.probe(draw_target)
def sweep_at(student: Student, q0: list, target_pos: list, target_quat: list) -> list:
    """``sweep(LAMS, q0, target_pos, target_quat, MAX_ITERS)`` with the grader's ``lm_step``."""
    with _reference_step(student):
        return student.call(
            "sweep",
            list(LAMS),
            np.array(q0),
            np.array(target_pos),
            np.array(target_quat),
            MAX_ITERS,
        )


@lru_cache(maxsize=32)  # a batch, or a test, grades many submissions on the same draws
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
    if any(r["iterations"] == 0 for r in rows[1:]):
        j.fail(
            "a run after the first starts at the target (0 iterations): the loop changed q0 in "
            "place, so each damping starts where the previous one ended (copy q0)"
        )
    speeds = np.array([float(r["max_speed"]) for r in rows])
    want = np.array([w["max_speed"] for w in ref])
    if np.allclose(speeds, want * DT, rtol=1e-3):
        j.fail("max_speed is the step in rad per iteration: the joint speed is the step / DT")
    for lam, r, w in zip(LAMS, rows, ref, strict=True):
        where = f"at lam = {lam:.0e}"
        if (r["iterations"] is None) != (w["iterations"] is None):
            j.fail(
                f"{where} the run should {'not ' if w['iterations'] is None else ''}converge "
                f"(|e| < {TOL:g}) within {MAX_ITERS} iterations"
            )
        if w["iterations"] is not None and int(r["iterations"]) != w["iterations"]:
            off = int(r["iterations"]) - w["iterations"]
            how = f"one {'too many' if off > 0 else 'too few'}" if abs(off) == 1 else "off"
            j.fail(
                f"{where} iterations is {how}: count the steps taken until |e| < {TOL:g} "
                f"(0 if the start already is)"
            )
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
    "Near the singularity small lam is Gauss-Newton: few iterations but the weak direction gets "
    "the gain 1/sigma_min and overshoots (the worked run, sigma_min = 0.0047: 36.79 rad/s at "
    "1e-6 for a 10 rad/s move); damping cuts the speed (8.92 at 1e-4, 4.22 at 1e-3) for more "
    "iterations (6, 33), and from 1e-2 it stalls (keeps 1/(1 + rho) of the weak step). Best near: "
    "about 1e-4. Far (sigma_min = 0.1377) the speed hardly changes for lam <= 1e-3 (11.07 to "
    "10.59 rad/s) and damping only costs iterations (3 at 1e-6, 10 at 1e-2, 60 at 1e-1), so the "
    "best value moves down (anything up to 1e-3). Full marks need the student's own table and "
    "the amplification argument.",
)
EX.written(
    "q2",
    "What is the core advantage of adaptive damping (LM) over fixed damping (diffIK)?",
    "lam adapts per iteration to whether the step lowered the error (shrink on success towards "
    "Gauss-Newton, grow and undo on failure towards a short gradient step): it never keeps a "
    "worsening step and needs no per-target tuning; a fixed lam is slow far away or unsafe near "
    "singularities.",
)
