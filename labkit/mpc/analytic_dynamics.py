"""Analytic dynamics: the :class:`Dynamics` protocol and its simulator adapter.

Any object with ``nx, nu, dt, nq, ctrl_range``, ``step(x, u)`` and
``derivatives(x, u)`` (such as the chapter's analytic cart-pole of exercise
5, :mod:`labkit.mpc.analytic`) can be planned with through
:class:`AnalyticSimulator`; it offers the same operations as
:class:`labkit.mpc.dynamics.MujocoSimulator`.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import mujoco
import numpy as np
from numpy.typing import ArrayLike

from labkit.errors import InvalidInputError
from labkit.mpc.task import States


@runtime_checkable
class Dynamics(Protocol):
    """Discrete-time dynamics ``x' = step(x, u)`` that iLQG can plan with.

    Attributes
    ----------
    nx, nu
        State and control dimensions.
    dt
        Time step in seconds.
    nq
        How many leading state entries are positions (the rest are velocities);
        tasks see them as ``States.qpos`` and ``States.qvel``.
    ctrl_range
        ``(nu, 2)`` control bounds, or ``None`` for unbounded controls.
    """

    nx: int
    nu: int
    dt: float
    nq: int
    ctrl_range: np.ndarray | None

    def step(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Next state; ``x (..., nx)``, ``u (..., nu)`` -> ``(..., nx)``."""
        ...

    def derivatives(self, x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Jacobians ``A = dstep/dx (nx, nx)`` and ``B = dstep/du (nx, nu)`` at one point."""
        ...


def check_ctrl_range(ctrl_range: np.ndarray | None) -> np.ndarray | None:
    """Validate control bounds; planners start from u = 0, so 0 must be inside."""
    if ctrl_range is None:
        return None
    r = np.asarray(ctrl_range, dtype=float)
    if r.ndim != 2 or r.shape[1] != 2 or np.any(np.isnan(r)) or np.any(r[:, 0] > r[:, 1]):
        raise InvalidInputError(f"control range must be (nu, 2) with low <= high, got {r}")
    if np.any(r[:, 0] > 0) or np.any(r[:, 1] < 0):
        raise InvalidInputError(
            f"control range {r.tolist()} excludes u = 0, where every planner starts; "
            "shift the actuator (e.g. use a bias) so that 0 is an admissible control"
        )
    return r


class AnalyticSimulator:
    """Adapt a :class:`Dynamics` object to the simulator interface.

    The state is the dynamics' own vector (``nstate = ndx = nx``); rollouts
    loop over time but are vectorised over the batch.
    """

    def __init__(self, dynamics: Dynamics):
        if not isinstance(dynamics, Dynamics):
            raise InvalidInputError(
                "dynamics must provide nx, nu, dt, nq, ctrl_range, step(x, u) and "
                "derivatives(x, u) (see labkit.mpc.dynamics.Dynamics)"
            )
        self.dyn = dynamics
        self.nstate = self.ndx = self.nx = int(dynamics.nx)
        self.nu = int(dynamics.nu)
        self.nq = int(dynamics.nq)
        self.nv = self.nx - self.nq
        self.nqt = self.nq
        self.na = 0
        self.ns = 0
        self.dt = float(dynamics.dt)
        self.ctrl_range = check_ctrl_range(dynamics.ctrl_range)
        self.t0 = 0.0
        self.nthread = 1

    def rollout(self, x0: np.ndarray, U: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Batched open-loop rollout: ``X (B, H+1, nx)``, empty sensors."""
        B, H = U.shape[:2]
        X = np.empty((B, H + 1, self.nx))
        X[:, 0] = x0
        for t in range(H):
            X[:, t + 1] = self.dyn.step(X[:, t], U[:, t])
        return X, np.empty((B, H, 0))

    def rollout_feedback(
        self, x0: np.ndarray, U: np.ndarray, X_ref: np.ndarray, K: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Closed-loop rollouts (see :meth:`MujocoSimulator.rollout_feedback`)."""
        B, H = U.shape[:2]
        X = np.empty((B, H + 1, self.nx))
        Ua = np.empty((B, H, self.nu))
        X[:, 0] = x0
        r = self.ctrl_range
        for t in range(H):
            u = U[:, t] + (X[:, t] - X_ref[t]) @ K[t].T
            if r is not None:
                u = np.clip(u, r[:, 0], r[:, 1])
            Ua[:, t] = u
            X[:, t + 1] = self.dyn.step(X[:, t], u)
        return X, np.empty((B, H, 0)), Ua

    def states(self, X: np.ndarray, U: np.ndarray, S: np.ndarray) -> tuple[States, States]:
        """Positions are the first ``nq`` entries, velocities the rest."""
        H = U.shape[-2]
        run, last = X[..., :H, :], X[..., H, :]
        t = self.t0 + self.dt * np.arange(H)

        def make(x, u, time):
            return States(
                time=np.broadcast_to(time, x.shape[:-1]),
                qpos=x[..., : self.nq],
                qvel=x[..., self.nq :],
                act=x[..., :0],
                ctrl=u,
                sensor=x[..., :0],
            )

        return make(run, U, t), make(last, np.zeros(last.shape[:-1] + (self.nu,)), t[-1])

    def derivatives(self, X: np.ndarray, U: np.ndarray, sensors: bool = False):
        """Stack the dynamics' own ``A, B`` along the plan."""
        H = U.shape[0]
        A = np.empty((H, self.nx, self.nx))
        Bm = np.empty((H, self.nx, self.nu))
        for t in range(H):
            A[t], Bm[t] = self.dyn.derivatives(X[t], U[t])
        return A, Bm, None, None

    def difference(self, x: np.ndarray, x_ref: np.ndarray) -> np.ndarray:
        """Plain vector difference."""
        return x - x_ref

    def perturb_qpos(self, qpos: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """Positions are Euclidean."""
        return qpos + dq

    def state_of(
        self, model: mujoco.MjModel, data: mujoco.MjData
    ):  # pragma: no cover - analytic has no MjData
        raise InvalidInputError("analytic dynamics have no MjData; pass the state vector")

    def set_mocap(self, pos: ArrayLike, quat: ArrayLike) -> None:
        """Analytic dynamics have no mocap bodies."""

    def close(self) -> None:
        """Nothing to stop."""
