"""The acceptance items' judgements: raise :class:`AcceptanceFailure` naming the item."""

from __future__ import annotations

import numpy as np

from labkit.acceptance.base import MODES, Verdict, as_array

# -- item 1: pause, single step, reset ------------------------------------------------


def judge_pause(m: dict, params: dict) -> None:
    item = Verdict("pause")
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


def judge_stiffness(m: dict, params: dict) -> None:
    item = Verdict("stiffness")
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
    a, b = as_array(m["ctrl"][0]), as_array(m["ctrl"][1])
    if np.array_equal(a, b):
        item.fail(
            f"the controller's output is the same at {k0:g} and {want[ups - 1]:g}: it does not "
            f"read {m['name']!r} from the session's parameters at each control step"
        )


# -- item 3: a mocap drag moves the end effector -------------------------------------------


def judge_drag(m: dict, params: dict) -> None:
    item = Verdict("drag")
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


def judge_rates(m: dict, params: dict) -> None:
    item = Verdict("rates")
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
        ctrl = as_array(run["ctrl"])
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
    a, b = (as_array(run["qpos"]) for run in m["runs"])
    if a.shape != b.shape or not np.array_equal(a, b):
        item.fail(
            "the render period changes the physics: rendering must never step or write MjData"
        )


# -- item 5: a push key makes a short pulse whose window is logged ---------------------------


def judge_push(m: dict, params: dict) -> None:
    item = Verdict("push")
    if "error" in m:
        item.fail(f"the testbed raised {m['error']}")
    if len(m["events"]) != 1:
        item.fail(
            f"one press of 'p' gave {len(m['events'])} logged pushes: push with session.push "
            f"(logged with its window), once per press"
        )
    step, _, value = m["events"][0]
    f = as_array(m["force"])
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


def judge_log(m: dict, params: dict) -> None:
    item = Verdict("log")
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
    target, want = as_array(m["q_target"]), as_array(m["target_mocap"])
    if target.shape != want.shape or not np.allclose(target, want, rtol=0, atol=1e-12):
        item.fail("the logged target is not the mocap target's position at each row")
    if m["mode"] != "impedance":
        item.fail(f"the impedance run says its mode is {m['mode']!r}, not 'impedance'")
    mode = as_array(m["q_mode"]).reshape(-1)
    if mode.shape != (m["T"],) or np.any(mode != MODES["impedance"]):
        item.fail(f"the logged mode is not {MODES['impedance']} (MODES['impedance']) at every row")


# -- item 7: a state replay reproduces the run -----------------------------------------------------


def judge_replay(m: dict, params: dict) -> None:
    item = Verdict("replay")
    if "error" in m:
        item.fail(f"the testbed raised {m['error']}")
    path = as_array(m["path"])
    if path.shape != (m["T"], 3):
        item.fail(
            f"tool_path(log, site) gave shape {path.shape}, not ({m['T']}, 3): one row per log row"
        )
    gap = np.abs(path[m["rows"]] - as_array(m["seen"])).max(axis=1)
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
