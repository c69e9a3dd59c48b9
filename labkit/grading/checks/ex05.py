"""Checks of exercise 5: iLQG from scratch on the analytic cart-pole (10 points).

The references are independent of the student's code: the dynamics and
central-difference Jacobians of :class:`labkit.mpc.analytic.CartPoleAnalytic`,
the Riccati recursion of labkit's iLQG
(:func:`labkit.mpc.planners.ilqg.backward_pass`) on the same nominal, and
labkit's iLQG run to convergence on :func:`labkit.mpc.analytic.cartpole_task`
(the same cost). The chapter's cost is the *sum* over the horizon; labkit
reports the mean, so its cost is multiplied by ``N``.

| check | points | what |
|---|---|---|
| ``ex05.linearize`` | 2 | ``A (4, 4)``, ``B (4, 1)`` equal the reference Jacobians |
| ``ex05.gains_shape`` | 1 | ``backward_pass`` returns ``k (N, 1)``, ``K (N, 1, 4)``, finite |
| ``ex05.gains`` | 2 | ``k``, ``K``, ``dV1``, ``dV2`` equal labkit's backward pass |
| ``ex05.regularisation`` | 1 | ``backward_pass`` returns ``None`` when ``Quu + mu I`` is not PD |
| ``ex05.cost_decreases`` | 2 | the cost never rises; every accepted iteration lowers it |
| ``ex05.converges`` | 1 | the plan ends near upright and is a true rollout of its controls |
| ``ex05.optimal`` | 1 | the final cost is within 5 % of labkit's iLQG optimum (or lower) |
"""

from __future__ import annotations

from functools import lru_cache
from types import SimpleNamespace

import numpy as np

from labkit.grading.registry import CheckFailed, Namespace, as_array, register
from labkit.mpc.analytic import CartPoleAnalytic, cartpole_task

#: The chapter's problem (exercise 5), restated here so a student's edits cannot move it.
N, NX, NU = 100, 4, 1
GOAL = np.array([0.0, np.pi, 0.0, 0.0])
Q = np.diag([1.0, 10.0, 0.1, 0.1])
R = np.array([[0.01]])
QF = 10.0 * Q


def _dyn() -> CartPoleAnalytic:
    return CartPoleAnalytic()


def _rollout(x0: np.ndarray, us: np.ndarray) -> np.ndarray:
    dyn = _dyn()
    xs = [np.asarray(x0, float)]
    for u in us:
        xs.append(dyn.step(xs[-1], u))
    return np.array(xs)


def _cost(xs: np.ndarray, us: np.ndarray) -> float:
    e = xs - GOAL
    run = 0.5 * np.einsum("ti,ij,tj->", e[:-1], Q, e[:-1])
    run += 0.5 * np.einsum("ti,ij,tj->", us, R, us)
    return float(run + 0.5 * e[-1] @ QF @ e[-1])


def _reference_gains(xs: np.ndarray, us: np.ndarray, mu: float):
    """labkit's Riccati recursion on the nominal ``(xs, us)`` (summed-cost derivatives)."""
    from labkit.mpc.planners.ilqg import backward_pass

    dyn = _dyn()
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


def _nominal() -> tuple[np.ndarray, np.ndarray]:
    """A non-trivial nominal: a pumping force from a tilted start."""
    t = 0.02 * np.arange(N)
    us = (3.0 * np.sin(2.0 * np.pi * t))[:, None]
    return _rollout(np.array([0.1, 0.4, 0.0, -0.3]), us), us


@lru_cache(maxsize=1)
def reference_optimum() -> float:
    """The summed cost labkit's iLQG reaches from rest on the same dynamics and cost."""
    from labkit.mpc import planners

    lab = planners.make("ilqg", cartpole_task(), dynamics=_dyn(), init_noise=0.0)
    best = np.inf
    for _ in range(200):
        it = lab.iterate(np.zeros(NX))
        best = min(best, it.stats.cost * lab.steps)
        if not it.stats.extra["accepted"]:
            break
    return float(best)


def _close(name: str, got: np.ndarray, want: np.ndarray, rtol: float, atol: float) -> None:
    if not np.allclose(got, want, rtol=rtol, atol=atol):
        err = float(np.max(np.abs(got - want)))
        raise CheckFailed(f"{name} differs from the reference by up to {err:.3g}")


@register("ex05.linearize", points=2)
def linearize(ns: Namespace) -> None:
    """linearize(x, u) gives A = df/dx (4, 4) and B = df/du (4, 1) of the cart-pole."""
    f = ns.function("linearize")
    dyn = _dyn()
    rng = np.random.default_rng(5)
    for _ in range(3):
        x = rng.uniform([-1, -np.pi, -2, -4], [1, np.pi, 2, 4])
        u = rng.uniform(-10, 10, size=1)
        out = f(x.copy(), u.copy())
        if not isinstance(out, tuple | list) or len(out) != 2:
            raise CheckFailed("linearize(x, u) should return the pair (A, B)")
        A = as_array(out[0], "A", (NX, NX))
        B = as_array(out[1], "B", (NX, NU))
        A_ref, B_ref = dyn.derivatives(x, u)
        _close("A", A, A_ref, 1e-5, 1e-6)
        _close("B", B, B_ref, 1e-5, 1e-6)


def _call_backward(ns: Namespace, xs: np.ndarray, us: np.ndarray, mu: float):
    out = ns.function("backward_pass")(xs.copy(), us.copy(), mu)
    if out is None:
        raise CheckFailed(
            f"backward_pass returned None (not positive definite) at mu = {mu:g}, where "
            f"Quu + mu I is positive definite"
        )
    if not isinstance(out, tuple | list) or len(out) != 4:
        raise CheckFailed("backward_pass should return (ks, Ks, dV1, dV2) or None")
    return out


@register("ex05.gains_shape", points=1)
def gains_shape(ns: Namespace) -> None:
    """backward_pass returns feedforward k (N, 1) and feedback K (N, 1, 4), finite."""
    xs, us = _nominal()
    ks, Ks, dV1, dV2 = _call_backward(ns, xs, us, 1.0)
    as_array(ks, "ks", (N, NU))
    as_array(Ks, "Ks", (N, NU, NX))
    as_array(dV1, "dV1", ())
    as_array(dV2, "dV2", ())


@register("ex05.gains", points=2)
def gains(ns: Namespace) -> None:
    """k, K, dV1 and dV2 equal labkit's backward pass on the same nominal and mu."""
    xs, us = _nominal()
    for mu in (1.0, 1e-3):
        ks, Ks, dV1, dV2 = _call_backward(ns, xs, us, mu)
        k_ref, K_ref, dV1_ref, dV2_ref = _reference_gains(xs, us, mu)
        _close(f"ks (mu = {mu:g})", as_array(ks, "ks", (N, NU)), k_ref, 1e-4, 1e-6)
        _close(f"Ks (mu = {mu:g})", as_array(Ks, "Ks", (N, NU, NX)), K_ref, 1e-4, 1e-6)
        _close(f"dV1 (mu = {mu:g})", as_array(dV1, "dV1", ()), dV1_ref, 1e-4, 1e-6)
        _close(f"dV2 (mu = {mu:g})", as_array(dV2, "dV2", ()), dV2_ref, 1e-4, 1e-6)


@register("ex05.regularisation", points=1)
def regularisation(ns: Namespace) -> None:
    """backward_pass returns None when Quu + mu I is not positive definite."""
    xs, us = _nominal()
    _call_backward(ns, xs, us, 1.0)  # a fine mu must not be refused
    out = ns.function("backward_pass")(xs.copy(), us.copy(), -1e9)
    if out is not None:
        raise CheckFailed(
            "backward_pass(xs, us, mu=-1e9) should return None: Quu + mu I is negative "
            "definite there, so the quadratic model has no minimum"
        )


def _check_history(history, accepted, what: str) -> np.ndarray:
    h = as_array(history, f"{what} history", (-1,))
    if len(h) < 2:
        raise CheckFailed(f"{what}: history should hold the initial cost and one per iteration")
    rises = np.flatnonzero(np.diff(h) > 1e-9 * max(1.0, abs(h[0])))
    if len(rises):
        i = int(rises[0]) + 1
        raise CheckFailed(
            f"{what}: the cost rose at iteration {i} ({h[i - 1]:.6g} -> {h[i]:.6g}); a step "
            f"that raises the cost must be rejected"
        )
    if accepted is not None:
        acc = np.asarray(accepted, dtype=bool).reshape(-1)
        if acc.shape != (len(h) - 1,):
            raise CheckFailed(f"{what}: accepted should hold one flag per iteration")
        flat = np.flatnonzero(acc & ~(np.diff(h) < 0))
        if len(flat):
            raise CheckFailed(
                f"{what}: iteration {int(flat[0]) + 1} is marked accepted but did not lower "
                f"the cost"
            )
    return h


def _check_plan(xs, us, x0: np.ndarray, what: str) -> tuple[np.ndarray, np.ndarray]:
    xs = as_array(xs, f"{what} xs", (N + 1, NX))
    us = as_array(us, f"{what} us", (N, NU))
    if not np.allclose(xs, _rollout(x0, us), atol=1e-6, rtol=1e-6):
        raise CheckFailed(f"{what}: xs is not the rollout of us from x0 on the cart-pole dynamics")
    return xs, us


@register("ex05.cost_decreases", points=2)
def cost_decreases(ns: Namespace) -> None:
    """The cost never rises, every accepted iteration lowers it, history matches the plan."""
    history = _check_history(ns.value("history"), ns.get("accepted"), "the notebook's run")
    x0 = np.zeros(NX)
    if abs(history[0] - _cost(_rollout(x0, np.zeros((N, NU))), np.zeros((N, NU)))) > 1e-6 * abs(
        history[0]
    ):
        raise CheckFailed("history[0] should be the cost of the initial controls (all zero)")
    if history[-1] >= history[0]:
        raise CheckFailed("the cost did not decrease at all")
    # A fresh run from another start, so the check does not rest on saved numbers alone.
    start = np.array([0.0, 0.5, 0.0, 0.0])
    out = ns.function("ilqg")(start.copy(), np.zeros((N, NU)), max_iter=8)
    if not isinstance(out, tuple | list) or len(out) != 4:
        raise CheckFailed("ilqg should return (xs, us, history, accepted)")
    xs, us, h, acc = out
    h = _check_history(h, acc, "ilqg from theta = 0.5")
    xs, us = _check_plan(xs, us, start, "ilqg from theta = 0.5")
    if abs(h[-1] - _cost(xs, us)) > 1e-6 * max(1.0, abs(h[-1])):
        raise CheckFailed("ilqg from theta = 0.5: the last history entry is not the plan's cost")


@register("ex05.converges", points=1)
def converges(ns: Namespace) -> None:
    """The notebook's plan (xs, us) is a true rollout and ends near upright, nearly at rest."""
    xs, us = _check_plan(ns.value("xs"), ns.value("us"), np.zeros(NX), "the notebook's plan")
    theta, theta_dot = xs[-1, 1], xs[-1, 3]
    if abs(theta - np.pi) > 0.1:
        raise CheckFailed(f"the pole ends at theta = {theta:.3f}, not within 0.1 of pi")
    if abs(theta_dot) > 1.0:
        raise CheckFailed(f"the pole ends swinging at {theta_dot:.2f} rad/s (want below 1)")


@register("ex05.optimal", points=1)
def optimal(ns: Namespace) -> None:
    """The final cost is within 5 % of labkit's iLQG optimum on the same problem (or lower)."""
    xs, us = _check_plan(ns.value("xs"), ns.value("us"), np.zeros(NX), "the notebook's plan")
    cost = _cost(xs, us)
    best = reference_optimum()
    if cost > 1.05 * best:
        raise CheckFailed(
            f"the plan's cost {cost:.2f} is {100 * (cost / best - 1):.1f} % above labkit's "
            f"iLQG optimum {best:.2f}"
        )
