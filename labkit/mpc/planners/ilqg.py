"""iLQG (iLQR with box-limited controls), as in MJPC and the chapter's S2.8.

One iteration:

1. roll out the nominal controls (warm-started by shifting the last plan);
2. ``A, B`` (and sensor Jacobians ``C, D``) with ``mjd_transitionFD`` along it;
3. Gauss-Newton cost derivatives (:mod:`labkit.mpc.derivatives`);
4. backward pass: ``Qxx, Qux, Quu`` and ``k, K``, with ``Quu + mu I``
   (``mu`` doubles and the pass restarts when ``Quu + mu I`` is not positive
   definite); controls at their bounds are clamped (one active-set pass);
5. parallel line search: the LQ solution's closed-loop direction
   ``du_t = k_t + K_t z_t`` (``z`` the linearised state deviation) is tried at
   log-spaced step sizes in one batched rollout; the best wins *only if it
   lowers the cost*;
6. ``mu`` update from the actual/expected decrease ratio ``z`` and step ``s``
   (MJPC: increase when ``z < 0.1`` or ``s < 0.06``, decrease when ``z > 0.5``
   or ``s > 0.3``).

The policy is ``u = u_nom + K (x - x_nom)`` (``alpha k`` is already folded into
the new nominal controls).
"""

from __future__ import annotations

import time
from typing import Any, ClassVar

import numpy as np

from labkit.checks import finite_array
from labkit.errors import InvalidInputError
from labkit.mpc.derivatives import cost_derivatives, uses_sensors
from labkit.mpc.planners.base import Iteration, Planner, Stats
from labkit.mpc.trajectory import Policy


class BackwardPassFailure(Exception):
    """``Quu + mu I`` was not positive definite at some step."""


def backward_pass(A, B, d, mu, U, ctrl_range):
    """Riccati recursion for the feedforward ``k (H, nu)`` and feedback ``K (H, nu, ndx)``.

    Parameters
    ----------
    A, B
        Dynamics Jacobians ``(H, ndx, ndx)``, ``(H, ndx, nu)``.
    d
        :class:`~labkit.mpc.derivatives.CostDerivatives` of the summed cost.
    mu
        Control regularisation added to ``Quu``.
    U
        Nominal controls ``(H, nu)`` (for the box constraints).
    ctrl_range
        ``(nu, 2)`` bounds or ``None``.

    Returns
    -------
    k, K, dV1, dV2
        Gains and the expected-decrease coefficients: a step ``alpha`` is
        predicted to change the cost by ``alpha dV1 + alpha^2 dV2``.

    Raises
    ------
    BackwardPassFailure
        When ``Quu + mu I`` is not positive definite.
    """
    H, ndx, nu = B.shape
    k = np.zeros((H, nu))
    K = np.zeros((H, nu, ndx))
    AT = np.ascontiguousarray(np.swapaxes(A, 1, 2))
    BT = np.ascontiguousarray(np.swapaxes(B, 1, 2))
    Vx = d.fx.copy()
    Vxx = d.fxx.copy()
    dV1 = dV2 = 0.0
    eye = np.eye(nu)
    lo = hi = None
    if ctrl_range is not None:
        lo, hi = ctrl_range[:, 0], ctrl_range[:, 1]
    scalar = nu == 1
    rhs = np.empty((nu, 1 + ndx))
    for t in range(H - 1, -1, -1):
        At, BTt = A[t], BT[t]
        Qx = d.lx[t] + AT[t] @ Vx
        Qu = d.lu[t] + BTt @ Vx
        VA = Vxx @ At
        Qxx = d.lxx[t] + AT[t] @ VA
        Qux = d.lux[t] + BTt @ VA
        Quu = d.luu[t] + BTt @ (Vxx @ B[t])
        if scalar:  # one control: plain division, no factorisation
            q = float(Quu[0, 0]) + mu
            if not q > 0:
                raise BackwardPassFailure(t)
            kt = Qu * (-1.0 / q)
            Kt = Qux * (-1.0 / q)
            if lo is not None:
                u_new = float(U[t, 0] + kt[0])
                if u_new <= lo[0] or u_new >= hi[0]:
                    kt = np.array([min(max(u_new, lo[0]), hi[0]) - U[t, 0]])
                    Kt = np.zeros((1, ndx))
        else:
            Quu_reg = Quu + mu * eye
            try:
                np.linalg.cholesky(Quu_reg)  # the positive-definiteness test
            except np.linalg.LinAlgError:
                raise BackwardPassFailure(t) from None
            rhs[:, 0] = Qu
            rhs[:, 1:] = Qux
            sol = np.linalg.solve(Quu_reg, rhs)
            kt, Kt = -sol[:, 0], -sol[:, 1:]
            if lo is not None:
                u_new = U[t] + kt
                clamped = (u_new <= lo) | (u_new >= hi)
                if clamped.any():
                    # One active-set pass of a box QP: fix the clamped controls at their
                    # bounds, re-solve for the free ones; clamped rows get no feedback.
                    kt = np.clip(u_new, lo, hi) - U[t]
                    free = ~clamped
                    Kt = np.zeros((nu, ndx))
                    if free.any():
                        Qff = Quu_reg[np.ix_(free, free)]
                        rhs_k = Qu[free] + Quu_reg[np.ix_(free, clamped)] @ kt[clamped]
                        kt[free] = -np.linalg.solve(Qff, rhs_k)
                        Kt[free] = -np.linalg.solve(Qff, Qux[free])
        k[t], K[t] = kt, Kt
        # Value update with the unregularised Quu (Tassa et al. 2012, eq. 11).
        KtT = Kt.T
        Quu_k = Quu @ kt
        Vx = Qx + KtT @ (Quu_k + Qu) + Qux.T @ kt
        Vxx = Qxx + KtT @ (Quu @ Kt + Qux) + Qux.T @ Kt
        Vxx = 0.5 * (Vxx + Vxx.T)
        dV1 += float(kt @ Qu)
        dV2 += 0.5 * float(kt @ Quu_k)
    return k, K, dV1, dV2


class ILQG(Planner):
    """iLQG with MJPC's regularisation schedule and a parallel line search.

    Settings
    --------
    horizon
        Seconds.
    mu_init, mu_factor, mu_min, mu_max
        Regularisation ``Quu + mu I``: start, factor, bounds (1, 2, 1e-6, 1e6).
    line_search_points, step_min
        Log-spaced step sizes in ``[step_min, 1]`` (10, 1e-3).
    max_backward_tries
        Backward-pass restarts with a larger ``mu`` before giving up.
    init_noise
        Std (fraction of half the control range) of seeded noise on the very
        first nominal. Derivatives vanish at symmetric equilibria such as the
        hanging cart-pole with u = 0, where a local method cannot move; a
        tiny perturbation breaks the symmetry. 0 disables it.
    """

    name = "ilqg"
    defaults: ClassVar[dict[str, Any]] = {
        "mu_init": 1.0,
        "mu_factor": 2.0,
        "mu_min": 1e-6,
        "mu_max": 1e6,
        "line_search_points": 10,
        "step_min": 1e-3,
        "max_backward_tries": 20,
        "init_noise": 0.01,
    }

    def __init__(self, task, **kwargs: Any):
        super().__init__(task, **kwargs)
        self.mu = float(self.settings["mu_init"])

    def _validate(self, key, value):
        if key == "init_noise":
            v = float(finite_array(key, value))
            if v < 0:
                raise InvalidInputError(f"init_noise must be >= 0, got {v}")
            return v
        if key in ("mu_init", "mu_factor", "mu_min", "mu_max", "step_min"):
            v = float(finite_array(key, value))
            if v <= 0 or (key == "mu_factor" and v <= 1) or (key == "step_min" and v > 1):
                raise InvalidInputError(f"{key} out of range: {v}")
            return v
        if key in ("line_search_points", "max_backward_tries"):
            v = int(value)
            if v < 1 or v != value:
                raise InvalidInputError(f"{key} must be an integer >= 1, got {value!r}")
            return v
        return super()._validate(key, value)

    def _uses_sensors(self) -> bool:
        # Sensor Jacobians cost extra; compute them only for tasks whose terms read sensors.
        if getattr(self, "_sensor_flag", None) is None:
            self._sensor_flag = uses_sensors(self.task, self.sim)
        return self._sensor_flag

    def reset(self):
        """Forget the plan and reset ``mu``."""
        super().reset()
        self.mu = float(self.settings["mu_init"])

    def steps_sizes(self) -> np.ndarray:
        """The line search's step sizes, largest first."""
        n = self.settings["line_search_points"]
        return np.logspace(0.0, np.log10(self.settings["step_min"]), n) if n > 1 else np.ones(1)

    def _increase(self) -> None:
        s = self.settings
        self.mu = min(max(self.mu * s["mu_factor"], s["mu_min"]), s["mu_max"])

    def _decrease(self) -> None:
        s = self.settings
        self.mu = max(self.mu / s["mu_factor"], s["mu_min"])

    def iterate(self, x0: np.ndarray, t0: float | None = None) -> Iteration:
        """One iLQG iteration from state ``x0``."""
        t_start = time.perf_counter()
        x0 = self.check_state(x0)
        t0 = self.start_time(x0, t0)
        if hasattr(self.sim, "t0"):
            self.sim.t0 = t0
        H, dt = self.steps, self.sim.dt
        cold = self.policy is None
        U = self.nominal(t0)
        if cold and self.settings["init_noise"] > 0:
            r = self.ctrl_range
            half = (
                np.ones(self.sim.nu)
                if r is None
                else np.where(np.isfinite(r[:, 1] - r[:, 0]), 0.5 * (r[:, 1] - r[:, 0]), 1.0)
            )
            noise = self.rng.standard_normal(U.shape) * self.settings["init_noise"] * half
            U = self.clamp(U + noise)
        nom = self.evaluate(x0, U[None])
        J0 = float(nom.cost.total[0])
        X, S = nom.X[0], nom.S[0]
        t_roll = nom.t_rollout
        t_cost = nom.t_cost

        t = time.perf_counter()
        use_sensors = self._uses_sensors()
        A, B, C, D = self.sim.derivatives(X, U, sensors=use_sensors)
        t_deriv = time.perf_counter() - t
        t = time.perf_counter()
        d = cost_derivatives(self.task, self.sim, X, U, S, C, D)
        t_cost += time.perf_counter() - t

        t = time.perf_counter()
        failures = 0
        while True:
            try:
                k, K, dV1, dV2 = backward_pass(A, B, d, self.mu, U, self.ctrl_range)
                break
            except BackwardPassFailure:
                failures += 1
                if (
                    self.mu >= self.settings["mu_max"]
                    or failures >= self.settings["max_backward_tries"]
                ):
                    k = K = None
                    break
                self._increase()
        t_back = time.perf_counter() - t

        t = time.perf_counter()
        accepted, step, expected, ratio = False, 0.0, 0.0, float("nan")
        new_U, new_X, J1, terms, ev_best, traces = U, X, J0, self.terms(nom, 0), None, None
        if k is not None:
            # Closed-loop direction under the linearised dynamics: du = k + K z.
            z = np.zeros(self.sim.ndx)
            dU = np.empty_like(U)
            for i in range(H):
                dU[i] = k[i] + K[i] @ z
                z = A[i] @ z + B[i] @ dU[i]
            alphas = self.steps_sizes()
            cand = self.clamp(U[None] + alphas[:, None, None] * dU[None])
            t_update = time.perf_counter() - t
            ev = self.evaluate(x0, cand)
            t_roll += ev.t_rollout
            t_cost += ev.t_cost
            t = time.perf_counter()
            costs = ev.cost.total
            best = int(np.argmin(costs))
            traces = self.traces(ev)
            if costs[best] < J0:  # never accept a step that does not lower the cost
                accepted = True
                step = float(alphas[best])
                new_U, new_X, J1 = ev.U[best].copy(), ev.X[best].copy(), float(costs[best])
                terms = self.terms(ev, best)
                ev_best = best
            # Expected decrease of the summed cost, in the reported (mean) units.
            a = alphas[best]
            expected = -(a * dV1 + a * a * dV2) / H
            ratio = (J0 - float(costs[best])) / expected if expected > 0 else float("nan")
            if not accepted or ratio < 0.1 or step < 0.06:
                self._increase()
            elif ratio > 0.5 or step > 0.3:
                self._decrease()
        else:
            t_update = 0.0
        # Feedback about the new nominal (zero when the backward pass failed).
        gains = K if K is not None else np.zeros((H, self.sim.nu, self.sim.ndx))
        self.policy = Policy(
            t0=t0, dt=dt, ctrl=new_U, states=new_X, K=gains, ctrl_range=self.ctrl_range
        )
        self.iteration += 1
        t_update += time.perf_counter() - t
        t_end = time.perf_counter()
        stats = Stats(
            planner=self.name,
            iteration=self.iteration,
            cost=J1,
            nominal_cost=J0,
            improvement=J0 - J1,
            terms=terms,
            times={
                "rollout": t_roll,
                "derivatives": t_deriv,
                "backward": t_back,
                "cost": t_cost,
                "update": t_update,
                "total": t_end - t_start,
            },
            extra={
                "mu": self.mu,
                "step": step,
                "expected": expected,
                "ratio": ratio,
                "accepted": accepted,
                "backward_failures": failures,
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
            rollouts=None if k is None else ev.X,
            best=ev_best,
        )
