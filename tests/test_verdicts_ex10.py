"""Exercise 10's verdict matrix: dividers, held loops and metrics, right and wrong, 20 draws.

Every hidden draw holds periods whose floating-point ratio to the step is not
an integer, and runs the loop below 1 kHz, so truncation, holding and logging
errors show whatever is drawn.
"""

from __future__ import annotations

import math
import re

import nbformat
import numpy as np
import pytest

from tests.verdicts import (
    HIDDEN_SEEDS,
    assert_verdict,
    correct,
    mistake,
    notebook,
    redefine,
    solution,
)

EX = "ex10"


def _isclose_and_forward(ns: dict) -> dict:
    """math.isclose for the divider; mj_forward, the PD, then one mj_step for the loop."""
    model, arm, mujoco = ns["model"], ns["arm"], ns["mujoco"]

    def rate_divider(control_dt, timestep):
        ratio = control_dt / timestep
        k = round(ratio)
        if k < 1 or not math.isclose(ratio, k, rel_tol=1e-9):
            raise ValueError("not a multiple")
        return int(k)

    def run_pd(control_hz, kp, seconds):
        data = mujoco.MjData(model)
        mujoco.mj_resetDataKeyframe(model, data, 0)
        k = rate_divider(1.0 / control_hz, ns["TIMESTEP"])
        rows = []
        for step in range(round(seconds / ns["TIMESTEP"])):
            if step % k == 0:
                mujoco.mj_forward(model, data)
                data.ctrl[:] = ns["pd_torque"](data, kp)
            rows.append(
                (
                    data.time,
                    ns["target"](data.time),
                    data.qpos[arm.qpos_adr].copy(),
                    data.ctrl.copy(),
                )
            )
            mujoco.mj_step(model, data)
        return tuple(np.array(c) for c in zip(*rows, strict=True))

    return {"rate_divider": rate_divider, "run_pd": run_pd}


def _rounded_ratio_and_countdown(ns: dict) -> dict:
    """The ratio rounded to 6 decimals; a countdown to the next update instead of a modulo."""

    def rate_divider(control_dt, timestep):
        ratio = round(control_dt / timestep, 6)
        if ratio < 1 or ratio != int(ratio):
            raise ValueError("not a multiple")
        return int(ratio)

    edits = redefine(
        ns,
        EX,
        "ex10-loop",
        ("    for step in range(n):\n", "    left = 0\n    for step in range(n):\n"),
        ("        if step % k == 0:\n", "        if left == 0:\n            left = k\n"),
        (
            "        mujoco.mj_step2(model, data)\n",
            "        mujoco.mj_step2(model, data)\n        left -= 1\n",
        ),
    )
    return {"rate_divider": rate_divider, **edits}


def _norms(ns: dict) -> dict:
    """The metrics with np.linalg.norm, the peak from both ends."""

    def tracking_metrics(q_err, tau):
        e = np.linalg.norm(q_err, axis=1)
        du = np.linalg.norm(np.diff(tau, axis=0), axis=1)
        return {
            "rms": float(np.sqrt(e @ e / len(e))),
            "peak": float(max(tau.max(), -tau.min())),
            "chatter": float(np.linalg.norm(du) / math.sqrt(len(du))),
        }

    return {"tracking_metrics": tracking_metrics}


def _textbook_mj_step(ns: dict) -> dict:
    """The textbook loop: the PD on whatever the last mj_step left in data, then mj_step."""
    return redefine(
        ns,
        EX,
        "ex10-loop",
        ("        mujoco.mj_step1(model, data)\n", ""),
        ("mujoco.mj_step2(model, data)", "mujoco.mj_step(model, data)"),
    )


VARIANTS = [
    correct("isclose divider, mj_forward + mj_step", _isclose_and_forward),
    correct("rounded ratio, countdown hold", _rounded_ratio_and_countdown),
    correct("metrics with norms", _norms),
    mistake(
        "chapter's rounding divider",
        lambda ns: {"rate_divider": lambda c, t: max(1, round(c / t))},
        "ex10.divider",
        "must raise ValueError",
    ),
    mistake(
        "exact integer test",
        lambda ns: redefine(
            ns,
            EX,
            "ex10-divider",
            ("if k < 1 or abs(ratio - k) > 1e-9 * max(1.0, ratio):", "if k < 1 or ratio != k:"),
        ),
        "ex10.divider",
        "refused a period that is an integer multiple",
    ),
    mistake(
        "truncating divider",
        lambda ns: {"rate_divider": lambda c, t: max(1, int(c / t))},
        "ex10.divider",
        "truncates",
    ),
    mistake(
        "RMS averaged over the joints",
        lambda ns: redefine(
            ns, EX, "ex10-metrics", ("np.mean(np.sum(q_err**2, axis=1))", "np.mean(q_err**2)")
        ),
        "ex10.metrics",
        "['rms'] averages over the joints",
    ),
    mistake(
        "signed peak",
        lambda ns: redefine(ns, EX, "ex10-metrics", ("np.abs(tau).max()", "tau.max()")),
        "ex10.metrics",
        "['peak'] is the largest signed torque",
    ),
    mistake(
        "chatter as mean absolute change",
        lambda ns: redefine(
            ns,
            EX,
            "ex10-metrics",
            (
                "np.sqrt(np.mean(np.sum(np.diff(tau, axis=0) ** 2, axis=1)))",
                "np.mean(np.abs(np.diff(tau, axis=0)))",
            ),
        ),
        "ex10.metrics",
        "['chatter'] is a mean absolute change",
    ),
    mistake(
        "no hold",
        lambda ns: redefine(
            ns, EX, "ex10-loop", ("        if step % k == 0:\n", "        if True:\n")
        ),
        "ex10.loop",
        "zero-order hold",
    ),
    mistake(
        "logs the previous command",
        lambda ns: redefine(
            ns,
            EX,
            "ex10-loop",
            ("        tau[step] = data.ctrl\n", ""),
            (
                "        if step % k == 0:\n",
                "        tau[step] = data.ctrl\n        if step % k == 0:\n",
            ),
        ),
        "ex10.loop",
        "one step late",
    ),
    mistake(
        "floor-division divider",
        lambda ns: {"rate_divider": lambda c, t: max(1, int(c // t))},
        "ex10.divider",
        "truncates",
    ),
    mistake("textbook mj_step loop", _textbook_mj_step, "ex10.loop", "stale"),
    mistake(
        "first update at the end of the period",
        lambda ns: redefine(ns, EX, "ex10-loop", ("step % k == 0", "step % k == k - 1")),
        "ex10.loop",
        "must run at step 0, the first step of each control period",
    ),
]


@pytest.mark.parametrize("variant", VARIANTS, ids=[v.name for v in VARIANTS])
def test_verdict(variant) -> None:
    assert_verdict(EX, variant)


def test_every_draw_holds_the_float_traps() -> None:
    """Each hidden draw: a multiple that int() truncates, one that // misses, one no multiple."""
    from labkit_instructor.checks.ex10 import draw_periods, reference_divider

    for seed in HIDDEN_SEEDS:
        cases = draw_periods(np.random.default_rng(seed))["cases"]
        pairs = [(p, dt, reference_divider(p, dt)) for p, dt in cases]
        assert any(k is not None and int(p / dt) != k for p, dt, k in pairs), seed
        assert any(k is not None and p // dt != k for p, dt, k in pairs), seed
        assert any(k is None for _, _, k in pairs), seed


_TRAP = re.compile(r"`(\d+\.\d+) (//?) (\d+\.\d+)` (?:is|等于) `([^`]+)`")


@pytest.mark.parametrize("folder", ["solutions", "solutions/zh", "exercises", "exercises/zh"])
def test_the_float_trap_in_the_text_is_what_python_computes(folder: str) -> None:
    cells = nbformat.read(notebook(EX, folder), as_version=4).cells
    text = "\n".join(c.source for c in cells if c.cell_type == "markdown")
    found = _TRAP.findall(text)
    assert len(found) == 2, found
    for a, op, b, value in found:
        got = float(a) / float(b) if op == "/" else float(a) // float(b)
        assert repr(got) == value, (a, op, b, value)
    assert "(so `int()` gives 42)" in text or "（因此 `int()` 得到 42）" in text
    assert int(0.043 / 0.001) == 42


def test_the_worked_answer_states_what_the_solution_prints() -> None:
    """Q1's "more than a hundred times" and "87 N m" are the solution's own Kp = 300 runs."""
    ns = solution(EX)
    q1, limit = ns["q1"], float(ns["model"].actuator_ctrlrange[:, 1].max())
    assert q1[100]["chatter"] / q1[1000]["chatter"] > 100
    assert limit == 87.0 and q1[100]["peak"] == limit
    for folder, words in (
        ("solutions", ("more than a hundred times the 1 kHz value", "the 87 N m limit")),
        ("solutions/zh", ("1 kHz 时的一百多倍", "87 N m 的上限")),
    ):
        cells = nbformat.read(notebook(EX, folder), as_version=4).cells
        answer = next(c.source for c in cells if c.id == "ex10-answer-q1")
        assert all(w in answer for w in words), (folder, answer)
