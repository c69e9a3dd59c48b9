"""Checks of exercise 10: control rates (chapter-end exercise 2, S2.5) (6 points).

The student writes a rate divider, a control loop with zero-order hold on a
1 ms physics step, and the three metrics of the exercise. The grader's
references: the divider rule of :class:`labkit.sim.Rate` (an integer multiple
of the timestep, else refused), a :class:`labkit.sim.Session` running the same
joint PD at the same control period, and :func:`labkit.log.rms_error`,
:func:`labkit.log.hf_energy` and ``max |tau|``.

| check | points | probe | what |
|---|---|---|---|
| ``ex10.divider`` | 2 | ``divider_at`` | steps per period; no multiple: refused |
| ``ex10.metrics`` | 2 | ``metrics_of`` | RMS error, peak torque, chatter of hidden logs |
| ``ex10.loop`` | 2 | ``loop_at`` | the loop's metrics = the session's |

Hidden inputs: random timesteps and periods (multiples and not), logs of the
session at a drawn rate and stiffness, and a drawn (rate, stiffness) for the
student's loop.
"""

from __future__ import annotations

from functools import lru_cache

import mujoco
import numpy as np

from labkit.grading.judge import Judge
from labkit.grading.probe import Student
from labkit.grading.registry import Exercise

EX = Exercise("ex10", "Control rates: one PD at 1000, 500 and 100 Hz")

#: The exercise's problem, restated here so that a student's edits cannot move it.
TIMESTEP = 0.001
AMP, FREQ = 0.3, 0.5
WAVE = np.array([1.0, 0.0, 0.0, 0.5, 0.0, 1.0, 0.0])
RATES = (1000, 500, 200, 100)


# ------------------------------------------------------------------ references (grader side)


def reference_divider(control_dt: float, timestep: float) -> int | None:
    """Steps per control period, or None when the period is no multiple of the step."""
    from labkit.sim import Rate

    return Rate(control_dt, timestep).divider


@lru_cache(maxsize=1)
def _plant():
    import labkit.models
    from labkit.robot import Arm

    model = labkit.models.load("panda")
    model.opt.timestep = TIMESTEP
    return model, Arm(model)


def reference_run(control_hz: float, kp: float, seconds: float) -> dict:
    """The session's run of the exercise's joint PD: time, q_des, q and tau per physics step."""
    from labkit.controllers import PDParams, joint_pd
    from labkit.sim import Session

    model, arm = _plant()
    home = arm.keyframe_q("home")
    params = PDParams(kp=kp)

    def target(t: float) -> np.ndarray:
        return home + AMP * np.sin(2 * np.pi * FREQ * t) * WAVE

    def policy(m: mujoco.MjModel, d: mujoco.MjData) -> np.ndarray:
        qd_des = 2 * np.pi * FREQ * AMP * np.cos(2 * np.pi * FREQ * d.time) * WAVE
        res = joint_pd(arm, d, target(d.time), params, qd_des=qd_des)
        return arm.ctrl_for(res.command, res.kind, d.ctrl)

    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, 0)
    s = Session(model, policy=policy, control_dt=1.0 / control_hz, data=data, log=True)
    s.run_for(seconds)
    lg = s.episode()
    return {
        "time": lg.time,
        "q_des": np.array([target(t) for t in lg.time]),
        "q": lg.qpos[:, arm.qpos_adr],
        "tau": lg.ctrl,
    }


def reference_metrics(q_err: np.ndarray, tau: np.ndarray) -> dict[str, float]:
    """labkit's RMS error, peak |tau| and chatter (RMS torque change per step)."""
    from labkit.log import hf_energy, rms_error

    return {
        "rms": rms_error(q_err),
        "peak": float(np.abs(tau).max()),
        "chatter": hf_energy(tau),
    }


def _metrics_dict(j: Judge, out, what: str) -> dict[str, float]:
    if not isinstance(out, dict) or set(out) != {"rms", "peak", "chatter"}:
        j.fail(f"{what} should return a dict with the keys 'rms', 'peak' and 'chatter'")
    return {k: float(j.array(out[k], f"{what}['{k}']", ())) for k in ("rms", "peak", "chatter")}


# ------------------------------------------------------------------ 1. the rate divider


def draw_periods(rng: np.random.Generator) -> dict:
    """Timesteps and periods: integer multiples, and some that are not."""
    cases = []
    for _ in range(4):
        dt = float(rng.choice([0.0005, 0.001, 0.002, 0.004]))
        cases.append([int(rng.integers(1, 25)) * dt, dt])
    for _ in range(3):
        dt = float(rng.choice([0.001, 0.002]))
        cases.append([(int(rng.integers(2, 20)) + float(rng.uniform(0.2, 0.8))) * dt, dt])
    order = rng.permutation(len(cases))
    return {"cases": [cases[i] for i in order]}


PUBLIC_PERIODS = {"cases": [[0.001, 0.001], [0.002, 0.001], [0.01, 0.001], [1 / 300, 0.001]]}


@EX.probe(draw_periods, public=PUBLIC_PERIODS)
def divider_at(student: Student, cases: list) -> list:
    """``rate_divider(control_dt, timestep)`` for each case; "refused" for a ValueError."""
    f = student.function("rate_divider")
    out = []
    for control_dt, timestep in cases:
        try:
            out.append(f(control_dt, timestep))
        except ValueError:
            out.append("refused")
    return out


@EX.check("divider", points=2, probe=divider_at)
def divider(j: Judge) -> None:
    """rate_divider gives the steps per control period and refuses a period that is no multiple."""
    outs = j.items(j.output, len(j.inputs["cases"]), "the cases")
    for (control_dt, timestep), got in zip(j.inputs["cases"], outs, strict=True):
        want = reference_divider(control_dt, timestep)
        case = f"control_dt = {1e3 * control_dt:.4g} ms on a {1e3 * timestep:g} ms step"
        if want is None:
            if got != "refused":
                j.fail(
                    f"{case}: the period is no integer multiple of the step, so rate_divider "
                    f"must raise ValueError; rounding the ratio would run the controller at "
                    f"the wrong rate"
                )
        elif got == "refused" or not isinstance(got, int | float) or got != want:
            j.fail(f"{case}: rate_divider should return the number of physics steps per period")


# ------------------------------------------------------------------ 2. the metrics


def draw_logs(rng: np.random.Generator) -> dict:
    """Two short logs of the session at a drawn rate and stiffness (one stable, one fast-rate)."""
    logs = []
    for hz in (int(rng.choice([1000, 500])), int(rng.choice([200, 100]))):
        run = reference_run(hz, float(rng.uniform(50.0, 1500.0)), 0.5)
        logs.append({"q_err": run["q_des"] - run["q"], "tau": run["tau"]})
    return {"logs": logs}


@EX.probe(draw_logs)
def metrics_of(student: Student, logs: list) -> list:
    """``tracking_metrics(q_err, tau)`` of each log."""
    f = student.function("tracking_metrics")
    return [f(np.array(lg["q_err"]), np.array(lg["tau"])) for lg in logs]


@EX.check("metrics", points=2, probe=metrics_of)
def metrics(j: Judge) -> None:
    """tracking_metrics gives RMS error, peak |torque| and chatter (RMS torque change per step)."""
    outs = j.items(j.output, len(j.inputs["logs"]), "the logs")
    for lg, out in zip(j.inputs["logs"], outs, strict=True):
        got = _metrics_dict(j, out, "tracking_metrics")
        want = reference_metrics(np.array(lg["q_err"]), np.array(lg["tau"]))
        for key, hint in (
            ("rms", "sqrt(mean over steps of ||q_des - q||^2), the norm over the joints"),
            ("peak", "max |tau| over steps and joints"),
            ("chatter", "sqrt(mean over steps of ||tau[t+1] - tau[t]||^2)"),
        ):
            if not np.isclose(got[key], want[key], rtol=1e-6, atol=1e-9):
                j.fail(f"tracking_metrics['{key}'] is not {hint}")


# ------------------------------------------------------------------ 3. the loop


def draw_run(rng: np.random.Generator) -> dict:
    """A rate and a stiffness for the student's loop."""
    return {"control_hz": int(rng.choice(RATES)), "kp": float(rng.uniform(50.0, 1500.0))}


@EX.probe(draw_run, public={"control_hz": 100, "kp": 300.0}, timeout=120)
def loop_at(student: Student, control_hz: int, kp: float) -> dict:
    """``run_pd(control_hz, kp, 1.0)``: time, q_des, q, tau."""
    time, q_des, q, tau = student.call("run_pd", control_hz, kp, 1.0)
    return {"time": time, "q_des": q_des, "q": q, "tau": tau}


@EX.check("loop", points=2, probe=loop_at)
def loop(j: Judge) -> None:
    """run_pd holds the torque between updates; its RMS error, peak, chatter = the session's."""
    hz, kp = j.inputs["control_hz"], j.inputs["kp"]
    ref = reference_run(hz, kp, 1.0)
    n = len(ref["time"])
    j.close("time", j.output["time"], ref["time"], rtol=0, atol=1e-9)
    q_des = j.array(j.output["q_des"], "q_des", (n, 7))
    q = j.array(j.output["q"], "q", (n, 7))
    tau = j.array(j.output["tau"], "tau", (n, 7))
    j.close("q_des", q_des, ref["q_des"], rtol=1e-9, atol=1e-9)
    got = reference_metrics(q_des - q, tau)
    want = reference_metrics(ref["q_des"] - ref["q"], ref["tau"])
    k = round(1000 / hz)
    changes = np.count_nonzero(np.any(np.diff(tau, axis=0) != 0, axis=1))
    if k > 1 and changes > 1.5 * len(tau) / k:
        j.fail(
            f"at {hz} Hz the torque should change only every {k} physics steps (zero-order "
            f"hold), but it changes {changes} times in {len(tau)} steps"
        )
    for key, name in (("rms", "RMS error"), ("peak", "peak torque"), ("chatter", "chatter")):
        if not np.isclose(got[key], want[key], rtol=0.02, atol=1e-6):
            j.fail(
                f"at {hz} Hz, Kp = {kp:.0f}: the {name} of your run is "
                f"{100 * (got[key] / want[key] - 1):+.1f} % off the session's (step order: "
                f"mj_step1, the PD when the divider says so, log, mj_step2)"
            )


# ------------------------------------------------------------------ written answers

EX.written(
    "q1",
    "At which rate does the PD chatter at Kp = 300, and why does the same gain work at 1 kHz?",
    "At 100 Hz (and 200 Hz for stiffer gains): the sampled loop's stability depends on "
    "omega_n * T (T the control period, omega_n = sqrt(Kp / M)); with zero-order hold the torque "
    "acts on a state up to T old, and the derivative term on an old velocity. Full marks for "
    "naming the sampling delay / omega_n T and the measured numbers; half for 'the rate is too "
    "low' without why.",
)
