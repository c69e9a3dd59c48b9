"""The QP layer of QP IK: assemble ``(H, c)`` from task rows, solve with DAQP.

.. math::

    \\min_{dq} \\tfrac12 dq^T H dq + c^T dq \\quad \\text{s.t.} \\quad G\\, dq \\le h,
    \\qquad H = \\sum_i A_i^T A_i + \\mu I, \\quad c = -\\sum_i A_i^T b_i

DAQP (the ``daqp`` package) is called directly, with no qpsolvers layer in
between; mink reaches DAQP and every other solver through ``qpsolvers``.
:func:`installed_solvers` lists the solvers qpsolvers finds, for the labs
and notebooks that call mink with a solver of the student's choice.
"""

from __future__ import annotations

from collections.abc import Sequence

import daqp
import numpy as np

from labkit.controllers.qp_tasks import Residual

#: Relative slack below which a row counts as active.
ACTIVE_TOL = 1e-7


def installed_solvers() -> list[str]:
    """Return the QP solvers qpsolvers can use on this machine, sorted."""
    import qpsolvers

    return sorted(qpsolvers.available_solvers)


def objective(residuals: Sequence[Residual], n: int, damping: float) -> tuple:
    """``H = Σ AᵢᵀAᵢ + (damping + Σ μᵢ) I`` and ``c = -Σ Aᵢᵀ bᵢ`` (mink's assembly)."""
    A = np.vstack([r.A for r in residuals])
    b = np.concatenate([r.b for r in residuals])
    H = A.T @ A
    H[np.diag_indices(n)] += damping + sum(r.damping for r in residuals)
    return H, -(b @ A)


def solve_qp(H: np.ndarray, c: np.ndarray, G: np.ndarray, h: np.ndarray) -> np.ndarray | None:
    """DAQP's minimiser ``dq``, or ``None`` when it finds no solution."""
    lower = np.full(len(h), -1e30)  # DAQP reads |bound| >= 1e30 as "none"
    sense = np.zeros(len(h), dtype=np.intc)
    x, _, flag, _ = daqp.solve(H, c, G, np.ascontiguousarray(h), lower, sense)
    return np.asarray(x, dtype=float) if flag > 0 else None


def bounds_from_rows(G: np.ndarray, h: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The box ``(lb, ub)`` that the one-variable rows imply, and a mask of the other rows.

    A row with a single non-zero ``g`` in column ``j`` bounds ``dq_j`` from
    above (``g > 0``) or below (``g < 0``); the tightest bound per side wins.
    """
    lb = np.full(G.shape[1], -np.inf)
    ub = np.full(G.shape[1], np.inf)
    general = np.count_nonzero(G, axis=1) != 1
    for i in np.flatnonzero(~general):
        j = int(np.flatnonzero(G[i])[0])
        bound = h[i] / G[i, j]
        if G[i, j] > 0:
            ub[j] = min(ub[j], bound)
        else:
            lb[j] = max(lb[j], bound)
    return lb, ub, general


def active_rows(G: np.ndarray, h: np.ndarray, dq: np.ndarray) -> np.ndarray:
    """Indices of the rows that hold with equality at ``dq`` (slack within tolerance)."""
    slack = h - G @ dq
    return np.flatnonzero(np.isfinite(h) & (slack <= ACTIVE_TOL * (1.0 + np.abs(h))))


def conflicting_bounds(G: np.ndarray, h: np.ndarray) -> list[tuple[int, float, float]]:
    """Variables whose bounds (:func:`bounds_from_rows`) contradict: ``(index, lb, ub)``."""
    lb, ub, _ = bounds_from_rows(G, h)
    return [(int(j), lb[j], ub[j]) for j in np.flatnonzero(lb > ub)]
