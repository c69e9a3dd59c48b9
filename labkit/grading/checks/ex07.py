"""Checks of exercise 7 (S2.11): the elbow-repulsion torque in the OSC nullspace (8 points).

Two probes call the student's functions; three checks judge them against the
grader's own projector, repulsion and closed-loop run (labkit's ``opspace`` with
its posture task, the torque Panda ``panda_scene``).

| check | points | probe | what |
|---|---|---|---|
| ``ex07.no_task_acceleration`` | 3 | ``at_configurations`` | ``J M^-1 tau = 0``; ``N J_e^T f`` |
| ``ex07.elbow_away`` | 2 | ``at_configurations`` | ``elbow_repulsion`` = the chapter's field |
| ``ex07.tracking`` | 3 | ``circle`` | the returned run = the grader's re-simulation |

Each check judges one part: ``no_task_acceleration`` projects the student's
own force (from their ``elbow_repulsion``), so a wrong force costs
``elbow_away`` alone; the circle probe runs the student's loop with the
grader's ``null_space_torque`` (and projector and repulsion) in place of the
notebook's, restored afterwards, so ``tracking`` judges the loop: the judge
re-simulates the same loop with the push and compares the returned tool
errors and elbow distances step by step (a run that merely looks right, zeros
or constants, matches nothing).

Hidden inputs: four random configurations around the exercise's start with an
obstacle 8-20 cm from the elbow in a random direction and a fifth with it
beyond the influence distance; for the circle, an obstacle 10-14 cm beside the
elbow, a little above or below.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from functools import lru_cache

import mujoco
import numpy as np
from numpy.typing import ArrayLike

from labkit.controllers import OSCParams, opspace
from labkit.grading.judge import Judge
from labkit.grading.probe import Student
from labkit.grading.registry import Exercise
from labkit.robot import site_pose

EX = Exercise("ex07", "OSC nullspace: push the elbow away while the hand draws a circle")

#: The exercise's constants, restated here so that a student's edits cannot move them.
MODEL = "panda_scene"
K_REP, INFLUENCE = 10.0, 0.3  # the chapter's repulsion gain and influence distance [m]
START_OFFSET = np.array([0.0, 0.4, 0.0, -0.3, 0.0, 0.3, 0.0])  # from home
RADIUS, FREQ = 0.1, 0.5  # the circle [m, Hz]
#: The graded circle is short (the judge re-simulates it): 25 physics steps.
PROBE_SECONDS = 0.05
#: Tolerance of the step-by-step comparison [m]: rounding, not physics.
RUN_ATOL = 1e-7


def panda(name: str) -> tuple[mujoco.MjModel, object]:
    """The grader's Panda (the instructor's part: the drawers and judges run in the grader only;
    the kernel's probes never call this)."""
    from labkit_instructor.checks.arm_reference import panda as load

    return load(name)


def start_q() -> np.ndarray:
    """The exercise's start configuration."""
    _, arm = panda(MODEL)
    return arm.keyframe_q("home") + START_OFFSET


def _terms(data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """J (6, 7), M (7, 7), J_elbow (3, 7) and the elbow position of ``data`` (forward done)."""
    model, arm = panda(MODEL)
    J = arm.jacobian(data)
    J_elbow = arm.jacobian(data, "elbow_site", rows=3)
    return J, arm.mass_matrix(data), J_elbow, data.site("elbow_site").xpos.copy()


def _state(q: np.ndarray) -> tuple[mujoco.MjData, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Data at ``q`` (at rest) and J (6, 7), M (7, 7), J_elbow (3, 7), elbow position."""
    model, arm = panda(MODEL)
    data = mujoco.MjData(model)
    data.qpos[arm.qpos_adr] = q
    mujoco.mj_forward(model, data)
    return (data, *_terms(data))


def repulsion(elbow_pos: np.ndarray, obstacle_pos: np.ndarray) -> np.ndarray:
    """The chapter's force ``k (1/d - 1/d0) (x - o) / d`` inside ``d0``, else zero."""
    diff = np.asarray(elbow_pos) - np.asarray(obstacle_pos)
    d = float(np.linalg.norm(diff))
    if d >= INFLUENCE or d == 0.0:
        return np.zeros(3)
    return K_REP * (1.0 / d - 1.0 / INFLUENCE) * diff / d


def projector(J: np.ndarray, M: np.ndarray) -> np.ndarray:
    """``N = I - J^T Jbar^T`` with ``Jbar = M^-1 J^T Lambda``, ``Lambda = (J M^-1 J^T)^-1``."""
    Minv_Jt = np.linalg.solve(M, J.T)
    Lam = np.linalg.inv(J @ Minv_Jt)
    return np.eye(M.shape[0]) - J.T @ (Minv_Jt @ Lam).T


def null_torque(
    J: np.ndarray, M: np.ndarray, J_elbow: np.ndarray, elbow_pos: ArrayLike, obstacle_pos: ArrayLike
) -> np.ndarray:
    """The grader's projected repulsion ``N J_elbow^T f``."""
    J, M, J_elbow = (np.asarray(a, float) for a in (J, M, J_elbow))
    return projector(J, M) @ J_elbow.T @ repulsion(elbow_pos, obstacle_pos)


def _wrong_projectors(J: np.ndarray, M: np.ndarray) -> dict[str, np.ndarray]:
    """The projectors students use instead of N, each with what names it."""
    n = M.shape[0]
    Minv_Jt = np.linalg.solve(M, J.T)
    Jbar = Minv_Jt @ np.linalg.inv(J @ Minv_Jt)
    return {
        "it is the kinematic projector I - J^+ J (the pseudo-inverse of J), which ignores the "
        "inertia: use the dynamically consistent inverse Jbar = M^-1 J^T Lambda": np.eye(n)
        - np.linalg.pinv(J) @ J,
        "the projector is transposed: I - Jbar J projects accelerations, a torque is projected "
        "by N = I - J^T Jbar^T": np.eye(n) - Jbar @ J,
        "Lambda is the inverse (J M^-1 J^T)^-1, not J M^-1 J^T itself": np.eye(n)
        - J.T @ (Minv_Jt @ (J @ Minv_Jt)).T,
        "the repulsion torque J_elbow^T f is not projected at all": np.eye(n),
    }


# ------------------------------------------------------------------ 1. the projected torque


def draw_configurations(rng: np.random.Generator) -> dict:
    """Four configurations near the start with an obstacle 8-20 cm from the elbow, one beyond."""
    cases = []
    for k in range(5):
        q = start_q() + rng.uniform(-0.3, 0.3, 7)
        _, J, M, J_elbow, elbow = _state(q)
        u = rng.normal(size=3)
        d = rng.uniform(0.08, 0.2) if k < 4 else rng.uniform(1.1, 1.5) * INFLUENCE
        cases.append(
            {
                "J": J,
                "M": M,
                "J_elbow": J_elbow,
                "elbow": elbow,
                "obstacle": elbow + d * u / np.linalg.norm(u),
            }
        )
    return {"cases": cases}


@EX.probe(draw_configurations)
def at_configurations(student: Student, cases: list) -> list:
    """``null_space_torque(J, M, J_elbow, elbow_pos, obstacle_pos)`` and ``elbow_repulsion``."""
    torque, force = student.function("null_space_torque"), student.function("elbow_repulsion")
    out = []
    for c in cases:
        J, M, J_elbow, elbow, obstacle = (
            np.array(c[k]) for k in ("J", "M", "J_elbow", "elbow", "obstacle")
        )
        out.append({"tau": torque(J, M, J_elbow, elbow, obstacle), "force": force(elbow, obstacle)})
    return out


def _cases(j: Judge):
    outs = j.items(j.output, len(j.inputs["cases"]), "the probe")
    for k, (c, out) in enumerate(zip(j.inputs["cases"], outs, strict=True)):
        if not isinstance(out, dict) or not {"tau", "force"} <= set(out):
            j.fail("the probe should give each configuration's torque and force")
        yield k, {key: np.array(v) for key, v in c.items()}, out


@EX.check("no_task_acceleration", points=3, probe=at_configurations)
def no_task_acceleration(j: Judge) -> None:
    """The projected torque gives no tool acceleration: J M^-1 tau = 0 to rounding, and it is
    N J_elbow^T f of the student's own force f."""
    for k, c, out in _cases(j):
        where = f"at configuration {k + 1}"
        force = j.array(out["force"], f"elbow_repulsion(...) {where}", (3,))
        tau = j.array(out["tau"], f"null_space_torque(...) {where}", (7,))
        raw = c["J_elbow"].T @ force
        if not np.any(raw):
            continue  # no push here: nothing to project
        if np.linalg.norm(tau) < 1e-9 * np.linalg.norm(raw):
            j.fail(f"null_space_torque is zero {where}, where your repulsion acts")
        scale = np.linalg.norm(c["J"] @ np.linalg.solve(c["M"], raw))
        acc = np.linalg.norm(c["J"] @ np.linalg.solve(c["M"], tau))
        if acc > 1e-8 * scale + 1e-12:
            for why, P in _wrong_projectors(c["J"], c["M"]).items():
                if np.allclose(tau, P @ raw, rtol=1e-6, atol=1e-9 * np.abs(raw).max()):
                    j.fail(f"the torque accelerates the tool {where}: {why}")
            j.fail(
                f"the torque accelerates the tool {where}: project J_elbow^T f with "
                f"N = I - J^T Jbar^T, Jbar = M^-1 J^T Lambda, Lambda = (J M^-1 J^T)^-1"
            )
        want = projector(c["J"], c["M"]) @ raw
        j.close(f"null_space_torque {where} (N J_elbow^T f)", tau, want, rtol=1e-5, atol=1e-9)


@EX.check("elbow_away", points=2, probe=at_configurations)
def elbow_away(j: Judge) -> None:
    """elbow_repulsion is the chapter's field: k (1/d - 1/d0) (x - o)/d inside d0, zero beyond."""
    for k, c, out in _cases(j):
        where = f"at configuration {k + 1}"
        f = j.array(out["force"], f"elbow_repulsion(...) {where}", (3,))
        away = c["elbow"] - c["obstacle"]
        d = float(np.linalg.norm(away))
        want = repulsion(c["elbow"], c["obstacle"])
        if d >= INFLUENCE:
            if np.any(np.abs(f) > 1e-12):
                j.fail(f"elbow_repulsion should be zero {where}: the obstacle is beyond INFLUENCE")
            continue
        if f @ away <= 0:
            j.fail(
                f"the force pulls the elbow towards the obstacle {where}: the repulsion points "
                f"from the obstacle to the elbow, x - o"
            )
        if np.allclose(f, want * d, rtol=1e-6, atol=1e-12):
            j.fail(f"{where} the direction (x - o) / d must be a unit vector: divide by d")
        j.close(f"elbow_repulsion {where}", f, want, rtol=1e-6, atol=1e-12)


# ------------------------------------------------------------------ 2. the circle


def draw_obstacle(rng: np.random.Generator) -> dict:
    """An obstacle 10-14 cm beside the elbow (y), a little above or below."""
    return {"offset": [0.0, rng.uniform(0.10, 0.14), rng.uniform(-0.03, 0.03)]}


@contextmanager
def _grader_torque(student: Student) -> Iterator[None]:
    """The grader's projector, repulsion and nullspace torque in the notebook while it runs."""
    g = getattr(student.function("circle_run"), "__globals__", {})
    mine = {
        "null_space_torque": null_torque,
        "dynamic_nullspace_projector": lambda J, M: projector(
            np.asarray(J, float), np.asarray(M, float)
        ),
        "elbow_repulsion": repulsion,
    }
    theirs = {k: g[k] for k in mine if k in g}
    g.update({k: mine[k] for k in theirs})
    try:
        yield
    finally:
        g.update(theirs)


@EX.probe(draw_obstacle, public={"offset": [0.0, 0.12, 0.0]}, timeout=300)
def circle(student: Student, offset: list) -> dict:
    """``circle_run(obstacle_offset, PROBE_SECONDS, repel=True)``, with the grader's torque."""
    with _grader_torque(student):
        errors, distances = student.call("circle_run", np.array(offset), PROBE_SECONDS, True)
    return {"errors": errors, "distances": distances}


def reference_run(
    offset: np.ndarray, repel: bool, seconds: float = PROBE_SECONDS
) -> tuple[np.ndarray, np.ndarray]:
    """The grader's circle: labkit's opspace (full form, posture at the start) + projected push."""
    errors, distances = _reference_run(
        tuple(np.asarray(offset, float).tolist()), bool(repel), float(seconds)
    )
    return errors.copy(), distances.copy()


@lru_cache(maxsize=48)  # the judge needs each draw's run once per grading batch
def _reference_run(offset: tuple, repel: bool, seconds: float) -> tuple[np.ndarray, np.ndarray]:
    model, arm = panda(MODEL)
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    data.qpos[arm.qpos_adr] = start_q()
    mujoco.mj_forward(model, data)
    obstacle = data.site("elbow_site").xpos + np.array(offset)
    p0, quat0 = site_pose(model, data, arm.site)
    centre = p0 - np.array([0.0, RADIUS, 0.0])
    params = OSCParams(form="full", compensate_damping=True, posture=start_q())
    w = 2 * np.pi * FREQ
    errors, distances = [], []
    for _ in range(round(seconds / model.opt.timestep)):
        c, s = np.cos(w * data.time), np.sin(w * data.time)
        pos = centre + RADIUS * np.array([0.0, c, s])
        vel = np.r_[RADIUS * w * np.array([0.0, -s, c]), 0, 0, 0]
        acc = np.r_[-RADIUS * w * w * np.array([0.0, c, s]), 0, 0, 0]
        res = opspace(arm, data, pos, quat0, params, target_vel=vel, target_acc=acc)
        tau = res.command
        if repel:
            tau = tau + null_torque(*_terms(data), obstacle)
        arm.apply(data, tau, res.kind)
        mujoco.mj_step(model, data)
        errors.append(np.linalg.norm(site_pose(model, data, arm.site)[0] - pos))
        distances.append(np.linalg.norm(data.site("elbow_site").xpos - obstacle))
    return np.array(errors), np.array(distances)


@EX.check("tracking", points=3, probe=circle)
def tracking(j: Judge) -> None:
    """circle_run returns the run of the loop with the push: the grader re-simulates it and the
    tool errors and elbow distances agree step by step (that run tracks the circle as the run
    without the push does, with the elbow further from the obstacle)."""
    model, _ = panda(MODEL)
    n = round(PROBE_SECONDS / model.opt.timestep)
    errors = j.array(j.output["errors"], "circle_run's tool errors", (n,))
    distances = j.array(j.output["distances"], "circle_run's elbow distances", (n,))
    offset = np.array(j.inputs["offset"])
    ref_err, ref_dist = reference_run(offset, repel=True)
    ok_e = np.isclose(errors, ref_err, rtol=1e-6, atol=RUN_ATOL)
    ok_d = np.isclose(distances, ref_dist, rtol=1e-6, atol=RUN_ATOL)
    if ok_e.all() and ok_d.all():
        return
    free_err, free_dist = reference_run(offset, repel=False)
    if np.allclose(distances, free_dist, rtol=1e-6, atol=RUN_ATOL):
        j.fail(
            "the elbow distances are those of the run without the nullspace torque: with repel, "
            "add null_space_torque(...) to opspace's command"
        )
    if np.max(errors - free_err) > 1e-4:  # 0.1 mm worse than without the push: disturbed
        j.fail(
            "the hand leaves the circle (worse than without the push): the nullspace torque "
            "must be added to opspace's command, not replace it"
        )
    k = int(np.flatnonzero(~(ok_e & ok_d))[0])
    what = "tool errors" if not ok_e[k] else "elbow distances"
    j.fail(
        f"circle_run's {what} differ from the grader's re-simulation of the loop from step "
        f"{k + 1} on: compute J, M, J_elbow and the elbow position from the current state at "
        f"every step, and return the run's own errors and distances"
    )


# ------------------------------------------------------------------ written answers

EX.written(
    "q1",
    "Why must the nullspace projection use the dynamically consistent inverse "
    "Jbar = M^-1 J^T Lambda and not the pseudo-inverse of J?",
    "A torque tau gives the tool acceleration J M^-1 tau (at rest). N^T = I - Jbar J with Jbar "
    "= M^-1 J^T Lambda makes J M^-1 N tau = J M^-1 tau - J M^-1 J^T Lambda J M^-1 tau = 0 "
    "exactly, because J M^-1 J^T Lambda = I. The kinematic (I - J^+ J) removes components "
    "in joint-velocity space, which is not the same as torques that do not accelerate the task "
    "(the inertia couples them), so the push still disturbs the hand (the worked printout: tool "
    "acceleration 6.01e+00 unprojected, 2.73e+00 after I - J^+ J, below 1e-12 after N). Full "
    "marks: the acceleration argument with M.",
)
EX.written(
    "q2",
    "What happens to the elbow without the nullspace term, and why does the hand not notice?",
    "Without it the elbow follows the posture task and the circle; with it the elbow keeps "
    "further from the obstacle, by millimetres only with k = 10 (the worked printout: mean "
    "distance 15.13 cm against 14.90 cm, smallest 12.00 cm against 11.94 cm), balanced by the "
    "posture spring. The hand does not notice because the projected torque lies in the dynamic "
    "nullspace: its tool acceleration is zero to rounding, so the tool error is unchanged (RMS "
    "0.623 mm with, 0.624 mm without).",
)
