"""The fault lab: every fault shows its symptom on drawn scenarios, and a scripted student
walking the chain in the notebook's order finds it from the evidence alone.

The scripted student (:func:`walk_the_chain`) reads only what the lab shows a
student (the log, the trace, the evidence tools, the model's actuators); it
never reads the fault. The attacker (:func:`test_nothing_on_the_lab_names_its_fault`)
tries what a student might try instead of diagnosing.
"""

from __future__ import annotations

import io
import pickle
import re
from contextlib import redirect_stdout

import mujoco
import numpy as np
import pytest

from labkit import faults
from labkit.errors import InvalidInputError, UnknownNameError
from labkit.robot import actuator_map, orientation_error

SEEDS = (0, 5)  # two drawn scenarios per fault (gains, step, push differ)


def walk_the_chain(lab: faults.FaultLab, r: faults.Result) -> str:
    """The notebook's debugging order, as code: the first stage whose evidence is wrong."""
    log, tr, sc = r.log, r.trace, lab.scenario
    # 0. Is the evidence evidence? (chain 4: the trace against FK of the log; the replay)
    lag = lab.trace_lag(r)
    if lag is None:
        return "log_views"
    if lag > 0:
        return "stale_state"
    if not lab.replay_departure(r).exact:
        return "unlogged_clamp"
    # 1. What do the actuators do with ctrl? (question 1)  2. How often does ctrl change? (4)
    if any(a.kind.value != "torque" for a in actuator_map(lab.model)):
        return "torque_to_position"
    if lab.control_updates(r) < 0.5 / lab.model.opt.timestep:
        return "low_rate"
    # Chain 1 from its input end: target, error, Jacobian, dynamics, integration.
    rows = lab.control_rows(r)  # the log row of each control step
    mid = lab.model.body_mocapid[lab.model.body(faults.TARGET).id]
    if not np.allclose(tr["target_pos"], log.mocap_pos[rows, mid], atol=1e-9):
        return "wrong_frame"
    _, quat = lab.tool_poses(log)
    goal = log.mocap_quat[rows, mid]
    rot = np.array([orientation_error(q, g) for q, g in zip(quat[rows], goal, strict=True)])
    if not np.allclose(tr["error"][:, 3:], rot, atol=1e-9):
        return "euler_error"
    if np.median(lab.jacobian_check(r)) > 0.1:
        return "wrong_site"
    split = lab.torque_split(r)
    if not np.allclose(split["feedforward"], split["bias"], rtol=0.05, atol=0.05):
        return "gravity_twice"
    c = lab.contact(r)
    settled = (c["time"] > sc.t_push - 0.3) & (c["time"] < sc.t_push)
    if c["force"][settled].std() > 3 * abs(c["force"][settled].mean()):
        return "stiff_contact"
    # Chain 3: is the disturbance what the log says it was?
    if lab.push_windows(r)["outside"] > 1.0:
        return "push_not_cleared"
    return "none"


@pytest.fixture(scope="module")
def runs():
    """One episode per fault and seed (and the correct controller on the same scenarios)."""
    out = {}
    for seed in SEEDS:
        for name in ["none", *faults.names()]:
            lab = faults.FaultLab(name, seed)
            out[name, seed] = (lab, lab.run())
    return out


def _quiet(fn, *args):
    with redirect_stdout(io.StringIO()) as buf:
        value = fn(*args)
    return value, buf.getvalue()


# --------------------------------------------------------------------------
# the scenario is drawn


def test_scenarios_are_drawn_within_their_ranges():
    seen = [faults.FaultLab("none", s).scenario for s in range(6)]
    assert len({sc.kp for sc in seen}) == 6 and len({sc.push for sc in seen}) == 6
    for sc in seen:
        lo, hi = faults.RANGES["gain"]
        assert faults.KP * lo <= sc.kp <= faults.KP * hi
        assert faults.RANGES["t_push"][0] <= sc.t_push <= faults.RANGES["t_push"][1]
        lo, hi = faults.RANGES["push"]
        assert lo <= np.linalg.norm(sc.push) <= hi and sc.push[2] == 0
        assert faults.RANGES["step_z"][0] <= -sc.step[2] <= faults.RANGES["step_z"][1]
    # the same seed draws the same scenario; a mystery draws from another stream
    assert faults.FaultLab("none", 3).scenario == seen[3]
    assert faults.mystery(3).scenario != seen[3]


# --------------------------------------------------------------------------
# the correct controller


@pytest.mark.parametrize("seed", SEEDS)
def test_correct_controller_tracks_presses_and_recovers(runs, seed):
    lab, r = runs["none", seed]
    sc, m = lab.scenario, r.metrics
    # the stepped target is press below the plate: the fingers rest on it, press short of it
    assert m["error_before_push"] == pytest.approx(sc.press, abs=0.004)
    assert m["final_error"] == pytest.approx(sc.press, abs=0.004)  # regained after the push
    assert m["peak_error"] > 0.9 * np.linalg.norm(sc.step)  # the step is in the episode
    assert m["final_angle_error"] < 0.01 and m["saturation"] < 0.01
    c = lab.contact(r)
    settled = (c["time"] > sc.t_push - 0.3) & (c["time"] < sc.t_push)
    assert c["contacts"][settled].min() >= 1  # the fingers touch the plate throughout
    # and press with about K * press (less what friction and posture take)
    assert c["force"][settled].mean() == pytest.approx(sc.kp * sc.press, rel=0.35)
    # the push is in the log during its window only
    t, x = r.log.time, r.log.xfrc_applied[:, lab.model.body("hand").id, :3]
    during = (t >= sc.t_push - 1e-6) & (t < sc.t_push + faults.PUSH_S - 1e-6)
    assert np.allclose(x[during], sc.push)
    assert m["force_after_push"] == 0.0
    assert lab.replay_departure(r).exact
    assert lab.trace_lag(r) == 0
    assert np.median(lab.jacobian_check(r)) < 0.05
    assert lab.control_updates(r) == pytest.approx(1 / lab.model.opt.timestep, rel=0.05)


def test_reference_is_the_correct_controller_on_the_same_scenario():
    """``lab.reference()``: what working looks like on the mystery's own drawn scenario."""
    lab = faults.mystery(7)
    r = lab.reference()
    assert isinstance(r, faults.Result)
    m, sc = r.metrics, lab.scenario
    assert m["final_error"] == pytest.approx(sc.press, abs=0.004)
    assert m["force_after_push"] == 0.0 and lab.replay_departure(r).exact
    assert lab.trace_lag(r) == 0


# --------------------------------------------------------------------------
# each fault's symptom, measured against the correct run on the same scenario


@pytest.mark.parametrize("seed", SEEDS)
def test_symptoms(runs, seed):
    ref_lab, ref = runs["none", seed]
    base = ref.metrics
    sc = ref_lab.scenario

    _, r = runs["wrong_frame", seed]  # calm, far away, the controller content
    assert r.metrics["final_error"] > 0.3
    assert np.linalg.norm(r.trace["error"][-1][:3]) < 0.03
    true = r.log.mocap_pos[-1, 0]
    assert np.allclose(r.trace["target_pos"][-1], [-true[1], true[0], true[2]])

    _, r = runs["euler_error", seed]  # the wrist twists the long way
    assert r.metrics["final_angle_error"] > 0.5
    assert r.metrics["saturation"] > 0.1
    assert np.abs(r.trace["error"][:, 3:]).max() > 5.0  # a jump of about 2 pi

    lab, r = runs["wrong_site", seed]  # the tool does not converge
    assert r.metrics["final_error"] > 0.1
    assert np.median(lab.jacobian_check(r)) > 0.2

    lab, r = runs["gravity_twice", seed]  # the tool floats above the plate
    assert r.metrics["error_before_push"] > sc.press + 0.03
    pos, _ = lab.tool_poses(r.log)
    assert pos[-1, 2] > r.log.mocap_pos[-1, 0, 2] + 0.03  # above the target, not beside it
    split = lab.torque_split(r)
    assert np.allclose(split["feedforward"], 2 * split["bias"], rtol=1e-3, atol=1e-3)
    assert lab.contact(r)["contacts"][r.log.time > sc.t_step + 0.3].max() == 0

    lab, r = runs["torque_to_position", seed]
    assert r.metrics["saturation"] > 0.1
    m = lab.model
    q = r.log.qpos[:, lab.arm.qpos_adr]
    demand = np.abs(m.actuator_gainprm[:, 0] * (r.log.ctrl - q))
    assert (demand > m.actuator_forcerange[:, 1]).mean() > 0.5  # servos at their limit

    lab, r = runs["stiff_contact", seed]  # the fingers chatter on the plate
    c, c0 = lab.contact(r), ref_lab.contact(ref)
    settled = (c["time"] > sc.t_push - 0.3) & (c["time"] < sc.t_push)
    assert c["force"][settled].std() > 10 * c0["force"][settled].std()
    assert lab.model.geom_solref[lab.model.geom(faults.PLATE).id][0] < 0  # a direct stiffness

    lab, r = runs["stale_state", seed]  # chain 2: the same gains, a stale state: unstable
    assert r.metrics["speed_end"] > 10 * base["speed_end"]
    assert r.metrics["saturation"] > 0.05
    assert lab.trace_lag(r) == faults.STALE_STEPS
    assert lab.control_updates(r) > 400  # ctrl changes every step (not a rate fault)

    lab, r = runs["low_rate", seed]
    assert r.metrics["speed_end"] > 10 * base["speed_end"]
    assert lab.control_updates(r) <= 1 / faults.LOW_RATE_DT + 1

    lab, r = runs["push_not_cleared", seed]
    f = np.linalg.norm(sc.push)
    assert r.metrics["force_after_push"] == pytest.approx(f)
    w = lab.push_windows(r)
    assert [e[1] for e in w["events"]] == [faults.PUSH_S]  # the log says: a 0.1 s push
    assert w["outside"] == pytest.approx(f)  # the force says otherwise
    assert r.metrics["final_error"] > base["final_error"] + 0.5 * f / sc.kp

    lab, r = runs["unlogged_clamp", seed]
    rp = lab.replay_departure(r)
    assert not rp.exact and sc.t_step <= rp.first_time < sc.t_push
    speed = np.abs(r.log.qvel[:, lab.arm.dof_adr]).max(axis=1)
    assert speed[rp.first_step] == pytest.approx(faults.SPEED_LIMIT)  # where the clamp bit
    assert abs(r.metrics["final_error"] - base["final_error"]) < 0.005  # nothing else shows

    lab, r = runs["log_views", seed]
    assert np.ptp(r.trace["tool_pos"], axis=0).max() == 0.0
    assert np.array_equal(r.log.qpos, ref.log.qpos)  # the control itself is the correct one


# --------------------------------------------------------------------------
# diagnosis from evidence


@pytest.mark.parametrize("seed", SEEDS)
def test_scripted_student_finds_every_fault(runs, seed):
    found = {name: walk_the_chain(*runs[name, seed]) for name in ["none", *faults.names()]}
    assert found == {name: name for name in found}


def test_mysteries_are_diagnosed_first_try_and_check_counts():
    drawn = []
    for seed in (1, 2, 4):
        lab = faults.mystery(seed)
        guess = walk_the_chain(lab, lab.run())
        right, said = _quiet(lab.check, guess)
        assert right and lab.attempts == 1 and lab.solved_at == 1
        assert "attempt 1" in said
        drawn.append(guess)
    assert len(set(drawn)) > 2  # different seeds hide different faults
    # guessing: every wrong name costs an attempt, and the count is reported
    lab = faults.mystery(1)
    truth = drawn[0]
    wrong = next(n for n in faults.names() if n != truth)
    assert not _quiet(lab.check, wrong)[0]
    right, said = _quiet(lab.check, truth)
    assert right and lab.attempts == 2 and lab.solved_at == 2 and "attempt 2" in said
    with pytest.raises(UnknownNameError):
        lab.check("gremlins")
    assert lab.attempts == 2  # a typo is not a guess


def test_nothing_on_the_lab_names_its_fault():
    """A scripted attacker: repr, vars, __dict__, closures, pickling and the seed."""
    bad = faults.names()

    def dump(obj, seen, depth=0) -> list[str]:
        if id(obj) in seen or depth > 3:
            return []
        seen.add(id(obj))
        out = [repr(obj)]
        if callable(obj) and getattr(obj, "__closure__", None):
            for cell in obj.__closure__:
                out += dump(cell.cell_contents, seen, depth + 1)
        for name in getattr(type(obj), "__slots__", ()):
            out += [name] + dump(getattr(obj, name, None), seen, depth + 1)
        d = getattr(obj, "__dict__", None)
        if isinstance(d, dict):
            for k, v in d.items():
                out += [k] + dump(v, seen, depth + 1)
        if isinstance(obj, dict):
            for k, v in obj.items():
                out += [repr(k)] + dump(v, seen, depth + 1)
        return out

    for seed in range(8):
        lab = faults.mystery(seed)
        text = "\n".join(dump(lab, set()) + dump(lab.session.stepper.policy, set()))
        assert not [n for n in bad if re.search(rf"\b{n}\b", text)]
        assert not any(
            isinstance(v, bytes | str) and len(v) in (16, 32, 64) for v in vars(lab).values()
        )  # no salt, no digest
        for obj in (lab, lab.session.stepper.policy):
            with pytest.raises(TypeError, match="cannot be pickled"):
                pickle.dumps(obj)
        # the same seed through the public API draws another scenario: nothing to match
        assert all(faults.FaultLab(n, seed).scenario != lab.scenario for n in ("none", *bad))
    lab = faults.mystery(0)
    r = lab.run()
    for name in ["none", *bad]:  # so no named lab's metrics match the mystery's row by row
        other = faults.FaultLab(name, 0).run()
        assert all(r.metrics[k] != other.metrics[k] for k in r.metrics if r.metrics[k] != 0)
    # every lab's controller has the same parameters (only their values differ)
    slots = faults.StageController.__slots__
    kinds = {
        name: sorted(
            (k, type(getattr(faults.FaultLab(name).session.stepper.policy, k))) for k in slots
        )
        for name in ("none", *bad)
    }
    assert len({tuple(v) for v in kinds.values()}) == 1


def test_watch_draws_tool_and_target_frames(runs):
    lab, r = runs["none", SEEDS[0]]
    viewer = lab.watch(r)
    try:
        ids = list(viewer.site_frames.ids)
        assert ids == [lab.model.site(faults.SITE).id, lab.model.site(faults.TARGET).id]
    finally:
        viewer.stop()
        viewer.session.stop()


# --------------------------------------------------------------------------
# bad input and helpers


def test_bad_input():
    with pytest.raises(UnknownNameError, match="choose one of"):
        faults.FaultLab("gremlins")
    with pytest.raises(InvalidInputError, match="mystery"):
        faults.FaultLab(None)
    with pytest.raises(InvalidInputError, match="seed"):
        faults.mystery(-1)
    lab = faults.FaultLab("none")
    with pytest.raises(UnknownNameError):
        lab.check("gremlins")
    with pytest.raises(InvalidInputError, match="duration"):
        lab.run(0.5)


def test_euler_helper_matches_mujoco():
    """euler_xyz inverts mju_euler2Quat for the x-y-z sequence (MuJoCo's 'xyz')."""
    rng = np.random.default_rng(0)
    for _ in range(20):
        e = rng.uniform([-3, -1.5, -3], [3, 1.5, 3])
        q = np.empty(4)
        mujoco.mju_euler2Quat(q, e, "XYZ")
        assert np.allclose(faults.euler_xyz(q), e, atol=1e-9)
