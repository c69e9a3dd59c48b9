"""Exercise 4, public part: reading the iLQG backward pass (8 points).

| check | points | probe | what |
|---|---|---|---|
| ``ex04.labkit_map`` | 2 | ``split_at`` | the symbols as blocks of labkit's ``Q``, ``G``, ``M`` |
| ``ex04.mjpc_names`` | 2 | ``mjpc_at`` | the symbols' parameters of MJPC's Riccati step |
| ``ex04.mjpc_functions`` | 1 | ``mjpc_at`` | files and functions: Riccati step, caller, mu rule |
| ``ex04.mu_rule`` | 3 | ``mu_at`` | MJPC's mu update = labkit's ``mu_schedule="mjpc"`` |

The self-checks compare with the worked solution's results on the public
inputs (``ex04.json``): the blocks exactly (``Q`` and ``M`` are symmetric, so
either triangle gives the same numbers), the mu rule point by point, where at
a NaN ratio two answers are right (labkit's: grow by ``f^2``; MJPC's, whose
clamp makes the ratio 2: the answer at a ratio above 2 from the same state).
MJPC's names and functions are facts to read off its source: a self-check
could only say them, so the grader alone judges them (``GRADER_ONLY``).
The grade comes from hidden inputs, judged by ``labkit_instructor.checks.ex04``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from labkit.grading.judge import Judge
from labkit.grading.probe import Student
from labkit.grading.registry import Exercise, grader_only

EX = Exercise("ex04", "Reading the iLQG backward pass", split=True)


# ------------------------------------------------------------------ 1. labkit's blocks


@EX.probe()
def split_at(student: Student, cases: list) -> list:
    """``split_q``, ``split_gains``, ``split_value`` on each case."""
    sq = student.function("split_q")
    sg = student.function("split_gains")
    sv = student.function("split_value")
    return [
        {
            "q": sq(np.array(c["Q"]), c["ndx"], c["nu"]),
            "gains": sg(np.array(c["G"]), c["ndx"]),
            "value": sv(np.array(c["M"]), c["ndx"]),
        }
        for c in cases
    ]


def _labkit_map(j: Judge, expected: list) -> None:
    outs = j.items(j.output, len(expected), "the split results")
    for c, out, want in zip(j.inputs["cases"], outs, expected, strict=True):
        size = f"(ndx={c['ndx']}, nu={c['nu']})"
        for part, names in (("q", ("Qxx", "Qux", "Quu", "Qx", "Qu")), ("gains", ("K", "k"))):
            got = j.items(out.get(part) if isinstance(out, dict) else None, len(names), part)
            for name, g, w in zip(names, got, want[part], strict=True):
                j.close(f"{name} {size}", g, w, rtol=0, atol=1e-12)
        got = j.items(out["value"], 2, "split_value")
        for name, g, w in zip(("Vxx", "Vx"), got, want["value"], strict=True):
            j.close(f"{name} {size}", g, w, rtol=0, atol=1e-12)


EX.check(
    "labkit_map",
    2,
    split_at,
    "Qxx, Qux, Quu, Qx, Qu, K, k, Vxx, Vx are the right blocks of labkit's Q, G, M.",
    compare=_labkit_map,
)


# ------------------------------------------------------------------ 2. MJPC's names


@EX.probe(takes_inputs=False)
def mjpc_at(student: Student) -> dict:
    """The two dictionaries."""
    return {"names": student.value("MJPC_NAMES"), "functions": student.value("MJPC_FUNCTIONS")}


#: The keys of the two dictionaries (the notebook's; their values are the answers).
SYMBOLS = ("Q_xx", "Q_ux", "Q_uu", "k", "K", "V_x", "V_xx", "mu")
FUNCTION_KEYS = ("riccati_step", "called_from", "mu_update", "mu_scale")


def filled(j: Judge, key: str, what: str, keys: Sequence[str]) -> dict:
    """``j.output[key]``: a dict with every one of ``keys``, not all of them blank."""
    d = j.output.get(key) if isinstance(j.output, dict) else None
    if not isinstance(d, dict):
        j.fail(f"{what} should be a dict")
    missing = [k for k in keys if k not in d]
    if missing:
        j.fail(f"{what} lacks {', '.join(missing)}")
    if not any(str(d[k]).strip() for k in keys):
        j.fail(f"{what} is not filled in yet")
    return d


EX.check(
    "mjpc_names",
    2,
    mjpc_at,
    "Each symbol names the parameter of iLQGBackwardPass::RiccatiStep that holds it.",
    compare=grader_only(lambda j: filled(j, "names", "MJPC_NAMES", SYMBOLS)),
)
EX.check(
    "mjpc_functions",
    1,
    mjpc_at,
    "File and Class::Function of the Riccati step, its caller, the mu update and scaling.",
    compare=grader_only(lambda j: filled(j, "functions", "MJPC_FUNCTIONS", FUNCTION_KEYS)),
)


# ------------------------------------------------------------------ 3. the mu rule


@EX.probe()
def mu_at(student: Student, grid: list, sequence: list) -> dict:
    """``update_mu`` at every grid point, and along the sequence from mu = rate = 1."""
    f = student.function("update_mu")
    out = [f(mu, rate, z, s) for mu, rate, z, s in grid]
    mu, rate, trace = 1.0, 1.0, []
    for z, s in sequence:
        mu, rate = f(mu, rate, z, s)
        trace.append([mu, rate])
    return {"grid": out, "sequence": trace}


def _mu_rule(j: Judge, expected: dict) -> None:
    grid = j.inputs["grid"]
    j.items(j.output["grid"], len(grid), "update_mu on the grid")
    got = j.array(j.output["grid"], "update_mu's (mu, rate) on the grid", (len(grid), 2))
    want = np.array(expected["grid"], float)
    above_two = {(mu, rate, z, s): want[i] for i, (mu, rate, z, s) in enumerate(grid) if z > 2}
    for i, (mu, rate, z, s) in enumerate(grid):
        right = [want[i]]
        if np.isnan(z):  # MJPC's clamp: a NaN ratio acts as 2, as any ratio above 2 does
            right += [w for (m, r, zz, ss), w in above_two.items() if (m, r, ss) == (mu, rate, s)]
        if not any(np.allclose(got[i], w, rtol=1e-9, atol=0) for w in right):
            mu_ok = any(np.isclose(got[i, 0], w[0], rtol=1e-9, atol=0) for w in right)
            which = "the rate" if mu_ok else "mu"
            j.fail(
                f"update_mu at ratio={z:.3g}, step={s:.3g} from mu={mu:.3g}, rate={rate:.3g}: "
                f"{which} differs from the worked solution's"
            )
    trace = j.array(j.output["sequence"], "the sequence", (len(j.inputs["sequence"]), 2))
    bad = np.flatnonzero(~np.isclose(trace[:, 0], np.array(expected["sequence"])[:, 0], rtol=1e-9))
    if len(bad):
        j.fail(f"along a sequence of updates from mu = rate = 1, mu is wrong at update {bad[0]}")


EX.check(
    "mu_rule",
    3,
    mu_at,
    "update_mu gives MJPC's (mu, rate) on the grid and along a sequence.",
    compare=_mu_rule,
)


# ------------------------------------------------------------------ written answers

EX.written(
    "q1",
    "When does mu grow and when does it shrink; what does a large mu do to k and K; why test "
    "shrink first?",
)
EX.written(
    "q2", "What does iLQG drop compared with DDP (Crocoddyl), and what does it cost and buy?"
)
