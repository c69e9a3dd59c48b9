"""Exercise 4's verdict matrix: correct readings written other ways score full, mistakes lose
exactly their check with the message that names them, on each of 20 hidden draws.

The rows are in docs/grading.md section 6 (ex04).
"""

from __future__ import annotations

import numpy as np
import pytest
from verdicts import HIDDEN_SEEDS, assert_verdict, correct, mistake, redefine, solution

EX = "ex04"


def hidden_part():
    """The hidden part (drawers, references), imported only by the tests that read it."""
    from labkit_instructor.checks import ex04

    return ex04


BACKWARD = "mjpc/planners/ilqg/backward_pass.cc"
PLANNER = "mjpc/planners/ilqg/planner.cc"


def _lab(*edits: tuple[str, str]):
    """A variant of the labkit-block cell (split_q, split_gains, split_value)."""
    return lambda ns: redefine(ns, EX, "ex04-labkit", *edits)


def _mu(*edits: tuple[str, str]):
    """A variant of the mu-rule cell."""
    return lambda ns: redefine(ns, EX, "ex04-mu", *edits)


def _names(**changes: str):
    return lambda ns: {"MJPC_NAMES": dict(ns["MJPC_NAMES"], **changes)}


def _functions(**changes: str):
    return lambda ns: {"MJPC_FUNCTIONS": dict(ns["MJPC_FUNCTIONS"], **changes)}


SOLVED_Q = "return Q[:ndx, :ndx], Q[m:, :ndx], Q[m:, m:], Q[:ndx, ndx], Q[m:, ndx]"
SOLVED_V = "return M[:ndx, :ndx], M[:ndx, ndx]"
SOLVED_G = "return G[:, :ndx], G[:, ndx]"


def _mjpc_clamp_first(ns: dict) -> dict:
    """update_mu that clamps first with MuJoCo's mju_min/mju_max, exactly as MJPC runs."""

    def mju_max(a, b):
        return a if a >= b else b

    def mju_min(a, b):
        return a if a <= b else b

    def update_mu(mu, rate, ratio, step, factor=2.0, mu_min=1e-6, mu_max=1e6):
        z = mju_min(mju_max(0.0, ratio), 2.0)  # planner.cc's surprise: NaN becomes 2
        if np.isnan(z) or np.isnan(step):  # UpdateRegularization's mju_isBad
            phi = factor * factor
        elif z > 0.5 or step > 0.3:
            phi = 1.0 / factor
        elif z < 0.1 or step < 0.06:
            phi = factor
        else:
            return mu, rate
        rate = max(rate * phi, phi) if phi > 1 else min(rate * phi, phi)
        return min(max(mu * rate, mu_min), mu_max), rate

    return {"update_mu": update_mu}


def _one_scale_with_clip(ns: dict) -> dict:
    """update_mu that picks the factor first and scales in one place, with np.clip."""

    def update_mu(mu, rate, ratio, step, factor=2.0, mu_min=1e-6, mu_max=1e6):
        if np.isnan(ratio) or np.isnan(step):
            phi = factor**2
        else:
            z = float(np.clip(ratio, 0.0, 2.0))
            good, poor = z > 0.5 or step > 0.3, z < 0.1 or step < 0.06
            phi = 1.0 / factor if good else (factor if poor else 1.0)
        if phi == 1.0:
            return mu, rate
        rate = max(rate * phi, phi) if phi > 1.0 else min(rate * phi, phi)
        return float(np.clip(mu * rate, mu_min, mu_max)), rate

    return {"update_mu": update_mu}


VARIANTS = [
    # ---- correct, written otherwise
    correct(
        "the other triangle of the symmetric Q and M",
        _lab(
            (SOLVED_Q, "return Q[:ndx, :ndx], Q[:ndx, m:].T, Q[m:, m:], Q[ndx, :ndx], Q[ndx, m:]"),
            (SOLVED_V, "return M[:ndx, :ndx], M[ndx, :ndx]"),
        ),
    ),
    correct(
        "negative indices from the end",
        _lab(
            (
                SOLVED_Q,
                "return Q[:ndx, :ndx], Q[-nu:, :ndx], Q[-nu:, -nu:], Q[:ndx, -nu - 1], "
                "Q[-nu:, -nu - 1]",
            ),
            (SOLVED_G, "return G[:, :-1], G[:, -1]"),
            (SOLVED_V, "return M[:-1, :-1], M[:-1, -1]"),
        ),
    ),
    correct(
        "MJPC's member arrays and the backward-pass class's own loop",
        lambda ns: {
            **_names(
                Q_xx="Qxx",
                Q_ux="Qxu",
                Q_uu="Quu",
                k="action_improvement",
                K="feedback_gain",
                V_x="Vx",
                V_xx="Vxx",
                mu="regularization",
            )(ns),
            **_functions(called_from=f"{BACKWARD}:iLQGBackwardPass::Riccati")(ns),
        },
    ),
    correct("mu: MJPC's clamp-first NaN (a NaN ratio shrinks)", _mjpc_clamp_first),
    correct("mu: factor first, one scaling, np.clip", _one_scale_with_clip),
    # ---- mistakes
    mistake(
        "Q_ux read as MJPC's Q_xu (not transposed)",
        _lab((SOLVED_Q, "return Q[:ndx, :ndx], Q[:ndx, m:], Q[m:, m:], Q[:ndx, ndx], Q[m:, ndx]")),
        "ex04.labkit_map",
        "transposed",
    ),
    mistake(
        "the u block starts at ndx (the constant row counted as a control)",
        _lab(
            (
                SOLVED_Q,
                "return Q[:ndx, :ndx], Q[ndx:, :ndx], Q[ndx:, ndx:], Q[:ndx, ndx], Q[ndx:, ndx]",
            )
        ),
        "ex04.labkit_map",
        "Qux (ndx=",
    ),
    mistake(
        "k read from G's first column",
        _lab((SOLVED_G, "return G[:, :ndx], G[:, 0]")),
        "ex04.labkit_map",
        "k is wrong",
    ),
    mistake(
        "V_x counted from both triangles (twice the block)",
        _lab((SOLVED_V, "return M[:ndx, :ndx], 2.0 * M[:ndx, ndx]")),
        "ex04.labkit_map",
        "Vx is the right value times a constant factor",
    ),
    mistake(
        "Q_ux named Quxt (MJPC stores Q_xu)",
        _names(Q_ux="Quxt"),
        "ex04.mjpc_names",
        "MJPC has no Qux",
    ),
    mistake(
        "V_x named Wx (the next step's value, an input of the step)",
        _names(V_x="Wx", V_xx="Wxx"),
        "ex04.mjpc_names",
        "wrong for V_x, V_xx",
    ),
    mistake(
        "the chapter's pointer: planner.cc BackwardPass",
        _functions(riccati_step=f"{PLANNER}:BackwardPass"),
        "ex04.mjpc_functions",
        "does not exist",
    ),
    mistake(
        "called_from: OptimizePolicy (it calls Iteration, not the step)",
        _functions(called_from=f"{PLANNER}:iLQGPlanner::OptimizePolicy"),
        "ex04.mjpc_functions",
        "called_from is not right",
    ),
    mistake(
        "mu: increase tested first",
        _mu(
            ("    if z > 0.5 or step > 0.3:\n        return scale(1.0 / factor)\n", ""),
            (
                "        return scale(factor)\n",
                "        return scale(factor)\n    if z > 0.5 or step > 0.3:\n"
                "        return scale(1.0 / factor)\n",
            ),
        ),
        "ex04.mu_rule",
        "tests 'z > 0.5 or s > 0.3' first",
    ),
    mistake(
        "mu: no compounding rate",
        _mu(("r = max(rate * phi, phi) if phi > 1 else min(rate * phi, phi)", "r = phi")),
        "ex04.mu_rule",
        "through the compounding rate",
    ),
    mistake(
        "mu: clamped first with Python's max(0, .) (NaN becomes a poor step)",
        _mu(
            (
                "np.isnan(ratio) or np.isnan(step):  # before the clamp, which could hide it",
                "np.isnan(max(0.0, min(ratio, 2.0))) or np.isnan(step):",
            ),
            ("z = min(max(ratio, 0.0), 2.0)", "z = max(0.0, min(ratio, 2.0))"),
        ),
        "ex04.mu_rule",
        "at a NaN ratio mu is wrong",
    ),
    mistake(
        "mu: thresholds tested with >= and <=",
        _mu(
            ("if z > 0.5 or step > 0.3:", "if z >= 0.5 or step >= 0.3:"),
            ("if z < 0.1 or step < 0.06:", "if z <= 0.1 or step <= 0.06:"),
        ),
        "ex04.mu_rule",
        "at a threshold",
    ),
]


@pytest.mark.parametrize("variant", VARIANTS, ids=[v.name for v in VARIANTS])
def test_verdict(variant) -> None:
    assert_verdict(EX, variant, seeds=HIDDEN_SEEDS)


def test_the_matrix_has_its_rows() -> None:
    assert sum(v.correct for v in VARIANTS) >= 3
    assert sum(not v.correct for v in VARIANTS) >= 5
    assert len(HIDDEN_SEEDS) >= 20


def test_hidden_blocks_are_symmetric_and_one_case_is_not_square() -> None:
    """Either triangle is right only because labkit's Q and M are symmetric; so are the draws."""
    for seed in HIDDEN_SEEDS:
        cases = hidden_part().EX.probes["ex04.split_at"].inputs(seed)["cases"]
        for c in cases:
            for key in ("Q", "M"):
                a = np.array(c[key])
                np.testing.assert_array_equal(a, a.T)
        assert cases[1]["ndx"] != cases[1]["nu"]


def test_mjpcs_clamp_turns_a_nan_ratio_into_a_shrink() -> None:
    """planner.cc: surprise = mju_min(mju_max(0, ratio), 2); MuJoCo's min/max pass b on NaN."""
    variant = _mjpc_clamp_first({})["update_mu"]
    mu, rate = variant(1.0, 1.0, float("nan"), 1.0)
    assert (mu, rate) == hidden_part().mjpc_nan_update(1.0, 1.0, 1.0) == (0.5, 0.5)
    assert hidden_part().reference_update(1.0, 1.0, float("nan"), 1.0) == (4.0, 4.0)  # labkit: f^2


def test_hidden_mu_messages_carry_no_numbers() -> None:
    """On hidden inputs a wrong mu is described by the kind of point, never its values."""
    from labkit.grading.judge import judge

    check = hidden_part().EX.checks["ex04.mu_rule"]
    inputs = check.probe.inputs(HIDDEN_SEEDS[0])
    ns = solution(EX)
    ns.update(VARIANTS[-1].make(ns))  # the >= thresholds
    from labkit.grading import probe as probing

    probed = probing.run(check.probe, ns, inputs)
    hidden = judge(check, inputs, probed, public=False)
    public = judge(
        check,
        check.probe.inputs(None),
        probing.run(check.probe, ns, check.probe.inputs(None)),
        public=True,
    )
    assert hidden.points == 0 and "ratio=" not in hidden.message
    assert not any(ch.isdigit() for ch in hidden.message.split("(")[0]), hidden.message
    assert public.points == 0 and "ratio=" in public.message
