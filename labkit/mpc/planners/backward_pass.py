"""iLQG's backward pass: the Riccati recursion with ``Quu + mu I`` and box-clamped controls.

This is the part of S2.8 a student reads beside the chapter's equations. It
comes in two forms that compute the same numbers (a test holds them equal):

:func:`riccati` with :func:`riccati_step` (the reference)
    One function per time step in the chapter's variables ``Qx, Qu, Qxx,
    Qux, Quu, k, K, Vx, Vxx``, laid out as MJPC's
    ``iLQGBackwardPass::RiccatiStep`` (``mjpc/planners/ilqg/backward_pass.cc``;
    ``iLQGBackwardPass::Riccati`` is its loop): the quadratic model ``Q``,
    regularise, solve for the gains, update the cost-to-go.
:func:`backward_pass` (the augmented form)
    The same recursion on the augmented vector ``z = [dx; 1; du]``: one
    matrix ``Q_t`` holds every coefficient of the model and one product
    ``M_t = S^T Q_t S`` is the value update (exercise 4 reads it). Fewer,
    larger matrix products, so fewer NumPy calls per step.

:data:`FORMS` names both; ``ILQG.backward_form`` is the one switch between them.

**Which Q_uu goes where.** The gains use the regularised ``Quu + mu I``
(that is the point of ``mu``: a positive definite model, a shorter step).
The cost-to-go ``Vx, Vxx`` and the expected decrease ``dV`` use the
*unregularised* ``Quu``, as MJPC's ``RiccatiStep`` does (Tassa, Erez and
Todorov 2012, eq. 11): ``V`` is then the value of the true quadratic model
under the regularised policy, and ``dV`` predicts the true model's decrease,
which is what the line search's ratio ``z = actual / expected`` compares
with. (Putting ``Quu + mu I`` there instead collapses the update to the
Schur complement ``Vx = Qx + K^T Qu``, ``Vxx = Qxx + K^T Qux``; exercise 5
accepts both, they agree as ``mu -> 0``.)

:class:`labkit.mpc.planners.ilqg.ILQG` calls the backward pass once per
iteration and raises ``mu`` when it fails.
"""

from __future__ import annotations

from typing import NamedTuple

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


def gains(
    Quu_reg: np.ndarray,
    Qux_Qu: np.ndarray,
    u: np.ndarray,
    bounds: tuple[np.ndarray, np.ndarray] | None,
    t: int,
) -> np.ndarray:
    """The gains ``G = [K k]`` from the regularised model, controls kept in the box.

    Unconstrained, ``[K k] = -Quu_reg⁻¹ [Qux Qu]`` (one factorisation for
    both, as MJPC's ``RiccatiStep``). With bounds ``(lo, hi)`` on ``u + k``
    this is one active-set pass of the box QP MJPC solves (``mju_boxQP``):
    controls that ``k`` would push onto or past a bound are fixed there and
    get no feedback, and the free ones are re-solved with the clamped ones'
    contribution moved to the right-hand side.

    Parameters
    ----------
    Quu_reg
        ``Quu + mu I`` (nu, nu).
    Qux_Qu
        ``[Qux Qu]`` (nu, ndx + 1): the feedback and feedforward right-hand sides.
    u, bounds
        The nominal control and ``(lo, hi)``, or ``None`` for no bounds.
    t
        The step's index (reported by :class:`BackwardPassFailure`).

    Raises
    ------
    BackwardPassFailure
        When ``Quu_reg`` (or its free block) is not positive definite.
    """
    G = -_solve_pd(Quu_reg, Qux_Qu, t)
    if bounds is None:
        return G
    lo, hi = bounds
    u_new = u + G[:, -1]
    clamped = (u_new <= lo) | (u_new >= hi)
    if not clamped.any():
        return G
    k = np.minimum(np.maximum(u_new, lo), hi) - u
    G = np.zeros_like(G)
    G[:, -1] = k
    free = ~clamped
    if free.any():
        rhs = Qux_Qu[free]
        rhs[:, -1] += Quu_reg[np.ix_(free, clamped)] @ k[clamped]
        G[free] = -_solve_pd(Quu_reg[np.ix_(free, free)], rhs, t)
    return G


class RiccatiStep(NamedTuple):
    """One step of :func:`riccati_step`: the model ``Q``, the gains, the new cost-to-go."""

    Qx: np.ndarray
    Qu: np.ndarray
    Qxx: np.ndarray
    Qux: np.ndarray
    Quu: np.ndarray
    k: np.ndarray
    K: np.ndarray
    Vx: np.ndarray
    Vxx: np.ndarray
    dV: tuple[float, float]


def riccati_step(
    Vx: np.ndarray,
    Vxx: np.ndarray,
    A: np.ndarray,
    B: np.ndarray,
    lx: np.ndarray,
    lu: np.ndarray,
    lxx: np.ndarray,
    lux: np.ndarray,
    luu: np.ndarray,
    mu: float,
    u: np.ndarray,
    bounds: tuple[np.ndarray, np.ndarray] | None = None,
    t: int = 0,
) -> RiccatiStep:
    """One step of the Riccati recursion, in the order of MJPC's ``RiccatiStep``.

    Parameters
    ----------
    Vx, Vxx
        The next step's cost-to-go ``V'_x``, ``V'_xx``.
    A, B
        This step's dynamics Jacobians.
    lx, lu, lxx, lux, luu
        This step's cost derivatives (``lux`` is ``nu x ndx``).
    mu
        Control regularisation: the gains use ``Quu + mu I``.
    u, bounds
        The nominal control and ``(lo, hi)`` bounds, or ``None``; see :func:`gains`.
    t
        The step's index (reported by :class:`BackwardPassFailure`).
    """
    # ----- the quadratic model Q of this step (Gauss-Newton: no f_xx terms) ----- #
    Qx = lx + A.T @ Vx
    Qu = lu + B.T @ Vx
    Qxx = lxx + A.T @ Vxx @ A
    Qux = lux + B.T @ Vxx @ A
    Quu = luu + B.T @ Vxx @ B
    # ----- regularise the matrix the gains invert ----- #
    Quu_reg = Quu + mu * np.eye(len(Quu))
    # ----- gains: [K k] = -Quu_reg⁻¹ [Qux Qu] (box-clamped) ----- #
    G = gains(Quu_reg, np.column_stack([Qux, Qu]), u, bounds, t)
    K, k = G[:, :-1], G[:, -1]
    # ----- cost-to-go, with the unregularised Quu (module docstring) ----- #
    dV = (float(k @ Qu), 0.5 * float(k @ Quu @ k))
    Vx = Qx + K.T @ (Quu @ k + Qu) + Qux.T @ k
    Vxx = Qxx + K.T @ Quu @ K + K.T @ Qux + Qux.T @ K
    Vxx = 0.5 * (Vxx + Vxx.T)  # symmetrise, as MJPC does
    return RiccatiStep(Qx, Qu, Qxx, Qux, Quu, k, K, Vx, Vxx, dV)


def riccati(
    A: np.ndarray,
    B: np.ndarray,
    d: CostDerivatives,
    mu: float,
    U: np.ndarray,
    ctrl_range: ArrayLike,
) -> tuple[np.ndarray, np.ndarray, float, float]:
    """The backward pass by :func:`riccati_step`, from the final cost backwards (the reference).

    Same parameters, returns and failure as :func:`backward_pass`; MJPC's
    ``iLQGBackwardPass::Riccati`` is this loop. ``V`` starts at the final
    point's cost, ``Vx = fx``, ``Vxx = fxx``.
    """
    H, ndx, nu = B.shape
    bounds = None if ctrl_range is None else (ctrl_range[:, 0], ctrl_range[:, 1])
    k, K = np.empty((H, nu)), np.empty((H, nu, ndx))
    Vx, Vxx = d.fx, d.fxx
    dV1 = dV2 = 0.0
    for t in range(H - 1, -1, -1):
        step = riccati_step(
            Vx, Vxx, A[t], B[t], d.lx[t], d.lu[t], d.lxx[t], d.lux[t], d.luu[t], mu, U[t], bounds, t
        )
        k[t], K[t], Vx, Vxx = step.k, step.K, step.Vx, step.Vxx
        dV1, dV2 = dV1 + step.dV[0], dV2 + step.dV[1]
    return k, K, dV1, dV2


def backward_pass(
    A: np.ndarray,
    B: np.ndarray,
    d: CostDerivatives,
    mu: float,
    U: np.ndarray,
    ctrl_range: ArrayLike,
) -> tuple[np.ndarray, np.ndarray, float, float]:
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
    bounds = None if ctrl_range is None else (ctrl_range[:, 0], ctrl_range[:, 1])
    eye_mu = mu * np.eye(nu)
    rows = zip(range(H - 1, -1, -1), Qs[::-1], F[::-1], FT[::-1], L[::-1], G[::-1], strict=True)
    for t, Q, Ft, FTt, Lt, Gt in rows:
        np.matmul(FTt, M @ Ft, out=Q)
        Q += Lt
        # The gain rows [K k] of S, box-clamped (the same rule as riccati_step).
        Su[:] = gains(Q[m:, m:] + eye_mu, Q[m:, :m], U[t], bounds, t)  # Q[m:, :m] = [Qux Qu]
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


#: The two forms of the backward pass (module docstring); ``ILQG.backward_form`` picks one.
FORMS = {"riccati": riccati, "augmented": backward_pass}
