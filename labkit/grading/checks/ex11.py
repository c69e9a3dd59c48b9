"""Checks of exercise 11: push recovery vs damping (chapter-end exercise 3, S2.6) (6 points).

The student writes the experiment's push (``push_response``) and its two
metrics. The grader runs labkit's ``impedance-push`` lab headless with the
exercise's push (40 N along +y on the hand for 0.15 s at t = 0.3 s) at drawn
damping ratios; the references are :func:`labkit.log.recovery_time` (back
within 10 % of the excursion for good) and
:func:`labkit.log.quadruped_metrics.overshoot` (the swing past the pre-push
value after the largest excursion, as a fraction of it).

| check | points | what |
|---|---|---|
| ``ex11.recovery`` | 2 | ``recovery_time`` of two hidden logs = labkit's, within one sample |
| ``ex11.overshoot`` | 2 | ``overshoot`` of two hidden logs = labkit's |
| ``ex11.trend`` | 2 | ``push_response`` at a drawn damping ratio = the grader's own run |

The hidden logs are the lab's runs at one light and one heavy damping ratio,
with a steady error before the push (a drawn constant added to the logged
error, as a tracker with an offset would read) and the sideways position
measured from a drawn origin, so that a metric which ignores the pre-push
baseline is caught on every draw. The damping ratios come from two small
grids (never the lab's default 1.0, so that forgetting to set the parameter
always shows), which lets the grader reuse its runs across draws.

Recovery time is defined on samples, and two readings of "from when is it
inside for good" (the first sample inside for good, or the last sample
outside) differ by one sample: both are accepted. A mistake moves it by
more, and its message names the slip when the answer matches one of the
usual ones (first entry instead of for good, a threshold without the
baseline, another band, measured from the peak, samples instead of seconds).
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from labkit.grading.judge import Judge
from labkit.grading.probe import Student
from labkit.grading.registry import Exercise

EX = Exercise("ex11", "Push recovery: recovery time and overshoot vs damping")

#: The exercise's push, restated here so that a student's edits cannot move it.
PUSH_TIME, PUSH_FORCE, PUSH_DURATION, SECONDS = 0.3, 40.0, 0.15, 1.5
#: Damping ratios of the hidden draws: light (rings) and heavy (creeps); both settle in the log.
LIGHT = (0.25, 0.3, 0.35, 0.4, 0.45, 0.5)
HEAVY = (0.8, 0.9, 1.1, 1.2, 1.3, 1.4)
#: Damping ratios of the student's own hidden run (a few, so that runs repeat across draws).
RUNS = (0.3, 0.45, 0.9, 1.3)
#: The lab's default damping ratio (a push_response that never sets it runs at this one).
DEFAULT_ZETA = 1.0
#: Sample period of the lab's log (control and physics at 500 Hz).
DT = 0.002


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


def draw_zeta(rng: np.random.Generator) -> dict:
    """One damping ratio (light or heavy) for the student's own run."""
    return {"zeta": float(rng.choice(RUNS))}


@EX.probe(draw_logs, timeout=60)
def metrics_on_logs(student: Student, logs: list) -> list:
    """``recovery_time`` and ``overshoot`` of each of the grader's logs."""
    rec, over = student.function("recovery_time"), student.function("overshoot")
    return [
        {
            "recovery": rec(np.array(lg["time"]), np.array(lg["err"]), PUSH_TIME),
            "overshoot": over(np.array(lg["time"]), np.array(lg["y"]), PUSH_TIME),
        }
        for lg in logs
    ]


@EX.probe(draw_zeta, timeout=120)
def run_at(student: Student, zeta: float):
    """The student's ``push_response(zeta)``."""
    return student.call("push_response", zeta)


# ------------------------------------------------------------------ the metrics


def _value(j: Judge, out: dict, key: str, what: str) -> float:
    v = out.get(key) if isinstance(out, dict) else None
    if v is None:
        j.fail(f"{what} returned nothing")
    if isinstance(v, int | float) and math.isinf(v):
        return math.inf
    return float(j.array(v, what, ()))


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


def _within_a_sample(a: float, b: float) -> bool:
    if math.isinf(a) or math.isinf(b):
        return math.isinf(a) and math.isinf(b)
    return abs(a - b) <= DT * 1.01


def _diagnose(j: Judge, wrong: list[tuple[str, float, float]], slips: list[list], same) -> None:
    """Fail with the message of the slip that explains the answers on every log, if one does.

    ``wrong`` holds ``(what, got, want)`` per log, ``slips[i]`` the ``(value, message)``
    list of log ``i``; ``same(a, b)`` says when two values agree.
    """
    found: list[str] = []
    for c, (_, message) in enumerate(slips[0]):
        explains = all(same(got, s[c][0]) for (_, got, _), s in zip(wrong, slips, strict=True))
        differs = any(not same(s[c][0], want) for (_, _, want), s in zip(wrong, slips, strict=True))
        if explains and differs and message not in found:
            found.append(message)
    if found:  # two slips can give the same numbers on these logs: name both
        what = next(w for (w, got, want) in wrong if not same(got, want))
        j.fail(f"{what} is wrong: " + "; or ".join(found))


def _answers(j: Judge, key: str, name: str, unit: str, slips_of) -> tuple[list, list]:
    """Each log's ``(what, got, want)`` for the metric ``key``, and its usual slips.

    ``slips_of(log)`` gets the log with ``time`` and the signals as float arrays.
    """
    logs = j.inputs["logs"]
    outs = j.items(j.output, len(logs), "the logs")
    answers, slips = [], []
    for lg, out in zip(logs, outs, strict=True):
        z = lg["zeta"]
        got = _value(j, out, key, f"{name} (zeta = {z:g})")
        want = reference_metrics(lg)[key]
        shown = f" (got {got:.4g}{unit}, want {want:.4g}{unit})" if j.public else ""
        answers.append((f"{name} of the log at zeta = {z:g}{shown}", got, want))
        arrays = {k: np.asarray(v, float) for k, v in lg.items() if k in ("time", "err", "y")}
        slips.append(slips_of(arrays))
    return answers, slips


@EX.check("recovery", points=2, probe=metrics_on_logs)
def recovery(j: Judge) -> None:
    """recovery_time: from the push until the error is within 10 % of the excursion for good."""
    answers, slips = _answers(
        j, "recovery", "recovery_time", " s", lambda lg: recovery_slips(lg["time"], lg["err"])
    )
    if all(_within_a_sample(got, want) for _, got, want in answers):
        return
    _diagnose(j, answers, slips, _within_a_sample)
    what, got, want = next(a for a in answers if not _within_a_sample(a[1], a[2]))
    if math.isinf(got):
        j.fail(f"{what} is inf, but the error does settle within the log")
    j.fail(
        f"{what} is too {'short' if got < want else 'long'} by more than one sample: "
        f"count from the push until the error stays within baseline + 10 % of the excursion"
    )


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


def _same_fraction(a: float, b: float) -> bool:
    return bool(np.isclose(a, b, rtol=1e-6, atol=1e-9))


@EX.check("overshoot", points=2, probe=metrics_on_logs)
def overshoot_check(j: Judge) -> None:
    """overshoot: swing past the pre-push value after the peak, over the peak excursion."""
    answers, slips = _answers(
        j, "overshoot", "overshoot", "", lambda lg: overshoot_slips(lg["time"], lg["y"])
    )
    if all(_same_fraction(got, want) for _, got, want in answers):
        return
    _diagnose(j, answers, slips, _same_fraction)
    what, got, want = next(a for a in answers if not _same_fraction(a[1], a[2]))
    j.fail(
        f"{what} is too {'small' if got < want else 'large'}: the largest swing past "
        f"the pre-push value after the largest excursion, divided by that excursion"
    )


# ------------------------------------------------------------------ the student's own run

PUSH_WORDS = (
    f"{PUSH_FORCE:g} N along +y on the hand for {PUSH_DURATION:g} s at t = {PUSH_TIME:g} s, "
    f"{SECONDS:g} s in all"
)


def _matches(got: np.ndarray, want: np.ndarray) -> bool:
    return got.shape == want.shape and bool(np.allclose(got, want, rtol=1e-6, atol=1e-6))


def _moves_at(y: np.ndarray) -> int:
    """First sample where the sideways offset leaves its starting value."""
    moved = np.abs(y - y[0]) > 1e-6
    return int(np.argmax(moved)) if moved.any() else -1


@EX.check("trend", points=2, probe=run_at)
def trend(j: Judge) -> None:
    """push_response: the exercise's push at the drawn damping ratio, = the grader's own run."""
    z = j.inputs["zeta"]
    ref = reference_response(z)
    n = len(ref["time"])
    t, err, y = j.items(j.output, 3, f"push_response({z:g})")
    t = j.array(t, f"push_response({z:g})'s time", (-1,))
    if t.shape != (n,) or not np.allclose(t, ref["time"], atol=1e-9):
        j.fail(f"push_response({z:g}) should log the lab's time from its start ({PUSH_WORDS})")
    err = j.array(err, f"push_response({z:g})'s position error", (n,))
    y = j.array(y, f"push_response({z:g})'s sideways offset", (n,))
    want_e, want_y = np.asarray(ref["err"]), np.asarray(ref["y"])
    if _matches(err, want_e) and _matches(y, want_y):
        return
    if z != DEFAULT_ZETA:
        default = reference_response(DEFAULT_ZETA)
        if _matches(err, np.asarray(default["err"])):
            j.fail(
                f"push_response({z:g}) runs at the lab's default damping: set the "
                f"`damping_ratio` parameter to zeta before the push"
            )
    if _matches(err, want_e):
        if _matches(y, -want_y):
            j.fail(f"push_response({z:g}): y has the wrong sign (the push is along +y)")
        if _matches(y, 1e3 * want_y):
            j.fail(f"push_response({z:g}): y should be in metres")
        if _matches(y - y[0], want_y):
            j.fail(f"push_response({z:g}): y should be the offset y(t) - y(0)")
        j.fail(
            f"push_response({z:g}): the sideways offset is not the tool's (attachment_site) "
            f"y from the replayed states"
        )
    if _matches(err, 1e-3 * want_e) or _matches(err, 1e3 * want_e):
        j.fail(f"push_response({z:g}): the position error should be the logged one, in mm")
    if _moves_at(y) != _moves_at(want_y):
        j.fail(f"push_response({z:g}): the push starts at the wrong time ({PUSH_WORDS})")
    j.fail(
        f"push_response({z:g}) differs from the grader's run of the exercise's push ({PUSH_WORDS})"
    )


EX.written(
    "q1",
    "Which damping ratio recovers fastest, and why are both lighter and heavier damping slower?",
    "At an intermediate ratio, read off the sweep: zeta = 0.6 (0.604 s) in the worked run, 0.7 "
    "close behind; zeta <= 0.2 and zeta = 2 do not settle within the log. Light damping rings back "
    "and forth through the threshold (recovery counts until it stays inside); heavy damping creeps "
    "back slowly (overdamped, the slow pole ~ omega_n / (2 zeta)). Overshoot falls with damping, "
    "roughly like exp(-pi zeta / sqrt(1 - zeta^2)) for one mass, less for the arm (joint damping, "
    "the push is not an impulse). Full marks: the minimum named from the data and both mechanisms.",
)
