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
| ``ex10.loop`` | 2 | ``loop_at`` | the loop's log = the session's, row by row |

Hidden inputs, each draw: periods typed as decimals that are integer multiples
of the step but whose ratio is not an integer in floating point (``0.043 /
0.001`` is ``42.99999999999999``, ``0.009 // 0.001`` is ``8.0``), plain
multiples and periods that are no multiple; two logs of the session at a
drawn rate and stiffness (mirrored where needed so that the largest ``|tau|``
is a negative torque); and a drawn stiffness at a rate below 1 kHz for the
student's loop, whose every row (time, target, joint angles, the torque
applied in that step) is compared with the session's, so holding, logging
one step late and a PD computed on a stale state show at any rate.
"""

from __future__ import annotations

from functools import lru_cache
from typing import Any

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


@lru_cache(maxsize=256)
def reference_run(control_hz: float, kp: float, seconds: float) -> dict:
    """The session's run of the exercise's joint PD: time, q_des, q and tau per physics step.

    Cached: the grader draws the same runs for every submission of a seed (do
    not modify the arrays).
    """
    from labkit.controllers import PDParams, joint_pd
    from labkit.sim import Session, controller_policy

    model, arm = _plant()
    home = arm.keyframe_q("home")
    params = PDParams(kp=kp)

    def target(t: float) -> np.ndarray:
        return home + AMP * np.sin(2 * np.pi * FREQ * t) * WAVE

    def control(d: mujoco.MjData) -> Any:
        qd_des = 2 * np.pi * FREQ * AMP * np.cos(2 * np.pi * FREQ * d.time) * WAVE
        return joint_pd(arm, d, target(d.time), params, qd_des=qd_des)

    policy = controller_policy(arm, control)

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

#: Physics steps the divider is asked about (a 0.1 ms step makes traps likelier).
STEPS = (0.0001, 0.0005, 0.001, 0.002)


def _typed(k: int, dt: float) -> float:
    """``k * dt`` as a student types it: the decimal literal (``0.043``), not the product."""
    return float(f"{k * dt:.10g}")


def _trap(rng: np.random.Generator, fails) -> list[float]:
    """An integer multiple, typed as a decimal, on which ``fails(period, dt, k)`` is true."""
    while True:
        dt = float(rng.choice(STEPS))
        for k in rng.permutation(np.arange(2, 200)):
            p = _typed(int(k), dt)
            if fails(p, dt, int(k)):
                return [p, dt]


def draw_periods(rng: np.random.Generator) -> dict:
    """Multiples whose float ratio is not an integer, plain multiples, and no multiples."""
    cases = [
        _trap(rng, lambda p, dt, k: p / dt < k),  # int(p / dt) truncates to k - 1
        _trap(rng, lambda p, dt, k: p / dt < k),
        _trap(rng, lambda p, dt, k: p / dt == k and p // dt != k),  # floor division misses
    ]
    for _ in range(2):
        dt = float(rng.choice(STEPS))
        cases.append([_typed(int(rng.integers(2, 25)), dt), dt])
    dt = float(rng.choice(STEPS))
    cases.append([dt, dt])  # one step per period
    for _ in range(2):
        dt = float(rng.choice([0.001, 0.002]))
        cases.append([(int(rng.integers(2, 20)) + float(rng.uniform(0.2, 0.8))) * dt, dt])
    cases.append([1.0 / float(rng.choice([300, 700, 900])), 0.001])  # a rate, not a period
    order = rng.permutation(len(cases))
    return {"cases": [cases[i] for i in order]}


PUBLIC_PERIODS = {
    "cases": [[0.001, 0.001], [0.002, 0.001], [0.01, 0.001], [0.043, 0.001], [1 / 300, 0.001]]
}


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
    """rate_divider gives the steps per control period and refuses a period that is no multiple.

    Every wrong case is classified; the message names each kind of error found
    (in a fixed order, so that it does not depend on the order of the cases).
    """
    outs = j.items(j.output, len(j.inputs["cases"]), "the cases")
    found: dict[str, str] = {}
    for (control_dt, timestep), got in zip(j.inputs["cases"], outs, strict=True):
        want = reference_divider(control_dt, timestep)
        case = f" (control_dt = {control_dt!r} s on a {timestep!r} s step)" if j.public else ""
        if want is None:
            if got != "refused":
                found.setdefault("accepted", case)
        elif got == "refused":
            found.setdefault("refused", case)
        elif isinstance(got, bool) or not isinstance(got, int | float) or got != want:
            trunc = isinstance(got, int | float) and got == want - 1
            found.setdefault("truncated" if trunc else "count", case)
    texts = {
        "truncated": "rate_divider truncates{}: the floating-point ratio of an integer multiple "
        "can fall just below the integer, and int() or // cut it off; round to the nearest "
        "integer, then test how close the ratio is to it",
        "refused": "rate_divider refused a period that is an integer multiple of the step{}: in "
        "floating point the ratio of two decimals is rarely an exact integer, so compare it with "
        "the nearest integer within a tolerance",
        "accepted": "a period that is no integer multiple of the step must raise ValueError{}; "
        "rounding or cutting the ratio would run the controller at the wrong rate",
        "count": "rate_divider should return the number of physics steps per period{}",
    }
    if found:
        j.fail("; ".join(texts[kind].format(found[kind]) for kind in texts if kind in found))


# ------------------------------------------------------------------ 2. the metrics


def draw_logs(rng: np.random.Generator) -> dict:
    """Two short logs of the session at a drawn rate and stiffness (one stable, one fast-rate).

    A log is mirrored (every sign flipped, which leaves the metrics alone) where
    its largest ``|tau|`` is a positive torque, so a signed ``max`` shows.
    """
    logs = []
    for hz in (int(rng.choice([1000, 500])), int(rng.choice([200, 100]))):
        run = reference_run(hz, round(float(rng.uniform(50.0, 1500.0)), 1), 0.5)
        q_err, tau = run["q_des"] - run["q"], run["tau"]
        if tau.max() >= -tau.min():
            q_err, tau = -q_err, -tau
        logs.append({"q_err": q_err, "tau": tau})
    return {"logs": logs}


@EX.probe(draw_logs)
def metrics_of(student: Student, logs: list) -> list:
    """``tracking_metrics(q_err, tau)`` of each log."""
    f = student.function("tracking_metrics")
    return [f(np.array(lg["q_err"]), np.array(lg["tau"])) for lg in logs]


def _wrong_metrics(q_err: np.ndarray, tau: np.ndarray) -> dict[str, list[tuple[float, str]]]:
    """Values of common wrong definitions, each with what its message says."""
    du = np.diff(tau, axis=0)
    return {
        "rms": [
            (
                float(np.sqrt(np.mean(q_err**2))),
                "averages over the joints too: the norm runs "
                "over the joints, the mean over the steps",
            ),
            (float(np.mean(np.sum(q_err**2, axis=1))), "is a mean square: take its square root"),
            (
                float(np.mean(np.linalg.norm(q_err, axis=1))),
                "is a mean of the norms, not the root of the mean square",
            ),
        ],
        "peak": [
            (
                float(tau.max()),
                "is the largest signed torque: a negative torque counts by its size (|tau|)",
            ),
        ],
        "chatter": [
            (
                float(np.sqrt(np.mean(du**2))),
                "averages over the joints too: the norm runs over "
                "the joints, the mean over the steps",
            ),
            (float(np.mean(np.abs(du))), "is a mean absolute change, not an RMS"),
            (
                float(np.mean(np.linalg.norm(du, axis=1))),
                "is a mean of the norms, not the root of the mean square",
            ),
            (
                float(np.sqrt(np.mean(np.sum(np.diff(tau, axis=1) ** 2, axis=1)))),
                "differences "
                "neighbouring joints: the change runs from one physics step to the next",
            ),
            (
                float(np.sqrt(np.mean(np.sum((tau - tau.mean(axis=0)) ** 2, axis=1)))),
                "measures "
                "how far the torque spreads, not how much it changes from one step to the next",
            ),
        ],
    }


@EX.check("metrics", points=2, probe=metrics_of)
def metrics(j: Judge) -> None:
    """tracking_metrics gives RMS error, peak |torque| and chatter (RMS torque change per step)."""
    outs = j.items(j.output, len(j.inputs["logs"]), "the logs")
    for lg, out in zip(j.inputs["logs"], outs, strict=True):
        got = _metrics_dict(j, out, "tracking_metrics")
        q_err, tau = np.array(lg["q_err"]), np.array(lg["tau"])
        want = reference_metrics(q_err, tau)
        wrong = _wrong_metrics(q_err, tau)
        for key in ("rms", "peak", "chatter"):
            if np.isclose(got[key], want[key], rtol=1e-6, atol=1e-9):
                continue
            for value, why in wrong[key]:
                if np.isclose(got[key], value, rtol=1e-6, atol=1e-9):
                    j.fail(f"tracking_metrics['{key}'] {why}")
            j.fail(
                f"tracking_metrics['{key}'] does not follow the definition in the notebook "
                f"(section 3)"
            )


# ------------------------------------------------------------------ 3. the loop

#: Seconds of the student's loop on hidden draws (the public self-check runs 1 s).
LOOP_SECONDS = 0.5


def draw_run(rng: np.random.Generator) -> dict:
    """A rate below 1 kHz (so the hold shows) and a stiffness for the student's loop."""
    return {
        "control_hz": int(rng.choice(RATES[1:])),
        "kp": round(float(rng.uniform(50.0, 1500.0)), 1),
        "seconds": LOOP_SECONDS,
    }


@EX.probe(draw_run, public={"control_hz": 100, "kp": 300.0, "seconds": 1.0}, timeout=120)
def loop_at(student: Student, control_hz: int, kp: float, seconds: float) -> dict:
    """``run_pd(control_hz, kp, seconds)``: time, q_des, q, tau."""
    time, q_des, q, tau = student.call("run_pd", control_hz, kp, seconds)
    return {"time": time, "q_des": q_des, "q": q, "tau": tau}


#: Row-by-row agreement with the session (the same PD on the same physics: equal to rounding).
LOOP_ATOL = 1e-6


def _rows_equal(a: np.ndarray, b: np.ndarray) -> bool:
    return a.shape == b.shape and bool(np.allclose(a, b, rtol=0, atol=LOOP_ATOL))


@EX.check("loop", points=2, probe=loop_at)
def loop(j: Judge) -> None:
    """run_pd's log equals the session's row by row: the hold, the step order, the torque logged."""
    hz, kp, seconds = j.inputs["control_hz"], j.inputs["kp"], j.inputs["seconds"]
    ref = reference_run(hz, kp, seconds)
    n = len(ref["time"])
    j.close("time", j.output["time"], ref["time"], rtol=0, atol=1e-9)
    q_des = j.array(j.output["q_des"], "q_des", (n, 7))
    q = j.array(j.output["q"], "q", (n, 7))
    tau = j.array(j.output["tau"], "tau", (n, 7))
    j.close("q_des", q_des, ref["q_des"], rtol=1e-9, atol=1e-9)
    if _rows_equal(q, ref["q"]) and _rows_equal(tau, ref["tau"]):
        return
    k = round(1000 / hz)
    at = f"at {hz} Hz, Kp = {kp:g}: " if j.public else ""
    changes = np.count_nonzero(np.any(np.diff(tau, axis=0) != 0, axis=1))
    if changes > 1.5 * len(tau) / k:
        j.fail(
            f"{at}the torque should change only once per control period (zero-order hold), "
            f"but it changes nearly every physics step"
        )
    if _rows_equal(q, ref["q"]):
        if _rows_equal(tau[1:], ref["tau"][:-1]):
            j.fail(
                f"{at}tau is logged one step late: each row must hold the torque applied in "
                f"that step, so record it after the PD has run"
            )
        j.fail(f"{at}the joint angles match the session's but tau does not: log data.ctrl")
    bad_q = np.flatnonzero(np.any(np.abs(q - ref["q"]) > LOOP_ATOL, axis=1))
    bad_tau = np.flatnonzero(np.any(np.abs(tau - ref["tau"]) > LOOP_ATOL, axis=1))
    first_tau = int(bad_tau[0]) if len(bad_tau) else n
    first_q = int(bad_q[0]) if len(bad_q) else n
    updates = 1 + np.flatnonzero(np.any(np.diff(tau, axis=0) != 0, axis=1))
    if np.any(updates % k != 0):
        j.fail(
            f"{at}the torque changes at the wrong steps: the PD must run at step 0, the first "
            f"step of each control period, and then once per period"
        )
    if first_tau == 0 and first_q > 0:
        j.fail(
            f"{at}the first torque already differs from the session's although the state is "
            f"the same: the PD ran on stale quantities (bias forces, mass matrix) of the "
            f"previous state; compute it after mj_step1 (or mj_forward), not on the data "
            f"mj_step left behind"
        )
    row = min(first_tau, first_q)
    where = f" at row {row}" if j.public else ""
    j.fail(
        f"{at}your run departs from the session's{where}: each physics step runs mj_step1, the "
        f"PD when the divider says so (held in between), log the row, mj_step2"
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
