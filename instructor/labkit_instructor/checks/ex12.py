"""Exercise 12, hidden part: the recorder, the drawer, labkit's replays, the rubric.

The grader records a drag-the-target episode of labkit's ``diffik`` lab from a
drawn start away from the keyframe (the arm's joints offset and moving), sends
its fields to the student's two replays and compares with
:func:`labkit.log.control_replay` and :class:`labkit.log.StateReplay`. A replay
that starts from the keyframe, restores only ``qpos``, or stores its rows as
views of ``MjData`` fails on every draw, and the message says which.
"""

from __future__ import annotations

from collections.abc import Mapping
from functools import lru_cache
from typing import Any

import mujoco
import numpy as np

from labkit.grading.checks.ex12 import (
    EX,
    MODEL,
    MOVE_DT,
    SITE,
    TAIL,
    changed_model,
    control_changed_problems,
    control_problems,
    replays_of,
    state_problems,
)
from labkit.grading.judge import Judge

__all__ = ["EX", "replays_of"]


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


@EX.draw(replays_of)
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


def _wrong_start(j: Judge, got: np.ndarray) -> None:
    """Fail naming the wrong start (keyframe, qpos0, qpos only) that the replay matches."""
    log = _log(j.inputs["drag"])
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


@EX.judge("control")
def control(j: Judge) -> None:
    """control_replay_qpos re-simulates the logged qpos bit-exactly on the recorded model."""
    control_problems(j, _log(j.inputs["drag"]).qpos, _wrong_start)


@EX.judge("control_changed")
def control_changed(j: Judge) -> None:
    """On a changed model the control replay re-simulates (it departs as labkit's does)."""
    key = _key(j.inputs["drag"])
    control_changed_problems(j, _log(j.inputs["drag"]).qpos, lambda: _changed_reference(key))


@EX.judge("state")
def state(j: Judge) -> None:
    """state_replay_tool gives the tool position of every logged frame."""
    state_problems(j, _state_reference(_key(j.inputs["drag"])))


# ------------------------------------------------------------------ rubric

EX.rubric(
    "q1",
    "A state replay writes the logged states and only runs kinematics (mj_forward): it shows the "
    "recorded motion on any model with the same kinematic tree, so it cannot notice a change in "
    "dynamics. A control replay integrates the physics from the initial state with the logged "
    "inputs: on the recorded model it is bit-exact, on a changed model it departs from the first "
    "step (and grows), because the same ctrl now produces other torques. Full marks for kinematics "
    "vs dynamics and what each can prove (state: a video; control: a test of the log and the "
    "physics; neither re-runs the controller).",
)
