"""Sampling planners over spline knots: predictive sampling, MPPI and CEM.

All three perturb the knots of a control spline with Gaussian noise whose
standard deviation is ``exploration * 0.5 * (ctrl_max - ctrl_min)`` (MJPC),
roll every candidate out in one batched ``mujoco.rollout`` call and differ
only in how they turn the candidates' costs into the next nominal:

* **predictive sampling** (MJPC's "Sampling"): greedy, the best of N
  candidates, the unperturbed nominal included, so the chosen cost is never
  above the nominal's;
* **MPPI**: the exponentially weighted mean ``w_i ~ exp(-(S_i - S_min) / lambda)``;
  as ``lambda -> 0`` the weights collapse onto the best sample (greedy);
* **CEM**: the mean of the elite set (``max(N/10, 2)`` best) with its own,
  shrinking standard deviation (floored at ``std_min``).
"""

from __future__ import annotations

import time
from typing import Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike

from labkit.mpc.planners.base import Evaluated, Iteration, Planner, Stats
from labkit.mpc.planners.tunable import Setting
from labkit.mpc.task import Task
from labkit.mpc.trajectory import SPLINES, Policy, interpolation_matrix, knot_times


class SplinePlanner(Planner):
    """Shared machinery of the sampling planners (one batched rollout per iteration)."""

    declared: ClassVar[tuple[Setting, ...]] = (
        *Planner.declared,
        Setting("n_samples", 10, "rollouts per iteration", 4, 1024, integer=True, minimum=1),
        Setting(
            "exploration",
            0.1,
            "sampling noise std, fraction of half the ctrl range",
            0.01,
            1.0,
            log=True,
        ),
        Setting("knots", 8, "spline knots over the horizon", 2, 16, integer=True, minimum=1),
        Setting("spline", "cubic", "interpolation between the knots", choices=SPLINES),
    )

    def __init__(self, task: Task, **kwargs: Any):
        super().__init__(task, **kwargs)
        self._W: dict[tuple[int, int, str], np.ndarray] = {}

    # ---- spline helpers ------------------------------------------------------------
    def _layout(self, t0: float) -> tuple[np.ndarray, np.ndarray]:
        """Knot times and the (cached) interpolation matrix for this horizon."""
        H, n, kind = self.steps, min(self.settings["knots"], self.steps), self.settings["spline"]
        dt = self.sim.dt
        kt = knot_times(t0, (H - 1) * dt, n)
        key = (H, n, kind)
        if key not in self._W:  # relative layout is the same every iteration
            self._W[key] = interpolation_matrix(kt - t0, dt * np.arange(H), kind)
        return kt, self._W[key]

    def noise_scale(self) -> np.ndarray:
        """Per-actuator noise std: ``exploration * 0.5 * range`` (range 2 if unbounded)."""
        r = self.ctrl_range
        width = np.full(self.sim.nu, 2.0) if r is None else r[:, 1] - r[:, 0]
        width = np.where(np.isfinite(width), width, 2.0)
        return self.settings["exploration"] * 0.5 * width

    def sample_noise(self, n: int, shape: tuple[int, int]) -> np.ndarray:
        """Standard-normal noise ``(n, knots, nu)``; subclasses may correlate it in time."""
        return self.rng.standard_normal((n,) + shape)

    def candidates(self, mean: np.ndarray, std: np.ndarray) -> np.ndarray:
        """``(N, knots, nu)``: the unperturbed mean first, then noisy copies, clamped."""
        N = self.settings["n_samples"]
        K = np.empty((N,) + mean.shape)
        K[0] = mean
        if N > 1:
            K[1:] = mean + std * self.sample_noise(N - 1, mean.shape)
        return self.clamp(K)

    def select(self, K: np.ndarray, ev: Evaluated) -> tuple[np.ndarray, int, dict[str, Any]]:
        """Turn candidates into the new nominal knots; return (knots, best index, extra)."""
        raise NotImplementedError

    # ---- one iteration ----------------------------------------------------------------
    def iterate(self, x0: np.ndarray, t0: float | None = None) -> Iteration:
        """Sample around the nominal, roll out all candidates at once, update."""
        t_start = time.perf_counter()
        x0 = self.check_state(x0)
        t0 = self.start_time(x0, t0)
        kt, W = self._layout(t0)
        mean = self.nominal(t0, kt)
        std = self.current_std(mean)
        K = self.candidates(mean, std)
        U = self.clamp(np.einsum("hn,bnu->bhu", W, K))
        t_sample = time.perf_counter() - t_start
        ev = self.evaluate(x0, U)
        t_up = time.perf_counter()
        knots, best, extra = self.select(K, ev)
        ctrl = self.clamp(W @ knots)
        self.policy = Policy(
            t0=t0,
            dt=self.sim.dt,
            ctrl=ctrl,
            states=ev.X[best].copy(),
            knots=knots,
            knot_times=kt,
            spline=self.settings["spline"],
            ctrl_range=self.ctrl_range,
        )
        self.iteration += 1
        totals = ev.cost.total
        traces = self.traces(ev)
        t_end = time.perf_counter()
        stats = Stats(
            planner=self.name,
            iteration=self.iteration,
            cost=float(totals[best]),
            nominal_cost=float(totals[0]),
            improvement=float(totals[0] - totals[best]),
            terms=self.terms(ev, best),
            times={
                "rollout": ev.t_rollout,
                "cost": ev.t_cost,
                "update": t_sample + (t_end - t_up),
                "derivatives": 0.0,
                "backward": 0.0,
                "total": t_end - t_start,
            },
            extra={"best": int(best), "n_samples": int(K.shape[0]), **extra},
        )
        return Iteration(
            self.policy,
            stats,
            traces,
            None if traces is None else traces[best].copy(),
            rollouts=ev.X,
            best=best,
        )

    def current_std(self, mean: np.ndarray) -> np.ndarray:
        """Noise std per knot and actuator for this iteration."""
        return np.broadcast_to(self.noise_scale(), mean.shape)


class PredictiveSampling(SplinePlanner):
    """MJPC's predictive sampling: keep the best of N candidates (greedy).

    Settings: ``n_samples`` (N, nominal included), ``exploration`` (noise
    std as a fraction of half the control range), ``spline``
    (``zero``/``linear``/``cubic``), ``knots``, ``horizon`` (s).
    """

    name = "sampling"

    def select(self, K: np.ndarray, ev: Evaluated):
        """Greedy: the lowest cost wins; ties keep the nominal (index 0)."""
        best = int(np.argmin(ev.cost.total))
        return K[best].copy(), best, {}


class MPPI(SplinePlanner):
    """Model-predictive path integral control on spline knots.

    Extra settings: ``temperature`` (lambda; 0 gives greedy selection) and
    ``noise_correlation`` (beta in [0, 1): AR(1) correlation of the noise
    between neighbouring knots, for smoother samples).
    """

    name = "mppi"
    declared: ClassVar[tuple[Setting, ...]] = (
        *SplinePlanner.declared,
        Setting(
            "temperature",
            0.1,
            "MPPI's lambda: small = greedy, large = average",
            1e-3,
            10.0,
            log=True,
        ),
        Setting(
            "noise_correlation",
            0.0,
            "AR(1) correlation of the noise between neighbouring knots",
            maximum=1.0,
            open_max=True,
        ),
    )

    def sample_noise(self, n: int, shape: tuple[int, ...]):
        """White noise, or AR(1) noise along the knots when ``noise_correlation`` > 0."""
        eps = self.rng.standard_normal((n,) + shape)
        beta = self.settings["noise_correlation"]
        if beta > 0:
            c = np.sqrt(1.0 - beta * beta)  # keeps each knot's variance at 1
            for j in range(1, shape[0]):
                eps[:, j] = beta * eps[:, j - 1] + c * eps[:, j]
        return eps

    def weights(self, costs: np.ndarray) -> np.ndarray:
        """Softmax of ``-cost / lambda``, shifted by the minimum for stability."""
        lam = self.settings["temperature"]
        finite = np.isfinite(costs)
        w = np.zeros_like(costs)
        if not finite.any():
            w[0] = 1.0
            return w
        best = int(np.argmin(costs))
        if lam == 0:
            w[best] = 1.0
            return w
        z = -(costs[finite] - costs[best]) / lam
        w[finite] = np.exp(z)
        return w / w.sum()

    def select(self, K: np.ndarray, ev: Evaluated):
        """Exponentially weighted mean of the candidates."""
        w = self.weights(ev.cost.total)
        knots = self.clamp(np.einsum("b,bnu->nu", w, K))
        best = int(np.argmin(ev.cost.total))
        ess = 1.0 / float(np.sum(w * w))
        return (
            knots,
            best,
            {
                "temperature": self.settings["temperature"],
                "ess": ess,
                "weighted_cost": float(
                    np.sum(w * np.where(np.isfinite(ev.cost.total), ev.cost.total, 0.0))
                ),
            },
        )


class CrossEntropy(SplinePlanner):
    """Cross-entropy method: refit mean and std to the elite set each iteration.

    Extra settings: ``n_elite`` (``None``: ``max(N // 10, 2)``) and ``std_min``
    (floor of the std as a fraction of half the control range, like
    ``exploration``).
    """

    name = "cem"
    declared: ClassVar[tuple[Setting, ...]] = (
        *(
            s.but(default=0.3, doc=s.doc + " (restarts the adapted std)", resets=("std",))
            if s.name == "exploration"
            else s
            for s in SplinePlanner.declared
        ),
        Setting(
            "n_elite",
            None,
            "elite set size (None: max(N // 10, 2))",
            integer=True,
            minimum=1,
            optional=True,
        ),
        Setting("std_min", 0.01, "floor of the std, fraction of half the ctrl range"),
    )

    def __init__(self, task: Task, **kwargs: Any):
        super().__init__(task, **kwargs)
        self.std: np.ndarray | None = None

    def reset(self):
        """Forget the plan and the adapted std."""
        super().reset()
        self.std = None

    def elite_count(self) -> int:
        """Size of the elite set."""
        N = self.settings["n_samples"]
        n = self.settings["n_elite"]
        return min(N, max(N // 10, 2) if n is None else n)

    def current_std(self, mean: ArrayLike):
        """The adapted std (reset to ``exploration`` on a new layout)."""
        if self.std is None or self.std.shape != mean.shape:
            self.std = np.broadcast_to(self.noise_scale(), mean.shape).copy()
        return self.std

    def select(self, K: np.ndarray, ev: Evaluated):
        """Mean of the elite; std = elite std, floored."""
        costs = ev.cost.total
        order = np.argsort(costs, kind="stable")
        elite = K[order[: self.elite_count()]]
        scale = self.noise_scale() / max(self.settings["exploration"], 1e-12)
        floor = self.settings["std_min"] * scale
        self.std = np.maximum(elite.std(axis=0), floor)
        return (
            self.clamp(elite.mean(axis=0)),
            int(order[0]),
            {
                "std_mean": float(self.std.mean()),
                "n_elite": int(elite.shape[0]),
            },
        )
