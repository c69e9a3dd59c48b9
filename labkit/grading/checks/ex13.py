"""Checks of exercise 13: quadruped push recovery (chapter-end exercise 5, S2.14) (6 points).

The student designs the experiment (a written answer, marked by hand with the
rubric below) and implements its success criterion and recovery metric. The
hidden logs are runs of labkit's ``quadruped-push`` lab with drawn pushes (a
moderate one it recovers from, a hard one it falls from, one in between, at
drawn times); the references are
:func:`labkit.log.quadruped_metrics.fallen` and
:func:`labkit.log.quadruped_metrics.push_recovery` (docs/decisions.md D-quad2).

| check | points | what |
|---|---|---|
| ``ex13.fallen`` | 1 | ``fallen`` per sample = labkit's |
| ``ex13.success`` | 2 | ``push_success`` of the hidden logs = labkit's verdict |
| ``ex13.recovery`` | 3 | ``recovery_time`` of the hidden logs = labkit's |
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from labkit.grading.judge import Judge
from labkit.grading.probe import Student
from labkit.grading.registry import Exercise

EX = Exercise("ex13", "Quadruped push recovery: the experiment and its metrics")

PUSH_DURATION, SECONDS = 0.15, 1.5


@lru_cache(maxsize=8)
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


def reference(lg: dict):
    """labkit's verdict on one log."""
    from labkit.log.quadruped_metrics import push_recovery

    return push_recovery(
        np.asarray(lg["time"]),
        np.asarray(lg["height"]),
        np.asarray(lg["tilt"]),
        lg["push_time"],
        body_contact=np.asarray(lg["body_contact"]),
        feet_contact=np.asarray(lg["feet_contact"]),
    )


def draw_pushes(rng: np.random.Generator) -> dict:
    """A moderate, a hard and an in-between push at drawn times, recorded by the grader."""
    forces = [rng.uniform(60.0, 140.0), rng.uniform(350.0, 500.0), rng.uniform(140.0, 350.0)]
    pushes = [[round(float(f), 1), round(float(rng.uniform(0.2, 0.4)), 3)] for f in forces]
    return {"logs": [record_push(f, t) for f, t in pushes]}


@EX.probe(draw_pushes, timeout=120)
def metrics_of(student: Student, logs: list) -> list:
    """``fallen``, ``push_success`` and ``recovery_time`` of each log."""
    fallen = student.function("fallen")
    success = student.function("push_success")
    recovery = student.function("recovery_time")
    out = []
    for lg in logs:
        a = {k: np.array(v) for k, v in lg.items() if k != "push_time"}
        args = (a["time"], a["height"], a["tilt"], a["body_contact"], a["feet_contact"])
        out.append(
            {
                "fallen": fallen(a["height"], a["tilt"], a["body_contact"]),
                "success": success(*args, lg["push_time"]),
                "recovery": recovery(*args, lg["push_time"]),
            }
        )
    return out


def _outs(j: Judge) -> list:
    return j.items(j.output, len(j.inputs["logs"]), "the logs")


def _name(lg: dict) -> str:
    return f"the log pushed at t = {lg['push_time']:.3g} s"


@EX.check("fallen", points=1, probe=metrics_of)
def fallen_check(j: Judge) -> None:
    """fallen: height below 0.15 m, tilt above 45 deg, or a body (non-foot) contact."""
    from labkit.log.quadruped_metrics import fallen

    for lg, out in zip(j.inputs["logs"], _outs(j), strict=True):
        want = fallen(np.array(lg["height"]), np.array(lg["tilt"]), np.array(lg["body_contact"]))
        got = np.asarray(out["fallen"]).astype(bool).reshape(-1)
        if got.shape != want.shape:
            j.fail("fallen should return one flag per sample")
        if np.any(got != want):
            k = int(np.argmax(got != want))
            j.fail(
                f"fallen is wrong at sample {k} of {_name(lg)}: fallen means height < 0.15 m, "
                f"or tilt > 45 deg (the tilt is in radians), or a body contact"
            )


@EX.check("success", points=2, probe=metrics_of)
def success(j: Judge) -> None:
    """push_success: never fallen from the push on, and at least 3 feet down at the end."""
    for lg, out in zip(j.inputs["logs"], _outs(j), strict=True):
        want = reference(lg).success
        if bool(out["success"]) != want:
            j.fail(
                f"push_success of {_name(lg)} should be {want}: count only samples from the push "
                f"on, and require 3 feet on the ground at the last sample"
            )


@EX.check("recovery", points=3, probe=metrics_of)
def recovery(j: Judge) -> None:
    """recovery_time: until height and tilt are within 5 mm / 1 deg of before the push, for good."""
    for lg, out in zip(j.inputs["logs"], _outs(j), strict=True):
        want = reference(lg).recovery_time
        v = out["recovery"]
        if isinstance(v, int | float) and math.isinf(v):
            got = math.inf
        else:
            got = float(j.array(v, "recovery_time", ()))
        if math.isinf(want) and math.isinf(got):
            continue
        if math.isinf(want):
            j.fail(f"recovery_time of {_name(lg)} should be inf: the robot fell")
        if not np.isclose(got, want, rtol=1e-6, atol=1e-9):
            j.fail(
                f"recovery_time of {_name(lg)} is too {'short' if got < want else 'long'}: both "
                f"height (5 mm) and tilt (1 deg) must be back near their medians over the 0.5 s "
                f"before the push, and stay there"
            )


EX.written(
    "q1",
    "Design the experiment: high-level state, layers and rates, disturbance, logged fields, "
    "success criterion.",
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
