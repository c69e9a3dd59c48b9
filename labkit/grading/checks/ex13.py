"""Exercise 13, public part: quadruped push recovery (chapter-end exercise 5, S2.14) (6 points).

The student designs the experiment (a written answer, marked by hand) and
implements its success criterion and recovery metric, judged on runs of
labkit's ``quadruped-push`` lab with pushes drawn so that every rule of the
criterion decides one of them.

| check | points | what |
|---|---|---|
| ``ex13.fallen`` | 1 | ``fallen`` per sample = labkit's, on the logs and on drawn samples |
| ``ex13.success`` | 2 | ``push_success`` of the hidden logs = labkit's verdict |
| ``ex13.recovery`` | 3 | ``recovery_time`` of the hidden logs = labkit's, within one sample |

While ``push_success`` is probed, the notebook's ``fallen`` is labkit's
(:func:`labkit.log.quadruped_metrics.fallen`), and while ``recovery_time`` is
probed, its ``fallen`` and ``push_success`` are labkit's: a mistake in one
function costs that function's check only. The recovery time is accepted one
sample (2 ms) either way ("first sample inside for good" or "last sample
outside").

The self-checks compare with the worked solution's results on the public logs and
samples (``ex13.json``): ``fallen`` flag by flag, ``push_success`` log by log
(:func:`success_problems`, with a hint read off the log), ``recovery_time`` within a
sample (:func:`recovery_problems`). The grader's pushes, its rule-by-rule diagnosis
of ``fallen``, the usual slips of the recovery time and the rubric are in
``labkit_instructor.checks.ex13``.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Callable, Iterator

import numpy as np
from numpy.typing import ArrayLike

from labkit.grading.judge import Judge
from labkit.grading.probe import Student
from labkit.grading.registry import Exercise

EX = Exercise("ex13", "Quadruped push recovery: the experiment and its metrics", split=True)

PUSH_DURATION, SECONDS = 0.15, 1.5
#: Sample period of the lab's log (control and physics at 500 Hz).
DT = 0.002
#: The criterion's bounds (the exercise's numbers).
MIN_HEIGHT, MAX_TILT, MIN_FEET = 0.15, math.radians(45.0), 3
HEIGHT_TOL, TILT_TOL = 0.005, math.radians(1.0)


# ------------------------------------------------------------------ labkit's, for the probe


def reference(lg: dict):
    """labkit's verdict on one log."""
    from labkit.log.quadruped_metrics import push_recovery

    return push_recovery(
        np.asarray(lg["time"], float),
        np.asarray(lg["height"], float),
        np.asarray(lg["tilt"], float),
        lg["push_time"],
        body_contact=np.asarray(lg["body_contact"]),
        feet_contact=np.asarray(lg["feet_contact"]),
    )


def reference_fallen(height: ArrayLike, tilt: ArrayLike, body_contact: ArrayLike) -> np.ndarray:
    """labkit's ``fallen`` with the exercise's signature."""
    from labkit.log.quadruped_metrics import fallen

    return fallen(np.asarray(height), np.asarray(tilt), np.asarray(body_contact))


def reference_success(
    time: ArrayLike,
    height: ArrayLike,
    tilt: ArrayLike,
    body_contact: ArrayLike,
    feet_contact: ArrayLike,
    push_time: float,
) -> bool:
    """labkit's verdict with the exercise's signature."""
    lg = dict(time=time, height=height, tilt=tilt, body_contact=body_contact)
    return reference({**lg, "feet_contact": feet_contact, "push_time": push_time}).success


@contextlib.contextmanager
def _labkit_in_place(student: Student, **functions) -> Iterator[None]:
    """The notebook's functions ``functions`` replaced by labkit's while the block runs.

    So that a student's ``push_success`` calling a wrong ``fallen`` is judged
    on its own rule, not on ``fallen``'s mistake.
    """
    ns = student._ns  # the notebook's globals, which its functions look names up in
    saved = {k: ns[k] for k in functions if k in ns}
    ns.update(functions)
    try:
        yield
    finally:
        for k in functions:
            if k in saved:
                ns[k] = saved[k]
            else:
                ns.pop(k, None)


def _arrays(lg: dict) -> dict:
    return {k: np.array(v) for k, v in lg.items() if k != "push_time"}


def _stored(output: dict) -> dict:
    """What ``ex13.json`` stores: the output, an infinite recovery time as null (JSON: no inf)."""

    def finite(v):
        return None if isinstance(v, int | float) and math.isinf(v) else v

    return {
        **output,
        "logs": [{**row, "recovery": finite(row["recovery"])} for row in output["logs"]],
    }


@EX.probe(timeout=120, keep=_stored)
def metrics_of(student: Student, logs: list, samples: dict) -> dict:
    """``fallen``, ``push_success`` and ``recovery_time`` of each log; ``fallen`` of the samples."""
    fallen = student.function("fallen")
    success = student.function("push_success")
    recovery = student.function("recovery_time")
    out: dict = {"logs": []}
    for lg in logs:
        a = _arrays(lg)
        args = (a["time"], a["height"], a["tilt"], a["body_contact"], a["feet_contact"])
        row = {"fallen": fallen(a["height"], a["tilt"], a["body_contact"])}
        with _labkit_in_place(student, fallen=reference_fallen):
            row["success"] = success(*args, lg["push_time"])
        with _labkit_in_place(student, fallen=reference_fallen, push_success=reference_success):
            row["recovery"] = recovery(*args, lg["push_time"])
        out["logs"].append(row)
    s = {k: np.array(v) for k, v in samples.items()}
    out["samples"] = fallen(s["height"], s["tilt"], s["body_contact"])
    return out


def _outs(j: Judge) -> list:
    if not isinstance(j.output, dict) or "logs" not in j.output:
        j.fail("the probe gave no per-log results")
    return j.items(j.output["logs"], len(j.inputs["logs"]), "the logs")


def _name(lg: dict) -> str:
    return f"the log pushed at t = {lg['push_time']:.3g} s"


# ------------------------------------------------------------------ fallen


def _fallen(j: Judge, expected: dict) -> None:
    """The public comparison: the worked solution's flags, sample by sample."""
    s = j.inputs["samples"]
    if not isinstance(j.output, dict) or "samples" not in j.output:
        j.fail("the probe gave no result for the drawn samples")
    tables = [(j.output["samples"], expected["samples"], s, "the drawn samples")]
    for lg, out, want in zip(j.inputs["logs"], _outs(j), expected["logs"], strict=True):
        tables.append((out["fallen"], want["fallen"], lg, _name(lg)))
    for got_raw, want_raw, data, where in tables:
        want = np.asarray(want_raw).astype(bool).reshape(-1)
        try:
            got = np.asarray(got_raw).astype(bool).reshape(-1)
        except (TypeError, ValueError):
            j.fail(f"fallen should return one flag (True/False) per sample of {where}")
        if got.shape != want.shape:
            j.fail(f"fallen should return one flag per sample of {where}")
        bad = np.flatnonzero(got != want)
        if bad.size:
            i = int(bad[0])
            h, a, b = (float(np.asarray(data[k])[i]) for k in ("height", "tilt", "body_contact"))
            j.fail(
                f"fallen of {where} differs from the worked solution's at {bad.size} sample(s); "
                f"the first: sample {i} (height {h:.4g} m, tilt {math.degrees(a):.4g} deg, "
                f"body contact {b:g}) should be {bool(want[i])}"
            )


EX.check(
    "fallen",
    1,
    metrics_of,
    "fallen: height below 0.15 m, tilt above 45 deg, or a body (non-foot) contact.",
    compare=_fallen,
)


# ------------------------------------------------------------------ push_success


def success_hint(lg: dict, got: bool) -> str:
    """What a wrong ``push_success`` on this log most likely missed (from the log itself)."""
    t = np.asarray(lg["time"], float)
    after = t >= lg["push_time"]
    down = reference_fallen(lg["height"], lg["tilt"], lg["body_contact"])
    feet = np.asarray(lg["feet_contact"], float)
    if got and down[after].any() and not down[-1]:
        return "it fell after the push and got up again: every sample from the push on counts"
    if got and down[-1]:
        return "it fell after the push"
    if got and feet[-1] < MIN_FEET:
        return "fewer than 3 feet are on the ground at the last sample"
    if not got and feet[-1] == MIN_FEET:
        return "3 feet on the ground at the last sample are enough (at least 3)"
    if not got and feet[after].min() < MIN_FEET:
        return "only the last sample's feet count (feet may lift while it recovers)"
    return "never fallen from the push on, and at least 3 feet on the ground at the last sample"


def success_problems(j: Judge, wants: list[bool]) -> None:
    """Fail unless push_success of each log is ``wants``, with a hint read off the log."""
    for lg, out, want in zip(j.inputs["logs"], _outs(j), wants, strict=True):
        got = out.get("success") if isinstance(out, dict) else None
        if not isinstance(got, bool | int | float):
            j.fail(f"push_success of {_name(lg)} should return True or False")
        if bool(got) != bool(want):
            j.fail(f"push_success of {_name(lg)} is wrong: {success_hint(lg, bool(got))}")


def _success(j: Judge, expected: dict) -> None:
    """The public comparison: the worked solution's verdicts."""
    success_problems(j, [e["success"] for e in expected["logs"]])


EX.check(
    "success",
    2,
    metrics_of,
    "push_success: never fallen from the push on, and at least 3 feet down at the end.",
    compare=_success,
)


# ------------------------------------------------------------------ recovery_time


def _within_a_sample(a: float, b: float) -> bool:
    if math.isinf(a) or math.isinf(b):
        return math.isinf(a) and math.isinf(b)
    return abs(a - b) <= DT * 1.01


def recovery_problems(
    j: Judge, wants: list[float], slips_of: Callable[[dict], list] | None = None
) -> None:
    """Fail unless each log's recovery time is within one sample of ``wants``.

    ``slips_of(log)`` (the grader's) lists what the usual slips give, so that the message
    can name the slip; the self-check passes the worked solution's values alone.
    """
    answers, slips = [], []
    for lg, out, want in zip(j.inputs["logs"], _outs(j), wants, strict=True):
        v = out.get("recovery") if isinstance(out, dict) else None
        if v is None:
            j.fail(f"recovery_time of {_name(lg)} returned nothing")
        got = math.inf if isinstance(v, int | float) and math.isinf(v) else None
        if got is None:
            got = float(j.array(v, f"recovery_time of {_name(lg)}", ()))
        want = float(want)
        shown = f" (got {got:.4g} s, want {want:.4g} s)" if j.public else ""
        answers.append((lg, f"recovery_time of {_name(lg)}{shown}", got, want))
        if slips_of is not None:
            slips.append(slips_of(lg))
    if all(_within_a_sample(got, want) for _, _, got, want in answers):
        return
    found: list[str] = []
    for c, (_, message) in enumerate(slips[0] if slips else []):
        explains = all(_within_a_sample(a[2], s[c][0]) for a, s in zip(answers, slips, strict=True))
        differs = any(
            not _within_a_sample(s[c][0], a[3]) for a, s in zip(answers, slips, strict=True)
        )
        if explains and differs and message not in found:
            found.append(message)
    lg, what, got, want = next(a for a in answers if not _within_a_sample(a[2], a[3]))
    if found:
        j.fail(f"{what} is wrong: " + "; or ".join(found))
    if math.isinf(want):
        j.fail(f"{what} should be inf: the push was not survived")
    if math.isinf(got):
        j.fail(f"{what} is inf, but the robot survived the push and settles within the log")
    j.fail(
        f"{what} is too {'short' if got < want else 'long'} by more than one sample: both "
        f"height (5 mm) and tilt (1 deg) must be back near their medians over the 0.5 s "
        f"before the push, and stay there"
    )


def _recovery(j: Judge, expected: dict) -> None:
    """The public comparison: the worked solution's recovery times, within one sample."""
    wants = [math.inf if e["recovery"] is None else e["recovery"] for e in expected["logs"]]
    recovery_problems(j, wants)


EX.check(
    "recovery",
    3,
    metrics_of,
    "recovery_time: until height and tilt are within 5 mm / 1 deg of before the push, for good.",
    compare=_recovery,
)


EX.written(
    "q1",
    "Design the experiment: high-level state, layers and rates, disturbance, logged fields, "
    "success criterion.",
)
