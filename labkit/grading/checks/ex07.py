"""Checks of exercise 7 (S2.11): the elbow-repulsion torque in the OSC nullspace (8 points).

Two probes call the student's functions; three checks judge them against the
grader's own projector, repulsion and closed-loop run (labkit's ``opspace`` with
its posture task, the torque Panda ``panda_scene``).

| check | points | probe | what |
|---|---|---|---|
| ``ex07.no_task_acceleration`` | 3 | ``at_configurations`` | ``J M^-1 tau_null = 0`` to rounding |
| ``ex07.elbow_away`` | 2 | ``at_configurations`` | the projected repulsion pushes the elbow away |
| ``ex07.tracking`` | 3 | ``circle`` | the circle tracked as without it; elbow further |

Hidden inputs: four random configurations around the exercise's start with an
obstacle 8-20 cm from the elbow in a random direction; for the circle, an
obstacle 10-14 cm beside the elbow.
"""

from __future__ import annotations

import mujoco
import numpy as np

from labkit.controllers import OSCParams, opspace
from labkit.grading.checks.arm_reference import panda
from labkit.grading.judge import Judge
from labkit.grading.probe import Student
from labkit.grading.registry import Exercise
from labkit.robot import site_jacobian, site_pose

EX = Exercise("ex07", "OSC nullspace: push the elbow away while the hand draws a circle")

#: The exercise's constants, restated here so that a student's edits cannot move them.
MODEL = "panda_scene"
K_REP, INFLUENCE = 10.0, 0.3  # the chapter's repulsion gain and influence distance [m]
START_OFFSET = np.array([0.0, 0.4, 0.0, -0.3, 0.0, 0.3, 0.0])  # from home
RADIUS, FREQ = 0.1, 0.5  # the circle [m, Hz]
SECONDS = 2.0
SETTLE = 0.5  # the tracking error is measured after this [s]


def start_q() -> np.ndarray:
    """The exercise's start configuration."""
    _, arm = panda(MODEL)
    return arm.keyframe_q("home") + START_OFFSET


def _state(q: np.ndarray) -> tuple[mujoco.MjData, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Data at ``q`` (at rest) and J (6, 7), M (7, 7), J_elbow (3, 7), elbow position."""
    model, arm = panda(MODEL)
    data = mujoco.MjData(model)
    data.qpos[arm.qpos_adr] = q
    mujoco.mj_forward(model, data)
    J = arm.jacobian(data)
    J_elbow = site_jacobian(model, data, "elbow_site")[:3, arm.dof_adr]
    return data, J, arm.mass_matrix(data), J_elbow, data.site("elbow_site").xpos.copy()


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


# ------------------------------------------------------------------ 1. the projected torque


def draw_configurations(rng: np.random.Generator) -> dict:
    """Four configurations near the start, each with an obstacle 8-20 cm from the elbow."""
    cases = []
    for _ in range(4):
        q = start_q() + rng.uniform(-0.3, 0.3, 7)
        _, J, M, J_elbow, elbow = _state(q)
        u = rng.normal(size=3)
        obstacle = elbow + rng.uniform(0.08, 0.2) * u / np.linalg.norm(u)
        cases.append({"J": J, "M": M, "J_elbow": J_elbow, "elbow": elbow, "obstacle": obstacle})
    return {"cases": cases}


@EX.probe(draw_configurations)
def at_configurations(student: Student, cases: list) -> list:
    """``null_space_torque(J, M, J_elbow, elbow_pos, obstacle_pos)`` at each configuration."""
    f = student.function("null_space_torque")
    return [f(*(np.array(c[k]) for k in ("J", "M", "J_elbow", "elbow", "obstacle"))) for c in cases]


def _torques(j: Judge):
    outs = j.items(j.output, len(j.inputs["cases"]), "the probe")
    for k, (c, tau) in enumerate(zip(j.inputs["cases"], outs, strict=True)):
        arrays = {key: np.array(v) for key, v in c.items()}
        yield k, arrays, j.array(tau, "null_space_torque(...)", (7,))


@EX.check("no_task_acceleration", points=3, probe=at_configurations)
def no_task_acceleration(j: Judge) -> None:
    """The projected torque gives no tool acceleration: J M^-1 tau = 0 to rounding."""
    for k, c, tau in _torques(j):
        raw = c["J_elbow"].T @ repulsion(c["elbow"], c["obstacle"])
        scale = np.linalg.norm(c["J"] @ np.linalg.solve(c["M"], raw))
        if np.linalg.norm(tau) < 1e-6 * np.linalg.norm(raw):
            j.fail(f"null_space_torque is zero at configuration {k + 1}, where the repulsion acts")
        acc = np.linalg.norm(c["J"] @ np.linalg.solve(c["M"], tau))
        if acc > 1e-8 * scale + 1e-12:
            j.fail(
                f"the torque accelerates the tool at configuration {k + 1} ({acc / scale:.1e} of "
                f"the unprojected repulsion's effect): the projector must use the dynamically "
                f"consistent inverse Jbar = M^-1 J^T Lambda, not the pseudo-inverse of J"
            )


@EX.check("elbow_away", points=2, probe=at_configurations)
def elbow_away(j: Judge) -> None:
    """The torque is the chapter's repulsion projected by N, and it accelerates the elbow away."""
    for k, c, tau in _torques(j):
        away = c["elbow"] - c["obstacle"]
        elbow_acc = c["J_elbow"] @ np.linalg.solve(c["M"], tau)
        if elbow_acc @ away <= 0:
            j.fail(
                f"the torque accelerates the elbow towards the obstacle at configuration {k + 1}: "
                f"the repulsion points from the obstacle to the elbow"
            )
        want = projector(c["J"], c["M"]) @ c["J_elbow"].T @ repulsion(c["elbow"], c["obstacle"])
        j.close(f"null_space_torque at configuration {k + 1}", tau, want, rtol=1e-5, atol=1e-9)


# ------------------------------------------------------------------ 2. the circle


def draw_obstacle(rng: np.random.Generator) -> dict:
    """An obstacle 10-14 cm beside the elbow (y), a little above or below."""
    return {"offset": [0.0, rng.uniform(0.10, 0.14), rng.uniform(-0.03, 0.03)]}


@EX.probe(draw_obstacle, public={"offset": [0.0, 0.12, 0.0]}, timeout=300)
def circle(student: Student, offset: list) -> dict:
    """``circle_run(obstacle_offset, SECONDS, repel=True)``."""
    errors, distances = student.call("circle_run", np.array(offset), SECONDS, True)
    return {"errors": errors, "distances": distances}


def reference_run(offset: np.ndarray, repel: bool) -> tuple[np.ndarray, np.ndarray]:
    """The grader's circle: labkit's opspace (full form, posture at the start) + projected push."""
    model, arm = panda(MODEL)
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    data.qpos[arm.qpos_adr] = start_q()
    mujoco.mj_forward(model, data)
    obstacle = data.site("elbow_site").xpos + offset
    p0, quat0 = site_pose(model, data, arm.site)
    centre = p0 - np.array([0.0, RADIUS, 0.0])
    params = OSCParams(form="full", compensate_damping=True, posture=start_q())
    w = 2 * np.pi * FREQ
    errors, distances = [], []
    for _ in range(round(SECONDS / model.opt.timestep)):
        c, s = np.cos(w * data.time), np.sin(w * data.time)
        pos = centre + RADIUS * np.array([0.0, c, s])
        vel = np.r_[RADIUS * w * np.array([0.0, -s, c]), 0, 0, 0]
        acc = np.r_[-RADIUS * w * w * np.array([0.0, c, s]), 0, 0, 0]
        res = opspace(arm, data, pos, quat0, params, target_vel=vel, target_acc=acc)
        tau = res.command
        if repel:
            _, J, M, J_elbow, elbow = _state(arm.q(data))
            tau = tau + projector(J, M) @ J_elbow.T @ repulsion(elbow, obstacle)
        arm.apply(data, tau, res.kind)
        mujoco.mj_step(model, data)
        errors.append(np.linalg.norm(site_pose(model, data, arm.site)[0] - pos))
        distances.append(np.linalg.norm(data.site("elbow_site").xpos - obstacle))
    return np.array(errors), np.array(distances)


@EX.check("tracking", points=3, probe=circle)
def tracking(j: Judge) -> None:
    """The hand tracks the circle as well as without the push (RMS within 10 % + 0.2 mm after
    0.5 s) while the elbow keeps further from the obstacle on average than without it."""
    model, _ = panda(MODEL)
    n = round(SECONDS / model.opt.timestep)
    errors = j.array(j.output["errors"], "circle_run's tool errors", (n,))
    distances = j.array(j.output["distances"], "circle_run's elbow distances", (n,))
    ref_err, ref_dist = reference_run(np.array(j.inputs["offset"]), repel=False)
    after = np.arange(n) * model.opt.timestep >= SETTLE
    rms, ref_rms = (float(np.sqrt(np.mean(e[after] ** 2))) for e in (errors, ref_err))
    if rms > 1.1 * ref_rms + 2e-4:
        j.fail(
            f"the tool's RMS error on the circle is {1e3 * rms:.2f} mm, more than the same "
            f"controller gives without the nullspace torque: the push disturbs the task"
        )
    if distances.mean() <= ref_dist.mean() + 1e-3:
        j.fail("on average the elbow is no further from the obstacle than without the push")


# ------------------------------------------------------------------ written answers

EX.written(
    "q1",
    "Why must the nullspace projection use the dynamically consistent inverse "
    "Jbar = M^-1 J^T Lambda and not the pseudo-inverse of J?",
    "A torque tau gives the tool acceleration J M^-1 tau (at rest). N^T = I - Jbar J with Jbar "
    "= M^-1 J^T Lambda makes J M^-1 N tau = J M^-1 tau - J M^-1 J^T Lambda J M^-1 tau = 0 "
    "exactly, because J M^-1 J^T Lambda = I. The kinematic (I - J^+ J) removes components "
    "in joint-velocity space, which is not the same as torques that do not accelerate the task "
    "(the inertia couples them), so the push still disturbs the hand (the printout: ~1e-2 "
    "against ~1e-16). Full marks: the acceleration argument with M.",
)
EX.written(
    "q2",
    "What happens to the elbow without the nullspace term, and why does the hand not notice?",
    "Without it the elbow follows the posture task and the circle; with it the elbow keeps "
    "further from the obstacle (balanced by the posture spring, so only centimetres with "
    "k = 10). The hand does not notice because the projected torque lies in the dynamic "
    "nullspace: its tool acceleration is zero to rounding, so the tool error is unchanged.",
)
