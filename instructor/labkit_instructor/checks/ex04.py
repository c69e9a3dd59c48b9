"""Exercise 4, hidden part: the accepted MJPC facts, the drawers, the judges, the rubrics.

| check | points | probe | what |
|---|---|---|---|
| ``ex04.labkit_map`` | 2 | ``split_at`` | the symbols as blocks of labkit's ``Q``, ``G``, ``M`` |
| ``ex04.mjpc_names`` | 2 | ``mjpc_at`` | the symbols' parameters of MJPC's Riccati step |
| ``ex04.mjpc_functions`` | 1 | ``mjpc_at`` | files and functions: Riccati step, caller, mu rule |
| ``ex04.mu_rule`` | 3 | ``mu_at`` | MJPC's mu update = labkit's ``mu_schedule="mjpc"`` |

The block layout is the one of :func:`labkit.mpc.planners.ilqg.backward_pass`
(``z = [dx; 1; du]``); its ``Q`` and ``M`` are symmetric (``F^T M F + L``,
``S^T Q S``), so the hidden ``Q`` and ``M`` are symmetric too and either
triangle is right (``Qux = Q[m:, :ndx]`` or ``Q[:ndx, m:].T``); ``G`` is not
square and has one reading.

The MJPC facts were read off google-deepmind/mujoco_mpc (``main``, and its
history with ``git log -S``): ``iLQGBackwardPass::RiccatiStep(n, m, mu, Wx,
Wxx, At, Bt, cxt, cut, cxxt, cxut, cuut, Vxt, Vxxt, dut, Kt, dV, Qxt, Qut,
Qxxt, Qxut, Quut, ...)`` in ``mjpc/planners/ilqg/backward_pass.cc`` is the
step (same signature since the first commit). Two functions call it in a loop
over time, both accepted: ``iLQGPlanner::Iteration`` in ``planner.cc`` (the
planner's path since February 2023) and ``iLQGBackwardPass::Riccati`` in
``backward_pass.cc`` (the planner's path before, through
``iLQGPlanner::OptimizePolicy``; still there, called by MJPC's test).
``UpdateRegularization`` and ``ScaleRegularization`` update ``regularization``.

The mu rule's reference is labkit's :meth:`labkit.mpc.planners.ilqg.ILQG.update_mu`
with MJPC's schedule, which tests a NaN ratio before clamping it (grow by
``f^2``). MJPC itself clamps first (``planner.cc``: ``surprise =
mju_min(mju_max(0, improvement / expected), 2)``) and MuJoCo's
``mju_max(0, NaN)`` is NaN, ``mju_min(NaN, 2)`` is 2: a NaN ratio becomes 2 and
mu shrinks. The notebook states both; at a NaN ratio either answer is accepted.

Hidden inputs: random block sizes (one case with ``ndx != nu``) and symmetric
``Q``, ``M``; a random grid of (ratio, step) (including the thresholds
themselves and NaN) from random ``(mu, rate)`` states, and a random sequence of
updates from ``mu = rate = 1``. On hidden inputs the messages name the kind of
point (NaN, a threshold, the order of the tests), never its values.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from labkit.grading.checks.ex04 import EX, FUNCTION_KEYS, SYMBOLS, filled, mu_at, split_at
from labkit.grading.judge import Judge

FACTOR, MU_MIN, MU_MAX = 2.0, 1e-6, 1e6  # MJPC's defaults (ilqg/settings.h, backward_pass.cc)

#: symbol -> accepted MJPC names (the RiccatiStep parameter; the planner's member array).
MJPC_NAMES = {
    "Q_xx": ("Qxxt", "Qxx"),
    "Q_ux": ("Qxut", "Qxu"),
    "Q_uu": ("Quut", "Quu"),
    "k": ("dut", "action_improvement"),
    "K": ("Kt", "feedback_gain"),
    "V_x": ("Vxt", "Vx"),
    "V_xx": ("Vxxt", "Vxx"),
    "mu": ("mu", "regularization"),
}
BACKWARD = "mjpc/planners/ilqg/backward_pass.cc"
#: key -> every ``(file, Class::Function)`` that is true of MJPC's source.
MJPC_FUNCTIONS = {
    "riccati_step": ((BACKWARD, "iLQGBackwardPass::RiccatiStep"),),
    "called_from": (
        ("mjpc/planners/ilqg/planner.cc", "iLQGPlanner::Iteration"),
        (BACKWARD, "iLQGBackwardPass::Riccati"),
    ),
    "mu_update": ((BACKWARD, "iLQGBackwardPass::UpdateRegularization"),),
    "mu_scale": ((BACKWARD, "iLQGBackwardPass::ScaleRegularization"),),
}


@lru_cache(maxsize=65536)  # the same grid serves every variant of a submission's draw
def reference_update(mu: float, rate: float, ratio: float, step: float) -> tuple[float, float]:
    """labkit's MJPC schedule (``ILQG.update_mu``) from the state ``(mu, rate)``.

    A NaN ``ratio`` grows mu by ``f^2`` (tested before the clamp); MJPC's own
    clamp-first answer is :func:`mjpc_nan_update`.
    """
    from labkit.mpc.planners.ilqg import ILQG

    p = ILQG.__new__(ILQG)  # the rule only needs the settings and the state, not a task
    p.settings = dict(ILQG.defaults, mu_factor=FACTOR, mu_min=MU_MIN, mu_max=MU_MAX)
    p.mu, p.mu_rate = float(mu), float(rate)
    p.update_mu(float(ratio), float(step), True)
    return p.mu, p.mu_rate


def mjpc_nan_update(mu: float, rate: float, step: float) -> tuple[float, float]:
    """What MJPC does with a NaN ratio: its clamp makes the surprise 2, so mu shrinks."""
    return reference_update(mu, rate, 2.0, step)


# ------------------------------------------------------------------ 1. labkit's blocks


def _symmetric(rng: np.random.Generator, n: int) -> np.ndarray:
    """A random symmetric matrix (labkit's ``Q`` and ``M`` are symmetric)."""
    a = rng.normal(size=(n, n))
    return 0.5 * (a + a.T)


def draw_blocks(rng: np.random.Generator) -> dict:
    """Two (ndx, nu) sizes, the second with ``ndx > nu``, with random augmented matrices."""
    cases = []
    for i in range(2):
        nu = int(rng.integers(1, 4))
        ndx = int(rng.integers(2, 7)) if i == 0 else int(rng.integers(nu + 1, 7))
        m, n = ndx + 1, ndx + 1 + nu
        cases.append(
            {
                "ndx": ndx,
                "nu": nu,
                "Q": _symmetric(rng, n),
                "G": rng.normal(size=(nu, m)),
                "M": _symmetric(rng, m),
            }
        )
    return {"cases": cases}


EX.draw(split_at)(draw_blocks)


@EX.judge("labkit_map")
def labkit_map(j: Judge) -> None:
    """Qxx, Qux, Quu, Qx, Qu, K, k, Vxx, Vx are the right blocks of labkit's Q, G, M.

    Q and M are symmetric, so the blocks of either triangle are the same numbers.
    """
    for c, out in zip(j.inputs["cases"], j.items(j.output, 2, "the split results"), strict=True):
        ndx, m = c["ndx"], c["ndx"] + 1
        Q, G, M = np.array(c["Q"]), np.array(c["G"]), np.array(c["M"])
        want = {
            "Qxx": Q[:ndx, :ndx],
            "Qux": Q[m:, :ndx],
            "Quu": Q[m:, m:],
            "Qx": Q[:ndx, ndx],
            "Qu": Q[m:, ndx],
        }
        for name, got in zip(want, j.items(out["q"], 5, "split_q"), strict=True):
            j.close(f"{name} (ndx={ndx}, nu={c['nu']})", got, want[name], rtol=0, atol=1e-12)
        K, k = j.items(out["gains"], 2, "split_gains")
        j.close("K", K, G[:, :ndx], rtol=0, atol=1e-12)
        j.close("k", k, G[:, ndx], rtol=0, atol=1e-12)
        Vxx, Vx = j.items(out["value"], 2, "split_value")
        j.close("Vxx", Vxx, M[:ndx, :ndx], rtol=0, atol=1e-12)
        j.close("Vx", Vx, M[:ndx, ndx], rtol=0, atol=1e-12)


# ------------------------------------------------------------------ 2. MJPC's names


@EX.judge("mjpc_names")
def mjpc_names(j: Judge) -> float | None:
    """Each symbol names the parameter of iLQGBackwardPass::RiccatiStep that holds it."""
    d = filled(j, "names", "MJPC_NAMES", MJPC_NAMES)
    wrong = [s for s, ok in MJPC_NAMES.items() if str(d[s]).strip() not in ok]
    if not wrong:
        return None
    hint = ""
    if "Q_ux" in wrong and str(d["Q_ux"]).strip() in ("Quxt", "Qux"):
        hint = " (MJPC has no Qux: it stores the transpose, Q_xu)"
    j.fail(f"wrong for {', '.join(wrong)}{hint}; read RiccatiStep's parameter list")


@EX.judge("mjpc_functions")
def mjpc_functions(j: Judge) -> None:
    """File and Class::Function of the Riccati step, its caller, the mu update and scaling."""
    d = filled(j, "functions", "MJPC_FUNCTIONS", MJPC_FUNCTIONS)
    for key, accepted in MJPC_FUNCTIONS.items():
        got = str(d[key]).strip().replace(" ", "")
        where, _, name = got.partition(":")  # a path has no colon; "::" is in the name
        name = name.split("(")[0]
        if not any(where.endswith(p.split("/", 1)[1]) and name == f for p, f in accepted):
            hint = (
                " (the chapter's 'planner.cc BackwardPass' does not exist)"
                if key == "riccati_step" and "BackwardPass" in got and "iLQG" not in got
                else ""
            )
            j.fail(f'{key} is not right: write "path/file.cc:Class::Function"{hint}')


# ------------------------------------------------------------------ 3. the mu rule


def draw_mu(rng: np.random.Generator) -> dict:
    """A grid of (ratio, step) around the thresholds, from random states; and a sequence."""
    ratios = [float("nan"), -0.3, 0.0, 0.05, 0.1, 0.3, 0.5, 0.51, 1.0, 2.5]
    ratios += rng.uniform(-0.5, 3.0, 4).tolist()
    steps = [0.0, 0.001, 0.05, 0.06, 0.1, 0.3, 0.31, 1.0] + rng.uniform(0, 1, 2).tolist()
    # Rates other than 1 away from the bounds: a rule without the rate shows in mu itself.
    states = [[1.0, 1.0], [MU_MIN, 0.5], [MU_MAX / 2, 8.0], [1e-2, 4.0], [10.0, 0.25]]
    states += [[float(10 ** rng.uniform(-5, 5)), float(2.0 ** rng.integers(-4, 5))]]
    grid = [[mu, rate, z, s] for mu, rate in states for z in ratios for s in steps]
    n = 30
    seq = np.column_stack([rng.uniform(-0.2, 1.5, n), rng.choice(steps, n)]).tolist()
    return {"grid": grid, "sequence": seq}


EX.draw(mu_at)(draw_mu)


def _same(a: float, b: float) -> bool:
    """``a == b`` to 1e-9 relative (plain floats: the grid has thousands of points)."""
    return abs(a - b) <= 1e-9 * abs(b)


def _variant_mu(
    mu: float, rate: float, z: float, s: float, *, grow_first=False, strict=True, rate_on=True
) -> float:
    """mu after a plausible misreading of the rule (to name the mistake, not to grade)."""
    if np.isnan(z) or np.isnan(s):
        phi = FACTOR**2
    else:
        z = min(max(z, 0.0), 2.0)
        good = (z > 0.5 or s > 0.3) if strict else (z >= 0.5 or s >= 0.3)
        poor = (z < 0.1 or s < 0.06) if strict else (z <= 0.1 or s <= 0.06)
        if grow_first:
            phi = FACTOR if poor else (1.0 / FACTOR if good else 1.0)
        else:
            phi = 1.0 / FACTOR if good else (FACTOR if poor else 1.0)
    if phi == 1.0:
        return mu
    r = (max(rate * phi, phi) if phi > 1 else min(rate * phi, phi)) if rate_on else phi
    return min(max(mu * r, MU_MIN), MU_MAX)


def _kind(mu: float, rate: float, z: float, s: float, got: float, want: float) -> tuple[int, str]:
    """``(priority, what)`` of a wrong mu at one grid point (the lowest priority is reported)."""

    def same(**how) -> bool:
        return _same(got, _variant_mu(mu, rate, z, s, **how))

    if np.isnan(z) and not same(rate_on=False):
        return 2, (
            "at a NaN ratio mu is wrong: rule 1 tests NaN before the clamp (a clamp can turn "
            "NaN into a poor step)"
        )
    if same(grow_first=True):
        return 0, "mu should shrink: MJPC tests 'z > 0.5 or s > 0.3' first"
    if same(strict=False):
        return 1, (
            "at a threshold (z = 0.1 or 0.5, s = 0.06 or 0.3) mu is wrong: the tests are "
            "strict (z > 0.5, not z >= 0.5)"
        )
    if same(rate_on=False):
        return 3, (
            "mu is scaled by the factor alone: growing and shrinking go through the "
            "compounding rate"
        )
    if abs(want - mu) <= 1e-12 * mu:
        return 4, "mu should stay as it is (between the thresholds)"
    return 4, "mu is wrong (grow by f, f^2 or shrink by 1/f, through the rate)"


def _at(j: Judge, z: float, s: float, mu: float) -> str:
    """Where: the values on public inputs; on hidden ones only that it is a grid point."""
    return f"at ratio={z:.3g}, step={s:.3g} (mu={mu:.3g}): " if j.public else ""


@EX.judge("mu_rule")
def mu_rule(j: Judge) -> float | None:
    """update_mu gives MJPC's (mu, rate) on the grid and along a sequence.

    At a NaN ratio labkit's answer (grow by f^2) and MJPC's (its clamp makes
    the ratio 2: shrink) are both accepted. Of the wrong grid points the
    message describes the most telling one (the order of the tests, a
    threshold, NaN, the missing rate).
    """
    grid = j.inputs["grid"]
    j.items(j.output["grid"], len(grid), "update_mu on the grid")
    outs = j.array(j.output["grid"], "update_mu's (mu, rate) on the grid", (len(grid), 2))
    wrong_mu: list[tuple[int, str]] = []
    wrong_rate: list[str] = []
    for (mu, rate, z, s), (got_mu, got_rate) in zip(grid, outs.tolist(), strict=True):
        wants = [reference_update(mu, rate, z, s)]
        if np.isnan(z):
            wants.append(mjpc_nan_update(mu, rate, s))
        ok_mu = [w for w in wants if _same(got_mu, w[0])]
        if not ok_mu:
            priority, what = _kind(mu, rate, z, s, got_mu, wants[0][0])
            wrong_mu.append((priority, _at(j, z, s, mu) + what))
        elif not any(_same(got_rate, w[1]) for w in ok_mu):
            wrong_rate.append(
                _at(j, z, s, mu) + "the rate is wrong: growing by phi sets "
                "rate = max(rate phi, phi), shrinking min(rate phi, phi)"
            )
    if wrong_mu:
        j.fail(min(wrong_mu, key=lambda w: w[0])[1])
    if wrong_rate:
        j.fail(wrong_rate[0])
    mu, rate = 1.0, 1.0
    trace = j.items(j.output["sequence"], len(j.inputs["sequence"]), "the sequence")
    for i, ((z, s), got) in enumerate(zip(j.inputs["sequence"], trace, strict=True)):
        mu, rate = reference_update(mu, rate, z, s)
        if not _same(float(j.array(j.items(got, 2, "update_mu"), "update_mu", (2,))[0]), mu):
            j.fail(f"along a sequence of updates from mu = rate = 1, mu is wrong at update {i}")
    return None


# ------------------------------------------------------------------ written answers

EX.rubric(
    "q1",
    "Grows: failed backward pass (Quu + mu I not PD), poor step (z < 0.1 or s < 0.06), NaN "
    "ratio (by f^2 in labkit; MJPC's clamp turns a NaN ratio into 2, so MJPC shrinks: either "
    "is right if the answer says which); shrinks: z > 0.5 or s > 0.3. Large mu: "
    "(Quu + mu I)^-1 ~ I/mu, k ~ -Qu/mu a short gradient step, K small (trust region / LM). "
    "Order: e.g. (z, s) = (0.05, 1): MJPC shrinks, an increase-first rule grows. Full marks "
    "need all three parts.",
)
EX.rubric(
    "q2",
    "The dynamics' second derivatives f_xx, f_ux, f_uu contracted with V_x (Gauss-Newton). Buys: "
    "only A, B needed (finite differences), Quu stays PSD for convex costs. Costs: no quadratic "
    "convergence near the optimum; less accurate where the dynamics curve strongly.",
)

assert tuple(MJPC_NAMES) == SYMBOLS and tuple(MJPC_FUNCTIONS) == FUNCTION_KEYS
