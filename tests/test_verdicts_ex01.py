"""Exercise 1's verdict matrix (planner comparison) and its worked answer pinned to the run.

Correct variants write the harness, the roughness and the flicker other ways
(the cost re-evaluated from ``x0`` before each iteration, a while loop with
try/finally, norms instead of sums of squares, einsum); mistakes lose exactly
the check that names them on all twenty hidden draws. No check grades the
planning times (a wall time cannot be verified).
"""

from __future__ import annotations

import contextlib
import io
import re
import time

import matplotlib
import nbformat
import numpy as np
import pytest
from verdicts import assert_covers, assert_verdict, correct, mistake, notebook, redefine

from labkit.grading import get_exercise

matplotlib.use("Agg")
EX = "ex01"


def _harness(*edits: tuple[str, str]):
    return lambda ns: redefine(ns, EX, "ex01-harness", *edits)


def _cell(cell: str, *edits: tuple[str, str]):
    return lambda ns: redefine(ns, EX, cell, *edits)


def _evaluate_first(ns: dict) -> dict:
    """Each cost by evaluating the held plan from x0 before the iteration; a while loop."""

    def run_planner(name, settings, x0, iterations, seed, horizon):
        planner = ns["planners"].make(name, ns["swing"], seed=seed, horizon=horizon, **settings)
        costs, times = [], []
        try:
            while len(times) < iterations:
                held = planner.nominal(planner.policy.t0) if planner.policy else None
                start = time.monotonic()
                it = planner.iterate(x0)
                times.append(time.monotonic() - start)
                if held is None:
                    costs.append(it.stats.nominal_cost)
                else:
                    costs.append(float(planner.evaluate(x0, held[None]).cost.total[0]))
            plan = planner.nominal(planner.policy.t0)
            costs.append(float(planner.evaluate(x0, plan[None]).cost.total[0]))
        finally:
            planner.close()
        return {"costs": np.array(costs), "times": np.array(times), "plan": plan}

    return {"run_planner": run_planner}


def _norms(ns: dict) -> dict:
    def roughness(ctrl):
        u = np.asarray(ctrl, float)
        u = u[:, None] if u.ndim == 1 else u
        return float(np.linalg.norm(np.diff(u, axis=0)) / np.sqrt(len(u) - 1))

    def flicker(before, after):
        change = np.asarray(after, float) - np.asarray(before, float)
        return float(np.linalg.norm(change) / np.sqrt(change.shape[0] * change.shape[1]))

    return {"roughness": roughness, "flicker": flicker}


def _einsum(ns: dict) -> dict:
    def flicker(before, after):
        d = np.asarray(after, float) - np.asarray(before, float)
        d = d if d.ndim == 3 else d[..., None]
        return float(np.sqrt(np.einsum("kwi,kwi->", d, d) / (d.shape[0] * d.shape[1])))

    return {"flicker": flicker}


FLICKER = "return float(np.sqrt(np.mean(np.sum(change**2, axis=-1))))"

VARIANTS = [
    correct("costs re-evaluated from x0, a while loop with try/finally", _evaluate_first),
    correct("roughness and flicker as Frobenius norms", _norms),
    correct("flicker by einsum", _einsum),
    correct(
        "the planner closed by a with-free try/finally, timing by monotonic",
        _harness(
            ("start = time.perf_counter()", "start = time.monotonic()"),
            ("times.append(time.perf_counter() - start)", "times.append(time.monotonic() - start)"),
        ),
    ),
    mistake(
        "the best sample's cost (stats.cost) instead of the plan's",
        _harness(
            (
                "costs.append(it.stats.nominal_cost)",
                "costs.append(it.stats.cost if costs else it.stats.nominal_cost)",
            )
        ),
        "ex01.curves",
        "costs[1] differs from the grader's run (record the cost of the plan the planner keeps",
    ),
    mistake(
        "no cost after the last iteration",
        _harness(("costs.append(float(planner.evaluate(x0, plan[None]).cost.total[0]))", "")),
        "ex01.curves",
        "iLQG costs should have shape (5)",
    ),
    mistake(
        "the seed not passed to the planner",
        _harness(("seed=seed, horizon", "horizon")),
        ["ex01.curves", "ex01.plan"],
        {
            "ex01.curves": "a fresh planner made with the given seed",
            "ex01.plan": "plan is wrong",
        },
    ),
    mistake(
        "roughness of the level, not of the change",
        _cell("ex01-roughness", ("np.diff(ctrl, axis=0)", "ctrl")),
        "ex01.roughness",
        "use the step-to-step change",
    ),
    mistake(
        "roughness averaged over T samples, not T - 1 changes",
        _cell(
            "ex01-roughness",
            (
                "np.mean(np.sum(np.diff(ctrl, axis=0) ** 2, axis=1))",
                "np.sum(np.diff(ctrl, axis=0) ** 2) / len(ctrl)",
            ),
        ),
        "ex01.roughness",
        "average over the T - 1 changes",
    ),
    mistake(
        "flicker as the roughness of each new plan",
        _cell(
            "ex01-flicker",
            (
                "change = (after - before).reshape(len(after), after.shape[1], -1)",
                "change = np.diff(after, axis=1).reshape(len(after), after.shape[1] - 1, -1)",
            ),
        ),
        "ex01.flicker",
        "the change along each plan",
    ),
    mistake(
        "flicker without the square root",
        _cell("ex01-flicker", (FLICKER, "return float(np.mean(np.sum(change**2, axis=-1)))")),
        "ex01.flicker",
        "take the square root",
    ),
    mistake(
        "flicker as the mean of each re-plan's RMS",
        _cell(
            "ex01-flicker",
            (
                FLICKER,
                "return float(np.mean(np.sqrt(np.mean(np.sum(change**2, axis=-1), axis=1))))",
            ),
        ),
        "ex01.flicker",
        "averages each re-plan's RMS",
    ),
    mistake(
        "flicker with |.|_1 over the controls",
        _cell(
            "ex01-flicker",
            (FLICKER, "return float(np.sqrt(np.mean(np.sum(np.abs(change), axis=-1) ** 2)))"),
        ),
        "ex01.flicker",
        "Euclidean norm of each step's change",
    ),
]


@pytest.mark.parametrize("variant", VARIANTS, ids=lambda v: v.name)
def test_verdict(variant) -> None:
    assert_verdict(EX, variant)


def test_the_matrix_covers_the_exercise() -> None:
    assert_covers(EX, VARIANTS)
    assert "ex01.times" not in get_exercise(EX).checks  # nothing the judge cannot verify
    assert get_exercise(EX).max_points == 6


# ------------------------------------------------------------------ the worked answer's numbers


def _printout() -> str:
    out, ns = io.StringIO(), {}
    with contextlib.redirect_stdout(out):
        for cell in nbformat.read(notebook(EX), as_version=4).cells:
            if cell.cell_type == "code" and "labkit-check" not in cell.metadata.get("tags", []):
                exec(compile(cell.source, cell.id, "exec"), ns)
    return out.getvalue()


def test_the_worked_answer_and_rubric_quote_the_closed_loop_flicker() -> None:
    """Q1's numbers are section 6's printout; the effect it explains is in the numbers."""
    text = _printout()
    rows = {
        m[1].strip(): (m[2], m[3])
        for m in re.finditer(
            r"^(iLQG|sampling N=\d+|MPPI N=128, lambda=\S+)\s+(\d\.\d{4})\s+(\d+\.\d{3})$",
            text,
            re.M,
        )
    }
    assert set(rows) == {
        "iLQG",
        "sampling N=32",
        "sampling N=128",
        "MPPI N=128, lambda=0.1",
        "MPPI N=128, lambda=0.01",
    }, text
    fl = {k: v[0] for k, v in rows.items()}
    cost = {k: v[1] for k, v in rows.items()}
    cells = {c.id: c.source for c in nbformat.read(notebook(EX), as_version=4).cells}
    answer = " ".join(cells["ex01-answer-q1"].split())
    rubric = " ".join(get_exercise(EX).questions["ex01.q1"].rubric.split())
    for q in (
        f"the flicker is {fl['sampling N=32']} with 32 samples and {fl['sampling N=128']} with "
        f"128, against {fl['iLQG']} for iLQG",
        f"lower mean cost ({cost['sampling N=32']} to {cost['sampling N=128']})",
        f"flickers least of the sampling planners ({fl['MPPI N=128, lambda=0.1']})",
        f"(mean cost {cost['MPPI N=128, lambda=0.1']})",
        f"more flicker ({fl['MPPI N=128, lambda=0.01']}), lower cost "
        f"({cost['MPPI N=128, lambda=0.01']})",
    ):
        assert q in answer, q
    for q in (
        f"flicker {fl['sampling N=32']} with 32 samples, {fl['sampling N=128']} with 128, "
        f"{fl['iLQG']} for iLQG; mean cost {cost['sampling N=32']} and {cost['sampling N=128']}",
        f"flickers least of the sampling planners ({fl['MPPI N=128, lambda=0.1']}) but costs most "
        f"({cost['MPPI N=128, lambda=0.1']})",
        f"({fl['MPPI N=128, lambda=0.01']}, {cost['MPPI N=128, lambda=0.01']})",
    ):
        assert q in rubric, q
    f = {k: float(v) for k, v in fl.items()}
    c = {k: float(v) for k, v in cost.items()}
    assert f["iLQG"] < f["sampling N=128"] / 3 < f["sampling N=32"] / 3
    sampling = {k: v for k, v in f.items() if k != "iLQG"}
    assert f["MPPI N=128, lambda=0.1"] == min(sampling.values())  # "least of the sampling"
    assert f["MPPI N=128, lambda=0.1"] < f["MPPI N=128, lambda=0.01"] < f["sampling N=128"]
    assert (
        c["MPPI N=128, lambda=0.1"] == max(c.values()) and c["sampling N=128"] < c["sampling N=32"]
    )
    assert c["MPPI N=128, lambda=0.01"] < c["MPPI N=128, lambda=0.1"]
    # section 5: a single plan's roughness; "iLQG's final swing-up plan is the roughest one"
    plans = dict(re.findall(r"^(\S.*?)\s+-?\d+\.\d{3}\s+\d+\s+(\d+\.\d{3})$", text, re.M))
    assert len(plans) == 5 and max(plans, key=lambda k: float(plans[k])) == "iLQG", plans
    assert "iLQG's final swing-up plan is the roughest one" in answer
