"""Exercise 11, hidden part: the lab's runs, labkit's metrics, the drawers, slips, rubric.

The grader runs labkit's ``impedance-push`` lab headless with the exercise's push
(40 N along +y on the hand for 0.15 s at t = 0.3 s) at drawn damping ratios; the
references are :func:`labkit.log.recovery_time` (back within 10 % of the
excursion for good) and :func:`labkit.log.quadruped_metrics.overshoot` (the
swing past the pre-push value after the largest excursion, as a fraction of it).

The hidden logs are the lab's runs at one light and one heavy damping ratio,
with a steady error before the push (a drawn constant added to the logged
error, as a tracker with an offset would read) and the sideways position
measured from a drawn origin, so that a metric which ignores the pre-push
baseline is caught on every draw. The damping ratios come from two small
grids (never the lab's default 1.0, so that forgetting to set the parameter
always shows), which lets the grader reuse its runs across draws.

A mistake of the recovery time moves it by more than one sample, and its
message names the slip when the answer matches one of the usual ones (first
entry instead of for good, a threshold without the baseline, another band,
measured from the peak, samples instead of seconds).
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from labkit.grading.checks.ex11 import (
    DT,
    EX,
    PUSH_DURATION,
    PUSH_FORCE,
    PUSH_TIME,
    SECONDS,
    metrics_on_logs,
    overshoot_problems,
    recovery_problems,
    run_at,
    trend_problems,
)
from labkit.grading.judge import Judge

__all__ = ["DT", "EX", "metrics_on_logs", "run_at"]

#: Damping ratios of the hidden draws: light (rings) and heavy (creeps); both settle in the log.
LIGHT = (0.25, 0.3, 0.35, 0.4, 0.45, 0.5)
HEAVY = (0.8, 0.9, 1.1, 1.2, 1.3, 1.4)
#: Damping ratios of the student's own hidden run (a few, so that runs repeat across draws).
RUNS = (0.3, 0.45, 0.9, 1.3)
#: The lab's default damping ratio (a push_response that never sets it runs at this one).
DEFAULT_ZETA = 1.0


@lru_cache(maxsize=16)
def reference_response(zeta: float) -> dict:
    """The lab's run at damping ratio ``zeta``: time, position error (mm), sideways offset (m)."""
    import labkit.labs
    from labkit.log import StateReplay

    lab = labkit.labs.open("impedance-push", serve=False, log=True)
    try:
        site = lab.model.site("attachment_site").id
        lab.session.set_param("damping_ratio", zeta)
        lab.run(PUSH_TIME)
        lab.session.push("hand", magnitude=PUSH_FORCE, direction=(0, 1, 0), duration=PUSH_DURATION)
        lab.run(SECONDS - PUSH_TIME)
        log = lab.session.episode()
    finally:
        lab.stop()
    replay = StateReplay(log, lab.model)
    y = np.array([replay.seek(i).site_xpos[site, 1] for i in range(log.T)])
    return {"time": log.time, "err": log.arrays["q_pos_err_mm"], "y": y - y[0]}


def reference_metrics(run: dict) -> dict[str, float]:
    """labkit's recovery time and overshoot of one run."""
    from labkit.log import recovery_time
    from labkit.log.quadruped_metrics import overshoot

    t = np.asarray(run["time"], float)
    return {
        "recovery": recovery_time(t, np.asarray(run["err"], float), PUSH_TIME),
        "overshoot": overshoot(t, np.asarray(run["y"], float), PUSH_TIME),
    }


@EX.draw(metrics_on_logs)
def draw_logs(rng: np.random.Generator) -> dict:
    """A light and a heavy damping ratio; the grader's logs of both, with a pre-push baseline."""
    logs = []
    for grid in (LIGHT, HEAVY):
        zeta = float(rng.choice(grid))
        run = reference_response(zeta)
        bias = round(float(rng.uniform(2.0, 5.0)), 2)  # mm of steady error before the push
        origin = round(float(rng.choice([-1, 1]) * rng.uniform(0.05, 0.3)), 3)  # m
        logs.append(
            {
                "zeta": zeta,
                "time": run["time"],
                "err": np.asarray(run["err"]) + bias,
                "y": np.asarray(run["y"]) + origin,
            }
        )
    return {"logs": logs}


@EX.draw(run_at)
def draw_zeta(rng: np.random.Generator) -> dict:
    """One damping ratio (light or heavy) for the student's own run."""
    return {"zeta": float(rng.choice(RUNS))}


# ------------------------------------------------------------------ the metrics


def _settle(t: np.ndarray, e: np.ndarray, threshold: float) -> float:
    """labkit's recovery time with a given threshold (inside for good, from the push)."""
    from labkit.log import recovery_time

    return recovery_time(t, e, PUSH_TIME, threshold)


#: What each usual slip of recovery_time is told (none gives a number away).
FIRST_ENTRY = (
    "it counts the first time the error comes back inside the threshold; recovery means "
    "inside for good (every later sample)"
)
NO_BASELINE = (
    "the threshold must start from the baseline: the median error in the 0.5 s before the "
    "push, plus 10 % of (largest error after the push - baseline)"
)
BAND = "the band is 10 % of the excursion (largest error after the push - baseline)"
FROM_PEAK = "measure the time from the push, not from the largest error"
SAMPLES = "return seconds, not a number of samples"


def recovery_slips(t: np.ndarray, e: np.ndarray) -> list[tuple[float, str]]:
    """What the usual mistakes of recovery_time give on one log, with the message of each."""
    e = np.abs(e)
    before = (t < PUSH_TIME) & (t >= PUSH_TIME - 0.5)
    base = float(np.median(e[before]))
    after = np.flatnonzero(t >= PUSH_TIME)
    k = after[int(np.argmax(e[after]))]
    peak = float(e[k])
    thr = base + 0.1 * (peak - base)
    ref = _settle(t, e, thr)
    inside_after_peak = np.flatnonzero(e[k:] <= thr)
    first = float(t[k + inside_after_peak[0]] - PUSH_TIME) if inside_after_peak.size else math.inf
    inside_after_push = after[e[after] <= thr]
    first_push = float(t[inside_after_push[0]] - PUSH_TIME) if inside_after_push.size else math.inf
    return [
        (first, FIRST_ENTRY),
        (first_push, FIRST_ENTRY),
        (_settle(t, e, 0.1 * peak), NO_BASELINE),
        (_settle(t, e, 0.1 * (peak - base)), NO_BASELINE),
        (_settle(t, e, base + 0.05 * (peak - base)), BAND),
        (_settle(t, e, base + 0.02 * (peak - base)), BAND),
        (_settle(t, e, base + 0.2 * (peak - base)), BAND),
        (ref - float(t[k] - PUSH_TIME), FROM_PEAK),
        (ref / DT, SAMPLES),
        (ref / DT + 1.0, SAMPLES),
    ]


@EX.judge("recovery")
def recovery(j: Judge) -> None:
    """recovery_time: from the push until the error is within 10 % of the excursion for good."""
    wants = [reference_metrics(lg)["recovery"] for lg in j.inputs["logs"]]
    recovery_problems(j, wants, recovery_slips)


#: What each usual slip of overshoot is told.
NOT_DIVIDED = "divide the swing by the largest excursion (a fraction, not metres)"
PERCENT = "return a fraction (0.25), not a percentage (25)"
SAME_SIDE = "count only the swing to the other side of the pre-push value"
NO_Y0 = "measure from the pre-push value (the median of y over the 0.5 s before the push)"


def overshoot_slips(t: np.ndarray, y: np.ndarray) -> list[tuple[float, str]]:
    """What the usual mistakes of overshoot give on one log, with the message of each."""
    from labkit.log.quadruped_metrics import overshoot

    after = t >= PUSH_TIME
    before = (t < PUSH_TIME) & (t >= PUSH_TIME - 0.5)
    dev = y[after] - float(np.median(y[before]))
    k = int(np.argmax(np.abs(dev)))
    ref = overshoot(t, y, PUSH_TIME)
    raw = y[after]
    kr = int(np.argmax(np.abs(raw)))
    no_y0 = max(0.0, float((-np.sign(raw[kr]) * raw[kr:]).max())) / abs(raw[kr])
    return [
        (ref * abs(dev[k]), NOT_DIVIDED),
        (100.0 * ref, PERCENT),
        (float(np.abs(dev[k:]).max() / abs(dev[k])), SAME_SIDE),
        (no_y0, NO_Y0),
    ]


@EX.judge("overshoot")
def overshoot_check(j: Judge) -> None:
    """overshoot: swing past the pre-push value after the peak, over the peak excursion."""
    wants = [reference_metrics(lg)["overshoot"] for lg in j.inputs["logs"]]
    overshoot_problems(j, wants, overshoot_slips)


# ------------------------------------------------------------------ the student's own run


@EX.judge("trend")
def trend(j: Judge) -> None:
    """push_response: the exercise's push at the drawn damping ratio, = the grader's own run."""
    z = j.inputs["zeta"]
    default = reference_response(DEFAULT_ZETA) if z != DEFAULT_ZETA else None
    trend_problems(j, reference_response(z), default)


# ------------------------------------------------------------------ rubric

EX.rubric(
    "q1",
    "At an intermediate ratio, read off the sweep: zeta = 0.6 (0.604 s) in the worked run, 0.7 "
    "close behind; zeta <= 0.2 and zeta = 2 do not settle within the log. Light damping rings back "
    "and forth through the threshold (recovery counts until it stays inside); heavy damping creeps "
    "back slowly (overdamped, the slow pole ~ omega_n / (2 zeta)). Overshoot falls with damping, "
    "roughly like exp(-pi zeta / sqrt(1 - zeta^2)) for one mass, less for the arm (joint damping, "
    "the push is not an impulse). Full marks: the minimum named from the data and both mechanisms.",
)
