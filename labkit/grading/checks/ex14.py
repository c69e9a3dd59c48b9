"""Checks of exercise 14: the student's interactive-control testbed (capstone, S2.14) (8 points).

The student assembles ``interactive_control_lab/`` (S01's diagnostic scaffold,
joint PD, impedance, mink IK, the rate divider, the log hook, the state
replay, the chapter's keys and three runs on labkit's session and viewer).
Each acceptance item of the chapter is one check: the probe is the item's
measurement from :mod:`labkit.acceptance`, run on the student's ``build`` and
``tool_path`` with drawn parameters (step counts, gains, drag offsets, rates,
push size and window), and the judge is the item's judgement, so a check's
message is the suite's, naming the item. ``ex14.diagnose`` compares the
scaffold's force decomposition with MuJoCo's on a drawn quadruped state with
its feet in contact.

| check | points | what |
|---|---|---|
| ``ex14.diagnose`` | 1 | ``diagnose(model, data)``: forces, ``M qacc`` balance, contacts |
| ``ex14.pause`` | 1 | item 1: space pauses, ``.`` steps once, ``r`` resets to the start |
| ``ex14.stiffness`` | 1 | item 2: ``[`` / ``]`` scale the stiffness, each change logged and used |
| ``ex14.drag`` | 1 | item 3: a dragged mocap target pulls the tool to it (mink IK run) |
| ``ex14.rates`` | 1 | item 4: control period and render period set independently |
| ``ex14.push`` | 1 | item 5: ``p`` gives one pulse of the drawn force and window, logged |
| ``ex14.log`` | 1 | item 6: the log holds time, qpos, qvel, ctrl, target and mode |
| ``ex14.replay`` | 1 | item 7: the state replay reproduces the run; the log replays exactly |
"""

from __future__ import annotations

from types import SimpleNamespace

import mujoco
import numpy as np

from labkit.acceptance import ITEMS, PUBLIC, AcceptanceFailure
from labkit.grading.judge import Judge
from labkit.grading.probe import Student
from labkit.grading.registry import Exercise

EX = Exercise("ex14", "The interactive-control testbed and its acceptance suite")

DIAGNOSE_MODEL = "quadruped_scene"
FORCES = ("actuator", "passive", "bias", "applied", "constraint")


def _package(student: Student, build: str, tool_path: str) -> SimpleNamespace:
    """The student's package as the acceptance suite sees it (its two entry points)."""
    return SimpleNamespace(build=student.function(build), tool_path=student.function(tool_path))


def _judge_item(key: str, j: Judge) -> None:
    try:
        ITEMS[key].judge(j.output, j.inputs)
    except AcceptanceFailure as exc:
        j.fail(str(exc))


def _offset(rng: np.random.Generator, lateral: tuple[float, float]) -> list:
    """A drag of the target: sideways (either way) and up or down, in metres."""
    y = rng.choice([-1.0, 1.0]) * rng.uniform(*lateral)
    return [0.0, round(float(y), 3), round(float(rng.uniform(-0.04, 0.02)), 3)]


# -- draws ---------------------------------------------------------------------------------


def draw_pause(rng: np.random.Generator) -> dict:
    return {"steps": int(rng.integers(3, 13))}


def draw_stiffness(rng: np.random.Generator) -> dict:
    return {
        "stiffness": round(float(rng.uniform(150.0, 600.0)), 1),
        "ups": int(rng.integers(1, 5)),
        "downs": int(rng.integers(1, 4)),
        "offset": _offset(rng, (0.03, 0.06)),
    }


def draw_drag(rng: np.random.Generator) -> dict:
    return {"offset": _offset(rng, (0.05, 0.09)), "seconds": 1.0}


def draw_rates(rng: np.random.Generator) -> dict:
    render = rng.choice([1 / 20, 1 / 30, 1 / 50, 1 / 60], size=2, replace=False)
    return {
        "control_dt": float(rng.choice([0.002, 0.004, 0.006, 0.01])),
        "render_dt": [float(r) for r in render],
    }


def draw_push(rng: np.random.Generator) -> dict:
    return {
        "push_force": round(float(rng.uniform(20.0, 80.0)), 1),
        "push_duration": round(float(rng.uniform(0.05, 0.3)), 3),
        "at": round(float(rng.uniform(0.05, 0.2)), 3),
    }


def draw_log(rng: np.random.Generator) -> dict:
    return {"offset": _offset(rng, (0.03, 0.06))}


def draw_replay(rng: np.random.Generator) -> dict:
    return {
        "offset": _offset(rng, (0.03, 0.07)),
        "push_force": round(float(rng.uniform(20.0, 60.0)), 1),
        "every": int(rng.choice([3, 5, 6])),
    }


def draw_state(rng: np.random.Generator) -> dict:
    """A quadruped state near its keyframe, feet on the floor, moving, with random controls."""
    import labkit.models

    m = labkit.models.load(DIAGNOSE_MODEL)
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    qpos = d.qpos.copy()
    qpos[7:] += rng.uniform(-0.1, 0.1, m.nq - 7)
    lo, hi = m.actuator_ctrlrange.T
    return {
        "qpos": qpos.round(6).tolist(),
        "qvel": rng.uniform(-0.5, 0.5, m.nv).round(6).tolist(),
        "ctrl": rng.uniform(0.3 * lo, 0.3 * hi).round(6).tolist(),
    }


# -- probes: the suite's measurements on the student's package ----------------------------


@EX.probe(draw_state)
def diagnosed(student: Student, qpos: list, qvel: list, ctrl: list) -> dict:
    """``diagnose(model, data)`` on the drawn state (printing off where it allows)."""
    import labkit.models

    m = labkit.models.load(DIAGNOSE_MODEL)
    d = mujoco.MjData(m)
    d.qpos[:], d.qvel[:], d.ctrl[:] = qpos, qvel, ctrl
    return student.function("diagnose")(m, d)


@EX.probe(draw_pause, public=PUBLIC["pause"])
def measured_pause(student: Student, **params: object) -> dict:
    """Item 1's measurement on the student's ``build``."""
    return ITEMS["pause"].measure(_package(student, "build", "tool_path"), params)


@EX.probe(draw_stiffness, public=PUBLIC["stiffness"])
def measured_stiffness(student: Student, **params: object) -> dict:
    """Item 2's measurement on the student's ``build``."""
    return ITEMS["stiffness"].measure(_package(student, "build", "tool_path"), params)


@EX.probe(draw_drag, public=PUBLIC["drag"])
def measured_drag(student: Student, **params: object) -> dict:
    """Item 3's measurement on the student's ``build``."""
    return ITEMS["drag"].measure(_package(student, "build", "tool_path"), params)


@EX.probe(draw_rates, public=PUBLIC["rates"])
def measured_rates(student: Student, **params: object) -> dict:
    """Item 4's measurement on the student's ``build``."""
    return ITEMS["rates"].measure(_package(student, "build", "tool_path"), params)


@EX.probe(draw_push, public=PUBLIC["push"])
def measured_push(student: Student, **params: object) -> dict:
    """Item 5's measurement on the student's ``build``."""
    return ITEMS["push"].measure(_package(student, "build", "tool_path"), params)


@EX.probe(draw_log, public=PUBLIC["log"])
def measured_log(student: Student, **params: object) -> dict:
    """Item 6's measurement on the student's ``build``."""
    return ITEMS["log"].measure(_package(student, "build", "tool_path"), params)


@EX.probe(draw_replay, public=PUBLIC["replay"])
def measured_replay(student: Student, **params: object) -> dict:
    """Item 7's measurement on the student's ``build`` and ``tool_path``."""
    return ITEMS["replay"].measure(_package(student, "build", "tool_path"), params)


# -- judges ----------------------------------------------------------------------------------


def reference_forces(qpos: list, qvel: list, ctrl: list) -> tuple[dict, mujoco.MjData]:
    """MuJoCo's generalized forces at the state (bias with its sign in the sum: ``-qfrc_bias``)."""
    import labkit.models

    m = labkit.models.load(DIAGNOSE_MODEL)
    d = mujoco.MjData(m)
    d.qpos[:], d.qvel[:], d.ctrl[:] = qpos, qvel, ctrl
    mujoco.mj_forward(m, d)
    forces = {
        "actuator": d.qfrc_actuator.copy(),
        "passive": d.qfrc_passive.copy(),
        "bias": -d.qfrc_bias,
        "applied": d.qfrc_applied.copy(),
        "constraint": d.qfrc_constraint.copy(),
    }
    return forces, d


@EX.check("diagnose", points=1, probe=diagnosed)
def diagnose(j: Judge) -> None:
    """The scaffold's forces are MuJoCo's, they balance ``M qacc``, and the contacts are counted."""
    want, d = reference_forces(j.inputs["qpos"], j.inputs["qvel"], j.inputs["ctrl"])
    out = j.output
    if not isinstance(out, dict) or "forces" not in out:
        j.fail(
            "diagnose(model, data) must return its report: a dict with 'forces', 'residual', 'ncon'"
        )
    got = out["forces"]
    missing = [k for k in FORCES if k not in got]
    if missing:
        j.fail(f"the force decomposition has no {', '.join(missing)} term")
    for k in FORCES:
        j.close(
            f"forces[{k!r}]",
            j.array(got[k], f"forces[{k!r}]", want[k].shape),
            want[k],
            rtol=1e-9,
            atol=1e-9,
        )
    # The constraint solver stops at its tolerance: M qacc balances the sum to about 1e-7 of it.
    scale = max(1.0, max(float(np.abs(v).max()) for v in want.values()))
    if not float(out["residual"]) <= 1e-5 * scale:
        j.fail(
            f"the residual |M qacc - sum of the forces| is {float(out['residual']):.3g}: the "
            f"sum of the five terms must balance M qacc (compute M qacc with mj_mulM)"
        )
    if int(out["ncon"]) != int(d.ncon) or len(out.get("contacts", [])) != int(d.ncon):
        j.fail("the contact count (ncon and the contacts listed) is not the state's")


@EX.check("pause", points=1, probe=measured_pause)
def pause(j: Judge) -> None:
    """Acceptance item 1: pause, single step and reset work."""
    _judge_item("pause", j)


@EX.check("stiffness", points=1, probe=measured_stiffness)
def stiffness(j: Judge) -> None:
    """Acceptance item 2: ``[`` and ``]`` change the stiffness; the log records each change."""
    _judge_item("stiffness", j)


@EX.check("drag", points=1, probe=measured_drag)
def drag(j: Judge) -> None:
    """Acceptance item 3: dragging the mocap target moves the end effector to it."""
    _judge_item("drag", j)


@EX.check("rates", points=1, probe=measured_rates)
def rates(j: Judge) -> None:
    """Acceptance item 4: the control rate and the render rate are set independently."""
    _judge_item("rates", j)


@EX.check("push", points=1, probe=measured_push)
def push(j: Judge) -> None:
    """Acceptance item 5: the push key makes one short pulse, its window in the log."""
    _judge_item("push", j)


@EX.check("log", points=1, probe=measured_log)
def log(j: Judge) -> None:
    """Acceptance item 6: the log holds time / qpos / qvel / ctrl / target / mode."""
    _judge_item("log", j)


@EX.check("replay", points=1, probe=measured_replay)
def replay(j: Judge) -> None:
    """Acceptance item 7: the state replay reproduces the run (and the log replays exactly)."""
    _judge_item("replay", j)


EX.written(
    "q1",
    "You add a feature that writes data.xfrc_applied from a button callback of your own, outside "
    "the session. Which acceptance item catches it, and what does the evidence look like?",
    "Item 7: the push is applied but never logged, so the control replay of the log departs from "
    "the run at the first step after the write (the log holds no input that explains the "
    "motion), while the state replay still draws the run (it only writes states). Item 5 may also "
    "fail (no push event, no window in the log); two writers of MjData also race. Full marks for "
    "naming the control replay's departure as the evidence and the session's command API "
    "(session.push) as the fix.",
)
