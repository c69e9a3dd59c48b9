"""Checks of exercise 12: state replay vs control replay (chapter-end exercise 4, S2.7) (6 points).

The grader records a drag-the-target episode of labkit's ``diffik`` lab (a
figure-eight of drawn size and speed, one mocap move every 40 ms, as a mouse
would), sends its fields to the student's two replays and compares with
:func:`labkit.log.control_replay` and :class:`labkit.log.StateReplay`.

| check | points | what |
|---|---|---|
| ``ex12.control`` | 3 | the control replay reproduces the logged qpos bit-exactly |
| ``ex12.control_changed`` | 1 | servo gains +10 %: = labkit's control replay |
| ``ex12.state`` | 2 | the state replay's tool position = labkit's, frame by frame |
"""

from __future__ import annotations

from functools import lru_cache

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


@lru_cache(maxsize=4)
def record_drag(moves: int, amp_y: float, amp_z: float):
    """The diffik lab's episode while its target is dragged along a figure-eight."""
    import labkit.labs

    lab = labkit.labs.open("diffik", serve=False, log=True)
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


def log_fields(log) -> dict:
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
    """A drag of random size and speed, recorded by the grader."""
    drag = [int(rng.integers(30, 50))]
    drag += [round(float(rng.uniform(0.05, 0.12)), 3), round(float(rng.uniform(0.03, 0.06)), 3)]
    return {"drag": drag, "log": log_fields(record_drag(*drag))}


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


@EX.check("control", points=3, probe=replays_of)
def control(j: Judge) -> None:
    """control_replay_qpos re-simulates the logged qpos bit-exactly on the recorded model."""
    log = record_drag(*j.inputs["drag"])
    got = j.array(j.output["control"], "control_replay_qpos", log.qpos.shape)
    if np.array_equal(got, log.qpos):
        return
    bad = np.flatnonzero(np.any(got != log.qpos, axis=1))
    if np.array_equal(got[1:], log.qpos[:-1]) or np.allclose(got[:-1], log.qpos[1:], atol=1e-12):
        j.fail("the replay is one step off: row i must hold the state before step i")
    j.fail(
        f"the control replay departs from the log at row {int(bad[0])} (of {len(got)}); restore "
        f"the full initial state (mj_setState, mjSTATE_INTEGRATION), write each row's mocap "
        f"poses and ctrl, record qpos before the step, then mj_step"
    )


@EX.check("control_changed", points=1, probe=replays_of)
def control_changed(j: Judge) -> None:
    """On a changed model the control replay re-simulates (it departs as labkit's does)."""
    from labkit.log import control_replay

    log = record_drag(*j.inputs["drag"])
    got = j.array(
        j.output["control_changed"], "control_replay_qpos (changed model)", log.qpos.shape
    )
    if np.array_equal(got, log.qpos):
        j.fail(
            "on a model with stiffer servos the replay still equals the log: it copies the "
            "logged states instead of re-simulating from the logged controls"
        )
    want = control_replay(log, changed_model(), allow_mismatch=True).qpos
    j.close("control_replay_qpos on the changed model", got, want, rtol=1e-9, atol=1e-12)


@EX.check("state", points=2, probe=replays_of)
def state(j: Judge) -> None:
    """state_replay_tool gives the tool position of every logged frame."""
    from labkit.log import StateReplay

    log = record_drag(*j.inputs["drag"])
    replay = StateReplay(log)
    site = replay.model.site(SITE).id
    want = np.array([replay.seek(i).site_xpos[site].copy() for i in range(log.T)])
    got = j.array(j.output["state"], "state_replay_tool", want.shape)
    bad = np.flatnonzero(np.any(np.abs(got - want) > 1e-12, axis=1))
    if len(bad):
        j.fail(
            f"the tool position differs from the logged state's at frame {int(bad[0])}: write "
            f"that frame's qpos, qvel and mocap poses, then mj_forward"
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
