"""The quadruped: model against the published Go2 figures, standing, pushes, metrics, lab.

Push levels (sideways, +y, on the trunk's centre of mass, for the chapter's
0.15 s pulse, with the lab's default controller: kp 60, kd 1.5, gravity
compensation and the base layer on):

* moderate: 100 N (15 N s, 1 m/s for the 15 kg robot): recovers in ~0.8 s;
* hard: 400 N (60 N s): falls (rolls over).

Measured boundaries: with the base layer it recovers from 200 N (30 N s) and
falls at 250 N (37.5 N s); without it, it recovers from 100 N and falls at
133 N (20 N s). :func:`test_base_layer_turns_a_fall_into_a_recovery` pushes
150 N between the two.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from labkit import labs, models
from labkit.cli import main
from labkit.controllers.stance import QUADRUPED_FEET, Legs, StanceParams, stance_control
from labkit.errors import ActuatorError, InvalidInputError
from labkit.fast import pick
from labkit.log import EpisodeLog, control_replay, load_log
from labkit.log.quadruped_metrics import (
    fallen,
    overshoot,
    push_recovery,
    roll_pitch,
    tilt,
)
from labkit.robot import ActuatorKind, actuator_map


def base_pose(qpos: np.ndarray, base_qpos: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """The free joint's position (T, 3) and quaternion (T, 4) from logged ``qpos`` (T, nq)."""
    q = np.asarray(qpos, dtype=float)
    if q.ndim != 2 or q.shape[1] < base_qpos + 7:
        raise InvalidInputError(
            f"qpos of shape {q.shape} holds no free joint at qpos[{base_qpos}:{base_qpos + 7}]"
        )
    return q[:, base_qpos : base_qpos + 3], q[:, base_qpos + 3 : base_qpos + 7]


def log_push_recovery(log, *, base_qpos: int = 0, **bounds: float):
    """:func:`push_recovery` for every push of an :class:`~labkit.log.EpisodeLog` (a test reader).

    Height, tilt and roll come from the logged ``qpos`` (the free joint at
    ``qpos[base_qpos:base_qpos + 7]``); body and foot contact from the
    per-step quantities ``q_body_contact`` and ``q_feet_contact`` when the
    log has them (the ``quadruped-push`` lab logs both). ``bounds`` are
    passed on (``min_height``, ``max_tilt``, ``min_feet``, ``height_tol``,
    ``tilt_tol``).
    """
    t = log.clock
    pos, quat = base_pose(log.qpos, base_qpos)
    a = tilt(quat)
    roll = roll_pitch(quat)[:, 0]
    q = log.quantities()
    times = [log.event_clock(ev) for ev in log.events_of("push")]
    times = [pt for pt in times if t.size and pt <= t[-1]]
    out = []
    for k, pt in enumerate(times):
        nxt = times[k + 1] if k + 1 < len(times) else None
        out.append(
            push_recovery(
                t,
                pos[:, 2],
                a,
                pt,
                body_contact=q.get("body_contact"),
                feet_contact=q.get("feet_contact"),
                roll=roll,
                until=nxt,
                **bounds,
            )
        )
    return out


# Unitree's go2_description (unitree_ros): link masses (kg), lengths (m), limits.
GO2_MASS = {"trunk": 6.921, "hip": 0.678, "thigh": 1.152, "calf": 0.154, "foot": 0.04}
GO2_LINK = 0.213
GO2_TORQUE = {"hip": 23.7, "thigh": 23.7, "calf": 35.55}
GO2_PRODUCT_MASS = 15.0  # Unitree's product page: "about 15 kg" with the battery

MODERATE_PUSH = 100.0  # N
HARD_PUSH = 400.0  # N
PULSE = 0.15  # s
PUSH_AT = 0.5  # s of standing before the push


@pytest.fixture(autouse=True)
def _close_labs():
    yield
    labs.stop_all()


def _home(model: mujoco.MjModel) -> mujoco.MjData:
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    mujoco.mj_forward(model, data)
    return data


# ----------------------------------------------------------------------- model


def test_model_matches_the_published_go2_figures():
    model = models.load("quadruped")
    assert model.nu == 12 and model.njnt == 13  # 12 leg joints + the free joint
    assert model.jnt_type[0] == mujoco.mjtJoint.mjJNT_FREE
    acts = actuator_map(model)
    assert all(a.kind is ActuatorKind.TORQUE and a.joint_space for a in acts)
    assert sorted(a.joint for a in acts) == sorted(model.joint(j).name for j in range(1, 13))
    for a in acts:
        limit = GO2_TORQUE[a.joint.split("_")[1]]
        assert a.ctrl_range == (-limit, limit)
    per_leg = sum(GO2_MASS[k] for k in ("hip", "thigh", "calf", "foot"))
    total = float(model.body_mass.sum())
    assert total == pytest.approx(GO2_MASS["trunk"] + 4 * per_leg, abs=1e-9)
    assert abs(total - GO2_PRODUCT_MASS) / GO2_PRODUCT_MASS < 0.02
    assert model.body("trunk").mass[0] == pytest.approx(GO2_MASS["trunk"])
    for leg in ("FL", "FR", "RL", "RR"):
        assert model.joint(f"{leg}_hip").range == pytest.approx([-1.0472, 1.0472])
        assert model.joint(f"{leg}_calf").range == pytest.approx([-2.7227, -0.83776])
    assert model.joint("FL_thigh").range == pytest.approx([-1.5708, 3.4907])
    assert model.joint("RR_thigh").range == pytest.approx([-0.5236, 4.5379])


def test_home_pose_puts_each_foot_under_its_thigh_joint():
    model = models.load("quadruped_scene")
    data = _home(model)
    q = 0.9  # the keyframe's thigh angle; the knee is -2 q
    for leg in ("FL", "FR", "RL", "RR"):
        hip = data.xpos[model.body(f"{leg}_thigh").id]
        foot = data.xpos[model.body(f"{leg}_foot").id]
        # Closed form: two 0.213 m links at +-q from the vertical.
        assert foot - hip == pytest.approx([0.0, 0.0, -2 * GO2_LINK * math.cos(q)], abs=1e-9)


def test_legs_need_a_free_joint():
    with pytest.raises(ActuatorError, match="free joint"):
        Legs(models.load("panda"))


# ------------------------------------------------------------------ controller


def test_bias_compensation_carries_the_weight_through_the_feet():
    model = models.load("quadruped_scene")
    legs = Legs(model)
    data = _home(model)
    res = stance_control(legs, data, legs.arm.q(data), StanceParams(base_layer=False))
    weight = float(model.body_mass.sum()) * -model.opt.gravity[2]
    assert res.foot_forces.sum(axis=0) == pytest.approx([0.0, 0.0, weight], abs=1e-6)
    # Sitting still in the home pose the PD error is zero: the command is the
    # leg bias minus what the planned foot forces do at the legs.
    jac = legs.foot_jacobian(data)
    h = data.qfrc_bias[legs.arm.dof_adr]
    expect = h - jac[:, legs.arm.dof_adr].T @ res.foot_forces.ravel()
    assert res.command == pytest.approx(expect, abs=1e-9)
    with pytest.raises(InvalidInputError):
        stance_control(legs, data, np.full(12, np.nan))
    # Kinematics never computed: every foot sits at the origin, a clear error.
    with pytest.raises(InvalidInputError, match="mj_forward"):
        stance_control(legs, mujoco.MjData(model), legs.arm.q(data))


def test_base_layer_pushes_the_trunk_back_level_and_to_height():
    from labkit.controllers.stance import base_wrench

    model = models.load("quadruped_scene")
    legs = Legs(model)
    data = _home(model)
    p = StanceParams(height=0.3, attitude_damping=0.0, height_damping=0.0)
    for axis, k in (("x", 3), ("y", 4)):
        for angle in (0.2, -0.1):
            data.qpos[3:7] = _quat_about(axis, np.array([angle]))[0]
            data.qpos[2] = 0.28
            mujoco.mj_forward(model, data)
            w = base_wrench(legs, data, p)
            # A spring on the tilt: torque -K angle about the tilted axis (trunk frame).
            assert w[k] == pytest.approx(-p.attitude_stiffness * angle)
            assert w[2] == pytest.approx(p.height_stiffness * 0.02)


def _stand(params: StanceParams, seconds: float) -> dict[str, np.ndarray]:
    model = models.load("quadruped_scene")
    legs = Legs(model)
    data = _home(model)
    home = legs.arm.q(data)
    rows = []
    for _ in range(round(seconds / model.opt.timestep)):
        res = stance_control(legs, data, home, params)
        legs.arm.apply(data, res.command, res.kind)
        mujoco.mj_step(model, data)
        feet, body = legs.ground_contacts(data)
        rows.append((legs.height(data), legs.up_in_trunk(data)[2], feet, body))
    h, cz, feet, body = map(np.array, zip(*rows, strict=True))
    return {"height": h, "tilt": np.arccos(np.clip(cz, -1, 1)), "feet": feet, "body": body}


def test_stands_for_ten_seconds():
    """10 s of real simulation (not shortened in fast mode): height band, level, four feet."""
    run = _stand(StanceParams(), 10.0)
    assert run["height"].min() > 0.27 and run["height"].max() < 0.30
    assert np.degrees(run["tilt"]).max() < 1.0
    assert run["feet"].min() == 4 and not run["body"].any()
    # Settled: the last second moves less than a millimetre.
    assert np.ptp(run["height"][-500:]) < 1e-3


def test_gravity_compensation_removes_the_pd_sag():
    seconds = pick(full=2.0, fast=1.0)
    with_ff = _stand(StanceParams(base_layer=False), seconds)["height"][-1]
    without = _stand(StanceParams(base_layer=False, bias_compensation=False), seconds)
    # Without the feed-forward the joint springs alone carry ~150 N: the trunk sinks.
    assert without["height"][-1] < with_ff - 0.01


# ----------------------------------------------------------------------- pushes


def _pushed(force: float, *, base_layer: bool = True, after: float | None = None):
    lab = labs.open("quadruped-push", serve=False, log=True)
    s = lab.session
    s.set_param("base_layer", base_layer)
    lab.run(PUSH_AT)
    s.push("trunk", magnitude=force, direction=(0.0, 1.0, 0.0), duration=PULSE)
    lab.run(after if after is not None else pick(full=3.0, fast=2.0))
    log = s.episode()
    lab.stop()
    (result,) = log_push_recovery(log)
    return result, log


def test_recovers_from_a_moderate_side_push():
    r, log = _pushed(MODERATE_PUSH)
    assert r.success and np.isnan(r.fell_at)
    assert r.push_time == pytest.approx(PUSH_AT, abs=0.003)
    assert 0.2 < r.recovery_time < 1.5
    assert math.radians(1.0) < r.peak_tilt < math.radians(10)
    q = log.quantities()
    # The uphill feet may unload for a moment; all four stand again at the end.
    assert not q["body_contact"].any() and q["feet_contact"][-200:].min() == 4


def test_falls_from_a_hard_side_push():
    r, log = _pushed(HARD_PUSH)
    assert not r.success and r.recovery_time == math.inf
    assert PUSH_AT < r.fell_at < PUSH_AT + 1.0
    assert r.peak_tilt > math.radians(45) or log.quantities()["body_contact"].any()


def test_base_layer_turns_a_fall_into_a_recovery():
    with_layer, _ = _pushed(150.0, base_layer=True)
    without, _ = _pushed(150.0, base_layer=False)
    assert with_layer.success and not without.success


# --------------------------------------------------------------------- metrics


def _quat_about(axis: str, angle: np.ndarray) -> np.ndarray:
    k = "xyz".index(axis) + 1
    q = np.zeros((len(angle), 4))
    q[:, 0] = np.cos(angle / 2)
    q[:, k] = np.sin(angle / 2)
    return q


def test_tilt_and_roll_pitch_of_known_rotations():
    a = np.array([0.0, 0.1, 0.5, 1.0, 3.0])
    for axis in "xy":
        assert tilt(_quat_about(axis, a)) == pytest.approx(a)
    assert tilt(_quat_about("z", a)) == pytest.approx(np.zeros(5), abs=1e-12)
    assert tilt(2.0 * _quat_about("x", a)) == pytest.approx(a)  # scale does not matter
    # ZYX: q = qz(yaw) qy(pitch) qx(roll), composed with MuJoCo's quaternion product.
    roll, pitch, yaw = 0.3, -0.2, 1.1
    q1, q = np.empty(4), np.empty(4)
    qz = _quat_about("z", np.array([yaw]))[0]
    qy = _quat_about("y", np.array([pitch]))[0]
    qx = _quat_about("x", np.array([roll]))[0]
    mujoco.mju_mulQuat(q1, qz, qy)
    mujoco.mju_mulQuat(q, q1, qx)
    assert roll_pitch(q[None])[0] == pytest.approx([roll, pitch])
    # Tilt of that rotation: the body z axis' world z is cos(roll) cos(pitch).
    assert tilt(q[None])[0] == pytest.approx(math.acos(math.cos(roll) * math.cos(pitch)))
    with pytest.raises(InvalidInputError):
        tilt(np.zeros((3, 3)))
    with pytest.raises(InvalidInputError):
        base_pose(np.zeros((4, 5)))


def test_fallen_by_height_tilt_or_body_contact():
    h = np.array([0.28, 0.14, 0.28, 0.28])
    a = np.array([0.0, 0.0, math.radians(50), 0.0])
    c = np.array([0, 0, 0, 1])
    assert fallen(h, a).tolist() == [False, True, True, False]
    assert fallen(h, a, c).tolist() == [False, True, True, True]
    assert fallen(h, a, min_height=0.1, max_tilt=math.radians(60)).tolist() == [False] * 4
    with pytest.raises(InvalidInputError):
        fallen(h, a[:3])


def _synthetic(T: int = 300, dt: float = 0.01):
    """Standing at 0.28 m, pushed at 1.0 s: tilt rises to 0.1 rad and decays."""
    t = np.arange(T) * dt
    s = np.clip(t - 1.0, 0.0, None)
    a = np.where(t < 1.0, 0.0, 0.1 * (s / 0.1) * np.exp(1 - s / 0.1))  # peak 0.1 at 1.1 s
    h = 0.28 - 0.2 * a  # the trunk sinks as it tilts: 0.02 m at the peak
    return t, h, a


def test_push_recovery_on_a_hand_built_response():
    t, h, a = _synthetic()
    r = push_recovery(t, h, a, 1.0, height_tol=0.005, tilt_tol=0.01)
    assert r.success and math.isnan(r.fell_at)
    assert r.peak_tilt == pytest.approx(0.1) and r.peak_height_drop == pytest.approx(0.02)
    # Recovered when a <= 0.01 (h then within 0.002 < 0.005): (s/0.1) e^(1 - s/0.1) = 0.1,
    # i.e. x e^-x = 0.1 / e with x = s / 0.1, on the falling side.
    inside = (t > 1.1) & (a <= 0.01)
    expect = t[np.argmax(inside)] - 1.0
    assert r.recovery_time == pytest.approx(expect)
    x = expect / 0.1
    assert x * math.exp(1 - x) <= 0.1 < (x - 0.1) * math.exp(1 - (x - 0.1))
    # A narrower band takes longer; the band around 0 is never entered before the push.
    slower = push_recovery(t, h, a, 1.0, height_tol=0.005, tilt_tol=0.002)
    assert slower.recovery_time > r.recovery_time


def test_push_recovery_failures():
    t, h, a = _synthetic()
    # Tilt beyond the bound: fallen at the first such sample.
    big = 6.0 * a  # peak 0.6 rad
    r = push_recovery(t, h, big, 1.0, max_tilt=0.5)
    assert not r.success and r.recovery_time == math.inf
    assert r.fell_at == pytest.approx(t[np.argmax(big > 0.5)])
    # A body contact after the push is a fall; one before it is not this push's.
    c = np.zeros(len(t))
    c[50] = 1
    assert push_recovery(t, h, a, 1.0, body_contact=c, tilt_tol=0.01).success
    c[150] = 1
    assert push_recovery(t, h, a, 1.0, body_contact=c).fell_at == pytest.approx(1.5)
    # Ending on two feet is not standing.
    feet = np.full(len(t), 4)
    feet[-1] = 2
    assert not push_recovery(t, h, a, 1.0, feet_contact=feet).success
    assert push_recovery(t, h, a, 1.0, feet_contact=feet, min_feet=2).success
    with pytest.raises(InvalidInputError, match="no sample"):
        push_recovery(t, h, a, 10.0)
    with pytest.raises(InvalidInputError):
        push_recovery(t, h[:-1], a, 1.0)


def test_overshoot_of_a_damped_swing():
    t = np.arange(0, 3, 0.001)
    s = np.clip(t - 0.5, 0, None)
    # Damped sine: first peak of sin near s = T/4, the swing back after half a period
    # is smaller by exp(-zeta*pi/sqrt(1-zeta^2)) = the log-decrement ratio.
    w, sigma = 2 * math.pi * 2.0, 2.0
    x = np.where(t < 0.5, 0.0, np.exp(-sigma * s) * np.sin(w * s))
    ratio = overshoot(t, x, 0.5)
    assert ratio == pytest.approx(math.exp(-sigma * math.pi / w), rel=1e-3)
    assert overshoot(t, -x, 0.5) == pytest.approx(ratio)
    assert overshoot(t, np.where(t < 0.5, 0.0, s * np.exp(-s)), 0.5) == 0.0
    assert math.isnan(overshoot(t, np.zeros_like(t), 0.5))


def test_log_push_recovery_reads_an_episode_log():
    t, h, a = _synthetic()
    T = len(t)
    qpos = np.zeros((T, 7))
    qpos[:, 2] = h
    qpos[:, 3:7] = _quat_about("x", a)  # a pure roll of a
    arrays = {
        "time": t,
        "qpos": qpos,
        "qvel": np.zeros((T, 6)),
        "ctrl": np.zeros((T, 0)),
        "qfrc_applied": np.zeros((T, 6)),
        "mocap_pos": np.zeros((T, 0, 3)),
        "mocap_quat": np.zeros((T, 0, 4)),
        "q_body_contact": np.zeros(T),
        "q_feet_contact": np.full(T, 4.0),
    }
    events = [
        {"time": 1.0, "row": 100, "kind": "push", "name": "trunk"},
        {"time": 2.5, "row": 250, "kind": "push", "name": "trunk"},
        {"time": 5.0, "row": T, "kind": "push", "name": "trunk"},  # after the last step
    ]
    log = EpisodeLog(arrays, events, {"timestep": 0.01, "nbody": 2})
    first, second = log_push_recovery(log, tilt_tol=0.01)
    direct = push_recovery(t, h, a, 1.0, roll=a, until=2.5, tilt_tol=0.01)
    got, want = first.as_dict(), direct.as_dict()
    assert math.isnan(got.pop("fell_at")) and math.isnan(want.pop("fell_at"))
    assert got == pytest.approx(want)
    assert first.success and first.roll_overshoot == 0.0
    assert second.push_time == pytest.approx(2.5) and second.peak_tilt < first.peak_tilt
    arrays["q_body_contact"][120] = 1.0
    assert not log_push_recovery(log)[0].success


# -------------------------------------------------------------------------- lab


def test_lab_headless_cli_writes_a_log_whose_control_replay_is_exact(tmp_path, capsys):
    path = tmp_path / "x.npz"
    rc = main(["lab", "quadruped-push", "--headless", "--duration", "2", "--log", str(path)])
    assert rc == 0, capsys.readouterr().err
    log = load_log(path)
    assert log.meta["lab"] == "quadruped-push" and log.meta["model"] == "quadruped_scene"
    assert log.time[-1] == pytest.approx(2.0, abs=0.003)
    q = log.quantities()
    for key in ("height", "tilt_deg", "roll_deg", "body_contact", "feet_contact", "tau_max"):
        assert key in q
    assert q["feet_contact"].min() == 4 and q["tau_max"].max() <= 35.55
    assert control_replay(log).exact


def test_push_sliders_set_the_push_and_its_log_replays_exactly():
    lab = labs.open("quadruped-push", serve=False, log=True)
    s = lab.session
    s.set_param("push_force", 250.0)
    s.set_param("push_duration", 0.05)
    lab.run(0.1)
    assert lab.spec.view.push["magnitude"] == 250.0 and lab.spec.view.push["duration"] == 0.05
    push = dict(lab.spec.view.push)
    s.push(push.pop("body"), **push)
    lab.run(pick(full=1.0, fast=0.4))
    log = s.episode()
    (ev,) = log.events_of("push")
    assert ev["value"]["force"] == pytest.approx([0.0, 250.0, 0.0])
    assert ev["value"]["duration"] == 0.05
    assert control_replay(log).exact


def test_feet_constant_names_the_models_feet():
    model = models.load("quadruped_scene")
    legs = Legs(model)
    assert [model.body(b).name for b in legs.foot_ids] == list(QUADRUPED_FEET)
    data = _home(model)
    for _ in range(50):
        mujoco.mj_step(model, data)
    assert legs.ground_contacts(data)[0] == 4  # the unpowered robot lands on its feet first
