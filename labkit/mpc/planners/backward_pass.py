"""iLQG's backward pass: the Riccati recursion with ``Quu + mu I`` and box-clamped controls.

This is the part of S2.8 a student reads beside the chapter's equations
(``Qxx, Qux, Quu, k, K, Vx, Vxx``); MJPC's counterpart is
``iLQGBackwardPass::RiccatiStep`` in ``mjpc/planners/ilqg/backward_pass.cc``.
:class:`labkit.mpc.planners.ilqg.ILQG` calls :func:`backward_pass` once per
iteration and raises ``mu`` when it fails.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from labkit.mpc.derivatives import CostDerivatives

try:  # one LAPACK call that both tests positive definiteness and solves (2 us)
    from scipy.linalg.lapack import dposv as _dposv
except ImportError:  # pragma: no cover - scipy ships with labkit's dependencies
    _dposv = None


class BackwardPassFailure(Exception):
    """``Quu + mu I`` was not positive definite at some step."""


def _solve_pd(Q: np.ndarray, rhs: np.ndarray, t: int) -> np.ndarray:
    """``Q^{-1} rhs`` for a symmetric ``Q``; :class:`BackwardPassFailure` if not PD."""
    if _dposv is not None:
        _, x, info = _dposv(Q, rhs)
        if info != 0:
            raise BackwardPassFailure(t)
        return x
    try:
        np.linalg.cholesky(Q)  # the positive-definiteness test
    except np.linalg.LinAlgError:
        raise BackwardPassFailure(t) from None
    return np.linalg.solve(Q, rhs)


def backward_pass(
    A: np.ndarray,
    B: np.ndarray,
    d: CostDerivatives,
    mu: float,
    U: np.ndarray,
    ctrl_range: ArrayLike,
):
    """Riccati recursion for the feedforward ``k (H, nu)`` and feedback ``K (H, nu, ndx)``.

    The recursion runs on the augmented vector ``z = [dx; 1; du]`` so that one
    step is a handful of small matrix products: with ``F_t`` mapping ``z`` to
    the next augmented state ``[A dx + B du; 1]`` and ``L_t`` the quadratic
    model of the step cost, ``Q_t = L_t + F_t^T M_{t+1} F_t`` holds ``Qxx,
    Qux, Quu, Qx, Qu`` at once; the gains ``G = [K k] = -(Quu + mu I)^{-1}
    [Qux Qu]`` give the new value matrix ``M_t = S^T Q_t S`` with
    ``S = [I; G]`` (Tassa et al. 2012, eq. 11, with the unregularised
    ``Quu``). Everything that does not depend on the recursion (``F``,
    ``L``, the expected decrease) is vectorised over the horizon.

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
    m = ndx + 1  # augmented state [dx; 1]
    n = m + nu  # augmented step [dx; 1; du]
    F = np.zeros((H, m, n))
    F[:, :ndx, :ndx] = A
    F[:, :ndx, m:] = B
    F[:, ndx, ndx] = 1.0
    FT = np.ascontiguousarray(np.swapaxes(F, 1, 2))
    L = np.zeros((H, n, n))
    L[:, :ndx, :ndx] = d.lxx
    L[:, m:, :ndx] = d.lux
    L[:, :ndx, m:] = np.swapaxes(d.lux, 1, 2)
    L[:, m:, m:] = d.luu
    L[:, :ndx, ndx] = d.lx
    L[:, ndx, :ndx] = d.lx
    L[:, m:, ndx] = d.lu
    L[:, ndx, m:] = d.lu
    M = np.zeros((m, m))
    M[:ndx, :ndx] = d.fxx
    M[:ndx, ndx] = M[ndx, :ndx] = d.fx
    Qs = np.empty((H, n, n))  # unregularised Q of every step (for the expected decrease)
    G = np.empty((H, nu, m))  # [K k] of every step
    S = np.zeros((n, m))
    S[:m, :m] = np.eye(m)
    Su = S[m:]  # the gain rows of S, a view
    lo = hi = None
    if ctrl_range is not None:
        lo, hi = ctrl_range[:, 0], ctrl_range[:, 1]
    eye_mu = mu * np.eye(nu)
    scalar = nu == 1
    u0 = U[:, 0].tolist() if scalar else None
    lo0, hi0 = (float(lo[0]), float(hi[0])) if scalar and lo is not None else (None, None)
    rows = zip(range(H - 1, -1, -1), Qs[::-1], F[::-1], FT[::-1], L[::-1], G[::-1], strict=True)
    for t, Q, Ft, FTt, Lt, Gt in rows:
        np.matmul(FTt, M @ Ft, out=Q)
        Q += Lt
        if scalar:  # one control: plain division, no factorisation
            q = float(Q[m, m]) + mu
            if not q > 0:
                raise BackwardPassFailure(t)
            np.multiply(Q[m:, :m], -1.0 / q, out=Su)
            if lo0 is not None:
                u_new = u0[t] + float(Su[0, ndx])
                if u_new <= lo0 or u_new >= hi0:
                    Su[0, :ndx] = 0.0
                    Su[0, ndx] = min(max(u_new, lo0), hi0) - u0[t]
        else:
            Quu_reg = Q[m:, m:] + eye_mu
            np.negative(_solve_pd(Quu_reg, Q[m:, :m], t), out=Su)
            if lo is not None:
                u_new = U[t] + Su[:, ndx]
                clamped = (u_new <= lo) | (u_new >= hi)
                if clamped.any():
                    # One active-set pass of a box QP: fix the clamped controls at their
                    # bounds, re-solve for the free ones; clamped rows get no feedback.
                    kt = np.clip(u_new, lo, hi) - U[t]
                    free = ~clamped
                    Gc = np.zeros((nu, m))
                    Gc[:, ndx] = kt
                    if free.any():
                        Qff = Quu_reg[np.ix_(free, free)]
                        rhs = Q[m:, :m][free].copy()
                        rhs[:, ndx] += Quu_reg[np.ix_(free, clamped)] @ kt[clamped]
                        Gc[free] = -_solve_pd(Qff, rhs, t)
                    Su[:] = Gc
        Gt[:] = Su
        # S^T Q S is symmetric up to rounding, which does not accumulate: no re-symmetrising.
        M = S.T @ (Q @ S)
    k = np.ascontiguousarray(G[:, :, ndx])
    K = np.ascontiguousarray(G[:, :, :ndx])
    Qu = Qs[:, m:, ndx]
    Quu = Qs[:, m:, m:]
    dV1 = float(np.einsum("tu,tu->", k, Qu))
    dV2 = 0.5 * float(np.einsum("tu,tuv,tv->", k, Quu, k))
    return k, K, dV1, dV2
