"""Exercise 12's verdict matrix: control and state replays, right and wrong, on 20 hidden drags.

Every hidden drag starts off the keyframe with the joints moving, so a replay
that does not restore the whole initial state fails whatever is drawn.
"""

from __future__ import annotations

import numpy as np
import pytest

from tests.verdicts import HIDDEN_SEEDS, assert_verdict, correct, mistake, redefine

EX = "ex12"


def _split_step_and_kinematics(ns: dict) -> dict:
    """mj_step1 / inputs / mj_step2 (the session's order), rows as copies; mj_kinematics."""
    mujoco = ns["mujoco"]

    def control_replay_qpos(model, initial_state, ctrl, mocap_pos, mocap_quat):
        data = mujoco.MjData(model)
        mujoco.mj_resetData(model, data)
        mujoco.mj_setState(model, data, initial_state, mujoco.mjtState.mjSTATE_INTEGRATION)
        rows = []
        for u, p, q in zip(ctrl, mocap_pos, mocap_quat, strict=True):
            rows.append(data.qpos.copy())
            mujoco.mj_step1(model, data)
            data.mocap_pos[:], data.mocap_quat[:], data.ctrl[:] = p, q, u
            mujoco.mj_step2(model, data)
        return np.array(rows)

    def state_replay_tool(model, qpos, qvel, mocap_pos, mocap_quat, site):
        data = mujoco.MjData(model)
        out = []
        for q in qpos:  # the tool's position depends on qpos alone
            data.qpos[:] = q
            mujoco.mj_kinematics(model, data)
            out.append(data.site(site).xpos.copy())
        return np.array(out)

    return {"control_replay_qpos": control_replay_qpos, "state_replay_tool": state_replay_tool}


def _list_of_copies(ns: dict) -> dict:
    """Rows collected in lists (copies), the state set through its own spec constant."""
    return {
        **redefine(
            ns,
            EX,
            "ex12-control",
            ("mujoco.mjtState.mjSTATE_INTEGRATION", "int(mujoco.mjtState.mjSTATE_INTEGRATION)"),
            ("        qpos[i] = data.qpos\n", "        qpos[i] = data.qpos.copy()\n"),
        ),
        **redefine(
            ns,
            EX,
            "ex12-state",
            ("tool[i] = data.site_xpos[sid]", "tool[i] = data.site(site).xpos"),
        ),
    }


def _control_views(ns: dict) -> dict:
    """The chapter's classic bug: rows appended as views of data.qpos."""
    return redefine(
        ns,
        EX,
        "ex12-control",
        ("    qpos = np.zeros((len(ctrl), model.nq))\n", "    rows = []\n"),
        ("        qpos[i] = data.qpos\n", "        rows.append(data.qpos)\n"),
        ("    return qpos", "    return np.array(rows)"),
    )


def _state_views(ns: dict) -> dict:
    """The tool positions appended as views of data.site_xpos."""
    return redefine(
        ns,
        EX,
        "ex12-state",
        ("    tool = np.zeros((len(qpos), 3))\n", "    rows = []\n"),
        ("        tool[i] = data.site_xpos[sid]\n", "        rows.append(data.site_xpos[sid])\n"),
        ("    return tool", "    return np.array(rows)"),
    )


_SET_STATE = (
    "    mujoco.mj_setState(model, data, initial_state, mujoco.mjtState.mjSTATE_INTEGRATION)\n"
)

VARIANTS = [
    correct("split step, mj_kinematics on qpos", _split_step_and_kinematics),
    correct("copies, site(name).xpos", _list_of_copies),
    correct(
        "mj_forward state replay without velocities",
        lambda ns: redefine(ns, EX, "ex12-state", ("        data.qvel[:] = qvel[i]\n", "")),
    ),
    mistake(
        "qpos logged after the step",
        lambda ns: redefine(
            ns,
            EX,
            "ex12-control",
            ("        qpos[i] = data.qpos\n", ""),
            (
                "mujoco.mj_step(model, data)\n",
                "mujoco.mj_step(model, data)\n        qpos[i] = data.qpos\n",
            ),
        ),
        "ex12.control",
        "one step off",
    ),
    mistake(
        "starts from the keyframe",
        lambda ns: redefine(
            ns,
            EX,
            "ex12-control",
            (_SET_STATE, "    mujoco.mj_resetDataKeyframe(model, data, 0)\n"),
        ),
        "ex12.control",
        "initial state was not restored",
    ),
    mistake(
        "restores qpos only",
        lambda ns: redefine(
            ns,
            EX,
            "ex12-control",
            (_SET_STATE, "    data.qpos[:] = initial_state[1 : 1 + model.nq]\n"),
        ),
        "ex12.control",
        "only qpos",
    ),
    mistake("rows as views (control)", _control_views, "ex12.control", "views of data.qpos"),
    mistake(
        "ctrl not written",
        lambda ns: redefine(ns, EX, "ex12-control", ("        data.ctrl[:] = ctrl[i]\n", "")),
        "ex12.control",
        "departs from the log at row",
    ),
    mistake(
        "loads its own model",
        lambda ns: redefine(
            ns,
            EX,
            "ex12-control",
            (
                "    data = mujoco.MjData(model)\n",
                "    model = labkit.models.load('panda_position_scene')\n"
                "    data = mujoco.MjData(model)\n",
            ),
        ),
        "ex12.control_changed",
        "does not simulate on the model it is given",
    ),
    mistake("rows as views (state)", _state_views, "ex12.state", "views of data.site_xpos"),
    mistake(
        "state without mj_forward",
        lambda ns: redefine(ns, EX, "ex12-state", ("        mujoco.mj_forward(model, data)\n", "")),
        "ex12.state",
        "then mj_forward",
    ),
]


@pytest.mark.parametrize("variant", VARIANTS, ids=[v.name for v in VARIANTS])
def test_verdict(variant) -> None:
    assert_verdict(EX, variant)


def test_every_draw_starts_off_the_keyframe_and_moving() -> None:
    """Every joint of every hidden drag's start is away from the keyframe and moving."""
    from labkit_instructor.checks.ex12 import draw_drag

    for seed in HIDDEN_SEEDS:
        _, _, _, dq, dqd = draw_drag(np.random.default_rng(seed))["drag"]
        assert min(abs(x) for x in dq) >= 0.05 and min(abs(x) for x in dqd) >= 0.1, seed


def test_the_worked_answer_states_what_the_solution_prints() -> None:
    """Q1: bit-exact on the recorded model, departs at the first step on stiffer servos,
    the state replay unchanged."""
    import nbformat

    from tests.verdicts import notebook, solution

    ns = solution(EX)
    assert np.array_equal(ns["replayed"], ns["log"].qpos)
    assert int(np.argmax(ns["gap"] > 0)) == 1  # row 1: the state after the first step
    assert np.array_equal(ns["tool_stiffer"], ns["tool"])
    cells = nbformat.read(notebook(EX), as_version=4).cells
    answer = next(c.source for c in cells if c.id == "ex12-answer-q1")
    for words in ("reproduces every state bit for bit", "departs at the first step"):
        assert words in answer
