"""Exercise 5, public part: iLQG from scratch on the analytic cart-pole (10 points).

Three probes call the student's functions; seven checks judge what comes back.

| check | points | probe | what |
|---|---|---|---|
| ``ex05.linearize`` | 2 | ``linearize_at`` | ``A (4, 4)``, ``B (4, 1)`` = reference Jacobians |
| ``ex05.gains_shape`` | 1 | ``backward_at`` | ``k (N, 1)``, ``K (N, 1, 4)``, within 10 % |
| ``ex05.gains`` | 2 | ``backward_at`` | ``k``, ``K``, ``dV1``, ``dV2`` = a Riccati recursion |
| ``ex05.regularisation`` | 1 | ``backward_at`` | ``None`` exactly when ``Quu + mu I`` is not PD |
| ``ex05.cost_decreases`` | 2 | ``ilqg_from`` | never rises; accepted steps (>= 3) lower it |
| ``ex05.converges`` | 1 | ``ilqg_from`` | a true rollout that ends near upright |
| ``ex05.optimal`` | 1 | ``ilqg_from`` | within 5 % of labkit's iLQG optimum (or lower) |

How the self-checks compare (public inputs, against the worked solution's
results stored in ``ex05.json``): ``linearize`` to the tolerance of one-sided
differences. The backward pass has four right answers (the notebook's
conventions: ``Quu`` or ``Quu + mu I`` in the value update and in ``dV2``),
which differ by up to 8 % at ``mu = 1e-3`` (``dV2`` by 16 %) and far more at
``mu = 1``; so the self-check compares ``k``, ``K``, ``dV1`` at ``mu = 1e-3``
to 10 % of their size and ``dV2`` to 25 %, the shapes at both ``mu``, and
says so; the grader compares each convention exactly. The swing-up is
checked by invariants of the student's own run (the cost never rises,
accepted steps lower it, it ends upright) and its final cost against the
worked solution's (the grader: against labkit's iLQG optimum). The grade
comes from hidden inputs, judged by ``labkit_instructor.checks.ex05``.
"""

from __future__ import annotations

import numpy as np

from labkit.grading.judge import Judge
from labkit.grading.probe import Student
from labkit.grading.registry import CheckFailed, Exercise

EX = Exercise("ex05", "iLQG from scratch on the analytic cart-pole", split=True)

#: The chapter's problem sizes, restated here so that a student's edits cannot move them.
N, NX, NU = 100, 4, 1
MUS = (1.0, 1e-3)  # regularisations at which the gains are compared
BAD_MU = -1e9  # Quu + mu I is negative definite: the backward pass must refuse


# ------------------------------------------------------------------ 1. linearisation


@EX.probe()
def linearize_at(student: Student, points: list) -> list:
    """``linearize(x, u)`` at each point."""
    f = student.function("linearize")
    return [f(np.array(x), np.array(u)) for x, u in points]


def _linearize(j: Judge, expected: list) -> None:
    outs = j.items(j.output, len(expected), "linearize at each point")
    for out, (A_ref, B_ref) in zip(outs, expected, strict=True):
        A, B = j.items(out, 2, "linearize(x, u)")
        # Loose enough for one-sided differences (error ~ eps/2 |f''|), tight for real slips.
        j.close("A", A, A_ref, rtol=1e-4, atol=1e-5)
        j.close("B", B, B_ref, rtol=1e-4, atol=1e-5)


EX.check(
    "linearize",
    2,
    linearize_at,
    "linearize(x, u) gives A = df/dx (4, 4) and B = df/du (4, 1) of the cart-pole.",
    compare=_linearize,
)


# ------------------------------------------------------------------ 2. backward pass


def _gains_only(out: dict) -> dict:
    """The stored result: the gains and the refusal (not the Jacobians along the nominal)."""
    return {"gains": out["gains"], "refused": out["refused"]}


@EX.probe(keep=_gains_only)
def backward_at(student: Student, xs: list, us: list) -> dict:
    """``backward_pass(xs, us, mu)`` at the checks' mu and a negative one; ``linearize`` on xs."""
    f = student.function("backward_pass")
    xs, us = np.array(xs), np.array(us)
    out = {
        "gains": [f(xs.copy(), us.copy(), mu) for mu in MUS],
        "refused": f(xs.copy(), us.copy(), BAD_MU),
    }
    try:  # the student's own Jacobians, so that the recursion is judged on its own
        lin = student.function("linearize")
        pairs = [lin(xs[t].copy(), us[t].copy()) for t in range(N)]
        out["jacobians"] = [np.asarray([np.asarray(p[i], float) for p in pairs]) for i in (0, 1)]
    except Exception:  # noqa: BLE001 (a broken linearize is ex05.linearize's to judge)
        out["jacobians"] = None
    return out


def gains_at(j: Judge, i: int) -> list:
    """``(ks, Ks, dV1, dV2)`` the student returned at ``MUS[i]``; fails on a refusal there."""
    out = j.output["gains"][i]
    if out is None:
        j.fail(
            f"backward_pass returned None (not positive definite) at mu = {MUS[i]:g}, where "
            f"Quu + mu I is positive definite"
        )
    return j.items(out, 4, "backward_pass")


def cosine(a: np.ndarray, b: np.ndarray) -> float:
    """The cosine similarity of two arrays (0 when either is zero)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    na, nb = float(np.linalg.norm(a)), float(np.linalg.norm(b))
    return float(np.vdot(a, b)) / (na * nb) if na > 0 and nb > 0 else 0.0


def points_like(j: Judge, refs: list[tuple]) -> None:
    """Fail unless the gains at mu = 1 have the right shapes and point like one of ``refs``'.

    "Point like": cosine similarity at least 0.5 (zeros or unrelated values of
    the right shape do not); ``refs`` are ``(ks, Ks, ...)`` references at mu = 1.
    """
    ks, Ks, dV1, dV2 = gains_at(j, 0)
    j.array(dV1, "dV1", ())
    j.array(dV2, "dV2", ())
    ks, Ks = j.array(ks, "ks", (N, NU)), j.array(Ks, "Ks", (N, NU, NX))
    for what, got, i in (("ks", ks, 0), ("Ks", Ks, 1)):
        if max(cosine(got, r[i]) for r in refs) < 0.5:
            j.fail(
                f"{what} (mu = 1) has the right shape but does not point like a backward "
                f"pass's gains (zeros, or unrelated values?)"
            )


def _gains_shape(j: Judge, expected: dict) -> None:
    points_like(j, [expected["gains"][0]])


def _gains(j: Judge, expected: dict) -> None:
    for i, mu in enumerate(MUS):
        ks, Ks, dV1, dV2 = gains_at(j, i)
        j.array(ks, f"ks (mu = {mu:g})", (N, NU))
        j.array(Ks, f"Ks (mu = {mu:g})", (N, NU, NX))
    got, want = gains_at(j, 1), expected["gains"][1]
    note = (
        " (the self-check compares at mu = 1e-3, to 10 % of the size, with the worked solution's "
        "Quu convention; the grader compares each convention the notebook allows exactly)"
    )
    tols = (0.1, 0.1, 0.1, 0.25)
    for what, g, w, tol in zip(("ks", "Ks", "dV1", "dV2"), got, want, tols, strict=True):
        w = np.asarray(w, float)
        g = j.array(g, f"{what} (mu = 0.001)", w.shape)
        scale = max(float(np.max(np.abs(w))), 1e-12)
        if np.max(np.abs(g - w)) > tol * scale:
            try:
                j.close(f"{what} (mu = 0.001)", g, w, rtol=0, atol=tol * scale)
            except CheckFailed as exc:  # say what was compared
                j.fail(f"{exc}{note}")


EX.check(
    "gains_shape",
    1,
    backward_at,
    "backward_pass returns k (N, 1) and K (N, 1, 4), finite, that point like a reference's.",
    compare=_gains_shape,
)
EX.check(
    "gains",
    2,
    backward_at,
    "k, K, dV1 and dV2 are a Riccati recursion's on the same nominal and mu.",
    compare=_gains,
)


def refusal(j: Judge) -> None:
    """Fail unless ``backward_pass`` refuses exactly the negative-definite ``mu``."""
    for i, mu in enumerate(MUS):
        if j.output["gains"][i] is None:
            j.fail(
                f"backward_pass refused mu = {mu:g}, where Quu + mu I is positive definite: "
                f"refuse only when Quu + mu I is not"
            )
    if j.output["refused"] is not None:
        j.fail(
            f"backward_pass(xs, us, mu={BAD_MU:g}) should return None: Quu + mu I is negative "
            f"definite there, so the quadratic model has no minimum"
        )


def _regularisation(j: Judge, expected: dict) -> None:
    refusal(j)
    points_like(j, [expected["gains"][0]])


EX.check(
    "regularisation",
    1,
    backward_at,
    "backward_pass returns None when Quu + mu I is not PD, and not when it is.",
    compare=_regularisation,
)


# ------------------------------------------------------------------ 3. the swing-up


def _history_only(out: dict) -> dict:
    """The stored result: the cost history (the checks compare nothing else with it)."""
    return {"history": out["history"]}


@EX.probe(timeout=300, keep=_history_only)
def ilqg_from(student: Student, x0: list) -> dict:
    """``ilqg(x0, zeros)`` with its default settings."""
    xs, us, history, accepted = student.call("ilqg", np.array(x0), np.zeros((N, NU)))
    return {"xs": xs, "us": us, "history": history, "accepted": accepted}


def history_steps(j: Judge, initial: float) -> np.ndarray:
    """The cost history, checked: starts at ``initial``, never rises, accepted steps lower it.

    ``initial`` is the cost of the all-zero controls (the grader's own, or the
    worked solution's on the public start).
    """
    h = j.array(j.output["history"], "history", (-1,))
    if len(h) < 2:
        j.fail("history should hold the initial cost and one entry per iteration")
    if abs(h[0] - initial) > 1e-6 * max(1.0, abs(h[0])):
        j.fail("history[0] should be the cost of the initial controls (all zero)")
    rises = np.flatnonzero(np.diff(h) > 1e-9 * max(1.0, abs(h[0])))
    if len(rises):
        i = int(rises[0]) + 1
        j.fail(
            f"the cost rose at iteration {i} (by {h[i] - h[i - 1]:.3g}); a step that raises "
            f"the cost must be rejected"
        )
    acc = np.asarray(j.output["accepted"], dtype=bool).reshape(-1)
    if acc.shape != (len(h) - 1,):
        j.fail("accepted should hold one flag per iteration")
    flat = np.flatnonzero(acc & ~(np.diff(h) < 0))
    if len(flat):
        j.fail(f"iteration {int(flat[0]) + 1} is marked accepted but did not lower the cost")
    if acc.sum() < 3:  # a loop that never steps is monotone too: it must make progress
        j.fail(
            f"the run stopped early: {int(acc.sum())} accepted iterations (the loop should "
            f"keep stepping while a step lowers the cost)"
        )
    return h


def upright(j: Judge, xs: np.ndarray) -> None:
    """Fail unless the plan ends near upright, nearly at rest."""
    theta, theta_dot = xs[-1, 1], xs[-1, 3]
    if abs(theta - np.pi) > 0.1:
        j.fail(f"the pole ends {abs(theta - np.pi):.3f} rad from upright (want within 0.1)")
    if abs(theta_dot) > 1.0:
        j.fail(f"the pole ends swinging at {abs(theta_dot):.2f} rad/s (want below 1)")


def _cost_decreases(j: Judge, expected: dict) -> None:
    j.array(j.output["xs"], "xs", (N + 1, NX))
    j.array(j.output["us"], "us", (N, NU))
    history_steps(j, expected["history"][0])


def _converges(j: Judge, expected: dict) -> None:
    upright(j, j.array(j.output["xs"], "xs", (N + 1, NX)))


def _optimal(j: Judge, expected: dict) -> None:
    h = j.array(j.output["history"], "history", (-1,))
    above = float(h[-1]) / float(expected["history"][-1]) - 1.0
    if above > 0.05:
        j.fail(
            f"the plan's cost is {100 * above:.1f} % above the worked solution's (want within "
            f"5 %; the grader compares with labkit's iLQG optimum)"
        )


EX.check(
    "cost_decreases",
    2,
    ilqg_from,
    "The cost never rises, accepted iterations lower it (at least 3), the history is the plan's.",
    compare=_cost_decreases,
)
EX.check(
    "converges",
    1,
    ilqg_from,
    "The plan is a true rollout of its controls and ends near upright, nearly at rest.",
    compare=_converges,
)
EX.check(
    "optimal",
    1,
    ilqg_from,
    "The final cost is within 5 % of labkit's iLQG optimum from the same start (or lower).",
    compare=_optimal,
)


# ------------------------------------------------------------------ written answers

EX.written("q1", "How many iterations does your solver need?")
EX.written("q2", "MJPC runs only 1-3 iterations per control period; why does that suffice?")
