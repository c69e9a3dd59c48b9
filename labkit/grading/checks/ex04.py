"""Checks of exercise 4: reading the iLQG backward pass (8 points).

| check | points | probe | what |
|---|---|---|---|
| ``ex04.labkit_map`` | 2 | ``split_at`` | the symbols as blocks of labkit's ``Q``, ``G``, ``M`` |
| ``ex04.mjpc_names`` | 2 | ``mjpc_at`` | the symbols' parameters of MJPC's Riccati step |
| ``ex04.mjpc_functions`` | 1 | ``mjpc_at`` | files and functions: Riccati step, caller, mu rule |
| ``ex04.mu_rule`` | 3 | ``mu_at`` | MJPC's mu update = labkit's ``mu_schedule="mjpc"`` |

The block layout is the one of :func:`labkit.mpc.planners.ilqg.backward_pass`
(``z = [dx; 1; du]``). The MJPC names were read off ``mjpc/planners/ilqg/
backward_pass.cc`` and ``planner.cc`` (google-deepmind/mujoco_mpc, main):
``iLQGBackwardPass::RiccatiStep(n, m, mu, Wx, Wxx, At, Bt, cxt, cut, cxxt, cxut,
cuut, Vxt, Vxxt, dut, Kt, dV, Qxt, Qut, Qxxt, Qxut, Quut, ...)`` is called in the
loop over time of ``iLQGPlanner::Iteration``; ``UpdateRegularization`` and
``ScaleRegularization`` update ``regularization``. The mu rule's reference is
labkit's :meth:`labkit.mpc.planners.ilqg.ILQG.update_mu` with MJPC's schedule.

Hidden inputs: random block sizes and matrices; a random grid of (ratio, step)
(including the thresholds' neighbourhoods and NaN) from random ``(mu, rate)``
states, and a random sequence of updates from ``mu = rate = 1``.
"""

from __future__ import annotations

import numpy as np

from labkit.grading.judge import Judge
from labkit.grading.probe import Student
from labkit.grading.registry import Exercise

EX = Exercise("ex04", "Reading the iLQG backward pass")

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
MJPC_FUNCTIONS = {
    "riccati_step": (BACKWARD, "iLQGBackwardPass::RiccatiStep"),
    "called_from": ("mjpc/planners/ilqg/planner.cc", "iLQGPlanner::Iteration"),
    "mu_update": (BACKWARD, "iLQGBackwardPass::UpdateRegularization"),
    "mu_scale": (BACKWARD, "iLQGBackwardPass::ScaleRegularization"),
}


def reference_update(mu: float, rate: float, ratio: float, step: float) -> tuple[float, float]:
    """labkit's MJPC schedule (``ILQG.update_mu``) from the state ``(mu, rate)``."""
    from labkit.mpc.planners.ilqg import ILQG

    p = ILQG.__new__(ILQG)  # the rule only needs the settings and the state, not a task
    p.settings = dict(ILQG.defaults, mu_factor=FACTOR, mu_min=MU_MIN, mu_max=MU_MAX)
    p.mu, p.mu_rate = float(mu), float(rate)
    p.update_mu(float(ratio), float(step), True)
    return p.mu, p.mu_rate


# ------------------------------------------------------------------ 1. labkit's blocks


def draw_blocks(rng: np.random.Generator) -> dict:
    """Two (ndx, nu) sizes with random augmented matrices."""
    cases = []
    for _ in range(2):
        ndx, nu = int(rng.integers(2, 7)), int(rng.integers(1, 4))
        m, n = ndx + 1, ndx + 1 + nu
        cases.append(
            {
                "ndx": ndx,
                "nu": nu,
                "Q": rng.normal(size=(n, n)),
                "G": rng.normal(size=(nu, m)),
                "M": rng.normal(size=(m, m)),
            }
        )
    return {"cases": cases}


@EX.probe(draw_blocks)
def split_at(student: Student, cases: list) -> list:
    """``split_q``, ``split_gains``, ``split_value`` on each case."""
    sq, sg, sv = (student.function(f) for f in ("split_q", "split_gains", "split_value"))
    return [
        {
            "q": sq(np.array(c["Q"]), c["ndx"], c["nu"]),
            "gains": sg(np.array(c["G"]), c["ndx"]),
            "value": sv(np.array(c["M"]), c["ndx"]),
        }
        for c in cases
    ]


@EX.check("labkit_map", points=2, probe=split_at)
def labkit_map(j: Judge) -> None:
    """Qxx, Qux, Quu, Qx, Qu, K, k, Vxx, Vx are the right blocks of labkit's Q, G, M."""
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


@EX.probe(None)
def mjpc_at(student: Student) -> dict:
    """The two dictionaries."""
    return {"names": student.value("MJPC_NAMES"), "functions": student.value("MJPC_FUNCTIONS")}


def _dict(j: Judge, key: str, what: str, keys) -> dict:
    d = j.output.get(key) if isinstance(j.output, dict) else None
    if not isinstance(d, dict):
        j.fail(f"{what} should be a dict")
    missing = [k for k in keys if k not in d]
    if missing:
        j.fail(f"{what} lacks {', '.join(missing)}")
    if not any(str(d[k]).strip() for k in keys):
        j.fail(f"{what} is not filled in yet")
    return d


@EX.check("mjpc_names", points=2, probe=mjpc_at)
def mjpc_names(j: Judge) -> float | None:
    """Each symbol names the parameter of iLQGBackwardPass::RiccatiStep that holds it."""
    d = _dict(j, "names", "MJPC_NAMES", MJPC_NAMES)
    wrong = [s for s, ok in MJPC_NAMES.items() if str(d[s]).strip() not in ok]
    if not wrong:
        return None
    hint = ""
    if "Q_ux" in wrong and str(d["Q_ux"]).strip() in ("Quxt", "Qux"):
        hint = " (MJPC has no Qux: it stores the transpose, Q_xu)"
    j.fail(f"wrong for {', '.join(wrong)}{hint}; read RiccatiStep's parameter list")


@EX.check("mjpc_functions", points=1, probe=mjpc_at)
def mjpc_functions(j: Judge) -> None:
    """File and Class::Function of the Riccati step, its caller, the mu update and scaling."""
    d = _dict(j, "functions", "MJPC_FUNCTIONS", MJPC_FUNCTIONS)
    for key, (path, func) in MJPC_FUNCTIONS.items():
        got = str(d[key]).strip().replace(" ", "")
        where, _, name = got.partition(":")  # a path has no colon; "::" is in the name
        if not where.endswith(path.split("/", 1)[1]) or name.split("(")[0] != func:
            hint = (
                " (the chapter's 'planner.cc BackwardPass' does not exist)"
                if key == "riccati_step"
                else ""
            )
            j.fail(f'{key} is not right: write "path/file.cc:Class::Function"{hint}')


# ------------------------------------------------------------------ 3. the mu rule


def draw_mu(rng: np.random.Generator) -> dict:
    """A grid of (ratio, step) around the thresholds, from random states; and a sequence."""
    ratios = [float("nan"), -0.3, 0.0, 0.05, 0.1, 0.3, 0.5, 0.51, 1.0, 2.5]
    ratios += rng.uniform(-0.5, 3.0, 4).tolist()
    steps = [0.0, 0.001, 0.05, 0.06, 0.1, 0.3, 0.31, 1.0] + rng.uniform(0, 1, 2).tolist()
    states = [[1.0, 1.0], [MU_MIN, 0.5], [MU_MAX / 2, 8.0]]
    states += [[float(10 ** rng.uniform(-5, 5)), float(2.0 ** rng.integers(-4, 5))]]
    grid = [[mu, rate, z, s] for mu, rate in states for z in ratios for s in steps]
    n = 30
    seq = np.column_stack([rng.uniform(-0.2, 1.5, n), rng.choice(steps, n)]).tolist()
    return {"grid": grid, "sequence": seq}


@EX.probe(draw_mu)
def mu_at(student: Student, grid: list, sequence: list) -> dict:
    """``update_mu`` at every grid point, and along the sequence from mu = rate = 1."""
    f = student.function("update_mu")
    out = [f(mu, rate, z, s) for mu, rate, z, s in grid]
    mu, rate, trace = 1.0, 1.0, []
    for z, s in sequence:
        mu, rate = f(mu, rate, z, s)
        trace.append([mu, rate])
    return {"grid": out, "sequence": trace}


def _describe(z: float, s: float, mu: float, got: float, want: float) -> str:
    up, down = want > mu * (1 + 1e-12), want < mu * (1 - 1e-12)
    where = f"at ratio={z:.3g}, step={s:.3g} (mu={mu:.3g})"
    if down and got > mu and (z < 0.1 or s < 0.06):
        return f"{where} mu should shrink: MJPC tests 'z > 0.5 or s > 0.3' first"
    if not (up or down):
        return f"{where} mu should stay as it is"
    return f"{where} mu is wrong (grow by f, f^2 or shrink by 1/f, through the rate)"


@EX.check("mu_rule", points=3, probe=mu_at)
def mu_rule(j: Judge) -> float | None:
    """update_mu gives MJPC's (mu, rate) on the grid and along a sequence."""
    grid = j.inputs["grid"]
    outs = j.items(j.output["grid"], len(grid), "update_mu on the grid")
    for (mu, rate, z, s), out in zip(grid, outs, strict=True):
        got = j.items(out, 2, "update_mu")
        want = reference_update(mu, rate, z, s)
        if not np.isclose(float(got[0]), want[0], rtol=1e-9, atol=0):
            j.fail(_describe(z, s, mu, float(got[0]), want[0]))
        if not np.isclose(float(got[1]), want[1], rtol=1e-9, atol=0):
            j.fail(
                f"at ratio={z:.3g}, step={s:.3g} the rate is wrong: growing by phi sets "
                f"rate = max(rate phi, phi), shrinking min(rate phi, phi)"
            )
    mu, rate = 1.0, 1.0
    trace = j.items(j.output["sequence"], len(j.inputs["sequence"]), "the sequence")
    for i, ((z, s), got) in enumerate(zip(j.inputs["sequence"], trace, strict=True)):
        mu, rate = reference_update(mu, rate, z, s)
        if not np.isclose(float(j.items(got, 2, "update_mu")[0]), mu, rtol=1e-9, atol=0):
            j.fail(f"along a sequence of updates from mu = rate = 1, mu is wrong at update {i}")
    return None


# ------------------------------------------------------------------ written answers

EX.written(
    "q1",
    "When does mu grow and when does it shrink; what does a large mu do to k and K; why test "
    "shrink first?",
    "Grows: failed backward pass (Quu + mu I not PD), poor step (z < 0.1 or s < 0.06), NaN "
    "(by f^2); shrinks: z > 0.5 or s > 0.3. Large mu: (Quu + mu I)^-1 ~ I/mu, k ~ -Qu/mu a short "
    "gradient step, K small (trust region / LM). Order: e.g. (z, s) = (0.05, 1): MJPC shrinks, "
    "an increase-first rule grows. Full marks need all three parts.",
)
EX.written(
    "q2",
    "What does iLQG drop compared with DDP (Crocoddyl), and what does it cost and buy?",
    "The dynamics' second derivatives f_xx, f_ux, f_uu contracted with V_x (Gauss-Newton). Buys: "
    "only A, B needed (finite differences), Quu stays PSD for convex costs. Costs: no quadratic "
    "convergence near the optimum; less accurate where the dynamics curve strongly.",
)
