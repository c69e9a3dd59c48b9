"""Exercise 12, public part: state replay vs control replay (exercise 4 of S2.7) (6 points).

The grader records a drag-the-target episode of labkit's ``diffik`` lab (a
figure-eight of drawn size and speed, one mocap move every 40 ms, as a mouse
would) from a drawn start away from the keyframe (the arm's joints offset and
moving), and sends its fields to the student's two replays.

| check | points | what |
|---|---|---|
| ``ex12.control`` | 3 | the control replay reproduces the logged qpos bit-exactly |
| ``ex12.control_changed`` | 1 | servo gains +10 %: it re-simulates on the model it is given \
(= labkit's control replay when the replay on the recorded model is exact) |
| ``ex12.state`` | 2 | the state replay's tool position = labkit's, frame by frame |

The self-checks run on the public drag (``ex12.json``): the control replay against the
log's own qpos (:func:`control_problems`: views of ``MjData``, one step off), the replay
on the changed model against the worked solution's (:func:`control_changed_problems`),
and the tool positions against the worked solution's, frame by frame
(:func:`state_problems`). The grader runs the same comparisons against labkit's
:func:`labkit.log.control_replay` and :class:`labkit.log.StateReplay` on hidden drags,
and also names a replay that starts from the keyframe or restores only ``qpos``; the
recorder, those references and the rubric are in ``labkit_instructor.checks.ex12``.
"""

from __future__ import annotations

from collections.abc import Callable

import mujoco
import numpy as np

from labkit.grading.judge import Judge
from labkit.grading.probe import Student
from labkit.grading.registry import Exercise

EX = Exercise("ex12", "State replay vs control replay of a dragged-target IK run", split=True)

MODEL, SITE, GAIN = "panda_position_scene", "attachment_site", 1.1
MOVE_DT, TAIL = 0.04, 0.2


def changed_model() -> mujoco.MjModel:
    """The recorded model with stiffer position servos (gain and bias times ``GAIN``)."""
    import labkit.models

    m = labkit.models.load(MODEL)
    m.actuator_gainprm[:, 0] *= GAIN
    m.actuator_biasprm[:, 1] *= GAIN
    return m


def _arrays(fields: dict) -> dict:
    return {k: np.array(v, dtype=float) for k, v in fields.items()}


@EX.probe(timeout=240)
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


def _views(got: np.ndarray, want: np.ndarray) -> bool:
    """Every row the same (the last state), where the log's rows differ: views of MjData."""
    return bool(np.all(got == got[-1]) and not np.all(want == want[-1]))


def control_problems(
    j: Judge, qpos: np.ndarray, diagnose: Callable[[Judge, np.ndarray], None] | None = None
) -> None:
    """Fail unless control_replay_qpos re-simulates the logged ``qpos`` bit-exactly.

    ``diagnose(j, got)`` (the grader's) may fail first with the wrong start it recognises.
    """
    got = j.array(j.output["control"], "control_replay_qpos", qpos.shape)
    if np.array_equal(got, qpos):
        return
    if _views(got, qpos):
        j.fail(
            "every row holds the same state, the last one: the rows were stored as views of "
            "data.qpos, which the next steps overwrite; store a copy of each row"
        )
    if np.array_equal(got[1:], qpos[:-1]) or np.allclose(got[:-1], qpos[1:], atol=1e-12):
        j.fail("the replay is one step off: row i must hold the state before step i")
    if diagnose is not None:
        diagnose(j, got)
    bad = np.flatnonzero(np.any(got != qpos, axis=1))
    j.fail(
        f"the control replay departs from the log at row {int(bad[0])} (of {len(got)}); restore "
        f"the full initial state (mj_setState, mjSTATE_INTEGRATION), write each row's mocap "
        f"poses and ctrl, record qpos before the step, then mj_step"
    )


def _logged_qpos(j: Judge) -> np.ndarray:
    return np.asarray(j.inputs["log"]["qpos"], dtype=float)


def _control(j: Judge, expected: dict) -> None:
    """The public comparison: the public log's own qpos, bit-exactly."""
    control_problems(j, _logged_qpos(j))


EX.check(
    "control",
    3,
    replays_of,
    "control_replay_qpos re-simulates the logged qpos bit-exactly on the recorded model.",
    compare=_control,
)


def control_changed_problems(j: Judge, qpos: np.ndarray, want: Callable[[], np.ndarray]) -> None:
    """Fail unless the replay on the changed model re-simulates (it departs as ``want()`` does).

    This check is about using the model it is given: when the replay on the
    recorded model is already wrong (``ex12.control`` says how), it only
    asks that the changed model changes the replay.
    """
    what = "control_replay_qpos (changed model)"
    got = j.array(j.output["control_changed"], what, qpos.shape)
    own = np.asarray(j.output["control"], dtype=float)
    if np.array_equal(got, qpos) or (own.shape == got.shape and np.array_equal(got, own)):
        j.fail(
            "on a model with stiffer servos the replay is unchanged: it does not simulate on the "
            "model it is given (it copies states, or loads its own model)"
        )
    if own.shape == qpos.shape and np.array_equal(own, qpos):
        j.close("control_replay_qpos on the changed model", got, want(), rtol=1e-9, atol=1e-12)


def _control_changed(j: Judge, expected: dict) -> None:
    """The public comparison: the worked solution's replay on the changed model."""
    control_changed_problems(
        j, _logged_qpos(j), lambda: np.asarray(expected["control_changed"], dtype=float)
    )


EX.check(
    "control_changed",
    1,
    replays_of,
    "On a changed model the control replay re-simulates (it departs as labkit's does).",
    compare=_control_changed,
)


def state_problems(j: Judge, want: np.ndarray) -> None:
    """Fail unless state_replay_tool gives ``want``'s tool position at every frame."""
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


def _state(j: Judge, expected: dict) -> None:
    """The public comparison: the worked solution's tool positions, frame by frame."""
    state_problems(j, np.asarray(expected["state"], dtype=float))


EX.check(
    "state",
    2,
    replays_of,
    "state_replay_tool gives the tool position of every logged frame.",
    compare=_state,
)


EX.written("q1", "Why do the two replays differ when the model changes (servo gains +10 %)?")
