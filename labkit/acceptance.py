"""The capstone testbed's acceptance suite: the chapter's seven items (S2.14, exercise 14).

The student assembles ``interactive_control_lab/``, a small package on top of
labkit's session and viewer, and this suite checks it *from outside*, only
through the session's command API and its episode log. The package exports

* ``build(run, **options) -> testbed`` for ``run`` in :data:`RUNS`, with the
  options ``control_dt``, ``render_dt``, ``stiffness``, ``push_force`` and
  ``push_duration`` (any of them left out: the run's default). The testbed
  holds ``session`` (a :class:`labkit.sim.Session` with logging on),
  ``key(k)`` (the chapter's keys: space pause / resume, ``.`` single step,
  ``r`` reset, ``[`` / ``]`` stiffness down / up, ``p`` push; it returns the
  command's id), and the names ``stiffness`` (the parameter the brackets
  scale), ``target`` (the mocap body), ``tool`` (the end-effector site) and
  ``mode`` (a key of :data:`MODES`);
* ``tool_path(log, site) -> (T, 3)``: its state replay, the site's position
  at every logged row.

Each item is a *measurement* (it drives the testbed and returns plain data)
and a *judgement* (it raises :class:`AcceptanceFailure`, whose message starts
with the item's number and name). The grader (``labkit.grading.checks.ex14``)
runs the same two halves, the measurement in the student's kernel on drawn
parameters; :func:`run_suite` runs them on :data:`PUBLIC` from a notebook, and
``python -m pytest <this file>`` does the same as a pytest suite
(``LABKIT_TESTBED`` names the package, ``interactive_control_lab`` by default).
"""

from __future__ import annotations

import importlib
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from labkit.errors import LabkitError
from labkit.i18n import t

#: The chapter's three runs.
RUNS = ("viewer_pd", "impedance_push", "mink_ik")
#: What the log's ``mode`` column holds for each controller mode.
MODES = {"joint_pd": 0, "impedance": 1, "ik": 2}
#: Each run's mode.
RUN_MODE = {"viewer_pd": "joint_pd", "impedance_push": "impedance", "mink_ik": "ik"}


class AcceptanceFailure(LabkitError, AssertionError):
    """An acceptance item does not hold; the message names the item and what failed."""


@dataclass(frozen=True)
class Item:
    """One acceptance item: its number and name, how it is measured and judged."""

    number: int
    key: str
    title: str
    measure: Callable[..., dict]
    judge: Callable[[dict, dict], None]

    def fail(self, what: str) -> None:
        """Raise the item's failure: ``"item N (title): what"``."""
        raise AcceptanceFailure(f"acceptance item {self.number} ({self.title}): {what}")


def _arr(v: Any) -> np.ndarray:
    return np.asarray(v, dtype=float)


def _guarded(measure: Callable[..., dict]) -> Callable[..., dict]:
    """A measurement that reports the testbed's exception as data (the judge names the item)."""

    def run(pkg: Any, params: dict) -> dict:
        try:
            return measure(pkg, **params)
        except NotImplementedError:  # an unwritten part: the grader says "not implemented yet"
            raise
        except Exception as exc:  # the student's code: any exception is a finding
            return {"error": f"{type(exc).__name__}: {exc}"}

    run.__name__ = measure.__name__
    run.__doc__ = measure.__doc__
    return run


def _tool(tb: Any, data: Any) -> np.ndarray:
    return np.array(data.site(tb.tool).xpos)


# -- item 1: pause, single step, reset ------------------------------------------------


@_guarded
def measure_pause(pkg: Any, steps: int) -> dict:
    """Run the viewer-PD testbed in the background; space, ``steps`` times ``.``, ``r``, space."""
    tb = pkg.build("viewer_pd")
    s = tb.session
    q_start = s.data.qpos.copy()
    s.start()
    try:
        time.sleep(0.05)
        s.wait_applied(tb.key(" "), timeout=5.0)
        paused = bool(s.paused)
        t1 = s.snapshot().time
        time.sleep(0.05)
        t2 = s.snapshot().time
        before = int(s.total_steps)
        for _ in range(steps):
            s.wait_applied(tb.key("."), timeout=5.0)
        stepped = int(s.total_steps) - before
        t3 = s.snapshot().time
        s.wait_applied(tb.key("r"), timeout=5.0)
        snap = s.snapshot()
        t4, q4 = snap.time, snap.qpos.copy()
        s.wait_applied(tb.key(" "), timeout=5.0)
        time.sleep(0.05)
        t5, resumed = s.snapshot().time, not s.paused
    finally:
        s.stop()
    return {
        "paused": paused,
        "held": [t1, t2],
        "stepped": stepped,
        "step_time": t3 - t2,
        "timestep": float(s.model.opt.timestep),
        "reset_time": t4,
        "reset_gap": float(np.max(np.abs(q4 - q_start))),
        "resumed": [bool(resumed), t5],
    }


def judge_pause(m: dict, params: dict) -> None:
    item = ITEMS["pause"]
    if "error" in m:
        item.fail(f"the testbed raised {m['error']}")
    if not m["paused"]:
        item.fail("space did not pause the session (session.paused is still False)")
    t1, t2 = m["held"]
    if t2 != t1:
        item.fail(f"paused, the simulation still advanced ({t2 - t1:.4f} s in 50 ms of wall time)")
    n = params["steps"]
    if m["stepped"] != n:
        item.fail(f"{n} presses of '.' took {m['stepped']} steps: each press is one step")
    if abs(m["step_time"] - n * m["timestep"]) > 1e-9:
        item.fail(f"{n} single steps moved sim time by {m['step_time']:.6f} s, not {n} timesteps")
    if m["reset_time"] != 0.0:
        item.fail(f"after 'r' the sim time is {m['reset_time']:.4f} s, not 0")
    if m["reset_gap"] > 1e-12:
        item.fail(
            f"'r' does not go back to the run's start (qpos differs by {m['reset_gap']:.3g}): "
            f"reset to the run's keyframe, not to qpos0"
        )
    resumed, t5 = m["resumed"]
    if not resumed or t5 <= 0.0:
        item.fail("a second space did not resume the simulation")


# -- item 2: the stiffness keys ---------------------------------------------------------


@_guarded
def measure_stiffness(pkg: Any, stiffness: float, ups: int, downs: int, offset: list) -> dict:
    """``ups`` presses of ``]`` then ``downs`` of ``[`` on the impedance testbed; what is logged."""
    out: dict = {}
    ctrl = []
    for presses in (0, ups):
        tb = pkg.build("impedance_push", stiffness=stiffness)
        s = tb.session
        s.set_mocap(tb.target, pos=_tool(tb, s.data) + np.asarray(offset))
        for _ in range(presses):
            tb.key("]")
        s.step_once()
        ctrl.append(s.data.ctrl.copy())
    s.run_for(0.01)
    values = [float(s.params[tb.stiffness])]  # after the ups (the log's start is below)
    for _ in range(downs):
        tb.key("[")
        s.run_for(0.01)
        values.append(float(s.params[tb.stiffness]))
    log = s.episode()
    out["name"] = tb.stiffness
    out["start"] = float(log.meta["params"][tb.stiffness])
    out["values"] = values
    out["events"] = [
        [ev["step"], ev["name"], ev["value"]] for ev in log.events if ev["kind"] == "param"
    ]
    out["ctrl"] = [c.tolist() for c in ctrl]
    return out


def judge_stiffness(m: dict, params: dict) -> None:
    item = ITEMS["stiffness"]
    if "error" in m:
        item.fail(f"the testbed raised {m['error']}")
    k0, ups, downs = params["stiffness"], params["ups"], params["downs"]
    if abs(m["start"] - k0) > 1e-9 * k0:
        item.fail(f"build(stiffness={k0:g}) starts with {m['name']} = {m['start']:g}")
    logged = [e for e in m["events"] if e[1] == m["name"]]
    if len(logged) != ups + downs:
        item.fail(
            f"{ups + downs} bracket presses, {len(logged)} logged changes of {m['name']!r}: "
            f"change the parameter with session.set_param, which logs each change"
        )
    seq = [float(e[2]) for e in logged]
    factor = seq[0] / k0
    if not factor > 1.0:
        item.fail(f"']' changed {m['name']} from {k0:g} to {seq[0]:g}: it must raise it")
    want = [k0 * factor ** (i + 1) for i in range(ups)]
    want += [want[-1] / factor ** (i + 1) for i in range(downs)]
    if not np.allclose(seq, want, rtol=1e-9):
        item.fail(
            f"the logged values {np.round(seq, 3).tolist()} are not one factor per press "
            f"(']' multiplies, '[' divides by the same factor)"
        )
    if not np.allclose(m["values"], seq[ups - 1 :], rtol=1e-12):
        item.fail("the session's parameter is not the logged value after a press")
    a, b = _arr(m["ctrl"][0]), _arr(m["ctrl"][1])
    if np.array_equal(a, b):
        item.fail(
            f"the controller's output is the same at {k0:g} and {want[ups - 1]:g}: it does not "
            f"read {m['name']!r} from the session's parameters at each control step"
        )


# -- item 3: a mocap drag moves the end effector -------------------------------------------


@_guarded
def measure_drag(pkg: Any, offset: list, seconds: float) -> dict:
    """Drag the mink-IK testbed's target by ``offset``; the tool's distance to it over time."""
    tb = pkg.build("mink_ik")
    s = tb.session
    goal = _tool(tb, s.data) + np.asarray(offset)
    s.set_mocap(tb.target, pos=goal)
    dist = [float(np.linalg.norm(_tool(tb, s.data) - goal))]
    for _ in range(int(round(seconds / 0.1))):
        s.run_for(0.1)
        dist.append(float(np.linalg.norm(_tool(tb, s.data) - goal)))
    return {"distance": dist}


def judge_drag(m: dict, params: dict) -> None:
    item = ITEMS["drag"]
    if "error" in m:
        item.fail(f"the testbed raised {m['error']}")
    d = m["distance"]
    if not d[-1] < 0.25 * d[0] or d[-1] > 0.02:
        item.fail(
            f"the target was dragged {1e3 * d[0]:.0f} mm away; after {params['seconds']:g} s the "
            f"tool is still {1e3 * d[-1]:.0f} mm from it: the IK must track the mocap target "
            f"(read data.mocap_pos every control step)"
        )


# -- item 4: control and render rates set independently --------------------------------------


@_guarded
def measure_rates(pkg: Any, control_dt: float, render_dt: list) -> dict:
    """The viewer-PD testbed at one control period and two render periods, pushed at the start."""
    runs = []
    for r in render_dt:
        tb = pkg.build("viewer_pd", control_dt=control_dt, render_dt=r)
        s = tb.session
        tb.key("p")
        s.run_for(0.2)
        log = s.episode()
        runs.append(
            {
                "control_period": float(s.control_rate.period),
                "render_dt": float(s.render_dt),
                "timestep": float(s.model.opt.timestep),
                "ctrl": log.ctrl.tolist(),
                "qpos": log.qpos.tolist(),
            }
        )
    return {"runs": runs}


def judge_rates(m: dict, params: dict) -> None:
    item = ITEMS["rates"]
    if "error" in m:
        item.fail(f"the testbed raised {m['error']}")
    c = params["control_dt"]
    for run, r in zip(m["runs"], params["render_dt"], strict=True):
        if abs(run["control_period"] - c) > 1e-12:
            item.fail(
                f"build(control_dt={c:g}) runs the controller every {run['control_period']:g} s"
            )
        if abs(run["render_dt"] - r) > 1e-12:
            item.fail(f"build(render_dt={r:.4g}) renders every {run['render_dt']:.4g} s")
        k = int(round(c / run["timestep"]))
        ctrl = _arr(run["ctrl"])
        changed = np.flatnonzero(np.any(ctrl[1:] != ctrl[:-1], axis=1)) + 1
        if np.any(changed % k):
            item.fail(
                f"ctrl changes between control periods (row {int(changed[changed % k != 0][0])}): "
                f"at control_dt={c:g} the controller runs every {k} physics steps and its output "
                f"is held in between"
            )
        if len(changed) < 0.8 * ((len(ctrl) - 1) // k):
            item.fail(
                "the pushed arm's ctrl rarely changes: the controller does not run every period"
            )
    a, b = (_arr(run["qpos"]) for run in m["runs"])
    if a.shape != b.shape or not np.array_equal(a, b):
        item.fail(
            "the render period changes the physics: rendering must never step or write MjData"
        )


# -- item 5: a push key makes a short pulse whose window is logged ---------------------------


@_guarded
def measure_push(pkg: Any, push_force: float, push_duration: float, at: float) -> dict:
    """Press ``p`` on the impedance testbed at ``at`` s; the log's pushes and applied forces."""
    tb = pkg.build("impedance_push", push_force=push_force, push_duration=push_duration)
    s = tb.session
    s.run_for(at)
    tb.key("p")
    s.run_for(push_duration + 0.1)
    log = s.episode()
    force = np.linalg.norm(log.xfrc_applied[:, :, :3], axis=2).sum(axis=1)
    return {
        "events": [[ev["step"], ev["name"], ev["value"]] for ev in log.events_of("push")],
        "force": force.tolist(),
        "timestep": float(s.model.opt.timestep),
    }


def judge_push(m: dict, params: dict) -> None:
    item = ITEMS["push"]
    if "error" in m:
        item.fail(f"the testbed raised {m['error']}")
    if len(m["events"]) != 1:
        item.fail(
            f"one press of 'p' gave {len(m['events'])} logged pushes: push with session.push "
            f"(logged with its window), once per press"
        )
    step, _, value = m["events"][0]
    f = _arr(m["force"])
    rows = np.flatnonzero(f > 0)
    n = max(1, int(round(params["push_duration"] / m["timestep"])))
    if len(rows) == 0 or np.any(np.diff(rows) != 1):
        item.fail("the applied force is not one pulse (one window of consecutive steps)")
    if len(rows) != n or rows[0] != step:
        item.fail(
            f"the pulse lasts {len(rows)} steps from row {rows[0]}; push_duration="
            f"{params['push_duration']:g} s is {n} steps from the press (row {step})"
        )
    if abs(float(value["duration"]) - params["push_duration"]) > 1e-12:
        item.fail("the logged push window is not the push's duration")
    if not np.allclose(f[rows], params["push_force"], rtol=1e-9):
        item.fail(
            f"the pulse's force is {f[rows].max():.3g} N, not push_force={params['push_force']:g} N"
        )


# -- item 6: the log holds time / qpos / qvel / ctrl / target / mode ----------------------------


@_guarded
def measure_log(pkg: Any, offset: list) -> dict:
    """The impedance testbed's log of a run whose target moves half way through."""
    tb = pkg.build("impedance_push")
    s = tb.session
    s.run_for(0.05)
    s.set_mocap(tb.target, pos=_tool(tb, s.data) + np.asarray(offset))
    s.run_for(0.05)
    log = s.episode()
    mid = int(s.model.body(tb.target).mocapid[0])
    out: dict = {"mode": tb.mode, "T": log.T, "keys": sorted(log.arrays)}
    out["target_mocap"] = log.mocap_pos[:, mid].tolist()
    for key in ("q_target", "q_mode"):
        if key in log:
            out[key] = log[key].tolist()
    return out


def judge_log(m: dict, params: dict) -> None:
    item = ITEMS["log"]
    if "error" in m:
        item.fail(f"the testbed raised {m['error']}")
    missing = [
        k for k in ("time", "qpos", "qvel", "ctrl", "q_target", "q_mode") if k not in m["keys"]
    ]
    if missing:
        item.fail(
            f"the log has no {', '.join(missing)} (target and mode are logged by your quantities "
            f"hook as 'target' and 'mode')"
        )
    target, want = _arr(m["q_target"]), _arr(m["target_mocap"])
    if target.shape != want.shape or not np.allclose(target, want, rtol=0, atol=1e-12):
        item.fail("the logged target is not the mocap target's position at each row")
    if m["mode"] != "impedance":
        item.fail(f"the impedance run says its mode is {m['mode']!r}, not 'impedance'")
    mode = _arr(m["q_mode"]).reshape(-1)
    if mode.shape != (m["T"],) or np.any(mode != MODES["impedance"]):
        item.fail(f"the logged mode is not {MODES['impedance']} (MODES['impedance']) at every row")


# -- item 7: a state replay reproduces the run -----------------------------------------------------


@_guarded
def measure_replay(pkg: Any, offset: list, push_force: float, every: int) -> dict:
    """Record the tool every ``every`` steps of a dragged, pushed run; replay the log's states."""
    from labkit.log import control_replay

    tb = pkg.build("impedance_push", push_force=push_force)
    s = tb.session
    rows, seen = [], []
    script = {30: ("drag", offset), 90: ("push", None)}
    for k in range(0, 240, every):
        if k in script:
            kind, value = script[k]
            if kind == "drag":
                s.set_mocap(tb.target, pos=_tool(tb, s.data) + np.asarray(value))
            else:
                tb.key("p")
        rows.append(int(s.total_steps))  # the snapshot: the state the viewer shows now
        seen.append(s.snapshot().site_xpos[s.model.site(tb.tool).id].tolist())
        s.step_once(every)
    log = s.episode()
    path = np.asarray(pkg.tool_path(log, tb.tool), dtype=float)
    return {
        "rows": rows,
        "seen": seen,
        "T": log.T,
        "path": path.tolist(),
        "control_exact": bool(control_replay(log).exact),
    }


def judge_replay(m: dict, params: dict) -> None:
    item = ITEMS["replay"]
    if "error" in m:
        item.fail(f"the testbed raised {m['error']}")
    path = _arr(m["path"])
    if path.shape != (m["T"], 3):
        item.fail(
            f"tool_path(log, site) gave shape {path.shape}, not ({m['T']}, 3): one row per log row"
        )
    gap = np.abs(path[m["rows"]] - _arr(m["seen"])).max(axis=1)
    if np.any(gap > 1e-9):
        i = int(np.argmax(gap > 1e-9))
        item.fail(
            f"the state replay's tool differs from the run's at row {m['rows'][i]} by "
            f"{1e3 * gap[i]:.2f} mm: write that row's qpos (and mocap), then mj_forward"
        )
    if not m["control_exact"]:
        item.fail(
            "the log does not reproduce the run under a control replay: an input bypassed "
            "the session"
        )


ITEMS: dict[str, Item] = {
    it.key: it
    for it in (
        Item(1, "pause", "pause / single step / reset", measure_pause, judge_pause),
        Item(2, "stiffness", "stiffness keys [ and ], logged", measure_stiffness, judge_stiffness),
        Item(3, "drag", "mocap drag moves the end effector", measure_drag, judge_drag),
        Item(4, "rates", "control and render rates independent", measure_rates, judge_rates),
        Item(5, "push", "push key: a short pulse, its window logged", measure_push, judge_push),
        Item(6, "log", "log holds time/qpos/qvel/ctrl/target/mode", measure_log, judge_log),
        Item(7, "replay", "state replay reproduces the run", measure_replay, judge_replay),
    )
}

#: The suite's public parameters (the grader draws hidden ones of the same kinds).
PUBLIC: dict[str, dict] = {
    "pause": {"steps": 5},
    "stiffness": {"stiffness": 300.0, "ups": 2, "downs": 1, "offset": [0.0, 0.05, 0.0]},
    "drag": {"offset": [0.0, 0.08, -0.04], "seconds": 1.0},
    "rates": {"control_dt": 0.004, "render_dt": [1 / 30, 1 / 60]},
    "push": {"push_force": 40.0, "push_duration": 0.15, "at": 0.1},
    "log": {"offset": [0.0, 0.05, -0.03]},
    "replay": {"offset": [0.0, 0.06, -0.03], "push_force": 40.0, "every": 5},
}


def check_item(pkg: Any, key: str, params: dict | None = None) -> None:
    """Measure and judge one item on ``pkg`` (raises :class:`AcceptanceFailure`)."""
    item = ITEMS[key]
    params = PUBLIC[key] if params is None else params
    item.judge(item.measure(pkg, params), params)


def run_suite(pkg: Any) -> dict[str, str | None]:
    """Every item on its public parameters; print a line per item, return ``{key: failure}``."""
    results: dict[str, str | None] = {}
    for key, item in ITEMS.items():
        try:
            check_item(pkg, key)
            results[key] = None
        except AcceptanceFailure as exc:
            results[key] = str(exc)
        except NotImplementedError as exc:  # an exercise's unwritten part
            results[key] = f"not implemented yet ({exc})"
        line = t(
            "ok   {number}. {title}" if results[key] is None else "FAIL {number}. {title}",
            number=item.number,
            title=t(item.title),
        )
        print(line + ("" if results[key] is None else f"\n     {results[key]}"))
    held = sum(v is None for v in results.values())
    print(t("{held} of {total} acceptance items hold", held=held, total=len(ITEMS)))
    return results


def pytest_suite(package: str = "interactive_control_lab", cwd: str | None = None) -> int:
    """Run this file under pytest in a fresh interpreter on ``package``; print the summary.

    ``package`` must be importable from ``cwd`` (default: the current folder,
    where a notebook's ``%%writefile`` cells put it). Returns pytest's exit
    code (0: every item holds).
    """
    import subprocess
    import sys

    where = cwd or os.getcwd()
    cmd = [sys.executable, "-m", "pytest", __file__, "-q", "-p", "no:cacheprovider"]
    cmd += ["--noconftest", "-o", "addopts=", "--rootdir", where, "-W", "ignore", "--tb=line"]
    env = {**os.environ, "LABKIT_TESTBED": package}
    done = subprocess.run(cmd, cwd=where, env=env, capture_output=True, text=True, check=False)
    lines = [ln for ln in done.stdout.splitlines() if ln.strip()]
    failed = [ln.split("AcceptanceFailure: ", 1)[-1] for ln in lines if "AcceptanceFailure" in ln]
    failed += [ln for ln in lines if ln.startswith(("FAILED", "ERROR"))]
    print("\n".join(dict.fromkeys(failed + lines[-1:])))
    return done.returncode


def _package() -> Any:
    return importlib.import_module(os.environ.get("LABKIT_TESTBED", "interactive_control_lab"))


def _pytest_items() -> list:  # pragma: no cover - collected only under pytest
    import pytest

    return [pytest.param(k, id=f"{it.number}-{k}") for k, it in ITEMS.items()]


try:  # the pytest form: `python -m pytest path/to/labkit/acceptance.py`
    import pytest as _pytest

    @_pytest.mark.parametrize("key", _pytest_items())
    def test_acceptance(key: str) -> None:
        """One acceptance item on the package ``LABKIT_TESTBED`` names."""
        check_item(_package(), key)

except ImportError:  # pragma: no cover - pytest is a test dependency
    pass
