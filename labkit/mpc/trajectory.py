"""Splines over the horizon and the policy a planner hands to the agent.

Sampling planners search over a few spline *knots* instead of every step's
control (MJPC: zero-order, linear or cubic Hermite, 3-16 knots). Every kind
is linear in the knots, so one interpolation matrix ``W (H, n)`` turns a
batch of knot sets ``(B, n, nu)`` into controls ``(B, H, nu)`` in one
``einsum``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from labkit.errors import InvalidInputError, UnknownNameError

SplineKind = Literal["zero", "linear", "cubic"]
SPLINES = ("zero", "linear", "cubic")


def interpolation_matrix(knot_times: np.ndarray, times: np.ndarray, kind: str) -> np.ndarray:
    """Weights ``W (len(times), len(knot_times))`` with ``u(times) = W @ knots``.

    Times outside the knot span hold the first or last knot.

    Parameters
    ----------
    knot_times
        Increasing knot times ``(n,)``.
    times
        Query times ``(m,)``.
    kind
        ``"zero"`` (hold the last knot at or before t), ``"linear"`` or
        ``"cubic"`` (Hermite with finite-difference slopes, as MJPC).
    """
    if kind not in SPLINES:
        raise UnknownNameError(f"unknown spline {kind!r}; valid splines are: {', '.join(SPLINES)}")
    tk = np.asarray(knot_times, dtype=float)
    n = tk.size
    t = np.clip(np.asarray(times, dtype=float), tk[0], tk[-1])
    W = np.zeros((t.size, n))
    if n == 1:
        W[:, 0] = 1.0
        return W
    rows = np.arange(t.size)
    # Small tolerance so a query exactly on a knot picks that knot under float noise.
    j = np.clip(np.searchsorted(tk, t + 1e-9 * (tk[-1] - tk[0]), side="right") - 1, 0, n - 1)
    if kind == "zero":
        W[rows, j] = 1.0
        return W
    j = np.minimum(j, n - 2)
    h = tk[j + 1] - tk[j]
    s = (t - tk[j]) / h
    if kind == "linear":
        W[rows, j] = 1.0 - s
        W[rows, j + 1] = s
        return W
    # Cubic Hermite: slopes m_j = (p_{j+1} - p_{j-1}) / (t_{j+1} - t_{j-1}), one-sided at ends.
    idx = np.arange(n)
    lo, hi = np.maximum(idx - 1, 0), np.minimum(idx + 1, n - 1)
    inv = 1.0 / (tk[hi] - tk[lo])
    Dm = np.zeros((n, n))
    Dm[idx, hi] = inv  # lo != hi for n >= 2: no index repeats within one assignment
    Dm[idx, lo] = -inv
    h00 = 2 * s**3 - 3 * s**2 + 1
    h10 = s**3 - 2 * s**2 + s
    h01 = -2 * s**3 + 3 * s**2
    h11 = s**3 - s**2
    W[rows, j] += h00
    W[rows, j + 1] += h01
    W += (h10 * h)[:, None] * Dm[j] + (h11 * h)[:, None] * Dm[j + 1]
    return W


def knot_times(t0: float, horizon: float, n: int) -> np.ndarray:
    """``n`` knots evenly spanning ``[t0, t0 + horizon]``."""
    if n < 1:
        raise InvalidInputError(f"a spline needs at least 1 knot, got {n}")
    return t0 + np.linspace(0.0, horizon, n) if n > 1 else np.array([t0])


@dataclass
class Policy:
    """A plan the agent can act on: nominal controls, optionally with feedback.

    Attributes
    ----------
    t0, dt
        Time of the plan's first step and step length.
    ctrl
        ``(H, nu)`` nominal controls at ``t0 + k dt``.
    states
        ``(H + 1, nstate)`` nominal states, or ``None``.
    K
        ``(H, nu, ndx)`` feedback gains (iLQG), or ``None``.
    knots, knot_times, spline
        The spline the sampling planners search over, for continuous-time
        evaluation (``None`` for step-wise plans).
    ctrl_range
        ``(nu, 2)`` bounds applied to every action, or ``None``.
    """

    t0: float
    dt: float
    ctrl: np.ndarray
    states: np.ndarray | None = None
    K: np.ndarray | None = None
    knots: np.ndarray | None = None
    knot_times: np.ndarray | None = None
    spline: str = "zero"
    ctrl_range: np.ndarray | None = None

    @property
    def horizon_steps(self) -> int:
        """Number of control steps H."""
        return int(self.ctrl.shape[0])

    def index(self, t: float) -> int:
        """Step index of time ``t`` (clipped into the plan)."""
        k = int(np.floor((t - self.t0) / self.dt + 1e-6))
        return min(max(k, 0), self.horizon_steps - 1)

    def controls_at(self, times: np.ndarray) -> np.ndarray:
        """Open-loop nominal controls ``(len(times), nu)``; holds the ends (warm start)."""
        times = np.atleast_1d(np.asarray(times, dtype=float))
        if self.knots is not None:
            return interpolation_matrix(self.knot_times, times, self.spline) @ self.knots
        k = np.floor((times - self.t0) / self.dt + 1e-6).astype(int)
        return self.ctrl[np.clip(k, 0, self.horizon_steps - 1)]

    def action(self, t: float, dx: np.ndarray | None = None) -> np.ndarray:
        """Control at time ``t``; ``dx`` is the state error for feedback policies."""
        if self.knots is not None:
            u = self.controls_at(np.array([t]))[0]
        else:
            k = self.index(t)
            u = self.ctrl[k].copy()
            if self.K is not None and dx is not None:
                u = u + self.K[k] @ dx
        if self.ctrl_range is not None:
            u = np.clip(u, self.ctrl_range[:, 0], self.ctrl_range[:, 1])
        return u
