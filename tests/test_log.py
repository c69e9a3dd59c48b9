"""Episode logs: format, copy semantics, control/state replay, errors, CLI."""

from __future__ import annotations

import json
from pathlib import Path

import mujoco
import numpy as np
import pytest

from labkit import models
from labkit.cli import main
from labkit.errors import LogFormatError, ReplayMismatchError
from labkit.log import (
    EpisodeLog,
    StateReplay,
    compare,
    control_replay,
    episode_metrics,
    load_log,
    model_hash,
    plot_compare,
    save_log,
)
from labkit.params import ParamSet, float_param
from labkit.robot import Arm
from labkit.sim import Session


def _cartpole_episode(seed: int = 3) -> Session:
    """Seeded random policy, pushes, mocap moves, gain changes, a reset, a custom call."""
    ps = ParamSet([float_param("gain", 0.5, 0.0, 1.0)])
    rng = np.random.default_rng(seed)

    def policy(m, d):
        return np.clip(ps["gain"] * rng.normal(size=m.nu) - 0.2 * d.qpos[:1], -1, 1)

    s = Session(
        "cartpole",
        policy=policy,
        control_dt=0.02,
        params=ps,
        log=True,
        seed=seed,
        lab="test",
        quantities=lambda m, d: {"pole_err": np.array([d.qpos[1], d.qvel[1]])},
    )
    s.run_for(0.3)
    s.push("pole", (4.0, 0.0, 0.0), duration=0.05)
    s.run_for(0.2)
    s.set_mocap("goal", pos=(0.3, 0.0, 1.2))
    s.set_param("gain", 0.9)
    s.push_joint("slider", -3.0, duration=0.04)
    s.run_for(0.3)
    s.reset("hanging")
    s.run_for(0.2)

    def nudge(m, d):
        d.qpos[1] += 0.1  # a custom callable writing the state: logged as a jump

    s.call(nudge)
    s.run_for(0.2)
    return s


def _panda_episode() -> Session:
    model = models.load("panda_scene")
    arm = Arm(model, site=None)
    q_home = arm.keyframe_q("home")
    ps = ParamSet([float_param("kp", 60.0, 1.0, 1000.0, log=True)])

    def pd(m, d):
        kp = ps["kp"]
        tau = kp * (q_home - arm.q(d)) - 2.0 * np.sqrt(kp) * arm.qdot(d) + arm.bias(d)
        return arm.ctrl_for(tau, "torque", d.ctrl)

    s = Session(model, policy=pd, control_dt=0.004, params=ps, log=True, model_name="panda_scene")
    s.run_for(0.1)
    s.push("link5", (0.0, 30.0, 0.0), torque=(0, 0, 2.0), duration=0.03)
    s.set_mocap("target", pos=(0.4, 0.1, 0.5))
    s.run_for(0.1)
    s.set_param("kp", 300.0)
    s.run_for(0.1)
    return s


@pytest.fixture(scope="module")
def cartpole_log(tmp_path_factory) -> Path:
    s = _cartpole_episode()
    return s.save_log(tmp_path_factory.mktemp("logs") / "cartpole.npz")


# ---------------------------------------------------------------- format
def test_log_has_the_contract_keys_and_round_trips(cartpole_log):
    lg = load_log(cartpole_log)
    with np.load(cartpole_log) as z:
        keys = set(z.files)
    for k in ("time", "qpos", "qvel", "ctrl", "qfrc_applied", "mocap_pos", "mocap_quat"):
        assert k in keys
    assert {"xfrc_step", "xfrc_body", "xfrc_value", "events", "meta"} <= keys
    m = lg.meta
    assert m["schema_version"] == 1 and m["lab"] == "test" and m["model"] == "cartpole"
    assert m["model_hash"] == model_hash(models.load("cartpole"))
    assert m["mujoco_version"] == mujoco.__version__ and m["seed"] == 3
    assert m["params"] == {"gain": 0.5}
    T = lg.T
    assert T == 120 and lg.qpos.shape == (T, 2) and lg.mocap_pos.shape == (T, 1, 3)
    assert lg["q_pole_err"].shape == (T, 2)
    kinds = [e["kind"] for e in lg.events]
    assert kinds == ["push", "mocap", "param", "push_joint", "reset", "call"]
    assert lg.events[0]["time"] == pytest.approx(0.3)
    # Save again and reload: identical.
    again = load_log(save_log(lg, cartpole_log.with_name("again.npz")))
    for k, v in lg.arrays.items():
        assert np.array_equal(v, again.arrays[k]), k
    assert again.events == lg.events


def test_logged_rows_are_copies_not_views():
    s = Session("acrobot", policy=lambda m, d: np.array([np.cos(3 * d.time)]), log=True)
    s.run_for(0.5)
    lg = s.stepper.logger.to_log(s)
    # The chapter's bug: every frame equal to the last one. Here each row differs.
    assert np.all(np.any(np.diff(lg.qpos, axis=0) != 0, axis=1))
    assert np.all(np.any(np.diff(lg.qvel, axis=0) != 0, axis=1))
    assert not np.array_equal(lg.qpos[0], s.data.qpos)
    before = lg.qpos.copy()
    s.data.qpos[:] = 42.0
    s.run_for(0.01)
    assert np.array_equal(s.stepper.logger.to_log(s).qpos[: len(before)], before)
    assert not np.shares_memory(lg.qpos, s.data.qpos)


# ---------------------------------------------------------------- control replay
def test_control_replay_is_bit_exact_with_pushes_mocap_gains_reset_and_rng(cartpole_log):
    lg = load_log(cartpole_log)
    res = control_replay(lg)
    assert res.exact, res.message()
    assert np.array_equal(res.qpos, lg.qpos) and np.array_equal(res.qvel, lg.qvel)
    assert max(np.max(np.abs(res.qpos - lg.qpos)), np.max(np.abs(res.qvel - lg.qvel))) == 0.0
    assert all(v == 0.0 for v in res.max_diff.values())


def test_control_replay_bit_exact_on_a_7dof_arm_with_pd_gain_change():
    s = _panda_episode()
    lg = s.stepper.logger.to_log(s)
    assert lg.events_of("param")[0]["value"] == 300.0
    res = control_replay(lg)
    assert res.exact, res.message()
    assert np.array_equal(res.qpos, lg.qpos) and np.array_equal(res.qvel, lg.qvel)


def test_control_replay_bit_exact_with_rk4():
    s = Session("acrobot", policy=lambda m, d: np.array([np.cos(7 * d.time)]), log=True)
    assert not s.stepper.split_step
    s.run_for(0.2)
    s.push("lower_arm" if "lower_arm" in _bodies(s.model) else _bodies(s.model)[-2], (1, 0, 0))
    s.run_for(0.2)
    res = control_replay(s.stepper.logger.to_log(s))
    assert res.exact, res.message()


def _bodies(model) -> list[str]:
    return [model.body(i).name for i in range(model.nbody)]


def test_control_replay_bit_exact_with_a_seeded_sampling_planner():
    mpc = pytest.importorskip("labkit.mpc.agent")
    try:
        agent = mpc.Agent("cartpole-swingup", "sampling", nthread=1, seed=5, n_samples=8)
    except Exception as exc:  # the planner's settings may differ
        pytest.skip(f"sampling agent unavailable: {exc}")
    s = Session(
        agent.model,
        policy=agent.action,
        slow=lambda m, d: agent.plan(m, d),
        slow_dt=0.02,
        log=True,
        model_name="cartpole",
    )
    s.run_for(0.3)
    s.push("pole", (2, 0, 0), duration=0.03)
    s.run_for(0.2)
    agent.close()
    res = control_replay(s.stepper.logger.to_log(s), agent.model)
    assert res.exact, res.message()


def test_removing_the_pushes_is_detected_at_the_first_pushed_step(cartpole_log, tmp_path):
    lg = load_log(cartpole_log)
    push_row = lg.events_of("push")[0]["row"]
    a = dict(lg.arrays)
    for k in ("xfrc_step", "xfrc_body"):
        a[k] = np.zeros(0, dtype=np.int64)
    a["xfrc_value"] = np.zeros((0, 6))
    stripped = EpisodeLog(a, [e for e in lg.events if e["kind"] != "push"], dict(lg.meta))
    res = control_replay(stripped)
    assert not res.exact
    # The pushed step is row push_row; its result (row push_row + 1) is the first to differ.
    assert res.first_step == push_row + 1
    assert res.first_field in ("qpos", "qvel") and res.first_diff > 0
    assert f"step {push_row + 1}" in res.message()
    # The CLI says the same and fails.
    p = save_log(stripped, tmp_path / "stripped.npz")
    assert main(["replay", str(p), "--control", "--headless"]) == 1


def test_changed_model_is_refused_unless_overridden(cartpole_log):
    spec = models.spec("cartpole")
    for b in spec.bodies:
        if b.name == "pole":
            for g in b.geoms:
                g.mass = 0.2
    heavier = spec.compile()
    with pytest.raises(ReplayMismatchError, match="allow"):
        control_replay(cartpole_log, heavier)
    res = control_replay(cartpole_log, heavier, allow_mismatch=True)
    assert not res.exact and res.first_step is not None
    with pytest.raises(ReplayMismatchError, match="nu=2"):
        control_replay(cartpole_log, models.load("particle"))


# ---------------------------------------------------------------- state replay
def test_state_replay_timeline(cartpole_log):
    rp = StateReplay(cartpole_log)
    lg = rp.log
    d = rp.seek(17)
    assert np.array_equal(d.qpos, lg.qpos[17]) and d.time == lg.time[17]
    ref = mujoco.MjData(rp.model)
    ref.qpos[:] = lg.qpos[17]
    ref.mocap_pos[:] = lg.mocap_pos[17]
    ref.mocap_quat[:] = lg.mocap_quat[17]
    mujoco.mj_forward(rp.model, ref)
    assert np.allclose(d.xpos, ref.xpos)
    assert rp.index_at(lg.time[40] + 1e-6) == 40
    rows = [i for i, _ in rp.frames(realtime=False, fps=10.0)]
    # One frame per 0.1 s of episode time, in order, through the reset (time jumps back).
    assert rows[0] == 0 and rows == sorted(rows)
    assert np.all(np.diff(rows) == 10) and rows[-1] >= lg.T - 10
    assert np.all(np.diff(rp.clock) > 0) and rp.clock[-1] == pytest.approx((lg.T - 1) * 0.01)


# ---------------------------------------------------------------- bad files
def _write(tmp_path: Path, name: str, log: EpisodeLog) -> Path:
    return save_log(log, tmp_path / name)


def test_truncated_corrupt_and_incomplete_logs_have_their_own_errors(cartpole_log, tmp_path):
    raw = cartpole_log.read_bytes()
    trunc = tmp_path / "trunc.npz"
    trunc.write_bytes(raw[: len(raw) // 2])
    with pytest.raises(LogFormatError, match="truncated or corrupt"):
        load_log(trunc)
    bad = bytearray(raw)
    mid = len(bad) // 3
    bad[mid : mid + 64] = bytes(64)
    corrupt = tmp_path / "corrupt.npz"
    corrupt.write_bytes(bytes(bad))
    with pytest.raises(LogFormatError, match="corrupt|not a readable"):
        load_log(corrupt)
    with pytest.raises(LogFormatError, match="no episode log"):
        load_log(tmp_path / "absent.npz")

    lg = load_log(cartpole_log)
    a = dict(lg.arrays)
    del a["qvel"]
    with pytest.raises(LogFormatError, match="missing key.*qvel"):
        load_log(_write(tmp_path, "missing.npz", EpisodeLog(a, lg.events, lg.meta)))

    newer = dict(lg.meta, schema_version=99)
    with pytest.raises(LogFormatError, match="newer"):
        load_log(_write(tmp_path, "newer.npz", EpisodeLog(lg.arrays, lg.events, newer)))

    a = dict(lg.arrays, qpos=lg.qpos[:, :1])
    with pytest.raises(LogFormatError, match="qpos has shape"):
        load_log(_write(tmp_path, "shape.npz", EpisodeLog(a, lg.events, lg.meta)))

    meta = dict(lg.meta)
    del meta["model_hash"]
    with pytest.raises(LogFormatError, match="model_hash"):
        load_log(_write(tmp_path, "nohash.npz", EpisodeLog(lg.arrays, lg.events, meta)))


# ---------------------------------------------------------------- metrics on a log
def test_episode_metrics_on_a_pd_arm_with_a_push():
    model = models.load("panda")
    arm = Arm(model, site=None)
    q_home = arm.keyframe_q("home")

    def pd(m, d):
        tau = 200.0 * (q_home - arm.q(d)) - 25.0 * arm.qdot(d) + arm.bias(d)
        return arm.ctrl_for(tau, "torque", d.ctrl)

    s = Session(
        model,
        policy=pd,
        log=True,
        quantities=lambda m, d: {"joint_err": q_home - arm.q(d)},
    )
    s.data.qpos[arm.qpos_adr] = q_home
    mujoco.mj_forward(model, s.data)
    s.stepper.logger.begin(s)
    s.run_for(0.1)
    s.push("link4", (0.0, 80.0, 0.0), duration=0.02)
    s.run_for(0.5)
    m = episode_metrics(s.stepper.logger.to_log(s))
    assert m["error_key"] == "joint_err" and m["pushes"] == 1
    assert m["peak_error"] > 1e-3 and 0 < m["rms_error"] < m["peak_error"]
    assert 0.0 < m["recovery_time"] < 0.5
    assert 0.0 <= m["saturation_rate"] < 1.0
    table = compare(
        s.stepper.logger.to_log(s), s.stepper.logger.to_log(s), names=("before", "after")
    )
    assert "before" in table and "RMS error" in table
    fig = plot_compare(
        s.stepper.logger.to_log(s), s.stepper.logger.to_log(s), names=("before", "after")
    )
    assert len(fig.axes) == 2 and len(fig.axes[1].lines) == 14
    import matplotlib.pyplot as plt

    plt.close(fig)


# ---------------------------------------------------------------- CLI
def test_cli_replay_and_report(cartpole_log, tmp_path, capsys):
    assert main(["replay", str(cartpole_log), "--control", "--headless"]) == 0
    assert "bit-exact" in capsys.readouterr().out
    assert main(["replay", str(cartpole_log), "--headless"]) == 0
    out = capsys.readouterr().out
    assert "state replay" in out and "bit-exact" in out
    png = tmp_path / "fig.png"
    assert main(["report", str(cartpole_log), "--out", str(png)]) == 0
    out = capsys.readouterr().out
    assert "RMS error" in out and "saturation rate" in out and png.stat().st_size > 1000
    # A log whose model hash no longer matches: refused (exit 2), unless overridden.
    lg = load_log(cartpole_log)
    other = _write(
        tmp_path, "hash.npz", EpisodeLog(lg.arrays, lg.events, dict(lg.meta, model_hash="0" * 64))
    )
    assert main(["replay", str(other), "--control", "--headless"]) == 2
    assert "allow-model-mismatch" in capsys.readouterr().err
    assert main(["replay", str(other), "--control", "--headless", "--allow-model-mismatch"]) == 0
    # A broken file: exit 2 with the reason.
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"not a zip")
    assert main(["report", str(junk)]) == 2
    assert "truncated or corrupt" in capsys.readouterr().err


def test_cli_replay_with_viewer_hands_the_log_to_the_viewer(cartpole_log, monkeypatch, capsys):
    viewer = pytest.importorskip("labkit.viewer")
    seen = {}

    def fake_replay_log(log, **kw):
        seen["T"] = log.T
        seen.update(kw)
        return 0

    monkeypatch.setattr(viewer, "replay_log", fake_replay_log, raising=False)
    assert main(["replay", str(cartpole_log), "--port", "9999"]) == 0
    assert seen["T"] == 120 and seen["port"] == 9999 and seen["control"] is False
    monkeypatch.delattr(viewer, "replay_log")
    assert main(["replay", str(cartpole_log)]) == 1
    assert "--headless" in capsys.readouterr().out


def test_events_are_json_text(cartpole_log):
    with np.load(cartpole_log) as z:
        events = json.loads(str(z["events"]))
        meta = json.loads(str(z["meta"]))
    assert events[0]["kind"] == "push" and "time" in events[0]
    assert meta["model"] == "cartpole"


def test_a_model_not_loadable_by_name_replays_from_the_embedded_copy(tmp_path):
    xml = """
    <mujoco model="custom">
      <worldbody>
        <body name="box" pos="0 0 1"><freejoint/><geom type="box" size=".1 .1 .1"/></body>
        <geom type="plane" size="2 2 .1"/>
      </worldbody>
    </mujoco>"""
    s = Session(mujoco.MjModel.from_xml_string(xml), log=True)
    s.run_for(0.4)
    s.push("box", (0, 20.0, 0), duration=0.05)
    s.run_for(0.4)
    p = s.save_log(tmp_path / "custom.npz")
    lg = load_log(p)
    assert lg.meta["model"] == "custom" and "model_mjb" in lg
    assert np.max(lg["ncon"]) > 0  # it landed: contacts were logged
    assert control_replay(lg).exact
    # The same episode with xfrc_applied stored dense instead of sparse.
    a = {k: v for k, v in lg.arrays.items() if not k.startswith("xfrc_")}
    a["xfrc_applied"] = lg.xfrc_applied
    dense = load_log(save_log(EpisodeLog(a, lg.events, lg.meta), tmp_path / "dense.npz"))
    assert np.array_equal(dense.xfrc_applied, lg.xfrc_applied)
    assert control_replay(dense).exact


_DRAGGED = """
<mujoco model="dragged">
  <option timestep="0.005"/>
  <worldbody>
    <body name="hand" mocap="true" pos="0 0 0.5"/>
    <body name="ball" pos="0 0 0.5"><freejoint/><geom type="sphere" size="0.05"/></body>
  </worldbody>
  <equality><weld body1="hand" body2="ball" solref="0.02 1"/></equality>
</mujoco>"""


def test_commands_posted_from_inside_a_callback_wait_for_the_next_step():
    holder = {}

    def slow(m, d):
        holder["s"].set_mocap("hand", pos=(0.2 * np.sin(5 * d.time), 0.0, 0.5))

    def policy(m, d):
        if holder["s"].stepper.step_count % 7 == 3:  # a target move from inside the step
            holder["s"].set_mocap("hand", pos=(0.0, d.time, 0.5))

    s = Session(mujoco.MjModel.from_xml_string(_DRAGGED), policy=policy, slow=slow, log=True)
    holder["s"] = s
    s.run_for(0.5)
    lg = s.stepper.logger.to_log(s)
    assert len(lg.events_of("mocap")) > 100
    assert np.ptp(lg.qpos[:, 1]) > 1e-3  # the mocap target really moves the ball
    assert control_replay(lg).exact
