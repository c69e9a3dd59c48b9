"""The QP layer of QP IK: assemble ``(H, c)`` from task rows, solve with DAQP or qpsolvers.

.. math::

    \\min_{dq} \\tfrac12 dq^T H dq + c^T dq \\quad \\text{s.t.} \\quad G\\, dq \\le h,
    \\qquad H = \\sum_i A_i^T A_i + \\mu I, \\quad c = -\\sum_i A_i^T b_i

``"daqp"`` is called directly (the ``daqp`` package, no qpsolvers layer in
between); any other name goes through ``qpsolvers.solve_qp``, the path mink
takes for every solver.
"""

from __future__ import annotations

from collections.abc import Sequence

import daqp
import numpy as np

from labkit.controllers.qp_tasks import Residual
from labkit.errors import UnknownNameError

#: Relative slack below which a row counts as active.
ACTIVE_TOL = 1e-7


def installed_solvers() -> list[str]:
    """Return the QP solvers qpsolvers can use on this machine, sorted."""
    import qpsolvers

    return sorted(qpsolvers.available_solvers)


def check_solver(name: str) -> str:
    """``name`` if it is an installed QP solver, else :class:`UnknownNameError`."""
    solvers = installed_solvers()
    if name not in solvers:
        raise UnknownNameError(
            f"QP solver {name!r} is not installed; installed solvers: {', '.join(solvers)} "
            f"(install more with `pip install labkit[solvers]`)"
        )
    return name


def objective(residuals: Sequence[Residual], n: int, damping: float) -> tuple:
    """``H = Σ AᵢᵀAᵢ + (damping + Σ μᵢ) I`` and ``c = -Σ Aᵢᵀ bᵢ`` (mink's assembly)."""
    A = np.vstack([r.A for r in residuals])
    b = np.concatenate([r.b for r in residuals])
    H = A.T @ A
    H[np.diag_indices(n)] += damping + sum(r.damping for r in residuals)
    return H, -(b @ A)


def solve_qp(H, c, G, h, solver: str) -> np.ndarray | None:
    """The minimiser ``dq``, or ``None`` when the solver finds no solution.

    DAQP gets the rows as they are. For qpsolvers back ends the one-variable
    rows become the box ``lb <= dq <= ub`` that those solvers handle natively
    (interior-point methods converge more tightly on a box than on parallel
    rows); the feasible set is the same.
    """
    if solver == "daqp":
        lower = np.full(len(h), -1e30)  # DAQP reads |bound| >= 1e30 as "none"
        sense = np.zeros(len(h), dtype=np.intc)
        x, _, flag, _ = daqp.solve(H, c, G, np.ascontiguousarray(h), lower, sense)
        return np.asarray(x, dtype=float) if flag > 0 else None
    import qpsolvers

    lb, ub, general = bounds_from_rows(G, h)
    rows = bool(general.any())
    x = qpsolvers.solve_qp(
        H,
        c,
        G[general] if rows else None,
        h[general] if rows else None,
        lb=lb,
        ub=ub,
        solver=solver,
    )
    return None if x is None else np.asarray(x, dtype=float)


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
