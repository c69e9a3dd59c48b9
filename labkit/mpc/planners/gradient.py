"""First-order planner: adjoint gradient on spline knots plus a parallel line search.

The adjoint (costate) pass ``lambda_H = l_f,x``, ``Qu_t = l_u + B_t^T lambda_{t+1}``,
``lambda_t = l_x + A_t^T lambda_{t+1}`` gives ``dJ/du_t = Qu_t`` (the ``k = -Qu``
of MJPC's gradient planner); the chain rule through the spline,
``dJ/dknots = W^T dJ/dU``, maps it onto the knots. The step is scaled so that
step 1 moves the largest knot by ``0.5 * exploration_step * range``; log-spaced
steps are tried in one batched rollout and the best is kept only if it lowers
the cost.
"""

from __future__ import annotations

import time
from typing import ClassVar

import numpy as np

from labkit.mpc.derivatives import CostDerivatives, cost_derivatives, uses_sensors
from labkit.mpc.planners.base import Iteration, Planner, Stats
from labkit.mpc.planners.sampling import SplinePlanner
from labkit.mpc.planners.tunable import Setting
from labkit.mpc.trajectory import Policy


def adjoint_gradient(A: np.ndarray, B: np.ndarray, d: CostDerivatives) -> np.ndarray:
    """``dJ/du_t (H, nu)`` of the summed cost by the adjoint recursion."""
    H = B.shape[0]
    lam = d.fx.copy()
    g = np.empty((H, B.shape[2]))
    for t in range(H - 1, -1, -1):
        g[t] = d.lu[t] + B[t].T @ lam
        lam = d.lx[t] + A[t].T @ lam
    return g


class Gradient(SplinePlanner):
    """Gradient descent on spline knots (MJPC's "Gradient" planner).

    Settings: ``spline``, ``knots``, ``horizon``, ``line_search_points`` (16),
    ``step_min`` (1e-4), ``max_step`` (fraction of the control range moved at
    step 1, 1.0).
    """

    name = "gradient"
    declared: ClassVar[tuple[Setting, ...]] = (
        *Planner.declared,
        *(s for s in SplinePlanner.declared if s.name in ("spline", "knots")),
        Setting(
            "line_search_points", 16, "step sizes tried per iteration", integer=True, minimum=1
        ),
        Setting("step_min", 1e-4, "smallest step size", open_min=True),
        Setting("max_step", 1.0, "fraction of the control range moved at step 1", open_min=True),
    )

    def iterate(self, x0: np.ndarray, t0: float | None = None) -> Iteration:
        """One gradient step on the knots from state ``x0``."""
        t_start = time.perf_counter()
        x0 = self.check_state(x0)
        t0 = self.start_time(x0, t0)
        if hasattr(self.sim, "t0"):
            self.sim.t0 = t0
        kt, W = self._layout(t0)
        knots = self.nominal(t0, kt)
        U = self.clamp(W @ knots)
        nom = self.evaluate(x0, U[None])
        J0 = float(nom.cost.total[0])
        t = time.perf_counter()
        A, B, C, D = self.sim.derivatives(nom.X[0], U, sensors=uses_sensors(self.task, self.sim))
        t_deriv = time.perf_counter() - t
        t = time.perf_counter()
        d = cost_derivatives(self.task, self.sim, nom.X[0], U, nom.S[0], C, D, hessians=False)
        gU = adjoint_gradient(A, B, d)
        t_cost = nom.t_cost + time.perf_counter() - t
        t = time.perf_counter()
        g = W.T @ gU
        scale = np.max(np.abs(g))
        r = self.ctrl_range
        width = (
            np.full(self.sim.nu, 2.0)
            if r is None
            else np.where(np.isfinite(r[:, 1] - r[:, 0]), r[:, 1] - r[:, 0], 2.0)
        )
        direction = -g / scale * 0.5 * width * self.settings["max_step"] if scale > 0 else 0 * g
        n = self.settings["line_search_points"]
        alphas = np.logspace(0.0, np.log10(self.settings["step_min"]), n) if n > 1 else np.ones(1)
        cand = self.clamp(knots[None] + alphas[:, None, None] * direction[None])
        Uc = self.clamp(np.einsum("hn,bnu->bhu", W, cand))
        t_update = time.perf_counter() - t
        ev = self.evaluate(x0, Uc)
        t = time.perf_counter()
        best = int(np.argmin(ev.cost.total))
        accepted = bool(ev.cost.total[best] < J0)
        if accepted:
            new_knots, J1, X1, terms = (
                cand[best],
                float(ev.cost.total[best]),
                ev.X[best],
                self.terms(ev, best),
            )
        else:
            new_knots, J1, X1, terms = knots, J0, nom.X[0], self.terms(nom, 0)
        self.policy = Policy(
            t0=t0,
            dt=self.sim.dt,
            ctrl=self.clamp(W @ new_knots),
            states=X1.copy(),
            knots=new_knots.copy(),
            knot_times=kt,
            spline=self.settings["spline"],
            ctrl_range=self.ctrl_range,
        )
        self.iteration += 1
        traces = self.traces(ev)
        t_end = time.perf_counter()
        stats = Stats(
            planner=self.name,
            iteration=self.iteration,
            cost=J1,
            nominal_cost=J0,
            improvement=J0 - J1,
            terms=terms,
            times={
                "rollout": nom.t_rollout + ev.t_rollout,
                "derivatives": t_deriv,
                "backward": 0.0,
                "cost": t_cost + ev.t_cost,
                "update": t_update + (t_end - t),
                "total": t_end - t_start,
            },
            extra={
                "step": float(alphas[best]) if accepted else 0.0,
                "accepted": accepted,
                "gradient_norm": float(np.linalg.norm(g)),
            },
        )
        best_trace = None
        if traces is not None:
            best_trace = traces[best] if accepted else self.traces(nom)[0]
        return Iteration(
            self.policy, stats, traces, best_trace, rollouts=ev.X, best=best if accepted else None
        )
