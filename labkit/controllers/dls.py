"""Damped least squares: the linear algebra of differential IK (chapter S2.2, S2.10).

One step of velocity-level IK solves

.. math::

    \\min_{\\dot q} \\tfrac12 \\|J \\dot q - v\\|^2 + \\tfrac{\\lambda^2}{2} \\|\\dot q\\|^2
    \\quad\\Rightarrow\\quad
    \\dot q = J^T (J J^T + \\lambda^2 I)^{-1} v = (J^T J + \\lambda^2 I)^{-1} J^T v

(equal by the push-through identity; :func:`damped_pinv` factors the smaller
matrix), plus, optionally, a posture velocity projected into the Jacobian's
nullspace with :func:`nullspace_projector`, ``(I - J^+ J) v_n``.
:func:`dls_velocity` is these two lines and mjctrl's uniform speed limit;
:mod:`labkit.controllers.diffik` turns a target pose into ``v`` and ``v_n``
and the result into position targets.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from numpy.typing import ArrayLike

from labkit.checks import finite_array, positive
from labkit.errors import InvalidInputError

# ---------------------------------------------------------------- linear algebra
#
# Each public function checks its input, then runs the law in the private
# function of the same name; the diffik controller, whose inputs are checked
# once (the target in task_error, the parameters when they are built), calls
# the private ones.


def _check_jac(jac: ArrayLike) -> np.ndarray:
    j = finite_array("Jacobian", jac)
    if j.ndim != 2:
        raise InvalidInputError(f"Jacobian must be a 2-D (m, n) array, got shape {j.shape}")
    return j


def damped_pinv_right(jac: ArrayLike, damping: float) -> np.ndarray:
    """Damped right inverse ``J^T (J J^T + damping I)^-1`` (factors an m x m matrix).

    ``damping`` is :math:`\\lambda^2`. With ``damping = 0`` this is the
    Moore-Penrose right inverse, which needs ``J`` to have full row rank.
    """
    return _damped_pinv_right(_check_jac(jac), positive("damping", damping, allow_zero=True))


def _damped_pinv_right(J: np.ndarray, lam2: float) -> np.ndarray:
    A = J @ J.T + lam2 * np.eye(J.shape[0])
    # Solve instead of inverting: A is symmetric, so (J^T A^-1) = (A^-1 J)^T.
    return np.linalg.solve(A, J).T


def damped_pinv_left(jac: ArrayLike, damping: float) -> np.ndarray:
    """Damped left inverse ``(J^T J + damping I)^-1 J^T`` (factors an n x n matrix).

    ``damping`` is :math:`\\lambda^2`. Equal to :func:`damped_pinv_right` for
    ``damping > 0`` (push-through identity).
    """
    return _damped_pinv_left(_check_jac(jac), positive("damping", damping, allow_zero=True))


def _damped_pinv_left(J: np.ndarray, lam2: float) -> np.ndarray:
    return np.linalg.solve(J.T @ J + lam2 * np.eye(J.shape[1]), J.T)


def damped_pinv(jac: ArrayLike, damping: float) -> np.ndarray:
    """Damped least-squares inverse of ``J`` (m x n), by the cheaper of the two forms.

    For a 6 x 7 arm Jacobian this factors the 6 x 6 ``J J^T + λ² I`` (what
    mjctrl does); for a tall Jacobian (n < m) it factors ``J^T J + λ² I``.
    Its SVD form is ``V diag(σ_i / (σ_i² + λ²)) U^T``: directions with
    ``σ_i >> λ`` are inverted (``1/σ_i``), directions with ``σ_i << λ`` are
    suppressed (``σ_i/λ² -> 0``) instead of blowing up. ``damping = 0`` is the
    limit ``λ -> 0``, the Moore-Penrose ``J^+`` (``np.linalg.pinv``), which
    exists at a singularity too, where ``J J^T`` cannot be inverted.
    """
    return _damped_pinv(_check_jac(jac), positive("damping", damping, allow_zero=True))


def _damped_pinv(J: np.ndarray, lam2: float) -> np.ndarray:
    if lam2 == 0:
        return np.linalg.pinv(J)
    m, n = J.shape
    return _damped_pinv_right(J, lam2) if m <= n else _damped_pinv_left(J, lam2)


def nullspace_projector(jac: ArrayLike, rcond: float = 1e-10) -> np.ndarray:
    """Kinematic nullspace projector ``I - J^+ J`` with the exact pseudoinverse.

    The exact (undamped) pseudoinverse makes ``J (I - J^+ J) = 0`` hold to
    rounding, so a posture velocity projected with it never disturbs the task;
    a damped inverse here would leak a little into the task. mjctrl uses
    ``np.linalg.pinv`` for the same reason.
    """
    return _nullspace_projector(_check_jac(jac), rcond)


def _nullspace_projector(J: np.ndarray, rcond: float = 1e-10) -> np.ndarray:
    return np.eye(J.shape[1]) - np.linalg.pinv(J, rcond=rcond) @ J


def adaptive_damping(
    sigma_min: float, damping: float, damping_max: float, sigma_threshold: float
) -> float:
    """Damping (λ²) that grows as the smallest singular value falls below a threshold.

    ``λ² = damping + damping_max * (1 - (σ/ε)²)`` for ``σ < ε`` and
    ``damping`` otherwise: far from singularities the solution stays accurate,
    and at ``σ = 0`` the damping reaches ``damping + damping_max``.
    """
    if damping_max <= 0 or sigma_min >= sigma_threshold:
        return float(damping)
    return float(damping + damping_max * (1.0 - (sigma_min / sigma_threshold) ** 2))


@dataclass(frozen=True, eq=False)
class DLSInfo:
    """Diagnostics of one damped-least-squares solve, computed beside the law.

    The law itself needs no SVD. The conditioning (``sigma_min``,
    ``sigma_max``, ``condition``, ``near_singular``) is computed from the
    stored Jacobian the first time one of them is read, and then kept: a
    loop that never looks at them never pays for the SVD, a plot that
    reads them every tenth step pays a tenth.

    Attributes
    ----------
    jacobian
        The ``J`` of the solve (a copy).
    damping
        The λ² actually used (adaptive damping included).
    max_joint_speed
        ``max |q̇_i|`` of the returned velocity (after the speed limit).
    max_joint_speed_raw
        The same before the speed limit.
    scaled
        True when the speed limit rescaled the velocity.
    sigma_threshold
        ε of the adaptive damping; ``near_singular`` compares σ_min with it.
    """

    jacobian: np.ndarray = field(repr=False)
    damping: float
    max_joint_speed: float
    max_joint_speed_raw: float
    scaled: bool
    sigma_threshold: float = 0.05

    @cached_property
    def singular_values(self) -> np.ndarray:
        """σ of ``J``, largest first (``min(m, n)`` of them; the last is σ_min)."""
        return np.linalg.svd(self.jacobian, compute_uv=False)

    @property
    def sigma_min(self) -> float:
        """Smallest singular value of ``J`` (0 at a singularity)."""
        return float(self.singular_values[-1])

    @property
    def sigma_max(self) -> float:
        """Largest singular value of ``J``."""
        return float(self.singular_values[0])

    @property
    def condition(self) -> float:
        """``sigma_max / sigma_min`` (``inf`` at an exact singularity)."""
        s_min = self.sigma_min
        return self.sigma_max / s_min if s_min > 0 else float("inf")

    @property
    def near_singular(self) -> bool:
        """True when ``sigma_min`` is below the adaptive-damping threshold."""
        return self.sigma_min < self.sigma_threshold


def dls_velocity(
    jac: ArrayLike,
    twist: ArrayLike,
    *,
    damping: float = 1e-4,
    damping_max: float = 0.0,
    sigma_threshold: float = 0.05,
    max_joint_speed: float | None = None,
    nullspace_velocity: ArrayLike | None = None,
) -> tuple[np.ndarray, DLSInfo]:
    """Joint velocity for a task twist by damped least squares (the core of :func:`diffik`).

    The chapter's law, term by term::

        dq = Jᵀ (J Jᵀ + λ² I)⁻¹ v  +  (I - J⁺ J) v_n

    with :func:`damped_pinv` and :func:`nullspace_projector`, then the
    uniform speed limit. The diagnostics in :class:`DLSInfo` are computed
    only when read (no SVD in the law), except that adaptive damping
    (``damping_max > 0``) needs σ_min before the solve.

    Parameters
    ----------
    jac, twist
        Task Jacobian ``J`` (m x n) and commanded task velocity ``v`` (m,).
    damping
        λ² (>= 0 here, so the undamped case can be studied; :class:`DiffIKParams` needs > 0).
    damping_max, sigma_threshold
        Adaptive damping, see :func:`adaptive_damping` (off when ``damping_max = 0``).
    max_joint_speed
        Uniformly rescale the result so that ``max |q̇_i| <= max_joint_speed``
        (direction kept, as mjctrl); ``None`` for no limit.
    nullspace_velocity
        Joint velocity ``v_n`` (n,), e.g. ``K_n (q₀ - q)``, projected with
        :func:`nullspace_projector` and added.

    Returns
    -------
    qdot, info
        The joint velocity and its :class:`DLSInfo`.
    """
    J = _check_jac(jac).copy()  # kept in the info; the caller may reuse its array
    v = finite_array("task twist", twist, J.shape[0])
    lam2 = positive("damping", damping, allow_zero=True)
    vn = None
    if nullspace_velocity is not None:
        vn = finite_array("nullspace velocity", nullspace_velocity, J.shape[1])
    if max_joint_speed is not None:
        positive("max_joint_speed", max_joint_speed)
    return damped_least_squares(J, v, lam2, damping_max, sigma_threshold, max_joint_speed, vn)


def damped_least_squares(
    J: np.ndarray,
    v: np.ndarray,
    lam2: float,
    damping_max: float,
    sigma_threshold: float,
    max_joint_speed: float | None,
    vn: np.ndarray | None,
) -> tuple[np.ndarray, DLSInfo]:
    """:func:`dls_velocity` on checked input (what the diffik controller calls).

    ``J`` (kept in the returned info, so not reused by the caller), ``v`` and
    ``vn`` must be finite arrays of matching shapes and the scalars valid, as
    :func:`dls_velocity` and :class:`~labkit.controllers.diffik.DiffIKParams`
    check them; nothing here checks them again.
    """
    if damping_max > 0:  # adaptive damping reads σ_min before the solve
        s_min = float(np.linalg.svd(J, compute_uv=False)[-1])
        lam2 = adaptive_damping(s_min, lam2, damping_max, sigma_threshold)
    qdot = _damped_pinv(J, lam2) @ v  # Jᵀ (J Jᵀ + λ² I)⁻¹ v
    if vn is not None:
        qdot = qdot + _nullspace_projector(J) @ vn  # (I - J⁺ J) v_n
    raw = float(np.abs(qdot).max()) if qdot.size else 0.0
    scaled = max_joint_speed is not None and raw > max_joint_speed
    if scaled:  # uniform rescale, direction kept (mjctrl)
        qdot = qdot * (max_joint_speed / raw)
    speed = float(max_joint_speed) if scaled else raw
    return qdot, DLSInfo(J, lam2, speed, raw, scaled, sigma_threshold)
