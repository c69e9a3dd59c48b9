"""Checks of exercise 2 (S2.2): the singularity of the stretched Panda (8 points).

Two probes call the student's functions; three checks judge what comes back
against the grader's own references (:mod:`labkit.grading.checks.arm_reference`: SVD,
damped least squares and the same full-step tracking loop on labkit's Panda).

| check | points | probe | what |
|---|---|---|---|
| ``ex02.sigma_min`` | 2 | ``sigma_at`` | ``sigma_min(J)`` = smallest singular value |
| ``ex02.dls_step`` | 3 | ``steps_at`` | ``dls_step(J, e, d)`` = ``J^T (J J^T + d I)^-1 e`` |
| ``ex02.table`` | 3 | ``sweep`` | final errors and largest steps = the grader's run |

Hidden inputs: Jacobians at random configurations within 0.05 rad of the
elbow singularity (``joint4`` = -0.467 rad, the other joints anywhere near the
chapter's pose) with random errors; a random start and a random stretched
target (reachable at the singularity) and the same target 3 cm further out.
"""

from __future__ import annotations

import mujoco
import numpy as np

from labkit.grading.checks.arm_reference import dls, dls_track, panda, tool
from labkit.grading.judge import Judge
from labkit.grading.probe import Student
from labkit.grading.registry import Exercise

EX = Exercise("ex02", "Singularity: sigma_min and damped least squares on the stretched Panda")

#: The exercise's constants, restated here so that a student's edits cannot move them.
Q_STRETCHED = np.array([0.0, 0.8, 0.0, -0.467, 0.0, 1.2, 0.785])  # shoulder-elbow-wrist aligned
JOINT4 = 3  # index of "joint4" (the elbow) in the arm's joint order joint1..joint7
DAMPINGS = (1e-6, 1e-5, 1e-4, 1e-3, 1e-2, 1e-1)  # lambda^2, as mjctrl's and labkit's `damping`
STEPS = 100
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


@EX.probe(draw_near_singular)
def sigma_at(student: Student, jacobians: list, errors: list) -> list:
    """``sigma_min(J)`` at each configuration."""
    f = student.function("sigma_min")
    return [f(np.array(J)) for J in jacobians]


@EX.probe(draw_near_singular)
def steps_at(student: Student, jacobians: list, errors: list) -> list:
    """``dls_step(J, e, damping)`` for every damping, at each configuration."""
    f = student.function("dls_step")
    return [
        [f(np.array(J), np.array(e), d) for d in DAMPINGS]
        for J, e in zip(jacobians, errors, strict=True)
    ]


@EX.check("sigma_min", points=2, probe=sigma_at)
def sigma_min(j: Judge) -> None:
    """sigma_min(J) is the smallest singular value of the 6 x 7 Jacobian."""
    got = j.array(j.output, "the sigma_min values", (len(j.inputs["jacobians"]),))
    want = [np.linalg.svd(np.array(J), compute_uv=False)[-1] for J in j.inputs["jacobians"]]
    j.close("sigma_min(J)", got, want, rtol=1e-6, atol=1e-10)


@EX.check("dls_step", points=3, probe=steps_at)
def dls_step(j: Judge) -> None:
    """dls_step(J, e, damping) = J^T (J J^T + damping I)^-1 e for damping 1e-6 ... 1e-1."""
    steps = j.items(j.output, len(j.inputs["jacobians"]), "the steps per configuration")
    for J, e, got in zip(j.inputs["jacobians"], j.inputs["errors"], steps, strict=True):
        got = j.items(got, len(DAMPINGS), "the steps per damping")
        for d, g in zip(DAMPINGS, got, strict=True):
            j.close(f"dls_step at damping {d:g}", g, dls(np.array(J), np.array(e), d), 1e-5, 1e-9)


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


def draw_sweep(rng: np.random.Generator) -> dict:
    """A bent start and a stretched goal, both near the chapter's pose."""
    q_start = Q_STRETCHED + rng.uniform(-0.2, 0.2, 7)
    q_start[JOINT4] = rng.uniform(-1.2, -0.8)
    q_goal = Q_STRETCHED + rng.uniform(-0.2, 0.2, 7)
    q_goal[JOINT4] = Q_STRETCHED[JOINT4]
    return {"q_start": q_start, "targets": _targets(q_goal)}


PUBLIC_SWEEP = {
    "q_start": [0.0, 0.8, 0.0, -1.0, 0.0, 1.2, 0.785],
    "targets": {k: [p.tolist(), r.tolist()] for k, (p, r) in _targets(Q_STRETCHED).items()},
}


@EX.probe(draw_sweep, public=PUBLIC_SWEEP)
def sweep(student: Student, q_start: list, targets: dict) -> dict:
    """``track(q_start, target_pos, target_quat, damping, STEPS)`` for every damping and target."""
    f = student.function("track")
    return {
        name: [f(np.array(q_start), np.array(p), np.array(r), d, STEPS) for d in DAMPINGS]
        for name, (p, r) in targets.items()
    }


def _same(j: Judge, what: str, got: float, want: float) -> None:
    """Fail unless ``got`` is within 5 % (or 1e-6) of the grader's run."""
    if abs(got - want) > 0.05 * abs(want) + 1e-6:
        j.fail(
            f"{what} differs from the grader's run of the same loop by "
            f"{100 * abs(got - want) / max(abs(want), 1e-6):.0f} %"
        )


@EX.check("table", points=3, probe=sweep)
def table(j: Judge) -> None:
    """The damping vs steady-error table: track's final error and largest step = the grader's run.

    On the stretched (reachable) target every run is compared; beyond reach the runs with
    damping below 1e-3 are chaotic (huge steps), so there only their size is compared.
    """
    q0 = np.array(j.inputs["q_start"])
    for name, (p, r) in j.inputs["targets"].items():
        rows = j.items(
            j.output.get(name) if isinstance(j.output, dict) else None,
            len(DAMPINGS),
            f"the {name} sweep",
        )
        for d, row in zip(DAMPINGS, rows, strict=True):
            err, peak = j.array(row, f"track(..., damping={d:g}) on the {name} target", (2,))
            want_err, want_peak = dls_track(q0, np.array(p), np.array(r), d, STEPS)
            if name == "stretched" or d >= 1e-3:
                _same(j, f"the final error ({name} target, damping {d:g})", err, want_err)
                _same(j, f"the largest joint step ({name} target, damping {d:g})", peak, want_peak)
            elif peak < 0.1 * want_peak:
                j.fail(
                    f"the largest joint step beyond reach at damping {d:g} is far too small: "
                    f"without enough damping the step along the weakest direction explodes"
                )


# ------------------------------------------------------------------ written answers

EX.written(
    "q1",
    "What does the damping term do, mathematically?",
    "It solves min |J dq - e|^2 + lambda^2 |dq|^2 (a penalty on joint speed), so "
    "dq = J^T (J J^T + lambda^2 I)^-1 e; in the SVD each gain 1/sigma_i becomes "
    "sigma_i / (sigma_i^2 + lambda^2): unchanged where sigma_i >> lambda, suppressed (-> 0) "
    "where sigma_i << lambda, bounded by 1/(2 lambda). JJ^T + lambda^2 I is always invertible. "
    "Full marks: the regularised least squares or the SVD gain, and the consequence (bounded "
    "speed, a residual error along weak directions).",
)
EX.written(
    "q2",
    "Read your table: which damping would you choose for this arm, and what does it cost?",
    "Around 1e-4 ... 1e-2 (lambda 1e-2 ... 1e-1): small enough that the reachable stretched "
    "target converges (error grows with damping: micrometres at 1e-6, millimetres at 1e-1 after "
    "100 steps), large enough that beyond reach the steps stay bounded (1e-6 / 1e-5 give steps "
    "of tens of rad and the arm flails). The cost is a slower, biased approach along the weak "
    "direction; adaptive damping raises lambda only when sigma_min is small.",
)
