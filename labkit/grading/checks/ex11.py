"""Exercise 11, public part: push recovery vs damping (chapter-end exercise 3, S2.6) (6 points).

The student writes the experiment's push (``push_response``) and its two
metrics.

| check | points | what |
|---|---|---|
| ``ex11.recovery`` | 2 | ``recovery_time`` of two hidden logs = labkit's, within one sample |
| ``ex11.overshoot`` | 2 | ``overshoot`` of two hidden logs = labkit's |
| ``ex11.trend`` | 2 | ``push_response`` at a drawn damping ratio = the grader's own run |

Recovery time is defined on samples, and two readings of "from when is it
inside for good" (the first sample inside for good, or the last sample
outside) differ by one sample: both are accepted.

The self-checks compare with the worked solution's results on the public logs
and damping ratio (``ex11.json``): the recovery time within one sample, the
overshoot to 1e-6, and the run sample by sample (:func:`trend_problems`: the
time base, the sign and unit of y, the push's start). The grader's judges run
the same comparisons against labkit's ``impedance-push`` lab and
:func:`labkit.log.recovery_time` / :func:`labkit.log.quadruped_metrics.overshoot`
on hidden logs; those references, the drawers, the diagnosis of the usual slips
and the rubric are in ``labkit_instructor.checks.ex11``.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from labkit.grading.judge import Judge
from labkit.grading.probe import Student
from labkit.grading.registry import Exercise

EX = Exercise("ex11", "Push recovery: recovery time and overshoot vs damping", split=True)

#: The exercise's push, restated here so that a student's edits cannot move it.
PUSH_TIME, PUSH_FORCE, PUSH_DURATION, SECONDS = 0.3, 40.0, 0.15, 1.5
#: Sample period of the lab's log (control and physics at 500 Hz).
DT = 0.002


@EX.probe(timeout=60)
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


@EX.probe(timeout=120)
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


def metric_answers(
    j: Judge, key: str, name: str, unit: str, wants: list[float]
) -> list[tuple[str, float, float]]:
    """Each log's ``(what, got, want)`` for the metric ``key``; ``wants`` one value per log."""
    logs = j.inputs["logs"]
    outs = j.items(j.output, len(logs), "the logs")
    answers = []
    for lg, out, want in zip(logs, outs, wants, strict=True):
        z = lg["zeta"]
        got = _value(j, out, key, f"{name} (zeta = {z:g})")
        want = math.inf if want is None else float(want)
        shown = f" (got {got:.4g}{unit}, want {want:.4g}{unit})" if j.public else ""
        answers.append((f"{name} of the log at zeta = {z:g}{shown}", got, want))
    return answers


def _slips(j: Judge, slips_of: Callable | None, signal: str) -> list[list] | None:
    """``slips_of(time, signal)`` of each log (the grader's diagnosis), or None."""
    if slips_of is None:
        return None
    return [
        slips_of(np.asarray(lg["time"], float), np.asarray(lg[signal], float))
        for lg in j.inputs["logs"]
    ]


def recovery_problems(j: Judge, wants: list[float], slips_of: Callable | None = None) -> None:
    """Fail unless each log's recovery time is within one sample of ``wants``.

    ``slips_of(time, err)`` (the grader's) lists what the usual slips give, so that the
    message can name the slip; the self-check passes the worked solution's values alone.
    """
    answers = metric_answers(j, "recovery", "recovery_time", " s", wants)
    if all(_within_a_sample(got, want) for _, got, want in answers):
        return
    slips = _slips(j, slips_of, "err")
    if slips is not None:
        _diagnose(j, answers, slips, _within_a_sample)
    what, got, want = next(a for a in answers if not _within_a_sample(a[1], a[2]))
    if math.isinf(got):
        j.fail(f"{what} is inf, but the error does settle within the log")
    j.fail(
        f"{what} is too {'short' if got < want else 'long'} by more than one sample: "
        f"count from the push until the error stays within baseline + 10 % of the excursion"
    )


def _recovery(j: Judge, expected: list) -> None:
    """The public comparison: the worked solution's recovery times, within one sample."""
    recovery_problems(j, [e["recovery"] for e in expected])


EX.check(
    "recovery",
    2,
    metrics_on_logs,
    "recovery_time: from the push until the error is within 10 % of the excursion for good.",
    compare=_recovery,
)


def _same_fraction(a: float, b: float) -> bool:
    return bool(np.isclose(a, b, rtol=1e-6, atol=1e-9))


def overshoot_problems(j: Judge, wants: list[float], slips_of: Callable | None = None) -> None:
    """Fail unless each log's overshoot is ``wants`` (to 1e-6); ``slips_of(time, y)`` as above."""
    answers = metric_answers(j, "overshoot", "overshoot", "", wants)
    if all(_same_fraction(got, want) for _, got, want in answers):
        return
    slips = _slips(j, slips_of, "y")
    if slips is not None:
        _diagnose(j, answers, slips, _same_fraction)
    what, got, want = next(a for a in answers if not _same_fraction(a[1], a[2]))
    j.fail(
        f"{what} is too {'small' if got < want else 'large'}: the largest swing past "
        f"the pre-push value after the largest excursion, divided by that excursion"
    )


def _overshoot(j: Judge, expected: list) -> None:
    """The public comparison: the worked solution's overshoots."""
    overshoot_problems(j, [e["overshoot"] for e in expected])


EX.check(
    "overshoot",
    2,
    metrics_on_logs,
    "overshoot: swing past the pre-push value after the peak, over the peak excursion.",
    compare=_overshoot,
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


def trend_problems(j: Judge, ref: dict, default: dict | None = None) -> None:
    """Fail unless push_response(zeta) equals ``ref`` (time, err, y), sample by sample.

    ``default`` (the grader's run at the lab's default damping, when zeta is not it)
    lets the message say the damping ratio was never set; the self-check passes the
    worked solution's run alone.
    """
    z = j.inputs["zeta"]
    ref_t = np.asarray(ref["time"], float)
    n = len(ref_t)
    t, err, y = j.items(j.output, 3, f"push_response({z:g})")
    t = j.array(t, f"push_response({z:g})'s time", (-1,))
    if t.shape != (n,) or not np.allclose(t, ref_t, atol=1e-9):
        j.fail(f"push_response({z:g}) should log the lab's time from its start ({PUSH_WORDS})")
    err = j.array(err, f"push_response({z:g})'s position error", (n,))
    y = j.array(y, f"push_response({z:g})'s sideways offset", (n,))
    want_e, want_y = np.asarray(ref["err"], float), np.asarray(ref["y"], float)
    if _matches(err, want_e) and _matches(y, want_y):
        return
    if default is not None and _matches(err, np.asarray(default["err"], float)):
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


def _trend(j: Judge, expected: list) -> None:
    """The public comparison: the worked solution's run at the public damping ratio."""
    t, err, y = expected
    trend_problems(j, {"time": t, "err": err, "y": y})


EX.check(
    "trend",
    2,
    run_at,
    "push_response: the exercise's push at the drawn damping ratio, = the grader's own run.",
    compare=_trend,
)


EX.written(
    "q1",
    "Which damping ratio recovers fastest, and why are both lighter and heavier damping slower?",
)
