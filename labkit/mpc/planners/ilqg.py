"""iLQG (iLQR with box-limited controls), as in MJPC and the chapter's S2.8.

One iteration:

1. roll out the nominal controls (warm-started by shifting the last plan);
2. ``A, B`` (and sensor Jacobians ``C, D``) with ``mjd_transitionFD`` along it;
3. Gauss-Newton cost derivatives (:mod:`labkit.mpc.derivatives`);
4. backward pass: ``Qxx, Qux, Quu`` and ``k, K``, with ``Quu + mu I``
   (``mu`` grows and the pass restarts when ``Quu + mu I`` is not positive
   definite); controls at their bounds are clamped (one active-set pass);
5. line search over *closed-loop* rollouts ``u = clamp(u_nom + alpha k +
   K (x - x_nom))`` (the standard iLQR forward pass, and MJPC's:
   ``iLQGPlanner::ActionRollouts`` adds the feedback term); a step is accepted
   *only if it lowers the cost*. ``line_search="backtrack"`` (default) tries
   ``alpha = 1, 0.46, 0.22, ...`` one rollout at a time and stops at the first
   decrease; ``"parallel"`` is MJPC's: all log-spaced step sizes in one batched
   rollout, the best wins (MJPC also tries ``alpha = 0``, the nominal; labkit
   keeps the nominal when no step helps, the same outcome). When the LQ model
   predicts a negligible decrease (``tolerance``), the iteration is converged
   and skips the search (``mu`` unchanged);
6. ``mu`` update from the actual/expected decrease ratio ``z`` and step ``s``.
   ``mu_schedule="mjpc"`` (default) is MJPC's rule (``iLQGBackwardPass::
   UpdateRegularization`` / ``ScaleRegularization`` in
   ``mjpc/planners/ilqg/backward_pass.cc``, after Tassa's ``muScale``): ``z``
   clamped to ``[0, 2]``; NaN ``z`` or ``s``: grow by ``f^2``; else
   ``z > 0.5 or s > 0.3``: shrink by ``1/f`` (tested first); else ``z < 0.1 or
   s < 0.06``: grow by ``f``; in between: unchanged. Growing and shrinking
   go through a compounding *rate*: growing sets ``rate = max(rate f, f)``,
   shrinking ``rate = min(rate f, f)``, then ``mu = clamp(mu rate)``, so a
   run of failures (or successes) accelerates. A failed backward pass grows
   by ``f`` the same way. ``mu_schedule="labkit"`` is labkit's earlier rule:
   increase first (rejected step, ``z < 0.1`` or ``s < 0.06``: ``mu *= f``),
   then decrease (``z > 0.5`` or ``s > 0.3``: ``mu /= f``), no rate. The two
   differ, e.g., for a full step that delivers too little (``s = 1, z =
   0.05``): MJPC shrinks ``mu``, labkit's rule grows it. A rejected search
   (no step lowers the cost: labkit keeps the nominal, which is what MJPC's
   zero step in its line search does) counts as ``s = 0``, ``z = 0``.

Why backtracking is the default: MJPC evaluates its ~10 line-search rollouts
in parallel threads, so they cost about one rollout of wall time; labkit
plans on few cores (often one), where they cost ten. Near the optimum the
full step ``alpha = 1`` is almost always accepted, so backtracking usually
costs one rollout (two when it backs off), and it passes the same
convergence tests (the ex05 comparison, the closed-loop swing-ups). The
pairing has a cost on long fixed problems: MJPC's decrease-first rule
assumes the search returned the best step of a batch; with backtracking
the first (often short, well predicted) step shrinks ``mu`` every time and
the cartpole swing-up from hanging stalls on a plateau (S2.8, experiment 1).
There choose ``line_search="parallel"`` or ``mu_schedule="labkit"``.

Why closed-loop rollouts: on an unstable system over a long horizon (the
acrobot, 2 s) an open-loop replay of ``u_nom + alpha du`` drifts away from the
linearised prediction and the search rejects every step; the feedback keeps
the candidate near the nominal, as the LQ model assumes.

The policy is ``u = u_nom + K (x - x_nom)`` (``u_nom`` holds the controls the
accepted closed-loop rollout applied, so ``alpha k`` is already folded in).
"""

from __future__ import annotations

import time
from typing import Any, ClassVar

import numpy as np

from labkit.mpc.derivatives import cost_derivatives, uses_sensors
from labkit.mpc.planners.backward_pass import (  # backward_pass: the notebooks import it here
    FORMS,
    BackwardPassFailure,
    backward_pass,  # noqa: F401
)
from labkit.mpc.planners.base import Evaluated, Iteration, Planner, Stats
from labkit.mpc.planners.stopwatch import Stopwatch
from labkit.mpc.planners.tunable import Setting
from labkit.mpc.task import CostBreakdown, Task
from labkit.mpc.trajectory import Policy


class ILQG(Planner):
    """iLQG with MJPC's regularisation schedule and a closed-loop line search.

    Settings
    --------
    horizon
        Seconds.
    mu_init, mu_factor, mu_min, mu_max
        Regularisation ``Quu + mu I``: start, factor, bounds (1, 2, 1e-6, 1e6:
        MJPC's values).
    mu_schedule
        ``"mjpc"`` (default): MJPC's decrease-first rule with a compounding
        rate; ``"labkit"``: increase-first, plain factor (module docstring).
    line_search
        ``"backtrack"`` (default): try ``alpha = 1`` first, then the next
        smaller step size, one closed-loop rollout at a time, and stop at the
        first that lowers the cost (standard iLQR; usually 1-2 rollouts).
        ``"parallel"``: MJPC's search, every step size in one batched
        closed-loop rollout, the lowest cost wins.
    line_search_points, step_min
        Log-spaced step sizes in ``[step_min, 1]`` (10, 1e-3), largest first.
    max_backward_tries
        Backward-pass restarts with a larger ``mu`` before giving up.
    init_noise
        Std (fraction of half the control range) of seeded noise on the very
        first nominal. Derivatives vanish at symmetric equilibria such as the
        hanging cart-pole with u = 0, where a local method cannot move; a
        tiny perturbation breaks the symmetry. 0 disables it.
    tolerance
        Converged: when the LQ model predicts a decrease (at ``alpha = 1``)
        below ``tolerance * |cost|``, the line search is skipped (no
        rollouts, not accepted, ``mu`` unchanged: a failed search would
        double it, and a long converged stretch would push it to ``mu_max``
        right before the next disturbance). 0 always searches.
    """

    name = "ilqg"
    LINE_SEARCHES = ("backtrack", "parallel")
    MU_SCHEDULES = ("mjpc", "labkit")
    #: Which form of the backward pass runs (:data:`~labkit.mpc.planners.backward_pass.FORMS`):
    #: ``"augmented"`` (default, fewer NumPy calls per step) or ``"riccati"``, the
    #: reference in the chapter's variables. Both give the same gains (a test holds them
    #: equal); set it on an instance (``planner.backward_form = "riccati"``) to step
    #: through the reference.
    backward_form: str = "augmented"
    declared: ClassVar[tuple[Setting, ...]] = (
        *Planner.declared,
        Setting(
            "mu_init",
            1.0,
            "regularisation Quu + mu I (restarts mu here)",
            1e-6,
            1e3,
            log=True,
            open_min=True,
        ),
        Setting("mu_factor", 2.0, "mu's growth factor", minimum=1.0, open_min=True),
        Setting("mu_min", 1e-6, "smallest mu", open_min=True),
        Setting("mu_max", 1e6, "largest mu", open_min=True),
        Setting(
            "mu_schedule",
            "mjpc",
            "how mu changes between iterations",
            choices=MU_SCHEDULES,
            gui=False,
        ),
        Setting(
            "line_search",
            "backtrack",
            "backtrack (1 rollout) or parallel (MJPC's batch)",
            choices=LINE_SEARCHES,
        ),
        Setting(
            "line_search_points", 10, "step sizes tried per iteration", integer=True, minimum=1
        ),
        Setting("step_min", 1e-3, "smallest step size", maximum=1.0, open_min=True),
        Setting(
            "max_backward_tries",
            20,
            "backward-pass restarts with a larger mu",
            integer=True,
            minimum=1,
        ),
        Setting("init_noise", 0.01, "noise on the very first nominal"),
        Setting("tolerance", 1e-10, "converged below this predicted relative decrease"),
    )

    def __init__(self, task: Task, **kwargs: Any):
        super().__init__(task, **kwargs)
        self.mu = float(self.settings["mu_init"])
        self.mu_rate = 1.0  # MJPC's compounding rate (regularization_rate)

    def _uses_sensors(self) -> bool:
        # Sensor Jacobians cost extra; compute them only for tasks whose terms read sensors.
        if getattr(self, "_sensor_flag", None) is None:
            self._sensor_flag = uses_sensors(self.task, self.sim)
        return self._sensor_flag

    def set(self, **settings: Any) -> None:
        """Change settings; a new ``mu_init`` restarts the schedule there (``mu`` and its rate)."""
        super().set(**settings)
        if "mu_init" in settings:
            self.mu = float(self.settings["mu_init"])
            self.mu_rate = 1.0

    def reset(self):
        """Forget the plan and reset ``mu``."""
        super().reset()
        self.mu = float(self.settings["mu_init"])
        self.mu_rate = 1.0

    def steps_sizes(self) -> np.ndarray:
        """The line search's step sizes, largest first."""
        n = self.settings["line_search_points"]
        return np.logspace(0.0, np.log10(self.settings["step_min"]), n) if n > 1 else np.ones(1)

    def _scale(self, factor: float) -> None:
        """MJPC's ``ScaleRegularization``: compound the rate, then scale and clamp ``mu``."""
        s = self.settings
        if factor > 1:
            self.mu_rate = max(self.mu_rate * factor, factor)
        else:
            self.mu_rate = min(self.mu_rate * factor, factor)
        self.mu = min(max(self.mu * self.mu_rate, s["mu_min"]), s["mu_max"])

    def _increase(self) -> None:
        """Grow ``mu`` by one factor (a failed backward pass, or a poor step)."""
        s = self.settings
        if s["mu_schedule"] == "mjpc":
            self._scale(s["mu_factor"])
        else:
            self.mu = min(max(self.mu * s["mu_factor"], s["mu_min"]), s["mu_max"])

    def _decrease(self) -> None:
        """Shrink ``mu`` by one factor (a good step)."""
        s = self.settings
        if s["mu_schedule"] == "mjpc":
            self._scale(1.0 / s["mu_factor"])
        else:
            self.mu = max(self.mu / s["mu_factor"], s["mu_min"])

    def update_mu(self, ratio: float, step: float, accepted: bool) -> None:
        """Update ``mu`` after a line search (``ratio`` z, accepted ``step`` s).

        ``mjpc``: MJPC's ``UpdateRegularization`` (decrease tested first);
        ``labkit``: increase tested first (module docstring).
        """
        if self.settings["mu_schedule"] == "mjpc":
            z = min(max(ratio, 0.0), 2.0) if accepted else 0.0  # MJPC's clamped "surprise"
            s = step if accepted else 0.0
            if not (np.isfinite(z) and np.isfinite(s)):
                self._scale(self.settings["mu_factor"] ** 2)
            elif z > 0.5 or s > 0.3:
                self._decrease()
            elif z < 0.1 or s < 0.06:
                self._increase()
        elif not accepted or ratio < 0.1 or step < 0.06:
            self._increase()
        elif ratio > 0.5 or step > 0.3:
            self._decrease()

    def _forward(self, x0, U, X, k, K, alphas) -> Evaluated:
        """Closed-loop rollouts ``u = clamp(u_nom + alpha k + K (x - x_nom))``, scored."""
        t = time.perf_counter()
        ff = U[None] + alphas[:, None, None] * k[None]
        Xc, Sc, Uc = self.sim.rollout_feedback(x0, ff, X, K)
        t1 = time.perf_counter()
        run, last = self.sim.states(Xc, Uc, Sc)
        cost = self.task.trajectory_cost(run, last)
        cost.total = np.where(np.isfinite(cost.total), cost.total, np.inf)
        return Evaluated(Xc, Sc, Uc, cost, t1 - t, time.perf_counter() - t1)

    def _line_search(self, x0, U, X, k, K, J0):
        """Return ``(ev, best, alpha, tried)``: the scored candidates and the chosen one.

        ``best`` indexes ``ev`` (the last candidate tried when none lowers the cost).
        """
        alphas = self.steps_sizes()
        if self.settings["line_search"] == "parallel":
            ev = self._forward(x0, U, X, k, K, alphas)
            best = int(np.argmin(ev.cost.total))
            return ev, best, float(alphas[best]), len(alphas)
        evs = []
        for i in range(len(alphas)):
            evs.append(self._forward(x0, U, X, k, K, alphas[i : i + 1]))
            if evs[-1].cost.total[0] < J0:
                break
        a = alphas[len(evs) - 1]
        if len(evs) == 1:
            return evs[0], 0, float(a), 1
        ev = Evaluated(
            np.concatenate([e.X for e in evs]),
            np.concatenate([e.S for e in evs]),
            np.concatenate([e.U for e in evs]),
            CostBreakdown(
                total=np.concatenate([e.cost.total for e in evs]),
                per_step=np.concatenate([e.cost.per_step for e in evs]),
                per_term=np.concatenate([e.cost.per_term for e in evs]),
                names=evs[0].cost.names,
            ),
            sum(e.t_rollout for e in evs),
            sum(e.t_cost for e in evs),
        )
        return ev, len(evs) - 1, float(a), len(evs)

    def _backward(self, A, B, d, U):
        """The backward pass, restarted with a larger ``mu`` while it fails.

        Returns ``(k, K, dV1, dV2, failures)``; ``k`` and ``K`` are ``None``
        when it gave up (``mu_max`` or ``max_backward_tries`` reached).
        """
        backward = FORMS[self.backward_form]
        failures = 0
        while True:
            try:
                return (*backward(A, B, d, self.mu, U, self.ctrl_range), failures)
            except BackwardPassFailure:
                failures += 1
                s = self.settings
                if self.mu >= s["mu_max"] or failures >= s["max_backward_tries"]:
                    return None, None, 0.0, 0.0, failures
                self._increase()

    def _first_nominal(self, t0: float) -> np.ndarray:
        """The nominal controls, with seeded noise on the very first one (``init_noise``)."""
        U = self.nominal(t0)
        if self.policy is None and self.settings["init_noise"] > 0:
            r = self.ctrl_range
            half = (
                np.ones(self.sim.nu)
                if r is None
                else np.where(np.isfinite(r[:, 1] - r[:, 0]), 0.5 * (r[:, 1] - r[:, 0]), 1.0)
            )
            noise = self.rng.standard_normal(U.shape) * self.settings["init_noise"] * half
            U = self.clamp(U + noise)
        return U

    def iterate(self, x0: np.ndarray, t0: float | None = None) -> Iteration:
        """One iLQG iteration from state ``x0``: derivatives, backward pass, line search, mu."""
        clock = Stopwatch("rollout", "derivatives", "backward", "cost", "update")
        x0 = self.check_state(x0)
        t0 = self.start_time(x0, t0)
        if hasattr(self.sim, "t0"):
            self.sim.t0 = t0
        H = self.steps
        U = self._first_nominal(t0)
        nom = self.evaluate(x0, U[None])
        clock.add("rollout", nom.t_rollout)
        clock.add("cost", nom.t_cost)
        J0, X, S = float(nom.cost.total[0]), nom.X[0], nom.S[0]

        with clock("derivatives"):
            A, B, C, D = self.sim.derivatives(X, U, sensors=self._uses_sensors())
        with clock("cost"):
            d = cost_derivatives(self.task, self.sim, X, U, S, C, D)
        with clock("backward"):
            k, K, dV1, dV2, failures = self._backward(A, B, d, U)

        accepted, step, expected, ratio, tried = False, 0.0, 0.0, float("nan"), 0
        new_U, new_X, J1, terms = U, X, J0, self.terms(nom, 0)
        ev_best = traces = ev = None
        converged = k is not None and -(dV1 + dV2) / H <= self.settings["tolerance"] * abs(J0)
        if converged:  # nothing was tried, nothing failed: mu stays
            expected = -(dV1 + dV2) / H
        elif k is not None:
            ev, best, a, tried = self._line_search(x0, U, X, k, K, J0)
            clock.add("rollout", ev.t_rollout)
            clock.add("cost", ev.t_cost)
            with clock("update"):
                costs = ev.cost.total
                traces = self.traces(ev)
                if costs[best] < J0:  # never accept a step that does not lower the cost
                    accepted, step, ev_best = True, a, best
                    new_U, new_X, J1 = ev.U[best].copy(), ev.X[best].copy(), float(costs[best])
                    terms = self.terms(ev, best)
                # Expected decrease of the summed cost, in the reported (mean) units.
                expected = -(a * dV1 + a * a * dV2) / H
                ratio = (J0 - float(costs[best])) / expected if expected > 0 else float("nan")
                self.update_mu(ratio, step, accepted)
        with clock("update"):
            # Feedback about the new nominal (zero when the backward pass failed).
            gains = K if K is not None else np.zeros((H, self.sim.nu, self.sim.ndx))
            self.policy = Policy(
                t0=t0, dt=self.sim.dt, ctrl=new_U, states=new_X, K=gains, ctrl_range=self.ctrl_range
            )
            self.iteration += 1
        stats = Stats(
            planner=self.name,
            iteration=self.iteration,
            cost=J1,
            nominal_cost=J0,
            improvement=J0 - J1,
            terms=terms,
            times=clock.times(),
            extra={
                "mu": self.mu,
                "step": step,
                "expected": expected,
                "ratio": ratio,
                "accepted": accepted,
                "backward_failures": failures,
                "rollouts": tried,
                "converged": converged,
            },
        )
        best_trace = None
        if traces is not None:
            best_trace = traces[ev_best] if ev_best is not None else self.traces(nom)[0]
        return Iteration(
            self.policy,
            stats,
            traces,
            best_trace,
            rollouts=None if ev is None else ev.X,
            best=ev_best,
        )
