"""Checks of exercise 5: iLQG from scratch on the analytic cart-pole (10 points).

Three probes call the student's functions; seven checks judge what comes back
against references computed in the grader: the Jacobians of
:class:`labkit.mpc.analytic.CartPoleAnalytic`, labkit's Riccati recursion
(:func:`labkit.mpc.planners.ilqg.backward_pass`) on the same nominal, and
labkit's iLQG run to convergence from the same start on
:func:`labkit.mpc.analytic.cartpole_task` (the same cost; labkit reports the
mean over the horizon, the chapter the sum, so its cost is multiplied by ``N``).

| check | points | probe | what |
|---|---|---|---|
| ``ex05.linearize`` | 2 | ``linearize_at`` | ``A (4, 4)``, ``B (4, 1)`` = reference Jacobians |
| ``ex05.gains_shape`` | 1 | ``backward_at`` | ``k (N, 1)``, ``K (N, 1, 4)``, within 10 % |
| ``ex05.gains`` | 2 | ``backward_at`` | ``k``, ``K``, ``dV1``, ``dV2`` = labkit's backward pass |
| ``ex05.regularisation`` | 1 | ``backward_at`` | ``None`` when ``Quu + mu I`` is not PD |
| ``ex05.cost_decreases`` | 2 | ``ilqg_from`` | never rises; accepted steps lower it; > half |
| ``ex05.converges`` | 1 | ``ilqg_from`` | a true rollout that ends near upright |
| ``ex05.optimal`` | 1 | ``ilqg_from`` | within 5 % of labkit's iLQG optimum (or lower) |

Hidden inputs: three random states and forces, a random pumping nominal, and
a random start near hanging at rest; the public self-checks use one fixed draw
(the swing-up starts at rest, as in the notebook). Every check compares with a
reference on those inputs, so output forged without solving the exercise (zeros
of the right shapes, a plan that is not a rollout) scores nothing.
"""

from __future__ import annotations

from functools import lru_cache
from types import SimpleNamespace

import numpy as np

from labkit.grading.judge import Judge
from labkit.grading.probe import Student
from labkit.grading.registry import Exercise
from labkit.mpc.analytic import CartPoleAnalytic, cartpole_task

EX = Exercise("ex05", "iLQG from scratch on the analytic cart-pole")

#: The chapter's problem, restated here so that a student's edits cannot move it.
N, NX, NU = 100, 4, 1
GOAL = np.array([0.0, np.pi, 0.0, 0.0])
Q = np.diag([1.0, 10.0, 0.1, 0.1])
R = np.array([[0.01]])
QF = 10.0 * Q
MUS = (1.0, 1e-3)  # regularisations at which the gains are compared
BAD_MU = -1e9  # Quu + mu I is negative definite: the backward pass must refuse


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


def reference_gains(xs: np.ndarray, us: np.ndarray, mu: float):
    """labkit's Riccati recursion on the nominal ``(xs, us)`` (summed-cost derivatives)."""
    from labkit.mpc.planners.ilqg import backward_pass

    dyn = CartPoleAnalytic()
    A = np.empty((N, NX, NX))
    B = np.empty((N, NX, NU))
    for t in range(N):
        A[t], B[t] = dyn.derivatives(xs[t], us[t])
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
    return backward_pass(A, B, d, mu, us, None)


@lru_cache(maxsize=8)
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


@EX.probe(draw_states)
def linearize_at(student: Student, points: list) -> list:
    """``linearize(x, u)`` at each point."""
    f = student.function("linearize")
    return [f(np.array(x), np.array(u)) for x, u in points]


@EX.check("linearize", points=2, probe=linearize_at)
def linearize(j: Judge) -> None:
    """linearize(x, u) gives A = df/dx (4, 4) and B = df/du (4, 1) of the cart-pole."""
    dyn = CartPoleAnalytic()
    for (x, u), out in zip(j.inputs["points"], j.output, strict=True):
        A, B = j.items(out, 2, "linearize(x, u)")
        A_ref, B_ref = dyn.derivatives(np.array(x), np.array(u))
        j.close("A", A, A_ref, rtol=1e-5, atol=1e-6)
        j.close("B", B, B_ref, rtol=1e-5, atol=1e-6)


# ------------------------------------------------------------------ 2. backward pass


def draw_nominal(rng: np.random.Generator) -> dict:
    """A non-trivial nominal: a pumping force of random size and rate from a tilted start."""
    t = 0.02 * np.arange(N)
    amp, freq = rng.uniform(1.0, 4.0), rng.uniform(0.5, 2.0)
    us = (amp * np.sin(2.0 * np.pi * freq * t))[:, None]
    x0 = np.concatenate([rng.uniform(-0.3, 0.3, 2), rng.uniform(-0.5, 0.5, 2)])
    return {"xs": rollout(x0, us), "us": us}


@EX.probe(draw_nominal)
def backward_at(student: Student, xs: list, us: list) -> dict:
    """``backward_pass(xs, us, mu)`` at the regularisations of the checks, and at a negative one."""
    f = student.function("backward_pass")
    xs, us = np.array(xs), np.array(us)
    return {
        "gains": [f(xs.copy(), us.copy(), mu) for mu in MUS],
        "refused": f(xs.copy(), us.copy(), BAD_MU),
    }


def _gains(j: Judge, i: int) -> list:
    out = j.output["gains"][i]
    if out is None:
        j.fail(
            f"backward_pass returned None (not positive definite) at mu = {MUS[i]:g}, where "
            f"Quu + mu I is positive definite"
        )
    return j.items(out, 4, "backward_pass")


@EX.check("gains_shape", points=1, probe=backward_at)
def gains_shape(j: Judge) -> None:
    """backward_pass returns k (N, 1) and K (N, 1, 4), finite and within 10 % of the reference."""
    ks, Ks, dV1, dV2 = _gains(j, 0)
    j.array(dV1, "dV1", ())
    j.array(dV2, "dV2", ())
    k_ref, K_ref, _, _ = reference_gains(np.array(j.inputs["xs"]), np.array(j.inputs["us"]), MUS[0])
    j.close("ks (mu = 1)", j.array(ks, "ks", (N, NU)), k_ref, rtol=0.0, atol=0.1 * _size(k_ref))
    j.close("Ks (mu = 1)", j.array(Ks, "Ks", (N, NU, NX)), K_ref, rtol=0.0, atol=0.1 * _size(K_ref))


def _size(a: np.ndarray) -> float:
    return float(np.max(np.abs(a)))


@EX.check("gains", points=2, probe=backward_at)
def gains(j: Judge) -> None:
    """k, K, dV1 and dV2 equal labkit's backward pass on the same nominal and mu."""
    xs, us = np.array(j.inputs["xs"]), np.array(j.inputs["us"])
    for i, mu in enumerate(MUS):
        ks, Ks, dV1, dV2 = _gains(j, i)
        refs = reference_gains(xs, us, mu)
        for what, got, want in zip(
            ("ks", "Ks", "dV1", "dV2"), (ks, Ks, dV1, dV2), refs, strict=True
        ):
            j.close(f"{what} (mu = {mu:g})", got, want, rtol=1e-4, atol=1e-6)


@EX.check("regularisation", points=1, probe=backward_at)
def regularisation(j: Judge) -> None:
    """backward_pass returns None when Quu + mu I is not PD, and the right gains when it is."""
    ks, Ks, _, _ = _gains(j, 0)  # a fine mu must not be refused, and must give the gains
    k_ref, K_ref, _, _ = reference_gains(np.array(j.inputs["xs"]), np.array(j.inputs["us"]), MUS[0])
    j.close("ks (mu = 1)", ks, k_ref, rtol=1e-4, atol=1e-6)
    j.close("Ks (mu = 1)", Ks, K_ref, rtol=1e-4, atol=1e-6)
    if j.output["refused"] is not None:
        j.fail(
            f"backward_pass(xs, us, mu={BAD_MU:g}) should return None: Quu + mu I is negative "
            f"definite there, so the quadratic model has no minimum"
        )


# ------------------------------------------------------------------ 3. the swing-up


def draw_start(rng: np.random.Generator) -> dict:
    """A start near hanging at rest."""
    return {"x0": np.concatenate([rng.uniform(-0.3, 0.3, 2), rng.uniform(-0.3, 0.3, 2)])}


@EX.probe(draw_start, public={"x0": [0.0, 0.0, 0.0, 0.0]}, timeout=300)
def ilqg_from(student: Student, x0: list) -> dict:
    """``ilqg(x0, zeros)`` with its default settings."""
    xs, us, history, accepted = student.call("ilqg", np.array(x0), np.zeros((N, NU)))
    return {"xs": xs, "us": us, "history": history, "accepted": accepted}


def _plan(j: Judge) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The returned plan, checked to be the rollout of its controls; and x0."""
    x0 = np.array(j.inputs["x0"])
    xs = j.array(j.output["xs"], "xs", (N + 1, NX))
    us = j.array(j.output["us"], "us", (N, NU))
    if not np.allclose(xs, rollout(x0, us), atol=1e-6, rtol=1e-6):
        j.fail("xs is not the rollout of us from x0 on the cart-pole dynamics")
    return xs, us, x0


@EX.check("cost_decreases", points=2, probe=ilqg_from)
def cost_decreases(j: Judge) -> None:
    """The cost never rises, every accepted iteration lowers it, the history matches the plan."""
    xs, us, x0 = _plan(j)
    h = j.array(j.output["history"], "history", (-1,))
    if len(h) < 2:
        j.fail("history should hold the initial cost and one entry per iteration")
    zero = np.zeros((N, NU))
    if abs(h[0] - cost(rollout(x0, zero), zero)) > 1e-6 * max(1.0, abs(h[0])):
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
    if h[-1] > 0.5 * h[0] or acc.sum() < 3:
        j.fail(
            f"the run stopped early: {int(acc.sum())} accepted iterations lowered the cost by "
            f"{100 * (1 - h[-1] / h[0]):.0f} % (a working iLQG lowers it by more than half)"
        )
    if abs(h[-1] - cost(xs, us)) > 1e-6 * max(1.0, abs(h[-1])):
        j.fail("the last history entry is not the cost of the returned plan")


@EX.check("converges", points=1, probe=ilqg_from)
def converges(j: Judge) -> None:
    """The plan is a true rollout of its controls and ends near upright, nearly at rest."""
    xs, _, _ = _plan(j)
    theta, theta_dot = xs[-1, 1], xs[-1, 3]
    if abs(theta - np.pi) > 0.1:
        j.fail(f"the pole ends {abs(theta - np.pi):.3f} rad from upright (want within 0.1)")
    if abs(theta_dot) > 1.0:
        j.fail(f"the pole ends swinging at {abs(theta_dot):.2f} rad/s (want below 1)")


@EX.check("optimal", points=1, probe=ilqg_from)
def optimal(j: Judge) -> None:
    """The final cost is within 5 % of labkit's iLQG optimum from the same start (or lower)."""
    xs, us, x0 = _plan(j)
    above = cost(xs, us) / reference_optimum(tuple(x0.tolist())) - 1.0
    if above > 0.05:
        j.fail(f"the plan's cost is {100 * above:.1f} % above labkit's iLQG optimum")


# ------------------------------------------------------------------ written answers

EX.written(
    "q1",
    "How many iterations does your solver need?",
    "About 15-30 from rest (the printout); full marks for a number read off the run and a "
    "word on what 'converged' means (within 1 % of the final cost, or no step accepted).",
)
EX.written(
    "q2",
    "MJPC runs only 1-3 iterations per control period; why does that suffice?",
    "Warm start: each re-plan starts from the previous plan shifted by one period, already "
    "near-optimal for the new state; a few Newton-like steps correct the small change, and the "
    "feedback gains K absorb deviations between re-plans.",
)
