"""The acceptance items' measurements: drive the student's testbed, return plain data.

Each runs in the student's kernel (the grader's probe) or the notebook's; it
only calls ``pkg.build``, the testbed's ``key`` and the session's command API,
and reads the episode log.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from labkit.acceptance.base import guarded, tool_position

# -- item 1: pause, single step, reset ------------------------------------------------


@guarded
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
        before = int(s.stepper.total_steps)
        for _ in range(steps):
            s.wait_applied(tb.key("."), timeout=5.0)
        stepped = int(s.stepper.total_steps) - before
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


# -- item 2: the stiffness keys ---------------------------------------------------------


@guarded
def measure_stiffness(pkg: Any, stiffness: float, ups: int, downs: int, offset: list) -> dict:
    """``ups`` presses of ``]`` then ``downs`` of ``[`` on the impedance testbed; what is logged."""
    out: dict = {}
    ctrl = []
    for presses in (0, ups):
        tb = pkg.build("impedance_push", stiffness=stiffness)
        s = tb.session
        s.set_mocap(tb.target, pos=tool_position(tb, s.data) + np.asarray(offset))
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


# -- item 3: a mocap drag moves the end effector -------------------------------------------


@guarded
def measure_drag(pkg: Any, offset: list, seconds: float) -> dict:
    """Drag the mink-IK testbed's target by ``offset``; the tool's distance to it over time."""
    tb = pkg.build("mink_ik")
    s = tb.session
    goal = tool_position(tb, s.data) + np.asarray(offset)
    s.set_mocap(tb.target, pos=goal)
    dist = [float(np.linalg.norm(tool_position(tb, s.data) - goal))]
    for _ in range(int(round(seconds / 0.1))):
        s.run_for(0.1)
        dist.append(float(np.linalg.norm(tool_position(tb, s.data) - goal)))
    return {"distance": dist}


# -- item 4: control and render rates set independently --------------------------------------


@guarded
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
                "control_period": float(s.stepper.control_rate.period),
                "render_dt": float(s.render_dt),
                "timestep": float(s.model.opt.timestep),
                "ctrl": log.ctrl.tolist(),
                "qpos": log.qpos.tolist(),
            }
        )
    return {"runs": runs}


# -- item 5: a push key makes a short pulse whose window is logged ---------------------------


@guarded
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


# -- item 6: the log holds time / qpos / qvel / ctrl / target / mode ----------------------------


@guarded
def measure_log(pkg: Any, offset: list) -> dict:
    """The impedance testbed's log of a run whose target moves half way through."""
    tb = pkg.build("impedance_push")
    s = tb.session
    s.run_for(0.05)
    s.set_mocap(tb.target, pos=tool_position(tb, s.data) + np.asarray(offset))
    s.run_for(0.05)
    log = s.episode()
    mid = int(s.model.body(tb.target).mocapid[0])
    out: dict = {"mode": tb.mode, "T": log.T, "keys": sorted(log.arrays)}
    out["target_mocap"] = log.mocap_pos[:, mid].tolist()
    for key in ("q_target", "q_mode"):
        if key in log:
            out[key] = log[key].tolist()
    return out


# -- item 7: a state replay reproduces the run -----------------------------------------------------


@guarded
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
                s.set_mocap(tb.target, pos=tool_position(tb, s.data) + np.asarray(value))
            else:
                tb.key("p")
        rows.append(int(s.stepper.total_steps))  # the snapshot: the state the viewer shows now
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
