"""Checks of exercise 12: state replay vs control replay (chapter-end exercise 4, S2.7) (6 points).

The grader records a drag-the-target episode of labkit's ``diffik`` lab (a
figure-eight of drawn size and speed, one mocap move every 40 ms, as a mouse
would) from a drawn start away from the keyframe (the arm's joints offset and
moving), sends its fields to the student's two replays and compares with
:func:`labkit.log.control_replay` and :class:`labkit.log.StateReplay`. A replay
that starts from the keyframe, restores only ``qpos``, or stores its rows as
views of ``MjData`` fails on every draw, and the message says which.

| check | points | what |
|---|---|---|
| ``ex12.control`` | 3 | the control replay reproduces the logged qpos bit-exactly |
| ``ex12.control_changed`` | 1 | servo gains +10 %: it re-simulates on the model it is given \
(= labkit's control replay when the replay on the recorded model is exact) |
| ``ex12.state`` | 2 | the state replay's tool position = labkit's, frame by frame |
"""

from __future__ import annotations

from collections.abc import Mapping
from functools import lru_cache
from typing import Any

import mujoco
import numpy as np

from labkit.grading.judge import Judge
from labkit.grading.probe import Student
from labkit.grading.registry import Exercise

EX = Exercise("ex12", "State replay vs control replay of a dragged-target IK run")

MODEL, SITE, GAIN = "panda_position_scene", "attachment_site", 1.1
MOVE_DT, TAIL = 0.04, 0.2


def changed_model() -> mujoco.MjModel:
    """The recorded model with stiffer position servos (gain and bias times ``GAIN``)."""
    import labkit.models

    m = labkit.models.load(MODEL)
    m.actuator_gainprm[:, 0] *= GAIN
    m.actuator_biasprm[:, 1] *= GAIN
    return m


@lru_cache(maxsize=32)
def record_drag(moves: int, amp_y: float, amp_z: float, dq: tuple = (), dqd: tuple = ()):
    """The diffik lab's episode while its target is dragged along a figure-eight.

    The episode starts at the lab's keyframe with the arm's joints moved by
    ``dq`` and moving at ``dqd`` (empty: at rest on the keyframe). Cached: every
    judge of a draw reads the same log (do not modify it).
    """
    import labkit.labs
    from labkit.labs.lab import Lab
    from labkit.robot import Arm

    spec = labkit.labs.entry("diffik").build()
    arm = Arm(spec.session.model)

    def start(m: mujoco.MjModel, d: mujoco.MjData) -> None:
        if dq:
            d.qpos[arm.qpos_adr] += np.asarray(dq)
            d.qvel[arm.dof_adr] = np.asarray(dqd)
            mujoco.mj_forward(m, d)

    spec.session.on_reset = start
    lab = Lab("diffik", spec, log=True)
    try:
        centre = lab.session.data.mocap_pos[0].copy()
        for k in range(moves):
            phase = 2 * np.pi * k / moves
            pos = centre + [0.0, amp_y * np.sin(phase), amp_z * np.sin(2 * phase)]
            lab.session.set_mocap("target", pos=pos)
            lab.run(MOVE_DT)
        lab.run(TAIL)
        return lab.session.episode()
    finally:
        lab.stop()


def log_fields(log: Mapping[str, Any]) -> dict:
    """What the student's replays get: the log's fields (JSON round-trips floats exactly)."""
    return {
        "initial_state": log["initial_state"],
        "ctrl": log.ctrl,
        "mocap_pos": log.mocap_pos,
        "mocap_quat": log.mocap_quat,
        "qpos": log.qpos,
        "qvel": log.qvel,
        "time": log.time,
    }


def draw_drag(rng: np.random.Generator) -> dict:
    """A drag of random size and speed from a start off the keyframe, recorded by the grader."""
    drag = [int(rng.integers(20, 36))]
    drag += [round(float(rng.uniform(0.05, 0.12)), 3), round(float(rng.uniform(0.03, 0.06)), 3)]
    # Every joint off the keyframe and moving, so a replay must restore the whole state.
    sign = rng.choice([-1.0, 1.0], 7)
    drag.append((sign * rng.uniform(0.05, 0.15, 7)).round(4).tolist())
    drag.append((rng.choice([-1.0, 1.0], 7) * rng.uniform(0.1, 0.3, 7)).round(4).tolist())
    return {"drag": drag, "log": log_fields(_log(drag))}


def _key(drag: list) -> tuple:
    """A drawn drag as :func:`record_drag`'s arguments (its JSON lists made hashable)."""
    moves, amp_y, amp_z, *start = drag
    return (int(moves), float(amp_y), float(amp_z), *(tuple(x) for x in start))


def _log(drag: list):
    """The recorded log of a drawn drag."""
    return record_drag(*_key(drag))


@lru_cache(maxsize=32)
def _changed_reference(key: tuple) -> np.ndarray:
    """labkit's control replay of the drag on the changed model (cached per drag)."""
    from labkit.log import control_replay

    return control_replay(record_drag(*key), changed_model(), allow_mismatch=True).qpos


@lru_cache(maxsize=32)
def _state_reference(key: tuple) -> np.ndarray:
    """labkit's state replay's tool position at every frame (cached per drag)."""
    from labkit.log import StateReplay

    log = record_drag(*key)
    replay = StateReplay(log)
    site = replay.model.site(SITE).id
    return np.array([replay.seek(i).site_xpos[site].copy() for i in range(log.T)])


def _arrays(fields: dict) -> dict:
    return {k: np.array(v, dtype=float) for k, v in fields.items()}


@EX.probe(draw_drag, timeout=240)
def replays_of(student: Student, drag: list, log: dict) -> dict:
    """Both replays of the grader's log; the control replay also on a changed model."""
    import labkit.models

    fields = _arrays(log)
    control, state = student.function("control_replay_qpos"), student.function("state_replay_tool")
    model = labkit.models.load(MODEL)
    ctrl_args = (fields["initial_state"], fields["ctrl"], fields["mocap_pos"], fields["mocap_quat"])
    state_args = (fields["qpos"], fields["qvel"], fields["mocap_pos"], fields["mocap_quat"])
    return {
        "control": control(model, *ctrl_args),
        "control_changed": control(changed_model(), *ctrl_args),
        "state": state(model, *state_args, SITE),
    }


def _replay_from(log, start: str) -> np.ndarray:
    """The control replay of ``log`` from a wrong start: ``"keyframe"``, ``"qpos0"``, ``"qpos"``.

    ``"qpos"`` restores the initial state's qpos only (qvel and the rest left at
    zero): what a student who copies only qpos out of the state gets.
    """
    import labkit.models

    m = labkit.models.load(MODEL)
    d = mujoco.MjData(m)
    if start == "keyframe":
        mujoco.mj_resetDataKeyframe(m, d, 0)
    elif start == "qpos":
        full = mujoco.MjData(m)
        mujoco.mj_setState(m, full, log["initial_state"], mujoco.mjtState.mjSTATE_INTEGRATION)
        d.qpos[:] = full.qpos
    out = np.empty_like(log.qpos)
    for i in range(log.T):
        out[i] = d.qpos
        d.mocap_pos[:], d.mocap_quat[:], d.ctrl[:] = (
            log.mocap_pos[i],
            log.mocap_quat[i],
            log.ctrl[i],
        )
        mujoco.mj_step(m, d)
    return out


def _views(got: np.ndarray, want: np.ndarray) -> bool:
    """Every row the same (the last state), where the log's rows differ: views of MjData."""
    return bool(np.all(got == got[-1]) and not np.all(want == want[-1]))


@EX.check("control", points=3, probe=replays_of)
def control(j: Judge) -> None:
    """control_replay_qpos re-simulates the logged qpos bit-exactly on the recorded model."""
    log = _log(j.inputs["drag"])
    got = j.array(j.output["control"], "control_replay_qpos", log.qpos.shape)
    if np.array_equal(got, log.qpos):
        return
    if _views(got, log.qpos):
        j.fail(
            "every row holds the same state, the last one: the rows were stored as views of "
            "data.qpos, which the next steps overwrite; store a copy of each row"
        )
    if np.array_equal(got[1:], log.qpos[:-1]) or np.allclose(got[:-1], log.qpos[1:], atol=1e-12):
        j.fail("the replay is one step off: row i must hold the state before step i")
    for start in ("keyframe", "qpos0"):
        if np.allclose(got, _replay_from(log, start), rtol=0, atol=1e-12):
            j.fail(
                f"the replay does not start from the logged initial state (it starts from "
                f"{'the keyframe' if start == 'keyframe' else 'the default qpos0'}): the initial "
                f"state was not restored; use mj_setState(..., mjSTATE_INTEGRATION)"
            )
    if np.allclose(got, _replay_from(log, "qpos"), rtol=0, atol=1e-12):
        j.fail(
            "only qpos of the initial state was restored: qvel (and the rest of "
            "mjSTATE_INTEGRATION: act, warm start, ...) must be restored too (mj_setState)"
        )
    bad = np.flatnonzero(np.any(got != log.qpos, axis=1))
    j.fail(
        f"the control replay departs from the log at row {int(bad[0])} (of {len(got)}); restore "
        f"the full initial state (mj_setState, mjSTATE_INTEGRATION), write each row's mocap "
        f"poses and ctrl, record qpos before the step, then mj_step"
    )


@EX.check("control_changed", points=1, probe=replays_of)
def control_changed(j: Judge) -> None:
    """On a changed model the control replay re-simulates (it departs as labkit's does).

    This check is about using the model it is given: when the replay on the
    recorded model is already wrong (``ex12.control`` says how), it only
    asks that the changed model changes the replay.
    """
    log = _log(j.inputs["drag"])
    what = "control_replay_qpos (changed model)"
    got = j.array(j.output["control_changed"], what, log.qpos.shape)
    own = np.asarray(j.output["control"], dtype=float)
    if np.array_equal(got, log.qpos) or (own.shape == got.shape and np.array_equal(got, own)):
        j.fail(
            "on a model with stiffer servos the replay is unchanged: it does not simulate on the "
            "model it is given (it copies states, or loads its own model)"
        )
    if own.shape == log.qpos.shape and np.array_equal(own, log.qpos):
        want = _changed_reference(_key(j.inputs["drag"]))
        j.close("control_replay_qpos on the changed model", got, want, rtol=1e-9, atol=1e-12)


@EX.check("state", points=2, probe=replays_of)
def state(j: Judge) -> None:
    """state_replay_tool gives the tool position of every logged frame."""
    want = _state_reference(_key(j.inputs["drag"]))
    got = j.array(j.output["state"], "state_replay_tool", want.shape)
    bad = np.flatnonzero(np.any(np.abs(got - want) > 1e-12, axis=1))
    if not len(bad):
        return
    if np.allclose(got, want[-1], rtol=0, atol=1e-12):
        j.fail(
            "every frame holds the same tool position, the last one: the rows were stored as "
            "views of data.site_xpos, which the next frames overwrite; store a copy of each"
        )
    if np.allclose(got[1:], want[:-1], rtol=0, atol=1e-12):
        j.fail(
            "the tool positions are one frame late: write the frame's state, then mj_forward, "
            "then read site_xpos"
        )
    j.fail(
        f"the tool position differs from the logged state's at frame {int(bad[0])}: write "
        f"that frame's qpos, qvel and mocap poses, then mj_forward (site_xpos is only "
        f"computed by the kinematics)"
    )


EX.written(
    "q1",
    "Why do the two replays differ when the model changes (servo gains +10 %)?",
    "A state replay writes the logged states and only runs kinematics (mj_forward): it shows the "
    "recorded motion on any model with the same kinematic tree, so it cannot notice a change in "
    "dynamics. A control replay integrates the physics from the initial state with the logged "
    "inputs: on the recorded model it is bit-exact, on a changed model it departs from the first "
    "step (and grows), because the same ctrl now produces other torques. Full marks for kinematics "
    "vs dynamics and what each can prove (state: a video; control: a test of the log and the "
    "physics; neither re-runs the controller).",
)
