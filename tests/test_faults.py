"""The fault-injection lab: each fault shows the symptom S2.13 describes; without it, it works."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from labkit import faults
from labkit.errors import InvalidInputError, UnknownNameError


@pytest.fixture(scope="module")
def runs():
    """One episode per fault (and one without), shared by the tests below."""
    out = {}
    for name in ["none", *faults.names()]:
        lab = faults.FaultLab(name)
        out[name] = (lab, lab.run())
    return out


def test_correct_controller_tracks_and_recovers(runs):
    lab, r = runs["none"]
    m = r.metrics
    assert m["error_before_push"] < 0.01  # the step is reached (it is 0.156 m)
    assert m["final_error"] < 0.005  # and regained after the push
    assert m["final_angle_error"] < 0.01
    assert m["peak_error"] > 0.9 * np.linalg.norm(faults.STEP)  # the step is in the episode
    assert m["saturation"] < 0.01
    assert m["force_after_push"] == 0.0
    # the push happened: the log holds the push force during its window only
    t, x = r.log.time, r.log.xfrc_applied[:, lab.model.body("hand").id, :3]
    during = (t >= faults.T_PUSH) & (t < faults.T_PUSH + faults.PUSH_S - 1e-9)
    assert np.allclose(x[during], faults.PUSH)
    assert np.all(x[t > faults.T_PUSH + faults.PUSH_S + 1e-9] == 0)


def test_wrong_frame(runs):
    """The controller's own error vanishes while the true error stays large."""
    _, r = runs["wrong_frame"]
    assert r.metrics["final_error"] > 0.3
    assert np.linalg.norm(r.trace["error"][-1][:3]) < 0.02
    # what the controller used as target is the true one turned 90 degrees about z
    mid = 0
    true = r.log.mocap_pos[-1, mid]
    assert np.allclose(r.trace["target_pos"][-1], [-true[1], true[0], true[2]])


def test_euler_error(runs):
    _, r = runs["euler_error"]
    base = runs["none"][1].metrics
    assert r.metrics["final_angle_error"] > 0.5
    assert r.metrics["saturation"] > 10 * max(base["saturation"], 1e-3)
    # the Euler "error" jumps by about 2 pi somewhere: roll wraps at +-pi
    rot = np.abs(r.trace["error"][:, 3:])
    assert rot.max() > 5.0


def test_wrong_site(runs):
    _, r = runs["wrong_site"]
    assert r.metrics["final_error"] > 0.1


def test_torque_to_position(runs):
    lab, r = runs["torque_to_position"]
    base = runs["none"][1].metrics
    assert r.metrics["final_error"] > 10 * base["final_error"]
    assert r.metrics["saturation"] > 0.1
    # a servo reads N m as rad: its force kp (ctrl - q) sits beyond the force range
    m = lab.model
    q = r.log.qpos[:, lab.arm.qpos_adr]
    demand = np.abs(m.actuator_gainprm[:, 0] * (r.log.ctrl - q))
    assert (demand > m.actuator_forcerange[:, 1]).mean(axis=0).min() > 0.9
    # and ctrl flips between two extremes from one step to the next
    flips = (np.diff(np.sign(r.log.ctrl[:, 0])) != 0).mean()
    assert flips > 0.5


def test_stale_state(runs):
    """The controller's tool position is the previous row's true one, not the current."""
    lab, r = runs["stale_state"]
    pos, _ = lab.tool_poses(r.log)
    seen = r.trace["tool_pos"]
    assert len(seen) == r.log.T
    assert np.allclose(seen[1:], pos[:-1], atol=1e-12)
    moving = np.linalg.norm(pos[1:] - pos[:-1], axis=1) > 1e-6
    assert np.abs(seen[1:][moving] - pos[1:][moving]).max() > 1e-6
    # the correct controller sees the current row
    lab0, r0 = runs["none"]
    assert np.allclose(r0.trace["tool_pos"], lab0.tool_poses(r0.log)[0], atol=1e-12)


def test_low_rate(runs):
    _, r = runs["low_rate"]
    base = runs["none"][1].metrics
    assert r.metrics["speed_end"] > 10 * base["speed_end"]  # still oscillating at the end
    assert r.metrics["saturation"] > 0.05
    steps = np.diff(r.log.ctrl, axis=0).any(axis=1).sum()
    assert steps <= r.log.time[-1] / faults.LOW_RATE_DT + 2  # ctrl changes at 20 Hz


def test_push_not_cleared(runs):
    _, r = runs["push_not_cleared"]
    assert r.metrics["force_after_push"] == pytest.approx(np.linalg.norm(faults.PUSH))
    # the tool rests displaced by about F / K
    offset = np.linalg.norm(faults.PUSH) / faults.KP
    assert r.metrics["final_error"] == pytest.approx(offset, rel=0.2)


def test_log_views(runs):
    lab, r = runs["log_views"]
    seen = r.trace["tool_pos"]
    assert np.ptp(seen, axis=0).max() == 0.0  # every row is the same array's last value
    pos, _ = lab.tool_poses(r.log)
    assert np.ptp(pos, axis=0).max() > 0.1  # while the tool moved
    assert r.metrics["final_error"] < 0.005  # the control itself is fine


def test_no_fault_changes_more_than_its_stage(runs):
    """Faults that only touch evidence leave the physics as the correct run's."""
    q0 = runs["none"][1].log.qpos
    assert np.array_equal(runs["log_views"][1].log.qpos, q0)


def test_random_choice_is_seeded_and_check_verifies():
    a, b = faults.FaultLab(seed=3), faults.FaultLab(seed=3)
    hits = [n for n in faults.names() if a.check(n)]
    assert len(hits) == 1 and b.check(hits[0])
    assert not a.check("none")
    drawn = {next(n for n in faults.names() if faults.FaultLab(seed=s).check(n)) for s in range(12)}
    assert len(drawn) > 2  # different seeds draw different faults
    # the fault's name is not an attribute of the lab
    lab = faults.FaultLab("wrong_site")
    assert all("wrong_site" not in repr(v) for v in vars(lab).values())


def test_bad_input():
    with pytest.raises(UnknownNameError, match="choose one of"):
        faults.FaultLab("gremlins")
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
