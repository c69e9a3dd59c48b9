"""Exercise 10, public part: control rates (chapter-end exercise 2, S2.5) (6 points).

The student writes a rate divider, a control loop with zero-order hold on a
1 ms physics step, and the three metrics of the exercise.

| check | points | probe | what |
|---|---|---|---|
| ``ex10.divider`` | 2 | ``divider_at`` | steps per period; no multiple: refused |
| ``ex10.metrics`` | 2 | ``metrics_of`` | RMS error, peak torque, chatter of hidden logs |
| ``ex10.loop`` | 2 | ``loop_at`` | the loop's log = the session's, row by row |

The self-checks compare with the worked solution's results on the public inputs
(``ex10.json``): the divider case by case (:func:`divider_problems`, which names the
kind of error: truncated, refused, accepted), the metrics key by key, and the loop
row by row (:func:`loop_problems`: the hold, the step order, the torque logged). The
grader's judges run the same comparisons against labkit's own references on hidden
periods, logs and gains; those, the drawers, the diagnosis of the usual metric slips
and the rubric are in ``labkit_instructor.checks.ex10``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from labkit.grading.judge import Judge
from labkit.grading.probe import Student
from labkit.grading.registry import Exercise

EX = Exercise("ex10", "Control rates: one PD at 1000, 500 and 100 Hz", split=True)

#: The exercise's problem, restated here so that a student's edits cannot move it.
TIMESTEP = 0.001
AMP, FREQ = 0.3, 0.5
WAVE = np.array([1.0, 0.0, 0.0, 0.5, 0.0, 1.0, 0.0])
RATES = (1000, 500, 200, 100)


# ------------------------------------------------------------------ 1. the rate divider


@EX.probe()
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


def divider_problems(j: Judge, want: list[int | None]) -> None:
    """Fail unless each case's divider is ``want`` (None: the period must be refused).

    Every wrong case is classified; the message names each kind of error found
    (in a fixed order, so that it does not depend on the order of the cases).
    The grader's judge passes labkit's divider rule, the self-check the worked
    solution's results on the public periods.
    """
    outs = j.items(j.output, len(j.inputs["cases"]), "the cases")
    found: dict[str, str] = {}
    for (control_dt, timestep), got, k in zip(j.inputs["cases"], outs, want, strict=True):
        case = f" (control_dt = {control_dt!r} s on a {timestep!r} s step)" if j.public else ""
        if k is None:
            if got != "refused":
                found.setdefault("accepted", case)
        elif got == "refused":
            found.setdefault("refused", case)
        elif isinstance(got, bool) or not isinstance(got, int | float) or got != k:
            trunc = isinstance(got, int | float) and got == k - 1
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


def _divider(j: Judge, expected: list) -> None:
    """The public comparison: the worked solution's dividers ("refused": must be refused)."""
    divider_problems(j, [None if e == "refused" else int(e) for e in expected])


EX.check(
    "divider",
    2,
    divider_at,
    "rate_divider gives the steps per control period and refuses a period that is no multiple.",
    compare=_divider,
)


# ------------------------------------------------------------------ 2. the metrics


@EX.probe()
def metrics_of(student: Student, logs: list) -> list:
    """``tracking_metrics(q_err, tau)`` of each log."""
    f = student.function("tracking_metrics")
    return [f(np.array(lg["q_err"]), np.array(lg["tau"])) for lg in logs]


def metrics_dict(j: Judge, out: Any, what: str) -> dict[str, float]:
    """The three metrics of ``out`` as floats, or fail naming the keys a result needs."""
    if not isinstance(out, dict) or set(out) != {"rms", "peak", "chatter"}:
        j.fail(f"{what} should return a dict with the keys 'rms', 'peak' and 'chatter'")
    return {k: float(j.array(out[k], f"{what}['{k}']", ())) for k in ("rms", "peak", "chatter")}


def _metrics(j: Judge, expected: list) -> None:
    """The public comparison: each log's three metrics against the worked solution's."""
    outs = j.items(j.output, len(j.inputs["logs"]), "the logs")
    for i, (out, want) in enumerate(zip(outs, expected, strict=True)):
        got = metrics_dict(j, out, "tracking_metrics")
        for key in ("rms", "peak", "chatter"):
            j.close(
                f"tracking_metrics['{key}'] of log {i}", got[key], want[key], rtol=1e-6, atol=1e-9
            )


EX.check(
    "metrics",
    2,
    metrics_of,
    "tracking_metrics gives RMS error, peak |torque| and chatter (RMS torque change per step).",
    compare=_metrics,
)


# ------------------------------------------------------------------ 3. the loop

#: Seconds of the student's loop on hidden draws (the public self-check runs 1 s).
LOOP_SECONDS = 0.5


@EX.probe(timeout=120)
def loop_at(student: Student, control_hz: int, kp: float, seconds: float) -> dict:
    """``run_pd(control_hz, kp, seconds)``: time, q_des, q, tau."""
    time, q_des, q, tau = student.call("run_pd", control_hz, kp, seconds)
    return {"time": time, "q_des": q_des, "q": q, "tau": tau}


#: Row-by-row agreement with the session (the same PD on the same physics: equal to rounding).
LOOP_ATOL = 1e-6


def _rows_equal(a: np.ndarray, b: np.ndarray) -> bool:
    return a.shape == b.shape and bool(np.allclose(a, b, rtol=0, atol=LOOP_ATOL))


def loop_problems(j: Judge, ref: dict) -> None:
    """Fail unless run_pd's log equals ``ref`` (time, q_des, q, tau) row by row.

    Names what differs: a torque that is not held, a torque logged one step late, the
    PD run at the wrong steps or on stale quantities. The grader's judge passes
    labkit's session run, the self-check the worked solution's run on the public gain.
    """
    hz, kp = j.inputs["control_hz"], j.inputs["kp"]
    ref = {k: np.asarray(ref[k], dtype=float) for k in ("time", "q_des", "q", "tau")}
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


def _loop(j: Judge, expected: dict) -> None:
    """The public comparison: the worked solution's run, row by row."""
    loop_problems(j, expected)


EX.check(
    "loop",
    2,
    loop_at,
    "run_pd's log equals the session's row by row: the hold, the step order, the torque logged.",
    compare=_loop,
)


# ------------------------------------------------------------------ written answers

EX.written(
    "q1",
    "At which rate does the PD chatter at Kp = 300, and why does the same gain work at 1 kHz?",
)
