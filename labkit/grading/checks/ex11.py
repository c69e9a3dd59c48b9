"""Checks of exercise 11: push recovery vs damping (chapter-end exercise 3, S2.6) (6 points).

The student writes the two metrics of the exercise and the experiment's push.
The grader runs labkit's ``impedance-push`` lab headless at the drawn damping
ratios with the exercise's push (40 N sideways on the hand for 0.15 s at
t = 0.3 s); its logs are the hidden logs, and its metrics are
:func:`labkit.log.recovery_time` (back within 10 % of the excursion for good)
and :func:`labkit.log.quadruped_metrics.overshoot` (swing past the pre-push
value as a fraction of the first excursion).

| check | points | what |
|---|---|---|
| ``ex11.recovery`` | 2 | ``recovery_time`` of the hidden logs = labkit's |
| ``ex11.overshoot`` | 2 | ``overshoot`` of the hidden logs = labkit's |
| ``ex11.trend`` | 2 | ``push_response`` = the grader's runs; damping cuts overshoot |

All three read one probe: the metrics on the grader's logs, and the
student's own runs at the same two damping ratios (one low, one high).
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from labkit.grading.judge import Judge
from labkit.grading.probe import Student
from labkit.grading.registry import Exercise

EX = Exercise("ex11", "Push recovery: recovery time and overshoot vs damping")

#: The exercise's push, restated here so that a student's edits cannot move it.
PUSH_TIME, PUSH_FORCE, PUSH_DURATION, SECONDS = 0.3, 40.0, 0.15, 1.5


@lru_cache(maxsize=8)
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


def draw_dampings(rng: np.random.Generator) -> dict:
    """One light and one heavy damping ratio, with the grader's logs of both."""
    zetas = [round(float(rng.uniform(0.15, 0.35)), 3), round(float(rng.uniform(1.0, 2.0)), 3)]
    return {"zetas": zetas, "logs": [reference_response(z) for z in zetas]}


@EX.probe(draw_dampings, timeout=240)
def metrics_and_runs(student: Student, zetas: list, logs: list) -> dict:
    """The metrics on the grader's logs; ``push_response`` at the same damping ratios."""
    rec, over = student.function("recovery_time"), student.function("overshoot")
    on_logs = [
        {
            "recovery": rec(np.array(lg["time"]), np.array(lg["err"]), PUSH_TIME),
            "overshoot": over(np.array(lg["time"]), np.array(lg["y"]), PUSH_TIME),
        }
        for lg in logs
    ]
    runs = []
    for z in zetas:
        t, err, y = student.call("push_response", z)
        runs.append({"time": t, "err": err, "y": y})
    return {"on_logs": on_logs, "runs": runs}


def _value(j: Judge, out: dict, key: str, what: str) -> float:
    v = out.get(key) if isinstance(out, dict) else None
    if v is None:
        j.fail(f"{what} returned nothing")
    return float("inf") if v == "inf" or v == float("inf") else float(j.array(v, what, ()))


def _metric(j: Judge, key: str, func: str, shorter: str, longer: str) -> None:
    outs = j.items(j.output["on_logs"], len(j.inputs["logs"]), "the logs")
    for z, lg, out in zip(j.inputs["zetas"], j.inputs["logs"], outs, strict=True):
        got = _value(j, out, key, f"{func} (zeta = {z:g})")
        want = reference_metrics(lg)[key]
        if np.isclose(got, want, rtol=1e-6, atol=1e-9) or (np.isinf(got) and np.isinf(want)):
            continue
        hint = shorter if got < want else longer
        j.fail(
            f"{func} of the log at zeta = {z:g} is too {'small' if got < want else 'large'}: {hint}"
        )


@EX.check("recovery", points=2, probe=metrics_and_runs)
def recovery(j: Judge) -> None:
    """recovery_time: from the push until the error is within 10 % of the excursion for good."""
    _metric(
        j,
        "recovery",
        "recovery_time",
        "the error must stay within the threshold for good, not just enter it once",
        "the threshold is the pre-push median (0.5 s before) plus 10 % of the excursion",
    )


@EX.check("overshoot", points=2, probe=metrics_and_runs)
def overshoot_check(j: Judge) -> None:
    """overshoot: swing past the pre-push value after the peak, over the peak excursion."""
    _metric(
        j,
        "overshoot",
        "overshoot",
        "measure the swing to the other side of the pre-push value after the largest excursion",
        "divide by the largest excursion, and count only the swing to the other side",
    )


@EX.check("trend", points=2, probe=metrics_and_runs)
def trend(j: Judge) -> None:
    """push_response is the exercise's push; more damping gives less overshoot."""
    runs = j.items(j.output["runs"], len(j.inputs["zetas"]), "the runs")
    overs = []
    for z, lg, run in zip(j.inputs["zetas"], j.inputs["logs"], runs, strict=True):
        n = len(lg["time"])
        t = j.array(run["time"], f"time (zeta = {z:g})", (n,))
        if not np.allclose(t, lg["time"], atol=1e-9):
            j.fail(f"push_response({z:g}) should log {SECONDS:g} s of the lab from its start")
        for key, what in (("err", "the position error"), ("y", "the sideways offset")):
            got = j.array(run[key], f"{key} (zeta = {z:g})", (n,))
            if not np.allclose(got, lg[key], rtol=1e-6, atol=1e-6):
                j.fail(
                    f"push_response({z:g}): {what} differs from the grader's run of the same "
                    f"push ({PUSH_FORCE:g} N along +y on the hand, {PUSH_DURATION:g} s, at "
                    f"t = {PUSH_TIME:g} s)"
                )
        overs.append(reference_metrics(run)["overshoot"])
    if not overs[0] > overs[1]:
        j.fail("the lightly damped run should overshoot more than the heavily damped one")


EX.written(
    "q1",
    "Which damping ratio recovers fastest, and why are both lighter and heavier damping slower?",
    "Near zeta 0.5-0.7 (read off the sweep). Light damping rings back and forth through the "
    "threshold (recovery counts until it stays inside); heavy damping creeps back slowly "
    "(overdamped, the slow pole ~ omega_n / (2 zeta)). Overshoot falls with damping, roughly "
    "like exp(-pi zeta / sqrt(1 - zeta^2)) for one mass, less for the arm (joint damping, "
    "the push is not an impulse). Full marks: the minimum named from the data and both mechanisms.",
)
