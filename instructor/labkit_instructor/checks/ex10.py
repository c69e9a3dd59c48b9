"""Exercise 10, hidden part: the drawers, the references, the metric diagnosis, the rubric.

The grader's references: the divider rule of :class:`labkit.sim.Rate` (an integer
multiple of the timestep, else refused), a :class:`labkit.sim.Session` running the
same joint PD at the same control period, and :func:`labkit.log.rms_error`,
:func:`labkit.log.hf_energy` and ``max |tau|``.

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

from labkit.grading.checks.ex10 import (
    AMP,
    EX,
    FREQ,
    LOOP_ATOL,
    LOOP_SECONDS,
    RATES,
    TIMESTEP,
    WAVE,
    divider_at,
    divider_problems,
    loop_at,
    loop_problems,
    metrics_dict,
    metrics_of,
)
from labkit.grading.judge import Judge

__all__ = ["EX", "LOOP_ATOL", "divider_at", "loop_at", "metrics_of"]

# ------------------------------------------------------------------ references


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


@EX.draw(
    divider_at,
    public={
        "cases": [[0.001, 0.001], [0.002, 0.001], [0.01, 0.001], [0.043, 0.001], [1 / 300, 0.001]]
    },
)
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


@EX.judge("divider")
def divider(j: Judge) -> None:
    """rate_divider gives the steps per control period and refuses a period that is no multiple."""
    divider_problems(j, [reference_divider(dt, step) for dt, step in j.inputs["cases"]])


# ------------------------------------------------------------------ 2. the metrics


@EX.draw(metrics_of)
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


@EX.judge("metrics")
def metrics(j: Judge) -> None:
    """tracking_metrics gives RMS error, peak |torque| and chatter (RMS torque change per step)."""
    outs = j.items(j.output, len(j.inputs["logs"]), "the logs")
    for lg, out in zip(j.inputs["logs"], outs, strict=True):
        got = metrics_dict(j, out, "tracking_metrics")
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


@EX.draw(loop_at, public={"control_hz": 100, "kp": 300.0, "seconds": 1.0})
def draw_run(rng: np.random.Generator) -> dict:
    """A rate below 1 kHz (so the hold shows) and a stiffness for the student's loop."""
    return {
        "control_hz": int(rng.choice(RATES[1:])),
        "kp": round(float(rng.uniform(50.0, 1500.0)), 1),
        "seconds": LOOP_SECONDS,
    }


@EX.judge("loop")
def loop(j: Judge) -> None:
    """run_pd's log equals the session's row by row: the hold, the step order, the torque logged."""
    loop_problems(j, reference_run(j.inputs["control_hz"], j.inputs["kp"], j.inputs["seconds"]))


# ------------------------------------------------------------------ rubric

EX.rubric(
    "q1",
    "At 100 Hz (and 200 Hz for stiffer gains): the sampled loop's stability depends on "
    "omega_n * T (T the control period, omega_n = sqrt(Kp / M)); with zero-order hold the torque "
    "acts on a state up to T old, and the derivative term on an old velocity. Full marks for "
    "naming the sampling delay / omega_n T and the measured numbers; half for 'the rate is too "
    "low' without why.",
)
