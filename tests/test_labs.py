"""Labs: the registry, the CLI contract and headless runs that write valid logs."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from labkit import labs
from labkit.cli import main
from labkit.log import load_log

CORE = ["joint-pd", "opspace", "diffik", "diffik-nullspace"]


def test_list_names_every_lab_one_line_each(capsys):
    assert main(["lab", "--list"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert [ln.split()[0] for ln in lines] == labs.names()
    for name in CORE:
        assert name in labs.names()
    assert all(len(ln.split(maxsplit=1)) == 2 for ln in lines)  # name + description


@pytest.mark.parametrize(
    "argv, words",
    [
        (["lab", "nosuch"], ["unknown lab 'nosuch'", "opspace", "joint-pd"]),
        (["lab"], ["--list"]),
        (["lab", "opspace", "--task", "x"], ["--task"]),
        (["lab", "joint-pd", "--headless", "--duration", "-1"], ["--duration"]),
        (["lab", "joint-pd", "--headless", "--duration", "nan"], ["--duration"]),
    ],
)
def test_bad_input_exits_nonzero_with_one_line(argv, words, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    for w in words:
        assert w in err


def test_native_without_display_is_a_clear_error(monkeypatch, capsys):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert main(["lab", "joint-pd", "--native"]) == 2
    assert "display" in capsys.readouterr().err


@pytest.mark.parametrize("name", sorted(set(labs.names())))
def test_each_lab_runs_headless_and_writes_a_valid_log(name, tmp_path, capsys):
    path = tmp_path / f"{name}.npz"
    rc = main(["lab", name, "--headless", "--duration", "0.2", "--log", str(path), "--seed", "3"])
    out = capsys.readouterr().out
    assert rc == 0, out
    assert "simulated 0.200 s" in out
    log = load_log(path)
    assert log.meta["lab"] == name
    assert log.meta["seed"] == 3
    assert log.time.shape[0] > 10
    assert np.all(np.isfinite(log.qpos))
    assert math.isclose(float(log.time[-1]) + float(np.diff(log.time)[0]), 0.2, rel_tol=0.02)


def test_controllers_converge_to_the_target():
    for name in ("opspace", "diffik"):
        lab = labs.open(name, serve=False)
        try:
            lab.run(3.0)
            q = lab.session.snapshot().quantities
            assert q["pos_err_mm"] < 1.0, (name, q)
        finally:
            lab.stop()


def test_unknown_option_and_params():
    from labkit.errors import InvalidInputError

    with pytest.raises(InvalidInputError, match="no option"):
        labs.open("opspace", serve=False, bogus=1)
    lab = labs.open("joint-pd", serve=False)
    try:
        assert lab.params["kp"] == 100.0
        lab.session.set_param("kp", 200.0)
        assert lab.params["kp"] == 200.0
        with pytest.raises(InvalidInputError):
            lab.session.set_param("kp", -1.0)
    finally:
        lab.stop()


def test_mpc_lab_options_and_toggles():
    lab = labs.open("mpc", serve=False, task="cartpole-swingup", planner="sampling")
    try:
        agent = lab.spec.agent
        assert agent.planner_name == "sampling"
        lab.session.set_param("planner", "ilqg")  # applied in the sim thread, logged
        assert agent.planner_name == "ilqg"
        lab.session.set_param("w_vertical", 20.0)
        assert lab.spec.task.term("vertical").weight == 20.0
        lab.run(0.2)
        assert lab.session.snapshot().quantities["planner_ms"] > 0
        lab.session.set_param("action", False)
        lab.run(0.05)
        assert np.all(lab.session.snapshot().ctrl == 0)
        assert [e["name"] for e in lab.session.events if e["kind"] == "param"][:2] == [
            "planner",
            "w_vertical",
        ]
    finally:
        lab.stop()


@pytest.mark.parametrize(
    ("task", "body"),
    [("cartpole-balance", "pole"), ("particle", "pointmass"), ("panda-reach", "link7")],
)
def test_mpc_lab_has_a_push_on_the_tip_that_moves_it_and_is_logged(task, body):
    from labkit.viewer.app import Viewer

    lab = labs.open("mpc", serve=False, task=task, log=True)
    try:
        spec = lab.spec.view.push
        assert spec is not None and spec["body"] == body  # the Push button and the P key
        m, bid = lab.session.model, lab.session.model.body(body).id
        # About 1 m/s of velocity change on the pushed subtree: J = F dt = m dv.
        impulse = spec["magnitude"] * spec["duration"]
        assert impulse == pytest.approx(m.body_subtreemass[bid] * 1.0)
        lab.run(0.05)
        before = lab.session.snapshot().qvel.copy()
        # What the viewer's button posts, without a browser.
        Viewer.push(SimpleNamespace(push_spec=spec, session=lab.session))
        lab.run(0.1)
        pushes = [e for e in lab.session.events if e["kind"] == "push"]
        assert len(pushes) == 1 and pushes[0]["name"] == body
        assert np.abs(lab.session.snapshot().qvel - before).max() > 0.3
    finally:
        lab.stop()


def test_mpc_lab_bad_task_and_planner(capsys):
    assert main(["lab", "mpc", "--task", "nosuch", "--headless"]) == 2
    assert "cartpole-swingup" in capsys.readouterr().err
    assert main(["lab", "mpc", "--planner", "nosuch", "--headless"]) == 2
    assert "ilqg" in capsys.readouterr().err


def test_cli_serves_prints_the_url_and_writes_the_log(tmp_path):
    import subprocess
    import sys

    log = tmp_path / "served.npz"
    proc = subprocess.run(
        [sys.executable, "-m", "labkit.cli", "lab", "joint-pd", "--duration", "0.3"]
        + ["--log", str(log), "--port", "0"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    assert "http://127.0.0.1:" in proc.stdout
    assert load_log(log).meta["lab"] == "joint-pd"


def test_mpc_task_parameters_and_mocap_targets():
    lab = labs.open("mpc", serve=False, task="cartpole-swingup")
    try:
        lab.session.set_param("p_goal", 0.5)
        assert lab.spec.task.parameter("goal")[0] == 0.5
        assert lab.spec.view.target is None
    finally:
        lab.stop()
    lab = labs.open("mpc", serve=False, task="particle", planner="mppi")
    try:
        assert lab.spec.view.target == "goal"
    finally:
        lab.stop()


def test_bad_host_or_busy_port_is_a_one_line_error(capsys):
    import socket

    assert main(["lab", "joint-pd", "--host", "999.1.1.1", "--duration", "0.1"]) == 2
    assert "cannot resolve host" in capsys.readouterr().err
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        assert main(["lab", "joint-pd", "--port", str(port), "--duration", "0.1"]) == 2
    err = capsys.readouterr().err.strip()
    assert "cannot listen" in err and len(err.splitlines()) == 1


def test_timed_serve_stops_with_an_error_when_the_simulation_fails(capsys):
    import argparse

    from labkit import models
    from labkit.labs import LABS, LabSpec, SessionSpec, register
    from labkit.labs.cli import lab_main
    from labkit.params import ParamSet

    def policy(m, d):
        if d.time > 0.05:
            raise RuntimeError("controller blew up")
        return np.zeros(m.nu)

    register("test-failing", "a lab whose controller fails")(
        lambda: LabSpec(SessionSpec(models.load("cartpole"), "cartpole", ParamSet(), policy=policy))
    )
    args = argparse.Namespace(
        name="test-failing", duration=30.0, host=None, port=0, log=None, seed=0
    )
    try:
        assert lab_main(args) == 1  # long before the 30 s of sim time
    finally:
        del LABS["test-failing"]
    assert "controller blew up" in capsys.readouterr().out


# ------------------------------------------------- mpc lab: planner settings as parameters

# (planner the lab starts with, parameter, a new in-range value)
PLANNER_SETTINGS = [
    ("mppi", "n_samples", 8),
    ("mppi", "exploration", 0.35),
    ("mppi", "temperature", 0.5),
    ("mppi", "knots", 3),
    ("mppi", "spline", "linear"),
    ("ilqg", "mu_init", 1e-2),
    ("ilqg", "line_search", "parallel"),
    ("ilqg", "horizon", 0.5),
]

# Out-of-range or ill-typed values for each new parameter.
BAD_VALUES = {
    "n_samples": [3, 1025, 8.5, math.nan],
    "exploration": [0.0, 0.005, 1.5, math.inf],
    "temperature": [0.0, 5e-4, 11.0, math.nan],
    "knots": [1, 17, 2.5],
    "spline": ["quintic"],
    "mu_init": [0.0, 1e-7, 1e4],
    "line_search": ["golden"],
}


def _wait_for(predicate, timeout=20.0):
    import time

    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(0.01)
    return predicate()


def test_lab_agent_is_the_mpc_agent_and_none_elsewhere():
    lab = labs.open("mpc", serve=False, task="particle", planner="sampling")
    try:
        assert lab.agent is lab.spec.agent
        assert lab.agent.planner_name == "sampling"
    finally:
        lab.stop()
    lab = labs.open("joint-pd", serve=False)
    try:
        assert lab.agent is None
    finally:
        lab.stop()


def test_mpc_lab_declares_the_planner_settings():
    from labkit.mpc import planners

    lab = labs.open("mpc", serve=False, task="cartpole-swingup", planner="mppi")
    try:
        for name in BAD_VALUES:
            assert name in lab.params
        # The sliders start at what the planner uses (the task's recommendation).
        for name in ("n_samples", "exploration", "temperature", "knots", "spline", "horizon"):
            assert lab.params[name] == lab.agent.settings[name], name
        spec = lab.params.spec
        assert spec("temperature").log and spec("exploration").log and spec("mu_init").log
        assert (spec("temperature").low, spec("temperature").high) == (1e-3, 10.0)
        assert (spec("exploration").low, spec("exploration").high) == (0.01, 1.0)
        assert (spec("n_samples").kind, spec("n_samples").low, spec("n_samples").high) == (
            "int",
            4,
            1024,
        )
        assert (spec("knots").kind, spec("knots").low, spec("knots").high) == ("int", 2, 16)
        assert set(spec("line_search").choices) == set(planners.PLANNERS["ilqg"].LINE_SEARCHES)
        assert "ignored by" in spec("temperature").doc and "mppi" in spec("temperature").doc
    finally:
        lab.stop()


@pytest.mark.parametrize("planner, name, value", PLANNER_SETTINGS)
def test_planner_setting_reaches_the_agent_through_the_session(planner, name, value):
    import threading

    lab = labs.open("mpc", serve=False, task="cartpole-swingup", planner=planner)
    seen = []
    lab.params.observe(lambda n, v: seen.append((n, v, threading.current_thread().name)))
    try:
        assert lab.agent.settings[name] != value
        lab.session.pause()
        lab.session.start()  # the simulation thread, paused: it still applies commands
        poster = threading.Thread(target=lab.session.set_param, args=(name, value))
        poster.start()
        poster.join()
        assert _wait_for(lambda: any(e["name"] == name for e in lab.session.events))
        assert lab.agent.settings[name] == value
        assert lab.params[name] == value
        assert seen == [(name, value, "labkit-session")]  # applied once, in the sim thread
        events = [e for e in lab.session.events if e["kind"] == "param" and e["name"] == name]
        assert [e["value"] for e in events] == [value]
        assert lab.session.error is None
        if name == "mu_init":
            assert lab.agent.planner.mu == value  # the schedule restarts at the new value
    finally:
        lab.stop()


@pytest.mark.parametrize("name", sorted(BAD_VALUES))
def test_out_of_range_planner_settings_raise_and_change_nothing(name):
    from labkit.errors import InvalidInputError

    planner = "ilqg" if name in ("mu_init", "line_search") else "mppi"
    lab = labs.open("mpc", serve=False, task="cartpole-swingup", planner=planner)
    try:
        settings, values = lab.agent.settings, lab.params.as_dict()
        for bad in BAD_VALUES[name]:
            with pytest.raises(InvalidInputError):
                lab.session.set_param(name, bad)
        assert lab.agent.settings == settings
        assert lab.params.as_dict() == values
        assert lab.session.events == []
    finally:
        lab.stop()


def test_settings_of_another_planner_are_harmless_and_sliders_follow_a_switch():
    lab = labs.open("mpc", serve=False, task="cartpole-swingup", planner="ilqg")
    try:
        before = lab.agent.settings
        lab.session.set_param("temperature", 2.0)  # MPPI's: iLQG ignores it
        lab.session.set_param("n_samples", 100)
        assert lab.agent.settings == before
        assert lab.session.error is None
        assert lab.params["temperature"] == 2.0
        lab.run(0.05)
        assert lab.session.error is None
        # Switching planner gives MPPI its own settings; the sliders follow,
        # each as a logged change after the switch.
        lab.session.set_param("planner", "mppi")
        assert lab.agent.planner_name == "mppi"
        for name in ("temperature", "n_samples", "exploration", "knots"):
            assert lab.params[name] == lab.agent.settings[name], name
        names = [e["name"] for e in lab.session.events if e["kind"] == "param"]
        assert names[:3] == ["temperature", "n_samples", "planner"]
        assert {"temperature", "n_samples"} <= set(names[3:])
        # Now the sliders drive MPPI.
        lab.session.set_param("temperature", 0.7)
        assert lab.agent.settings["temperature"] == 0.7
    finally:
        lab.stop()


def test_headless_mpc_run_with_changed_settings_writes_a_valid_log(tmp_path):
    changes = {"n_samples": 8, "knots": 3, "temperature": 0.5, "exploration": 0.3}
    lab = labs.open("mpc", serve=False, task="cartpole-swingup", planner="mppi", log=True)
    try:
        lab.run(0.05)
        for name, value in changes.items():
            lab.session.set_param(name, value)
        lab.session.set_param("horizon", 0.4)
        lab.run(0.15)
        assert lab.agent.settings["n_samples"] == 8
        assert lab.agent.stats is not None and np.isfinite(lab.agent.stats.cost)
        path = lab.save_log(tmp_path / "mpc.npz")
    finally:
        lab.stop()
    log = load_log(path)
    assert log.meta["lab"] == "mpc"
    assert np.all(np.isfinite(log.qpos)) and np.all(np.isfinite(log.ctrl))
    assert log.time.shape[0] > 10 and log.time[-1] > 0.15
    params = {e["name"]: e["value"] for e in log.events_of("param")}
    assert params == {**changes, "horizon": 0.4}
    assert all(e["time"] > 0.0 for e in log.events_of("param"))


# ------------------------------------------------- period overrides and the impedance target
def _count_calls(session, attr):
    calls: list[int] = []
    inner = getattr(session.stepper, attr)

    def counted(m, d):
        calls.append(session.stepper.step_count)
        return inner(m, d)

    setattr(session.stepper, attr, counted)
    return calls


@pytest.mark.parametrize("control_dt, expected", [(0.01, list(range(0, 100, 5))), (0.002, None)])
def test_open_with_control_dt_runs_the_policy_at_that_rate(control_dt, expected):
    lab = labs.open("joint-pd", serve=False, log=True, control_dt=control_dt)
    try:
        s = lab.session
        assert s.timestep == 0.002 and s.stepper.control_rate.period == control_dt
        calls = _count_calls(s, "policy")
        lab.run(0.2)
        assert calls == (expected if expected is not None else list(range(100)))
        ctrl = s.episode().ctrl
        for i, step in enumerate(calls):  # zero-order hold between control steps
            end = calls[i + 1] if i + 1 < len(calls) else 100
            assert np.all(ctrl[step:end] == ctrl[step])
        assert s.error is None
    finally:
        lab.stop()


def test_open_with_a_non_multiple_control_dt_keeps_the_average_rate():
    lab = labs.open("opspace", serve=False, control_dt=0.005)  # 2.5 physics steps
    try:
        calls = _count_calls(lab.session, "policy")
        lab.run(0.5)
        assert abs(len(calls) - 100) <= 1
        assert set(np.diff(calls).tolist()) == {2, 3}
    finally:
        lab.stop()


def test_open_with_slow_dt_runs_the_slow_layer_at_that_rate():
    lab = labs.open("joint-pd", serve=False, slow_dt=0.05)
    try:
        calls = _count_calls(lab.session, "slow")
        lab.run(0.2)
        assert calls == [0, 25, 50, 75]
    finally:
        lab.stop()
    if "mpc" in labs.names():
        lab = labs.open("mpc", serve=False, task="particle", planner="sampling", slow_dt=0.04)
        try:
            assert lab.session.stepper.slow_rate.period == 0.04 and lab.agent.plan_period == 0.04
        finally:
            lab.stop()


@pytest.mark.parametrize(
    "kw",
    [{"control_dt": v} for v in (0.0, -0.01, math.nan, math.inf, "fast", True, 0.001)]
    + [{"slow_dt": 0.0}, {"slow_dt": 0.001}],
)
def test_bad_periods_raise_and_leave_the_open_lab_running(kw):
    from labkit.errors import InvalidInputError
    from labkit.labs import lab as lab_module

    old = labs.open("joint-pd", serve=False)
    try:
        old.session.start()
        with pytest.raises(InvalidInputError, match="control_dt|slow_dt"):
            labs.open("joint-pd", serve=False, **kw)
        assert old.session.running and lab_module._OPEN["joint-pd"] is old
        assert old.session.stepper.control_rate.period == 0.002
    finally:
        old.stop()


def test_slow_dt_for_a_lab_without_a_slow_layer_is_refused():
    from labkit.errors import InvalidInputError

    with pytest.raises(InvalidInputError, match="no slow"):
        labs.open("opspace", serve=False, slow_dt=0.01)


def test_cli_control_dt(tmp_path, capsys):
    path = tmp_path / "pd.npz"
    argv = ["lab", "joint-pd", "--headless", "--duration", "0.1", "--control-dt", "0.01"]
    assert main([*argv, "--log", str(path)]) == 0
    log = load_log(path)
    assert log.meta["control_dt"] == pytest.approx(0.01)
    changes = np.flatnonzero(np.any(np.diff(log.ctrl, axis=0) != 0, axis=1)) + 1
    assert changes.size and np.all(changes % 5 == 0)  # held over 5-step (10 ms) periods
    capsys.readouterr()
    assert main(["lab", "joint-pd", "--headless", "--control-dt", "-1"]) == 2
    err = capsys.readouterr().err.strip()
    assert "control_dt" in err and len(err.splitlines()) == 1


@pytest.mark.skipif("impedance-push" not in labs.names(), reason="impedance controller missing")
def test_impedance_push_target_starts_and_resets_at_the_tool():
    from labkit.log import control_replay

    assert "starts" in labs.LABS["impedance-push"].doc  # the decision, in the lab's doc line
    lab = labs.open("impedance-push", serve=False, log=True)
    try:
        s = lab.session
        lab.run(0.5)
        lg = s.episode()
        assert lg.quantities()["pos_err_mm"].max() < 1e-6  # still until pushed
        assert np.abs(lg.qvel).max() < 1e-6
        s.set_mocap("target", pos=(0.5, 0.0, 0.5))  # the scene's default target
        lab.run(0.3)
        assert s.snapshot().quantities["pos_err_mm"] > 10.0
        s.reset("home")
        lab.run(0.2)
        assert s.snapshot().quantities["pos_err_mm"] < 1e-6
        assert control_replay(s.episode()).exact
    finally:
        lab.stop()


def test_a_new_planner_gets_its_sliders_from_its_tunables_without_a_lab_edit(monkeypatch):
    from typing import ClassVar

    from labkit.mpc import planners
    from labkit.mpc.planners.sampling import PredictiveSampling
    from labkit.mpc.planners.tunable import Setting

    class Toy(PredictiveSampling):
        name = "toy"
        declared: ClassVar[tuple] = (
            *PredictiveSampling.declared,
            Setting("toy_gain", 2.0, "a made-up gain", 0.5, 8.0, log=True, resets=("toy_state",)),
        )

    monkeypatch.setitem(planners.PLANNERS, "toy", Toy)
    lab = labs.open("mpc", serve=False, task="particle", planner="toy")
    try:
        spec = lab.params.spec("toy_gain")
        assert (spec.low, spec.high, spec.log) == (0.5, 8.0, True)
        assert "read by toy" in spec.doc and "ignored by" in spec.doc
        lab.agent.planner.toy_state = "adapted"
        lab.session.set_param("toy_gain", 4.0)  # applied between steps, logged
        assert lab.agent.settings["toy_gain"] == 4.0
        assert lab.agent.planner.toy_state is None  # what the tunable resets was restarted
        assert lab.session.events[-1]["name"] == "toy_gain"
    finally:
        lab.stop()


def test_tunables_restart_what_they_declare():
    from labkit.mpc import planners, tasks

    task = tasks.make("particle")
    ilqg = planners.make("ilqg", task, nthread=1)
    ilqg.mu = 123.0
    ilqg.set(mu_init=0.5)
    assert ilqg.mu == 0.5
    cem = planners.make("cem", task, nthread=1)
    cem.std = np.ones(3)
    cem.set(exploration=0.2)
    assert cem.std is None
    cem.std = np.ones(3)
    cem.set(n_samples=12)  # not a resetting setting: the adapted std stays
    assert cem.std is not None
    ilqg.close()
    cem.close()
