"""The simulation session: threads, lifecycle, schedules, pauses, pushes, errors."""

from __future__ import annotations

import threading
import time
from fractions import Fraction

import mujoco
import numpy as np
import pytest

from labkit import models
from labkit.errors import InvalidInputError, LabkitError, UnknownNameError
from labkit.params import ParamSet, float_param
from labkit.sim import Rate, Session


def _session_threads() -> list[threading.Thread]:
    return [t for t in threading.enumerate() if t.name == "labkit-session" and t.is_alive()]


def _wait(pred, timeout: float = 5.0) -> bool:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if pred():
            return True
        time.sleep(0.005)
    return pred()


# ---------------------------------------------------------------- threads
def test_random_commands_from_many_threads_are_each_applied_once_and_logged():
    ps = ParamSet([float_param("kp", 1.0, 0.0, 10.0)])

    def policy(m, d):
        return np.array([np.clip(-ps["kp"] * 0.1 * d.qpos[1], -1, 1)])

    s = Session("cartpole", policy=policy, params=ps, log=True, speed=4.0)
    posted: list[int] = []
    lock = threading.Lock()
    errors: list[BaseException] = []

    def worker(seed: int) -> None:
        rng = np.random.default_rng(seed)
        mine = []
        try:
            for i in range(400):
                if i % 8 == 0:
                    time.sleep(0.002)  # interleave with the loop's steps
                k = int(rng.integers(8))
                if k == 0:
                    mine.append(s.push("pole", rng.normal(size=3), duration=0.02))
                elif k == 1:
                    mine.append(s.set_param("kp", float(rng.uniform(0, 10))))
                elif k == 2:
                    mine.append(s.set_mocap("goal", pos=rng.normal(size=3)))
                elif k == 3:
                    mine.append(s.push_joint("hinge", float(rng.normal()), duration=0.03))
                elif k == 4:
                    mine.append(s.call(lambda m, d: None, name="noop"))
                elif k == 5:
                    mine.append(s.pause())
                elif k == 6:
                    mine.append(s.resume())
                else:
                    mine.append(s.step_once(2))
        except BaseException as exc:  # reported below
            errors.append(exc)
        with lock:
            posted.extend(mine)

    s.start()
    threads = [threading.Thread(target=worker, args=(i,)) for i in range(5)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    s.resume()
    time.sleep(0.1)
    s.stop()
    assert not errors
    assert s.error is None
    assert len(posted) == 2000 and len(set(posted)) == 2000
    ids = [e["id"] for e in s.events if e["id"]]
    assert sorted(ids) == sorted(posted + [ids[-1]])  # + the final resume
    assert len(ids) == len(set(ids))
    logged = [e["id"] for e in s.stepper.logger.events if e["id"]]
    assert logged == ids
    assert np.all(np.isfinite(s.data.qpos)) and np.all(np.isfinite(s.data.qvel))
    lg = s.stepper.logger.to_log(s)
    assert np.all(np.isfinite(lg.qpos))
    # Commands were applied between steps while the session ran, not in one batch.
    assert len({e["time"] for e in s.events}) > 10


# ---------------------------------------------------------------- lifecycle
def test_start_stop_twenty_times_leaks_no_thread():
    before = threading.active_count()
    s = Session("cartpole", policy=lambda m, d: np.zeros(m.nu))
    times = []
    for _ in range(20):
        s.start()
        assert s.running
        time.sleep(0.01)
        s.stop()
        assert not s.running
        times.append(s.snapshot().time)
    assert not _session_threads()
    assert threading.active_count() == before
    assert times == sorted(times)  # sim time resumes where it stopped
    with Session("cartpole") as s2:
        s2.start()
    assert not _session_threads()


def test_run_for_refused_while_running():
    s = Session("cartpole")
    with s.background():
        with pytest.raises(LabkitError, match="stop"):
            s.run_for(0.1)
    assert not _session_threads()


# ---------------------------------------------------------------- schedules
def _expected_calls(period: Fraction, dt: Fraction, n_steps: int) -> list[int]:
    """First step starting at or after each multiple of the period (exact arithmetic)."""
    out, k = [], 0
    for step in range(n_steps):
        if step * dt >= k * period:
            out.append(step)
            while k * period <= step * dt:
                k += 1
    return out


@pytest.mark.parametrize(
    "control_dt, expect_divider", [(0.03, 3), (0.01, 1), (0.025, None), (0.017, None)]
)
def test_control_schedule_and_zero_order_hold(control_dt, expect_divider):
    calls: list[int] = []
    holder = {}

    def policy(m, d):
        calls.append(holder["s"].stepper.step_count)
        return np.array([np.sin(len(calls))])

    s = Session("cartpole", policy=policy, control_dt=control_dt, log=True)
    holder["s"] = s
    assert s.stepper.control_rate.divider == expect_divider
    n = 200
    s.run_for(n * s.timestep)
    dt = Fraction(0.01).limit_denominator(10**6)
    want = _expected_calls(Fraction(control_dt).limit_denominator(10**6), dt, n)
    if expect_divider:
        want = list(range(0, n, expect_divider))
    assert calls == want
    # Average rate is exact: no drift over the run.
    assert abs(len(calls) - n * 0.01 / control_dt) <= 1
    # Zero-order hold: ctrl changes only at control steps, to the policy's value.
    ctrl = s.stepper.logger.to_log(s).ctrl[:, 0]
    for i, step in enumerate(calls):
        end = calls[i + 1] if i + 1 < len(calls) else n
        assert np.all(ctrl[step:end] == np.sin(i + 1))


def test_slow_callback_schedule():
    slow_steps: list[int] = []
    holder = {}
    s = Session(
        "cartpole",
        slow=lambda m, d: slow_steps.append(holder["s"].stepper.step_count),
        slow_dt=0.05,
    )
    holder["s"] = s
    s.run_for(1.0)
    assert slow_steps == list(range(0, 100, 5))


def test_rate_accumulator_matches_exact_reference():
    r = Rate(0.0035, 0.001)
    assert r.divider is None
    got = [i for i in range(1000) if r.due(i)]
    assert got == _expected_calls(Fraction(35, 10000), Fraction(1, 1000), 1000)


# ---------------------------------------------------------------- pause / step
def test_pause_stops_sim_time_and_step_once_advances_exactly():
    s = Session("cartpole", speed=2.0)
    s.start()
    assert _wait(lambda: s.snapshot().time > 0.05)
    s.pause()
    assert _wait(lambda: s.snapshot().paused)
    t0 = s.snapshot().time
    time.sleep(0.25)
    assert s.snapshot().time == t0
    v = s.snapshot().version
    s.step_once(3)
    snap = s.wait_snapshot(v, timeout=2.0)
    assert _wait(lambda: s.snapshot().time > t0)
    assert s.snapshot().time == pytest.approx(t0 + 3 * s.timestep, abs=1e-12)
    s.resume()
    assert _wait(lambda: s.snapshot().time > t0 + 0.1)
    assert snap.version > v
    s.stop()


def test_headless_step_once_and_run_for_are_deterministic():
    a = Session("acrobot", policy=lambda m, d: np.array([0.3 * np.sin(d.time)]))
    b = Session("acrobot", policy=lambda m, d: np.array([0.3 * np.sin(d.time)]))
    a.run_for(0.5)
    for _ in range(50):
        b.step_once()
    assert np.array_equal(a.data.qpos, b.data.qpos)
    assert a.data.time == pytest.approx(0.5)


# ---------------------------------------------------------------- pushes
def test_push_lasts_exactly_its_duration_and_matches_a_hand_written_loop():
    model = models.load("cartpole")
    s = Session(model, log=True)
    s.run_for(0.1)
    s.push("pole", (3.0, 0.0, 1.0), duration=0.05)
    s.push_joint("slider", 2.0, duration=0.03)
    s.run_for(0.3)
    lg = s.stepper.logger.to_log(s)
    pole = model.body("pole").id
    x = lg.xfrc_applied
    on = np.flatnonzero(np.any(x[:, pole] != 0, axis=1))
    assert on.tolist() == list(range(10, 15))  # 0.05 s / 0.01 s = 5 steps
    assert np.all(x[10:15, pole] == [3.0, 0.0, 1.0, 0.0, 0.0, 0.0])
    dof = model.jnt_dofadr[model.joint("slider").id]
    q_on = np.flatnonzero(lg.qfrc_applied[:, dof] != 0)
    assert q_on.tolist() == [10, 11, 12]
    assert not s.data.xfrc_applied.any() and not s.data.qfrc_applied.any()
    # Reference: plain MuJoCo with the same forces written by hand.
    d = mujoco.MjData(model)
    mujoco.mj_forward(model, d)
    for i in range(40):
        d.xfrc_applied[:] = 0
        d.qfrc_applied[:] = 0
        if 10 <= i < 15:
            d.xfrc_applied[pole, :3] = (3.0, 0.0, 1.0)
        if 10 <= i < 13:
            d.qfrc_applied[dof] = 2.0
        mujoco.mj_step(model, d)
    assert np.array_equal(d.qpos, s.data.qpos)
    assert np.array_equal(d.qvel, s.data.qvel)


def test_push_by_magnitude_and_direction():
    s = Session("cartpole", log=True)
    s.push("cart", magnitude=10.0, direction=(0, 3, 4), duration=0.01)
    s.run_for(0.02)
    x = s.stepper.logger.to_log(s).xfrc_applied[0, s.model.body("cart").id]
    assert np.allclose(x[:3], [0, 6, 8])


# ---------------------------------------------------------------- errors
def test_bad_commands_raise_clear_errors_and_leave_state_untouched():
    ps = ParamSet([float_param("kp", 1.0, 0.0, 10.0)])
    s = Session("cartpole", params=ps, log=True)
    s.run_for(0.1)
    q, t, n_ev = s.data.qpos.copy(), s.data.time, len(s.events)
    with pytest.raises(UnknownNameError, match="pole"):  # the message lists the bodies
        s.push("nose", (1, 0, 0))
    with pytest.raises(InvalidInputError, match="NaN"):
        s.push("pole", (np.nan, 0, 0))
    with pytest.raises(InvalidInputError, match=r"\[0, 10\]"):
        s.set_param("kp", 11.0)
    with pytest.raises(InvalidInputError):
        s.set_mocap("goal", pos=(0, np.inf, 0))
    with pytest.raises(UnknownNameError):
        s.set_mocap("pole", pos=(0, 0, 0))
    with pytest.raises(UnknownNameError):
        s.reset("no-such-key")
    with pytest.raises(InvalidInputError, match="keyframe name or index"):
        s.reset(1.5)
    with pytest.raises(InvalidInputError):
        s.push("pole", (1, 0, 0), duration=0)
    assert np.array_equal(s.data.qpos, q) and s.data.time == t and len(s.events) == n_ev
    assert ps["kp"] == 1.0


def test_nan_policy_output_is_refused_and_the_state_kept():
    s = Session("cartpole", policy=lambda m, d: np.array([np.nan]), log=True)
    q, v, t = s.data.qpos.copy(), s.data.qvel.copy(), s.data.time
    with pytest.raises(InvalidInputError, match="NaN"):
        s.run_for(0.1)
    assert np.array_equal(s.data.qpos, q) and np.array_equal(s.data.qvel, v)
    assert s.data.time == t and s.stepper.logger.rows == 0


def test_policy_error_in_background_pauses_with_a_message():
    def bad(m, d):
        if d.time > 0.05:
            raise RuntimeError("boom")
        return np.zeros(1)

    s = Session("cartpole", policy=bad, speed=4.0)
    s.start()
    assert _wait(lambda: s.snapshot().error is not None)
    assert "boom" in s.snapshot().error and s.paused and s.running
    s.stop()
    assert any(e["kind"] == "error" for e in s.events)


def test_reset_and_keyframe():
    s = Session("cartpole")
    s.push("cart", (50, 0, 0), duration=0.1)
    s.run_for(0.3)
    assert s.data.qpos[0] != 0
    s.reset()
    assert s.data.time == 0 and np.array_equal(s.data.qpos, s.model.qpos0)
    assert s.stepper.step_count == 0


# ---------------------------------------------------------------- snapshots
def test_snapshot_is_a_consistent_copy():
    s = Session("panda", log=False)
    s.run_for(0.05)
    snap = s.snapshot()
    ref = mujoco.MjData(s.model)
    ref.qpos[:] = snap.qpos
    ref.mocap_pos[:] = snap.mocap_pos
    ref.mocap_quat[:] = snap.mocap_quat
    mujoco.mj_kinematics(s.model, ref)
    assert np.array_equal(snap.xpos, ref.xpos)
    assert np.array_equal(snap.geom_xmat, ref.geom_xmat)
    snap.qpos[:] = 123.0
    assert not np.any(s.data.qpos == 123.0)
    got = []
    unsub = s.subscribe(got.append)
    s.step_once()
    unsub()
    s.step_once()
    assert len(got) == 1 and got[0].version > snap.version


def test_quantities_hook_reaches_snapshot_and_log():
    s = Session("cartpole", quantities=lambda m, d: {"err": d.qpos[1] - 0.0}, log=True)
    s.push("pole", (1, 0, 0), duration=0.02)
    s.run_for(0.2)
    lg = s.stepper.logger.to_log(s)
    assert np.array_equal(lg["q_err"], lg.qpos[:, 1])
    assert "err" in s.snapshot().quantities


# ---------------------------------------------------------------- viewer side
def test_a_viewer_thread_follows_snapshots_while_commands_arrive():
    s = Session("cartpole", policy=lambda m, d: np.array([0.2]), speed=2.0, render_dt=0.01)
    seen: list[tuple[int, float]] = []
    stop = threading.Event()

    def viewer() -> None:
        v = -1
        while not stop.is_set():
            snap = s.wait_snapshot(v, timeout=0.5)
            if snap.version > v:
                seen.append((snap.version, snap.time))
                assert np.all(np.isfinite(snap.xpos))
                v = snap.version

    t = threading.Thread(target=viewer)
    t.start()
    with s.background():
        for _ in range(20):
            s.push("pole", (1.0, 0, 0), duration=0.02)
            time.sleep(0.02)
        assert _wait(lambda: len(seen) > 10)
    stop.set()
    t.join()
    versions = [v for v, _ in seen]
    assert versions == sorted(set(versions))
    assert [tm for _, tm in seen] == sorted(tm for _, tm in seen)  # no reset: time only grows


def test_wait_snapshot_without_a_version_waits_until_posted_changes_show():
    """What S2.1 and S2.11 do: change settings, wait, print. The wait must wait."""
    ps = ParamSet([float_param("kp", 1.0, 0.0, 10.0)])
    gate, entered = threading.Event(), threading.Event()

    def policy(m, d):
        if d.time > 0.05 and not gate.is_set():
            entered.set()
            gate.wait(10.0)  # the loop is inside a step when the cell posts
        return np.zeros(m.nu)

    s = Session("cartpole", policy=policy, params=ps, speed=4.0)
    with s.background():
        assert entered.wait(5.0)
        s.set_param("kp", 7.0)
        threading.Timer(0.2, gate.set).start()
        snap = s.wait_snapshot(timeout=5.0)
        assert snap.params["kp"] == 7.0  # not the stale 1.0
        assert s.snapshot().version >= snap.version
        # Nothing pending while running: the next frame, newer than the current one.
        v = s.snapshot().version
        assert s.wait_snapshot(timeout=5.0).version > v
        # Paused with nothing pending: the current snapshot is already up to date.
        s.wait_applied(s.pause(), timeout=5.0)
        v = s.snapshot().version
        t0 = time.monotonic()
        assert s.wait_snapshot(timeout=5.0).version == v
        assert time.monotonic() - t0 < 2.0
        # An explicit -1 still means "any snapshot": the latest at once.
        assert s.wait_snapshot(-1, timeout=0.0).version == v
    # Not running: commands were applied by the posting thread; no wait.
    s.set_param("kp", 3.0)
    assert s.wait_snapshot(timeout=5.0).params["kp"] == 3.0
    with pytest.raises(InvalidInputError):
        s.wait_snapshot(timeout=-1.0)


def test_slow_motion_and_free_running_rtf():
    s = Session("cartpole", speed=0.25)
    with s.background():
        time.sleep(0.8)
        slow = s.rtf
    assert 0.1 < slow < 0.4  # paced to a quarter of real time (loose: shared machines)
    fast = Session("cartpole", paced=False)
    with fast.background():
        assert _wait(lambda: fast.rtf > 0)
        time.sleep(0.3)
    assert fast.snapshot().time > 1.0  # far beyond real time in ~0.3 s


def test_failing_custom_call_is_reported_and_replay_stays_exact():
    from labkit.log import control_replay

    s = Session("cartpole", policy=lambda m, d: np.array([np.sin(d.time)]), log=True)
    s.run_for(0.1)

    def half_done(m, d):
        d.qvel[0] = 0.5  # writes the state, then fails
        raise RuntimeError("oops")

    s.call(half_done)
    s.run_for(0.1)
    assert s.events[-1]["kind"] == "error" and "oops" in s.error
    assert control_replay(s.stepper.logger.to_log(s)).exact


class _FakeClock:
    """A wall clock the test moves by hand (deterministic pacing)."""

    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def test_pacing_follows_wall_time_makes_up_a_stall_gradually_and_drops_a_long_one():
    # The pacer alone, no physics: a turn takes the steps it owes and sim time
    # advances by that many timesteps.
    from labkit.sim import CATCH_UP_RATE, PACE_BATCH_S, PACE_LEAD_S, Pacer

    clock = _FakeClock()
    dt = 0.01
    pacer = Pacer(dt, speed=1.0, clock=clock)
    sim = {"t": 0.0}

    def turn() -> None:
        n = pacer.steps_due(sim["t"])
        sim["t"] += n * dt
        pacer.measure(sim["t"])

    wall0, sim0 = clock.now, sim["t"]
    turn()  # anchors pacing at the current wall time

    def lag() -> float:  # wall time elapsed minus sim time elapsed
        return (clock.now - wall0) - (sim["t"] - sim0)

    # Steady running: sim time stays within a step (plus the lead) of wall time.
    for _ in range(200):
        clock.now += 0.003
        turn()
        assert -(PACE_LEAD_S + dt) - 1e-12 <= lag() <= 1e-12
    assert pacer.rtf == pytest.approx(1.0, rel=0.05)
    # A 0.3 s stall is made up at no more than CATCH_UP_RATE x the wall time
    # since the previous turn, and at most a batch per turn.
    last = clock.now
    clock.now += 0.3
    turns = 0
    while lag() > dt:
        before = sim["t"]
        turn()
        advanced = sim["t"] - before
        assert advanced <= min(CATCH_UP_RATE * (clock.now - last), PACE_BATCH_S) + dt
        last = clock.now
        clock.now += 0.01  # each turn takes 10 ms of wall time
        turns += 1
        assert turns < 200, "the stall was never made up"
    assert turns > 10  # gradually, not in one burst
    # A stall longer than CATCH_UP_S is given up: sim time does not jump ahead.
    t_before = sim["t"]
    assert pacer.lost == 0.0
    clock.now += 2.0
    turn()
    assert sim["t"] - t_before <= PACE_LEAD_S + 2 * dt
    assert 1.9 < pacer.lost < 2.1  # and reported


def test_a_session_paces_its_steps_with_its_pacer():
    from labkit.sim import PACE_LEAD_S

    clock = _FakeClock()
    s = Session("cartpole")  # dt = 0.01, speed 1
    s.pacer.clock = clock
    s.loop.paced_turn()  # anchors
    for _ in range(50):
        clock.now += 0.02
        s.loop.paced_turn()
        lag = (clock.now - 100.0) - s.data.time
        assert -(PACE_LEAD_S + s.timestep) - 1e-12 <= lag <= 1e-12
    assert s.stepper.step_count == round(s.data.time / s.timestep)
    clock.now += 2.0
    s.loop.paced_turn()
    assert 1.9 < s.lost_time < 2.1


def test_a_failed_step_is_retried_with_the_same_schedule():
    # slow_dt = 0.025 is not a multiple of dt = 0.01: accumulator mode.
    calls: list[int] = []
    fail = {"at": 5}
    holder = {}

    def policy(m, d):
        if holder["s"].stepper.step_count == fail["at"]:
            fail["at"] = -1  # fail once
            raise RuntimeError("transient")
        return np.zeros(m.nu)

    s = Session(
        "cartpole",
        policy=policy,
        control_dt=0.025,
        slow=lambda m, d: calls.append(holder["s"].stepper.step_count),
        slow_dt=0.025,
    )
    holder["s"] = s
    with pytest.raises(RuntimeError):
        s.run_for(0.1)
    s.run_for(0.1)  # retries step 5, then goes on
    # Steps 0-4, then 5-14; step 5 runs its slow call again, as a divider would.
    assert calls == [0, 3, 5, 5, 8, 10, 13]


# ---------------------------------------------------------------- episode()
def test_episode_while_running_is_copied_between_steps_and_replays_exactly():
    from labkit.log import EpisodeLog, control_replay

    s = Session("cartpole", policy=lambda m, d: np.array([np.sin(d.time)]), log=True, speed=4.0)
    where: list[tuple[str, bool]] = []
    to_log = s.stepper.logger.to_log

    def spy(session):
        where.append((threading.current_thread().name, session.stepper.stepping))
        return to_log(session)

    s.stepper.logger.to_log = spy
    with s.background():
        assert _wait(lambda: s.snapshot().time > 0.1)
        s.push("pole", (1.0, 0.0, 0.0), duration=0.05)
        first = s.episode()
        assert _wait(lambda: s.snapshot().time > first.time[-1] + 0.1)
        second = s.episode()
    assert isinstance(first, EpisodeLog) and second.T > first.T > 0
    # Taken by the simulation thread, never in the middle of a step.
    assert where == [("labkit-session", False)] * 2
    # A consistent copy: rows one step apart, the final state after the last row.
    assert np.allclose(np.diff(first.time), s.timestep)
    assert control_replay(first).exact and control_replay(second).exact
    assert np.array_equal(second.qpos[: first.T], first.qpos)  # copies: later steps change nothing
    assert not np.shares_memory(second.qpos, s.data.qpos)
    after = s.episode()  # stopped: taken in the caller's thread, same content as save_log's
    assert after.T >= second.T and control_replay(after).exact


def test_episode_of_a_free_running_session_does_not_starve():
    s = Session("cartpole", paced=False, log=True)
    with s.background():
        assert _wait(lambda: s.snapshot().time > 0.5)
        lg = s.episode(timeout=5.0)
    assert lg.T > 50


def test_episode_without_logging_is_a_clear_error():
    s = Session("cartpole")
    with pytest.raises(LabkitError, match="log=True"):
        s.episode()
    with pytest.raises(LabkitError, match="log=True"):
        s.save_log("/tmp/apifix_never_written.npz")


# ---------------------------------------------------------------- wait_applied()
def test_wait_applied_from_another_thread_while_the_session_runs():
    ps = ParamSet([float_param("kp", 1.0, 0.0, 10.0)])
    s = Session("cartpole", params=ps, speed=2.0)
    results: list[tuple[str, bool, object]] = []

    def worker() -> None:
        cid = s.set_param("kp", 7.5)
        ok = s.wait_applied(cid, timeout=5.0)
        results.append(("param", ok, s.snapshot().params["kp"]))
        cid = s.set_mocap("goal", pos=(0.3, 0.0, 1.0))
        ok = s.wait_applied(cid, timeout=5.0)
        results.append(("mocap", ok, s.snapshot().mocap_pos[0].tolist()))
        cid = s.push("pole", (1.0, 0.0, 0.0), duration=0.05)
        ok = s.wait_applied(cid, timeout=5.0)
        results.append(("push", ok, [e["id"] for e in s.events if e["kind"] == "push"] == [cid]))

    with s.background():
        t = threading.Thread(target=worker)
        t.start()
        t.join(10.0)
        # Paused: a single-step command counts as applied once its steps are taken.
        assert s.wait_applied(s.pause(), timeout=5.0) and s.snapshot().paused
        t0 = s.snapshot().time
        assert s.wait_applied(s.step_once(3), timeout=5.0)
        assert s.snapshot().time == pytest.approx(t0 + 3 * s.timestep, abs=1e-12)
    assert results == [("param", True, 7.5), ("mocap", True, [0.3, 0.0, 1.0]), ("push", True, True)]
    ids = [e["id"] for e in s.events if e["id"]]
    assert ids == sorted(ids)  # ids increase in the order the loop applied them


def test_wait_applied_returns_at_once_for_applied_ids_and_rejects_unknown_ones():
    s = Session("cartpole")
    cid = s.push("pole", (1.0, 0.0, 0.0))  # not running: applied at once
    t0 = time.monotonic()
    assert s.wait_applied(cid, timeout=0) is True
    assert s.wait_applied(s.step_once(2)) is True  # 0: stepped at once
    assert time.monotonic() - t0 < 0.5
    with s.background():
        cid2 = s.resume()
        assert s.wait_applied(cid2, timeout=5.0)
        t1 = time.monotonic()
        assert s.wait_applied(cid2, timeout=0) and s.wait_applied(cid, timeout=0)
        assert time.monotonic() - t1 < 0.5
    for bad in (cid2 + 100, -1, "1", 1.0, True):
        with pytest.raises(InvalidInputError):
            s.wait_applied(bad)
    with pytest.raises(InvalidInputError):
        s.wait_applied(cid, timeout=float("nan"))


def test_wait_applied_times_out_while_the_loop_is_blocked_and_not_in_the_sim_thread():
    gate = threading.Event()
    entered = threading.Event()

    def policy(m, d):
        if d.time > 0.05:
            entered.set()
            gate.wait(10.0)
        return np.zeros(m.nu)

    s = Session("cartpole", policy=policy, speed=4.0)
    with s.background():
        assert entered.wait(5.0)
        cid = s.reset()
        assert s.wait_applied(cid, timeout=0.2) is False  # the loop is stuck in the policy
        gate.set()
        assert s.wait_applied(cid, timeout=5.0) is True
    # From the simulation thread a wait would wait for itself: refused.
    seen: list[str] = []

    def waiting_policy(m, d):
        if not seen:
            try:
                s2.wait_applied(s2.push("pole", (1.0, 0.0, 0.0)), timeout=1.0)
            except LabkitError as exc:
                seen.append(str(exc))
        return np.zeros(m.nu)

    s2 = Session("cartpole", policy=waiting_policy)
    s2.run_for(0.03)
    assert seen and "simulation thread" in seen[0]
    assert [e["kind"] for e in s2.events] == ["push"]  # applied between the next steps


def test_on_reset_hook_runs_after_every_reset_and_replays_exactly():
    from labkit.log import control_replay

    def to_goal(m, d):
        d.mocap_pos[0] = (0.0, 0.0, d.qpos[0] + 2.0)

    s = Session("cartpole", policy=lambda m, d: np.array([0.5]), log=True, on_reset=to_goal)
    before = s.data.mocap_pos.copy()
    s.run_for(0.2)
    assert np.array_equal(s.data.mocap_pos, before)  # not called at construction
    s.reset()
    assert s.data.mocap_pos[0].tolist() == [0.0, 0.0, 2.0]
    s.run_for(0.1)
    assert control_replay(s.episode()).exact


# ------------------------------------------------------------- the session's parts alone
def test_command_queue_ids_follow_the_order_of_application_and_wait_applied_waits_for_release():
    from labkit.sim import CommandQueue
    from labkit.sim.commands import Pause, Resume, Step

    q = CommandQueue()
    ids = [q.post(Pause()), q.post(Step(steps=3)), q.post(Resume())]
    assert ids == [1, 2, 3] and len(q) == 3 and q.last_id == 3
    taken = q.take()
    assert [c.id for c in taken] == ids and len(q) == 0
    q.steps_started(2)  # a step command: applied only once its steps are taken
    assert not q.is_applied(1)  # taken, but no snapshot published yet
    q.release()
    assert q.is_applied(1) and not q.is_applied(2) and q.is_applied(3)
    assert not q.wait_applied(2, timeout=0.01)
    q.steps_finished(q.take_pending_steps())
    q.release()
    assert q.is_applied(2) and q.wait_applied(2, timeout=0.0)
    with pytest.raises(InvalidInputError, match="no command with id 4"):
        q.check_id(4)
    with pytest.raises(InvalidInputError, match="int id"):
        q.check_id(1.0)
    assert q.check_id(np.int64(2)) == 2


def test_stepper_runs_the_documented_step_order():
    from labkit.sim import Stepper

    model = mujoco.MjModel.from_xml_string(
        """<mujoco><option timestep="0.01"/><worldbody><body name="b">
        <joint name="x" type="slide" axis="1 0 0"/><geom size="0.1"/></body></worldbody>
        <actuator><motor joint="x"/></actuator></mujoco>"""
    )
    data = mujoco.MjData(model)
    order: list[str] = []

    class Logger:
        def record(self, source, q):
            order.append("row")
            seen["row_time"] = source.data.time  # the state before the step

        def record_control(self, source, q):
            order.append("control_quantities")

    seen: dict[str, float] = {}

    def slow(m, d):
        order.append("slow")

    def policy(m, d):
        order.append("policy")
        seen["xfrc_at_policy"] = float(d.qfrc_applied[0])  # pushes are in before the policy
        return np.array([1.0])

    stepper = Stepper(
        model,
        data,
        control_dt=0.02,
        slow_dt=0.04,
        policy=policy,
        slow=slow,
        quantities=lambda m, d: order.append("quantities") or {"x": d.qpos[0]},
        control_quantities=lambda m, d: {"u": d.ctrl[0]},
        recorder=type("Recorder", (), {"data": data})(),
    )
    stepper.logger = Logger()
    from labkit.sim import Pulse

    stepper.pushes.add(Pulse("joint", 0, np.array([2.0]), steps_left=1))
    stepper.step()
    assert order == ["slow", "policy", "control_quantities", "quantities", "row"]
    assert seen == {"xfrc_at_policy": 2.0, "row_time": 0.0}
    assert data.ctrl[0] == 1.0 and data.time == pytest.approx(0.01)
    assert stepper.pushes.active == []  # a one-step pulse is used up by the committed step
    order.clear()
    stepper.step()  # step 1: no control (every 2 steps), no slow call (every 4)
    assert order == ["quantities", "row"] and stepper.step_count == 2
    assert float(data.qfrc_applied[0]) == 0.0  # cleared every step


def test_snapshot_publisher_versions_waits_and_survives_a_broken_subscriber():
    from labkit.sim import SnapshotPublisher, take_snapshot

    model = mujoco.MjModel.from_xml_string(
        "<mujoco><worldbody><geom size='1'/></worldbody></mujoco>"
    )
    data = mujoco.MjData(model)
    pub = SnapshotPublisher()
    assert pub.latest() is None
    errors: list[Exception] = []
    got: list[int] = []
    off = pub.subscribe(lambda s: got.append(s.version))
    pub.subscribe(lambda s: 1 / 0)

    def make(v):
        return take_snapshot(
            data,
            data,
            version=v,
            step=0,
            quantities={"a": np.ones(2)},
            params={},
            paused=False,
            rtf=1.0,
            speed=1.0,
            error=None,
        )

    first = pub.publish(make, on_error=errors.append)
    assert first.version == 1 and got == [1] and isinstance(errors[0], ZeroDivisionError)
    off()
    off()  # twice is harmless
    second = pub.publish(make)
    assert got == [1] and pub.wait(1, timeout=0.0) is second
    assert pub.wait(5, timeout=0.01) is second  # timeout: the latest, not newer


def test_controller_policy_maps_the_result_through_the_actuator_map():
    from types import SimpleNamespace

    from labkit.robot import Arm
    from labkit.sim import controller_policy

    model = mujoco.MjModel.from_xml_string(
        """<mujoco><worldbody><body><joint name="a"/><geom size=".1" pos="0 0 .2"/>
        <body><joint name="b"/><geom size=".1" pos="0 0 .4"/></body></body></worldbody>
        <actuator><motor joint="b" gear="2"/><motor joint="a"/></actuator></mujoco>"""
    )
    data = mujoco.MjData(model)
    arm = Arm(model, joints=["a", "b"], site=None)
    results = []
    policy = controller_policy(
        arm,
        lambda d: SimpleNamespace(command=np.array([1.0, 4.0]), kind="torque"),
        on_result=results.append,
    )
    ctrl = policy(model, data)
    # Actuator 0 drives joint b with gear 2, actuator 1 drives joint a.
    np.testing.assert_allclose(ctrl, [2.0, 1.0])
    np.testing.assert_allclose(ctrl, arm.ctrl_for([1.0, 4.0], "torque", data.ctrl))
    assert len(results) == 1


def test_session_and_replay_source_satisfy_the_protocols_the_viewer_and_logger_use(tmp_path):
    from labkit.sim import LoggedSession, ViewedSession
    from labkit.viewer.replay import ReplaySource

    s = Session("cartpole", log=True)
    s.run_for(0.05)
    assert isinstance(s, ViewedSession) and isinstance(s, LoggedSession)
    path = s.save_log(tmp_path / "a.npz")
    source = ReplaySource(path)
    assert isinstance(source, ViewedSession)
    assert source.snapshot().version == 1 and source.snapshot().qpos.shape == (s.model.nq,)
