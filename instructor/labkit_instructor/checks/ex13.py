"""Exercise 13, hidden part: the pushes, the drawers, the diagnosis, the rubric.

The hidden logs are runs of labkit's ``quadruped-push`` lab with pushes drawn
so that every rule of the criterion decides one of them (:data:`KINDS`): a push
it recovers from where the tilt settles last, one where the height settles
last, one that leaves fewer than three feet down without a fall, one that
ends on exactly three feet, one after which it falls and gets up again, and
one it falls from for good. The references are
:func:`labkit.log.quadruped_metrics.fallen` and
:func:`labkit.log.quadruped_metrics.push_recovery` (docs/decisions.md D-quad2).

``fallen`` is also judged on a table of drawn samples where each of its three
rules fires alone (the logs rarely separate them).
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from labkit.grading.checks.ex13 import (
    DT,
    EX,
    HEIGHT_TOL,
    MAX_TILT,
    MIN_HEIGHT,
    PUSH_DURATION,
    SECONDS,
    TILT_TOL,
    _name,
    _outs,
    metrics_of,
    recovery_problems,
    reference,
    reference_fallen,
    success_problems,
)
from labkit.grading.judge import Judge

__all__ = ["DT", "EX", "metrics_of", "reference", "reference_fallen"]

#: Pushes (force N, time s) of each kind; a draw takes one of each. ``test_verdicts_ex13``
#: checks that every one still is of its kind.
KINDS: dict[str, tuple[tuple[float, float], ...]] = {
    "recovers, tilt last": ((100.0, 0.2), (110.0, 0.25), (100.0, 0.3), (100.0, 0.35)),
    "recovers, height last": ((70.0, 0.2), (80.0, 0.25), (90.0, 0.3), (70.0, 0.35)),
    "fewer than three feet": ((120.0, 0.2), (190.0, 0.25), (150.0, 0.3), (170.0, 0.35)),
    "three feet": ((180.0, 0.25), (180.0, 0.3), (110.0, 0.35)),
    "falls and gets up": ((220.0, 0.2), (300.0, 0.2), (130.0, 0.3), (310.0, 0.3)),
    "falls": ((260.0, 0.2), (240.0, 0.25), (280.0, 0.3), (320.0, 0.35)),
}


@lru_cache(maxsize=32)
def record_push(force: float, push_time: float) -> dict:
    """The quadruped-push lab pushed sideways with ``force`` for 0.15 s at ``push_time``."""
    import labkit.labs

    lab = labkit.labs.open("quadruped-push", serve=False, log=True)
    try:
        lab.run(push_time)
        lab.session.push("trunk", magnitude=force, direction=(0, 1, 0), duration=PUSH_DURATION)
        lab.run(SECONDS - push_time)
        log = lab.session.episode()
    finally:
        lab.stop()
    q = log.quantities()
    return {
        "time": log.time,
        "height": q["height"],
        "tilt": np.radians(q["tilt_deg"]),
        "body_contact": q["body_contact"],
        "feet_contact": q["feet_contact"],
        "push_time": float(log.event_clock(log.events_of("push")[0])),
    }


def draw_samples(rng: np.random.Generator, each: int = 30) -> dict:
    """Samples where each rule of ``fallen`` fires alone, none fires, or several do."""
    ok_h = rng.uniform(MIN_HEIGHT + 0.005, 0.35, 5 * each)
    ok_a = rng.uniform(0.0, MAX_TILT - 0.02, 5 * each)
    low_h = rng.uniform(0.03, MIN_HEIGHT - 0.005, each)
    big_a = rng.uniform(MAX_TILT + 0.02, math.pi, each)
    height = np.concatenate([low_h, ok_h[:each], ok_h[each : 2 * each], ok_h[2 * each :]])
    tilt = np.concatenate([ok_a[:each], big_a, ok_a[each : 2 * each], ok_a[2 * each :]])
    body = np.zeros(height.size)
    body[2 * each : 3 * each] = 1.0  # body contact alone
    mixed = slice(3 * each, 4 * each)  # all three rules at random
    height[mixed] = rng.uniform(0.03, 0.35, each)
    tilt[mixed] = rng.uniform(0.0, math.pi, each)
    body[mixed] = rng.random(each) < 0.5
    order = rng.permutation(height.size)  # the last 2 * each samples: none fires
    return {"height": height[order], "tilt": tilt[order], "body_contact": body[order]}


@EX.draw(metrics_of)
def draw_pushes(rng: np.random.Generator) -> dict:
    """One push of each kind, recorded by the grader, and a table of drawn samples."""
    logs = []
    for pushes in KINDS.values():
        force, push_time = pushes[int(rng.integers(len(pushes)))]
        logs.append(record_push(force, push_time))
    return {"logs": logs, "samples": draw_samples(rng)}


# ------------------------------------------------------------------ fallen


def _fallen_rules(height, tilt, body) -> dict[str, np.ndarray]:
    h, a, b = (np.asarray(x, float) for x in (height, tilt, body))
    return {"height": h < MIN_HEIGHT, "tilt": a > MAX_TILT, "body": b > 0}


RULE_WORDS = {
    "height": "a trunk height below 0.15 m counts as fallen",
    "tilt": "a tilt above 45 deg counts as fallen (the tilt is in radians)",
    "body": "a body contact (a non-foot geom on the ground) counts as fallen",
}


def _fallen_verdict(j: Judge, got_raw, height, tilt, body, where: str) -> None:
    rules = _fallen_rules(height, tilt, body)
    want = rules["height"] | rules["tilt"] | rules["body"]
    try:
        got = np.asarray(got_raw).astype(bool).reshape(-1)
    except (TypeError, ValueError):
        j.fail(f"fallen should return one flag (True/False) per sample of {where}")
    if got.shape != want.shape:
        j.fail(f"fallen should return one flag per sample of {where}")
    if np.array_equal(got, want):
        return
    missed = want & ~got
    for rule, alone in rules.items():
        others = [r for k, r in rules.items() if k != rule]
        only = alone & ~others[0] & ~others[1]
        if np.any(missed & only):
            j.fail(f"fallen misses samples of {where}: {RULE_WORDS[rule]}")
    if np.any(got & ~want):
        j.fail(
            f"fallen flags samples of {where} that are not fallen: fallen means height "
            f"< 0.15 m, or tilt > 45 deg, or a body contact (any one of them)"
        )
    j.fail(f"fallen misses samples of {where} where several rules hold at once")


@EX.judge("fallen")
def fallen_check(j: Judge) -> None:
    """fallen: height below 0.15 m, tilt above 45 deg, or a body (non-foot) contact."""
    s = j.inputs["samples"]
    if not isinstance(j.output, dict) or "samples" not in j.output:
        j.fail("the probe gave no result for the drawn samples")
    _fallen_verdict(
        j, j.output["samples"], s["height"], s["tilt"], s["body_contact"], "the drawn samples"
    )
    for lg, out in zip(j.inputs["logs"], _outs(j), strict=True):
        _fallen_verdict(j, out["fallen"], lg["height"], lg["tilt"], lg["body_contact"], _name(lg))


# ------------------------------------------------------------------ push_success


@EX.judge("success")
def success(j: Judge) -> None:
    """push_success: never fallen from the push on, and at least 3 feet down at the end."""
    success_problems(j, [reference(lg).success for lg in j.inputs["logs"]])


# ------------------------------------------------------------------ recovery_time


def _settle(lg: dict, use_height: bool = True, use_tilt: bool = True) -> float:
    """labkit's recovery time on one log, from the chosen signals (inf when not a success)."""
    from labkit.log import recovery_time as settle
    from labkit.log.quadruped_metrics import pre_push_baseline

    if not reference(lg).success:
        return math.inf
    t, pt = np.asarray(lg["time"], float), lg["push_time"]
    h, a = np.asarray(lg["height"], float), np.asarray(lg["tilt"], float)
    err = np.zeros_like(t)
    if use_height:
        err = np.maximum(err, np.abs(h - pre_push_baseline(t, h, pt)) / HEIGHT_TOL)
    if use_tilt:
        err = np.maximum(err, np.abs(a - pre_push_baseline(t, a, pt)) / TILT_TOL)
    return settle(t, err, pt, 1.0)


def _first_entry(lg: dict) -> float:
    """The first sample after the push inside both bands, after having left them."""
    from labkit.log.quadruped_metrics import pre_push_baseline

    if not reference(lg).success:
        return math.inf
    t, pt = np.asarray(lg["time"], float), lg["push_time"]
    h, a = np.asarray(lg["height"], float), np.asarray(lg["tilt"], float)
    away = (np.abs(h - pre_push_baseline(t, h, pt)) > HEIGHT_TOL) | (
        np.abs(a - pre_push_baseline(t, a, pt)) > TILT_TOL
    )
    after = np.flatnonzero(t >= pt)
    out = after[away[after]]
    if out.size == 0:
        return 0.0
    back = after[(after > out[0]) & ~away[after]]
    return float(t[back[0]] - pt) if back.size else math.inf


FIRST_ENTRY = (
    "it counts the first return into the bands; recovered means inside both bands for good "
    "(every later sample)"
)
NO_TILT = "the tilt must be back within 1 deg too (in radians: radians(1)), not the height alone"
NO_HEIGHT = "the height must be back within 5 mm too, not the tilt alone"


def recovery_slips(lg: dict) -> list[tuple[float, str]]:
    """What the usual mistakes of recovery_time give on one log, with the message of each."""
    return [
        (_settle(lg, use_tilt=False), NO_TILT),
        (_settle(lg, use_height=False), NO_HEIGHT),
        (_first_entry(lg), FIRST_ENTRY),
    ]


@EX.judge("recovery")
def recovery(j: Judge) -> None:
    """recovery_time: until height and tilt are within 5 mm / 1 deg of before the push, for good."""
    wants = [reference(lg).recovery_time for lg in j.inputs["logs"]]
    recovery_problems(j, wants, recovery_slips)


# ------------------------------------------------------------------ rubric

EX.rubric(
    "q1",
    "One point each (5): (1) a low-dimensional high-level state: the single rigid body (trunk "
    "position, orientation, linear and angular velocity, 12-13 states) plus contact schedule / "
    "foot positions, not the 37-D full state; (2) layers with rates on sim time: physics 1-2 kHz, "
    "low-level joint torque (PD + feed-forward or whole-body QP) 500-1000 Hz, SRBD/centroidal MPC "
    "30-100 Hz, viewer 30-60 Hz wall time that never blocks physics; (3) a scripted, logged "
    "disturbance: a force on the trunk of set size, direction, duration (0.15 s) and time, swept "
    "over levels (recover, boundary, fall), never a live mouse drag for comparisons; (4) logged "
    "fields: time, qpos/qvel (trunk pose), ctrl/torques, contacts per foot and non-foot, the push "
    "events, controller parameters, model hash (so a control replay is possible); (5) a success "
    "criterion decided from the log alone, with numbers: not fallen (height, tilt, body contact "
    "bounds) from the push on, feet down at the end, recovery time within tolerance bands, plus "
    "the replay being bit-exact. Deduct for criteria that need watching the viewer.",
)
