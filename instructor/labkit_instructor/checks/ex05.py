"""Exercise 5, hidden part: drawers, judges, references and rubrics.

The judges compare with references computed in the grader: the Jacobians of
:class:`labkit.mpc.analytic.CartPoleAnalytic`, labkit's Riccati recursion
(:func:`labkit.mpc.planners.ilqg.backward_pass`) on the same nominal, and
labkit's iLQG run to convergence from the same start on
:func:`labkit.mpc.analytic.cartpole_task` (the same cost; labkit reports the
mean over the horizon, the chapter the sum, so its cost is multiplied by ``N``).

| check | points | probe | what |
|---|---|---|---|
| ``ex05.linearize`` | 2 | ``linearize_at`` | ``A (4, 4)``, ``B (4, 1)`` = reference Jacobians |
| ``ex05.gains_shape`` | 1 | ``backward_at`` | ``k (N, 1)``, ``K (N, 1, 4)``, within 10 % |
| ``ex05.gains`` | 2 | ``backward_at`` | ``k``, ``K``, ``dV1``, ``dV2`` = a Riccati recursion |
| ``ex05.regularisation`` | 1 | ``backward_at`` | ``None`` exactly when ``Quu + mu I`` is not PD |
| ``ex05.cost_decreases`` | 2 | ``ilqg_from`` | never rises; accepted steps (>= 3) lower it |
| ``ex05.converges`` | 1 | ``ilqg_from`` | a true rollout that ends near upright |
| ``ex05.optimal`` | 1 | ``ilqg_from`` | within 5 % of labkit's iLQG optimum (or lower) |

Conventions accepted (the notebook states them): the gains always use
``Quu + mu I``; the value update ``V_x, V_xx`` may use the unregularised
``Quu`` (Tassa et al. 2012 eq. 11, MJPC's ``RiccatiStep``, labkit) or
``Quu + mu I`` (then it is the Schur complement ``V_x = Q_x + K^T Q_u``,
``V_xx = Q_xx + K^T Q_ux``), and ``dV2`` either ``1/2 sum k^T Quu k`` or with
``Quu + mu I``: four references, all from labkit's recursion (``Quu + mu I`` in
the value update is labkit's recursion on ``l_uu + mu I`` with ``mu = 0``).
The backward pass is judged on its own: its references are computed from the
exact Jacobians and also from the student's ``linearize`` along the nominal, so
a wrong ``linearize`` costs ``ex05.linearize`` (and the swing-up it spoils), not
the gains of a right recursion. ``ex05.regularisation`` checks the refusal
only; the gains are ``ex05.gains``'s.

Hidden inputs: three random states and forces, a random pumping nominal, and
a random start near hanging at rest; the public self-checks use one fixed draw
(the swing-up starts at rest, as in the notebook). Every check compares with a
reference on those inputs, so output forged without solving the exercise (zeros
of the right shapes, a plan that is not a rollout) scores nothing. On hidden
inputs no message holds a number from which a reference could be worked out.
"""

from __future__ import annotations

from functools import lru_cache
from types import SimpleNamespace

import numpy as np

from labkit.grading.checks.ex05 import (
    EX,
    MUS,
    NU,
    NX,
    N,
    backward_at,
    gains_at,
    history_steps,
    ilqg_from,
    linearize_at,
    points_like,
    refusal,
    upright,
)
from labkit.grading.judge import Judge
from labkit.grading.registry import CheckFailed
from labkit.mpc.analytic import CartPoleAnalytic, cartpole_task

#: The chapter's problem, restated here so that a student's edits cannot move it.
GOAL = np.array([0.0, np.pi, 0.0, 0.0])
Q = np.diag([1.0, 10.0, 0.1, 0.1])
R = np.array([[0.01]])
QF = 10.0 * Q


# ------------------------------------------------------------------ references (grader side)


def rollout(x0: np.ndarray, us: np.ndarray) -> np.ndarray:
    """States ``(N + 1, 4)`` of controls ``us`` from ``x0`` on the reference dynamics."""
    dyn = CartPoleAnalytic()
    xs = [np.asarray(x0, float)]
    for u in us:
        xs.append(dyn.step(xs[-1], u))
    return np.array(xs)


def cost(xs: np.ndarray, us: np.ndarray) -> float:
    """The chapter's summed cost of a plan."""
    e = xs - GOAL
    run = 0.5 * np.einsum("ti,ij,tj->", e[:-1], Q, e[:-1])
    run += 0.5 * np.einsum("ti,ij,tj->", us, R, us)
    return float(run + 0.5 * e[-1] @ QF @ e[-1])


#: The accepted conventions: (what V_x, V_xx use, what dV2 uses).
CONVENTIONS = (
    ("Quu", "Quu"),
    ("Quu", "Quu + mu I"),
    ("Quu + mu I", "Quu + mu I"),
    ("Quu + mu I", "Quu"),
)


def jacobians(xs: np.ndarray, us: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The reference ``A (N, 4, 4)``, ``B (N, 4, 1)`` along a nominal."""
    dyn = CartPoleAnalytic()
    A = np.empty((N, NX, NX))
    B = np.empty((N, NX, NU))
    for t in range(N):
        A[t], B[t] = dyn.derivatives(xs[t], us[t])
    return A, B


def reference_gains(
    xs: np.ndarray, us: np.ndarray, mu: float, jac: tuple[np.ndarray, np.ndarray] | None = None
) -> dict[tuple[str, str], tuple]:
    """``{convention: (k, K, dV1, dV2)}``: labkit's Riccati recursion on the nominal ``(xs, us)``.

    Summed-cost derivatives; ``jac = (A, B)`` replaces the exact Jacobians.
    """
    from labkit.mpc.planners.ilqg import backward_pass

    A, B = jacobians(xs, us) if jac is None else jac
    e = xs - GOAL
    d = SimpleNamespace(
        lx=e[:-1] @ Q,
        lu=us @ R,
        lxx=np.repeat(Q[None], N, axis=0),
        lux=np.zeros((N, NU, NX)),
        luu=np.repeat(R[None], N, axis=0),
        fx=QF @ e[-1],
        fxx=QF.copy(),
    )
    k, K, dV1, dV2 = backward_pass(A, B, d, mu, us, None)  # Quu in the value update
    d.luu = d.luu + mu * np.eye(NU)  # Quu + mu I everywhere: the Schur-complement update
    kr, Kr, dV1r, dV2r = backward_pass(A, B, d, 0.0, us, None)
    shift, shift_r = 0.5 * mu * float(np.sum(k**2)), 0.5 * mu * float(np.sum(kr**2))
    return {
        CONVENTIONS[0]: (k, K, dV1, dV2),
        CONVENTIONS[1]: (k, K, dV1, dV2 + shift),
        CONVENTIONS[2]: (kr, Kr, dV1r, dV2r),
        CONVENTIONS[3]: (kr, Kr, dV1r, dV2r - shift_r),
    }


@lru_cache(maxsize=256)  # every variant of one draw needs the same optimum
def reference_optimum(x0: tuple[float, ...]) -> float:
    """The summed cost labkit's iLQG reaches from ``x0`` on the same dynamics and cost."""
    from labkit.mpc import planners

    lab = planners.make("ilqg", cartpole_task(), dynamics=CartPoleAnalytic(), init_noise=0.0)
    best = np.inf
    for _ in range(200):
        it = lab.iterate(np.asarray(x0, float))
        best = min(best, it.stats.cost * lab.steps)
        if not it.stats.extra["accepted"]:
            break
    return float(best)


# ------------------------------------------------------------------ 1. linearisation


def draw_states(rng: np.random.Generator) -> dict:
    """Three states and forces anywhere in the swing-up's range."""
    xs = rng.uniform([-1, -np.pi, -2, -4], [1, np.pi, 2, 4], size=(3, NX))
    return {"points": [[x, rng.uniform(-10, 10, size=NU)] for x in xs]}


EX.draw(linearize_at)(draw_states)


@EX.judge("linearize")
def linearize(j: Judge) -> None:
    """linearize(x, u) gives A = df/dx (4, 4) and B = df/du (4, 1) of the cart-pole."""
    dyn = CartPoleAnalytic()
    for (x, u), out in zip(j.inputs["points"], j.output, strict=True):
        A, B = j.items(out, 2, "linearize(x, u)")
        A_ref, B_ref = dyn.derivatives(np.array(x), np.array(u))
        # Loose enough for one-sided differences (error ~ eps/2 |f''|), tight for real slips.
        j.close("A", A, A_ref, rtol=1e-4, atol=1e-5)
        j.close("B", B, B_ref, rtol=1e-4, atol=1e-5)


# ------------------------------------------------------------------ 2. backward pass


def draw_nominal(rng: np.random.Generator) -> dict:
    """A non-trivial nominal: a pumping force of random size and rate from a tilted start."""
    t = 0.02 * np.arange(N)
    amp, freq = rng.uniform(1.0, 4.0), rng.uniform(0.5, 2.0)
    us = (amp * np.sin(2.0 * np.pi * freq * t))[:, None]
    x0 = np.concatenate([rng.uniform(-0.3, 0.3, 2), rng.uniform(-0.5, 0.5, 2)])
    return {"xs": rollout(x0, us), "us": us}


EX.draw(backward_at)(draw_nominal)


def _references(j: Judge) -> list[list[dict]]:
    """Per Jacobian source (exact; the student's linearize), per mu, ``{convention: refs}``."""
    xs, us = np.array(j.inputs["xs"]), np.array(j.inputs["us"])
    sources = [None]
    jac = j.output.get("jacobians")
    if jac is not None:
        try:
            A, B = (np.asarray(m, dtype=float) for m in jac)
        except (TypeError, ValueError):
            A = B = None
        if (
            A is not None
            and A.shape == (N, NX, NX)
            and B.shape == (N, NX, NU)
            and np.all(np.isfinite(A))
            and np.all(np.isfinite(B))
        ):
            sources.append((A, B))
    return [[reference_gains(xs, us, mu, src) for mu in MUS] for src in sources]


def _matches(got: list, refs: tuple) -> bool:
    for g, w in zip(got, refs, strict=True):
        w = np.asarray(w, dtype=float)
        try:
            g = np.asarray(g, dtype=float)
        except (TypeError, ValueError):
            return False
        if g.shape != w.shape or not np.allclose(g, w, rtol=1e-4, atol=1e-6):
            return False
    return True


def _distance(got: list, refs: tuple) -> float:
    """How far ``ks, Ks`` are from ``refs`` (relative; inf when not comparable)."""
    try:
        return max(
            float(np.max(np.abs(np.asarray(g, float) - w))) / max(_size(w), 1e-12)
            for g, w in zip(got[:2], refs[:2], strict=True)
        )
    except (TypeError, ValueError):
        return np.inf


@EX.judge("gains_shape")
def gains_shape(j: Judge) -> None:
    """backward_pass returns k (N, 1) and K (N, 1, 4), finite, that point like a reference's.

    "Point like": cosine similarity at least 0.5 with some accepted reference
    (zeros or unrelated values of the right shape do not); how exactly they
    agree is ``ex05.gains``'s to judge.
    """
    _points_like_a_backward_pass(j)


def _points_like_a_backward_pass(j: Judge) -> None:
    """Fail unless the gains at mu = 1 have the right shapes and point like a reference's."""
    points_like(j, [r for source in _references(j) for r in source[0].values()])


def _size(a: np.ndarray) -> float:
    return float(np.max(np.abs(a)))


@EX.judge("gains")
def gains(j: Judge) -> None:
    """k, K, dV1 and dV2 are a Riccati recursion's on the same nominal and mu.

    Any of :data:`CONVENTIONS`, the same at every mu; on the exact Jacobians or
    on the student's own ``linearize``.
    """
    got = [gains_at(j, i) for i in range(len(MUS))]
    sources = _references(j)
    for per_mu in sources:
        for conv in CONVENTIONS:
            if all(_matches(g, refs[conv]) for g, refs in zip(got, per_mu, strict=True)):
                return
    # No convention fits: describe the difference from the closest one.
    conv, per_mu = min(
        ((c, pm) for pm in sources for c in CONVENTIONS),
        key=lambda cp: max(_distance(g, r[cp[0]]) for g, r in zip(got, cp[1], strict=True)),
    )
    note = f" (compared with {conv[0]} in V_x, V_xx and {conv[1]} in dV2, the closest)"
    for mu, g, refs in zip(MUS, got, per_mu, strict=True):
        for what, value, want in zip(("ks", "Ks", "dV1", "dV2"), g, refs[conv], strict=True):
            try:
                j.close(f"{what} (mu = {mu:g})", value, want, rtol=1e-4, atol=1e-6)
            except CheckFailed as exc:
                j.fail(f"{exc}{note}")
    j.fail(  # each mu fits some convention, but not the same one
        "ks, Ks, dV1, dV2 follow a different convention at each mu: one backward pass should "
        "use one (Quu or Quu + mu I in V_x, V_xx; Quu or Quu + mu I in dV2)"
    )


@EX.judge("regularisation")
def regularisation(j: Judge) -> None:
    """backward_pass returns None when Quu + mu I is not PD, and not when it is.

    How exactly the gains agree is ``ex05.gains``'s to judge; but a refusal
    only counts from a function that computes a backward pass at all (gains
    that point like one, as ``ex05.gains_shape`` asks), so that returning
    zeros and None for a negative mu earns nothing.
    """
    refusal(j)
    _points_like_a_backward_pass(j)


# ------------------------------------------------------------------ 3. the swing-up


def draw_start(rng: np.random.Generator) -> dict:
    """A start near hanging at rest."""
    return {"x0": np.concatenate([rng.uniform(-0.3, 0.3, 2), rng.uniform(-0.3, 0.3, 2)])}


EX.draw(ilqg_from, public={"x0": [0.0, 0.0, 0.0, 0.0]})(draw_start)


def _plan(j: Judge) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The returned plan, checked to be the rollout of its controls; and x0."""
    x0 = np.array(j.inputs["x0"])
    xs = j.array(j.output["xs"], "xs", (N + 1, NX))
    us = j.array(j.output["us"], "us", (N, NU))
    if not np.allclose(xs, rollout(x0, us), atol=1e-6, rtol=1e-6):
        j.fail("xs is not the rollout of us from x0 on the cart-pole dynamics")
    return xs, us, x0


@EX.judge("cost_decreases")
def cost_decreases(j: Judge) -> None:
    """The cost never rises, accepted iterations lower it (at least 3), the history is the plan's.

    This is the loop's logic; how good the plan is, is ``converges`` and ``optimal``'s (a
    wrong derivative spoils those, not this).
    """
    xs, us, x0 = _plan(j)
    zero = np.zeros((N, NU))
    h = history_steps(j, cost(rollout(x0, zero), zero))
    if abs(h[-1] - cost(xs, us)) > 1e-6 * max(1.0, abs(h[-1])):
        j.fail("the last history entry is not the cost of the returned plan")


@EX.judge("converges")
def converges(j: Judge) -> None:
    """The plan is a true rollout of its controls and ends near upright, nearly at rest."""
    xs, _, _ = _plan(j)
    upright(j, xs)


@EX.judge("optimal")
def optimal(j: Judge) -> None:
    """The final cost is within 5 % of labkit's iLQG optimum from the same start (or lower)."""
    xs, us, x0 = _plan(j)
    above = cost(xs, us) / reference_optimum(tuple(x0.tolist())) - 1.0
    if above > 0.05:
        # The student knows their own cost: the margin would give the optimum away.
        by = f"{100 * above:.1f} %" if j.public else "more than 5 %"
        j.fail(f"the plan's cost is {by} above labkit's iLQG optimum (want within 5 %)")


# ------------------------------------------------------------------ written answers

EX.rubric(
    "q1",
    "The worked solution from rest: 22 iterations run, within 1 % of the final cost after 12 "
    "(its printout). Full marks for the number read off the student's own run and a word on "
    "what 'converged' means (within 1 % of the final cost, or no step accepted).",
)
EX.rubric(
    "q2",
    "Warm start: each re-plan starts from the previous plan shifted by one period, already "
    "near-optimal for the new state; a few Newton-like steps correct the small change, and the "
    "feedback gains K absorb deviations between re-plans.",
)
