"""The chapter's analytic cart-pole (exercise 5) as :class:`~labkit.mpc.dynamics.Dynamics`.

State ``x = [p, theta, p_dot, theta_dot]`` with ``theta = 0`` hanging *down*
(the chapter's convention, opposite to the MuJoCo model's), control = force
on the cart, semi-implicit Euler with ``dt = 0.02``. labkit's iLQG plans on
it through the same interface as on MuJoCo, so exercise 5's from-scratch
solver can be checked against it.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from labkit.mpc.task import ResidualTerm, Task


class CartPoleAnalytic:
    """Cart-pole ``x' = f(x, u)`` (chapter parameters; vectorised over leading axes).

    Parameters
    ----------
    mc, mp, l, g
        Cart mass, pole mass, pole half-length, gravity.
    dt
        Time step.
    ctrl_range
        ``(1, 2)`` force bounds, or ``None`` (the chapter leaves force unbounded).
    """

    nx = 4
    nu = 1
    nq = 2

    def __init__(
        self,
        mc: float = 1.0,
        mp: float = 0.3,
        l: float = 0.5,
        g: float = 9.81,
        dt: float = 0.02,
        ctrl_range: ArrayLike | None = None,
        eps: float = 1e-5,
    ):
        self.mc, self.mp, self.l, self.g, self.dt = mc, mp, l, g, dt
        self.ctrl_range = None if ctrl_range is None else np.asarray(ctrl_range, float)
        self.eps = eps

    def step(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Next state ``(..., 4)`` for states ``(..., 4)`` and forces ``(..., 1)``."""
        x = np.asarray(x, dtype=float)
        u = np.asarray(u, dtype=float)
        p, th, pd, thd = x[..., 0], x[..., 1], x[..., 2], x[..., 3]
        s, c = np.sin(th), np.cos(th)
        total = self.mc + self.mp
        temp = (u[..., 0] + self.mp * self.l * thd**2 * s) / total
        thdd = (self.g * s - c * temp) / (self.l * (4.0 / 3.0 - self.mp * c**2 / total))
        pdd = temp - self.mp * self.l * thdd * c / total
        pd1 = pd + self.dt * pdd  # semi-implicit Euler: velocities first
        thd1 = thd + self.dt * thdd
        return np.stack([p + self.dt * pd1, th + self.dt * thd1, pd1, thd1], axis=-1)

    def derivatives(self, x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Central-difference ``A (4, 4)``, ``B (4, 1)`` (one vectorised call)."""
        e = self.eps
        pts = np.concatenate([np.eye(4) * e, -np.eye(4) * e, np.zeros((2, 4))])
        xs = x[None] + pts
        us = np.repeat(np.asarray(u, float).reshape(1, 1), 10, axis=0)
        us[8, 0] += e
        us[9, 0] -= e
        f = self.step(xs, us)
        A = ((f[:4] - f[4:8]) / (2 * e)).T
        B = ((f[8] - f[9]) / (2 * e))[:, None]
        return A, B


def cartpole_task(
    Q: ArrayLike = (1.0, 10.0, 0.1, 0.1),
    R: float = 0.01,
    Qf_scale: float = 10.0,
    horizon: float = 2.0,
) -> Task:
    """Exercise 5's quadratic cost as a labkit task (goal: theta = pi, the rest 0).

    ``0.5 (x - x*)^T Q (x - x*) + 0.5 R u^2`` per step and ``0.5 (x - x*)^T Qf (x - x*)``
    at the end, ``Qf = Qf_scale * Q``; labkit reports the mean over the horizon,
    so the chapter's summed cost is ``H * cost``.
    """
    goal = np.array([0.0, np.pi, 0.0, 0.0])
    sq = np.sqrt(np.asarray(Q, dtype=float))

    def err(s, p):
        x = np.concatenate([s.qpos, s.qvel], axis=-1)
        return (x - goal) * sq

    return Task(
        name="cartpole-analytic",
        model=None,
        terms=[
            ResidualTerm("state", err, "quadratic", 1.0, dim=4),
            ResidualTerm(
                "control", lambda s, p: s.ctrl[..., 0], "quadratic", float(R), uses_ctrl=True
            ),
        ],
        terminal=[ResidualTerm("final", err, "quadratic", float(Qf_scale), dim=4)],
        horizon=horizon,
        doc="exercise 5: analytic cart-pole swing-up (theta = 0 down)",
    )
