"""Planning on a background thread: lifecycle, consistent policies, late plans, swing-up."""

from __future__ import annotations

import threading
import time

import mujoco
import numpy as np
import pytest

from labkit import labs
from labkit.errors import LabkitError
from labkit.log import control_replay
from labkit.mpc import Agent, BackgroundPlanner


def _threads(name: str) -> list[threading.Thread]:
    return [t for t in threading.enumerate() if t.name == name]


def _wait(cond, timeout: float = 60.0) -> bool:
    t0 = time.perf_counter()
    while not cond():
        if time.perf_counter() - t0 > timeout:
            return False
        time.sleep(0.01)
    return True


def _wrap(a):
    return np.arctan2(np.sin(a), np.cos(a))


def _mpc(lab):
    return lab.spec.session.policy  # the MPCControl


def test_planner_thread_starts_with_the_lab_and_stops_with_it_twice():
    before = len(_threads("labkit-planner"))
    for _ in range(2):  # re-open: the old lab is stopped first, nothing leaks
        lab = labs.open("mpc", serve=False, planner="sampling", planning="background")
        lab.session.set_param("n_samples", 8)
        lab.session.start()
        bg = _mpc(lab).background
        assert _wait(lambda bg=bg: bg.plans >= 2), "no plan was published"
        assert bg.running and len(_threads("labkit-planner")) == before + 1
        lab.stop()
        assert not bg.running
        assert len(_threads("labkit-planner")) == before
        assert not lab.session.running


def test_auto_plans_in_the_background_only_when_served_without_a_log():
    lab = labs.open("mpc", serve=False, planner="sampling")
    try:
        mpc = _mpc(lab)
        lab.run(0.05)  # headless: synchronous, no planner thread
        assert not mpc.in_background() and not mpc.background.running
        lab.session.start()
        assert mpc.in_background()
        assert _wait(lambda: mpc.background.plans >= 1)
        lab.session.stop()
        lab.run(0.05)  # headless again: the thread is stopped, planning is synchronous
        assert not mpc.background.running
    finally:
        lab.stop()
    logged = labs.open("mpc", serve=False, planner="sampling", log=True)
    try:
        logged.session.start()
        assert not _mpc(logged).in_background()  # a logged run stays deterministic
    finally:
        logged.stop()
    with pytest.raises(Exception, match="planning must be one of"):
        labs.open("mpc", serve=False, planning="sometimes")


def test_published_policy_is_a_copy_never_torn_by_an_in_place_planner():
    """A planner that rewrites one policy's arrays in place, slowly, while the
    simulation side reads: every published policy holds one iteration's values."""
    agent = Agent("cartpole-swingup", "ilqg", nthread=1, seed=0)
    real = agent.planner.iterate
    shared = {}

    def in_place(x0, *args):
        it = real(x0, *args)
        pol = shared.setdefault("policy", it.policy)
        value = float(agent.planner.iteration)
        for k in range(pol.ctrl.shape[0]):  # element by element, yielding the GIL
            pol.ctrl[k] = value
            pol.K[k] = value
            time.sleep(0)
        agent.planner.policy = pol
        return it

    agent.planner.iterate = in_place
    bg = BackgroundPlanner(agent).start()
    model, data = agent.model, agent.task.make_data()
    seen, torn = set(), 0
    try:
        t0 = time.perf_counter()
        while len(seen) < 5 and time.perf_counter() - t0 < 60:
            data.time += 0.02
            bg.post(model, data)
            for _ in range(200):
                pub = bg.published
                if pub is not None:
                    c = pub.policy.ctrl
                    torn += int(not (np.all(c == c[0]) and np.all(pub.policy.K == c[0, 0])))
                    seen.add(float(c[0, 0]))
                time.sleep(0)
    finally:
        bg.stop()
        agent.close()
    assert len(seen) >= 5, seen
    assert torn == 0
    assert pub.policy.ctrl is not shared["policy"].ctrl


def test_a_late_plan_is_waited_for_and_lag_stays_within_the_bound():
    """A planner far slower than real time: the free-running simulation waits,
    so no action uses a policy planned more than max_lag before it."""
    lab = labs.open("mpc", serve=False, planner="sampling", planning="background")
    try:
        mpc = _mpc(lab)
        lab.session.set_param("n_samples", 8)
        real = mpc.agent.planner.iterate

        def slow(x0, *args):
            time.sleep(0.05)
            return real(x0, *args)

        mpc.agent.planner.iterate = slow
        bg = mpc.background
        lags = []
        act = bg.action

        def record(m, d, wait=True):
            u = act(m, d, wait)
            lags.append(bg.lag)
            return u

        bg.action = record
        lab.run(0.6)
        assert lab.session.time == pytest.approx(0.6)
        assert bg.late_waits >= 2 and bg.wait_wall > 0
        assert max(lags) <= bg.max_lag + 1e-9
        assert bg.max_lag == pytest.approx(5 * 0.02)  # the documented default
    finally:
        lab.stop()


def test_a_failing_planner_thread_raises_in_the_simulation_thread():
    lab = labs.open("mpc", serve=False, planner="sampling", planning="background")
    try:
        mpc = _mpc(lab)

        def broken(*_args):
            raise RuntimeError("boom")

        mpc.agent.planner.iterate = broken
        with pytest.raises(LabkitError, match="planner thread failed: RuntimeError: boom"):
            lab.run(0.2)
    finally:
        lab.stop()
    assert not mpc.background.running


def test_background_swingup_holds_upright_and_its_log_replays_exactly():
    """Paced at speed 1 with a log: the agent swings up with background plans,
    and the log (applied controls) replays bit for bit."""
    lab = labs.open("mpc", serve=False, planner="ilqg", planning="background", log=True)
    try:
        s = lab.session
        s.start()
        bg = _mpc(lab).background
        assert _wait(lambda: s.time >= 5.0, timeout=120)
        s.stop()
        lg = s.episode()
        theta = _wrap(lg.qpos[:, 1])
        hold = lg.time >= 4.0
        assert abs(theta[0]) == pytest.approx(np.pi)
        assert np.abs(theta[hold]).max() < 0.1, np.abs(theta[hold]).max()
        assert bg.plans > 10
        assert control_replay(lg).exact
    finally:
        lab.stop()


def test_snapshot_policy_shares_no_array():
    from labkit.mpc.background import snapshot_policy

    agent = Agent("cartpole-swingup", "ilqg", nthread=1)
    d = agent.task.make_data()
    mujoco.mj_forward(agent.model, d)
    agent.plan(agent.model, d)
    p = agent.policy
    c = snapshot_policy(p)
    for name in ("ctrl", "states", "K"):
        a, b = getattr(p, name), getattr(c, name)
        assert np.array_equal(a, b) and not np.shares_memory(a, b)
    assert c.action(0.01) == pytest.approx(p.action(0.01))
    agent.close()
