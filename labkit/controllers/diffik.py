"""Differential IK: damped least squares, adaptive damping, nullspace posture.

The velocity-level IK of the chapter's S2.2 / S2.10 and of mjctrl's
``diffik.py`` and ``diffik_nullspace.py``. One step solves

.. math::

    \\min_{\\dot q} \\tfrac12 \\|J \\dot q - v\\|^2 + \\tfrac{\\lambda^2}{2} \\|\\dot q\\|^2
    \\quad\\Rightarrow\\quad
    \\dot q = J^T (J J^T + \\lambda^2 I)^{-1} v = (J^T J + \\lambda^2 I)^{-1} J^T v

(the two forms are equal by the push-through identity; :func:`damped_pinv`
factors the smaller matrix, the controller uses the equal SVD form
``V diag(σ/(σ² + λ²)) Uᵀ`` from the SVD it needs for its diagnostics),
where ``v`` is the commanded task twist ``K e / integration_dt``. Optionally
it adds a posture term projected into the Jacobian's nullspace,
``(I - J^+ J) K_n (q_0 - q)``, and rescales the whole joint velocity
uniformly so no joint exceeds a speed limit (as mjctrl does).

Defaults follow mjctrl's ``diffik_nullspace.py`` (Panda, position servos):

* ``damping`` (λ²) ``1e-4``: mjctrl's ``diag = damping * eye(6)`` added to J Jᵀ;
* ``integration_dt`` ``0.1`` s: mjctrl's ``integration_dt``;
* ``pos_gain`` / ``ori_gain`` ``0.95``: ``Kpos = Kori = 0.95``, twist = K e / dt;
* ``max_joint_speed`` ``0.785`` rad/s: ``max_angvel``, uniform rescale;
* ``nullspace_gain`` off; the preset gives ``Kn = [10, 10, 10, 10, 5, 5, 5]``.

:meth:`DiffIKParams.mjctrl_diffik` gives mjctrl's plain ``diffik.py`` (UR5e:
``integration_dt = 1``, unit gains, no speed limit) and
:meth:`DiffIKParams.mjctrl_nullspace` adds the nullspace posture gains.

The controller is pure: it reads ``data`` (after ``mj_forward`` or
``mj_step``) and returns joint position targets for position servos, or the
joint velocity itself; it never writes ``data``.

Position servos sag under gravity unless the model compensates it: load the
arm with ``labkit.models.load(name, gravcomp=True)`` (the steady error then
falls from ~10 mm to well under 2 mm). mjctrl sets ``body_gravcomp`` on the
already compiled model, which does nothing (docs/architecture.md, section 7). mjctrl also
indexes ``qpos`` by dof ids, which only works when ``nq == nv``; here targets
go through ``mj_integratePos`` on the full ``qpos`` and ``jnt_qposadr``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import mujoco
import numpy as np
from numpy.typing import ArrayLike

from labkit.checks import finite_array, positive
from labkit.controllers.joint_space import gains, posture
from labkit.controllers.task_space import task_error
from labkit.errors import InvalidInputError
from labkit.params.declared import check_declared, declared
from labkit.robot import Arm, Command

#: mjctrl's nullspace posture gains for the 7-joint Panda (``diffik_nullspace.py``).
MJCTRL_KN = (10.0, 10.0, 10.0, 10.0, 5.0, 5.0, 5.0)


# ---------------------------------------------------------------- linear algebra


def _check_jac(jac) -> np.ndarray:
    j = finite_array("Jacobian", jac)
    if j.ndim != 2:
        raise InvalidInputError(f"Jacobian must be a 2-D (m, n) array, got shape {j.shape}")
    return j


def damped_pinv_right(jac: np.ndarray, damping: float) -> np.ndarray:
    """Damped right inverse ``J^T (J J^T + damping I)^-1`` (factors an m x m matrix).

    ``damping`` is :math:`\\lambda^2`. With ``damping = 0`` this is the
    Moore-Penrose right inverse, which needs ``J`` to have full row rank.
    """
    j = _check_jac(jac)
    lam2 = positive("damping", damping, allow_zero=True)
    a = j @ j.T + lam2 * np.eye(j.shape[0])
    # Solve instead of inverting: A is symmetric, so (J^T A^-1) = (A^-1 J)^T.
    return np.linalg.solve(a, j).T


def damped_pinv_left(jac: np.ndarray, damping: float) -> np.ndarray:
    """Damped left inverse ``(J^T J + damping I)^-1 J^T`` (factors an n x n matrix).

    ``damping`` is :math:`\\lambda^2`. Equal to :func:`damped_pinv_right` for
    ``damping > 0`` (push-through identity).
    """
    j = _check_jac(jac)
    lam2 = positive("damping", damping, allow_zero=True)
    a = j.T @ j + lam2 * np.eye(j.shape[1])
    return np.linalg.solve(a, j.T)


def damped_pinv(jac: np.ndarray, damping: float) -> np.ndarray:
    """Damped least-squares inverse of ``J`` (m x n), by the cheaper of the two forms.

    For a 6 x 7 arm Jacobian this factors the 6 x 6 ``J J^T + λ² I`` (what
    mjctrl does); for a tall Jacobian (n < m) it factors ``J^T J + λ² I``.
    Its SVD form is ``V diag(σ_i / (σ_i² + λ²)) U^T``: directions with
    ``σ_i >> λ`` are inverted (``1/σ_i``), directions with ``σ_i << λ`` are
    suppressed (``σ_i/λ² -> 0``) instead of blowing up.
    """
    j = _check_jac(jac)
    m, n = j.shape
    return damped_pinv_right(j, damping) if m <= n else damped_pinv_left(j, damping)


def nullspace_projector(jac: np.ndarray, rcond: float = 1e-10) -> np.ndarray:
    """Kinematic nullspace projector ``I - J^+ J`` with the exact pseudoinverse.

    The exact (undamped) pseudoinverse makes ``J (I - J^+ J) = 0`` hold to
    rounding, so a posture velocity projected with it never disturbs the task;
    a damped inverse here would leak a little into the task. mjctrl uses
    ``np.linalg.pinv`` for the same reason.
    """
    j = _check_jac(jac)
    return np.eye(j.shape[1]) - np.linalg.pinv(j, rcond=rcond) @ j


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


@dataclass(frozen=True)
class DLSInfo:
    """Diagnostics of one damped-least-squares solve.

    Attributes
    ----------
    sigma_min, sigma_max
        Smallest and largest singular value of ``J`` (the smallest of the
        ``min(m, n)`` values, so it is 0 at a singularity).
    condition
        ``sigma_max / sigma_min`` (``inf`` at an exact singularity).
    damping
        The λ² actually used (adaptive damping included).
    max_joint_speed
        ``max |q̇_i|`` of the returned velocity (after the speed limit).
    max_joint_speed_raw
        The same before the speed limit.
    scaled
        True when the speed limit rescaled the velocity.
    near_singular
        True when ``sigma_min`` is below the adaptive-damping threshold.
    """

    sigma_min: float
    sigma_max: float
    condition: float
    damping: float
    max_joint_speed: float
    max_joint_speed_raw: float
    scaled: bool
    near_singular: bool


def dls_velocity(
    jac: np.ndarray,
    twist: ArrayLike,
    *,
    damping: float = 1e-4,
    damping_max: float = 0.0,
    sigma_threshold: float = 0.05,
    max_joint_speed: float | None = None,
    nullspace_velocity: ArrayLike | None = None,
) -> tuple[np.ndarray, DLSInfo]:
    """Joint velocity for a task twist by damped least squares (the core of :func:`diffik`).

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
        Joint velocity (n,) projected with :func:`nullspace_projector` and added.

    Returns
    -------
    qdot, info
        The joint velocity and its :class:`DLSInfo`.
    """
    J = _check_jac(jac)
    v = finite_array("task twist", twist, J.shape[0])
    lam2 = positive("damping", damping, allow_zero=True)
    # One thin SVD J = U diag(σ) Vᵀ serves everything: the diagnostics, the
    # damped inverse V diag(σ/(σ² + λ²)) Uᵀ (equal to the normal-equation
    # forms, better conditioned) and the exact nullspace projector I - V_r V_rᵀ.
    U, sigma, Vt = np.linalg.svd(J, full_matrices=False)
    s_min, s_max = float(sigma[-1]), float(sigma[0])  # σ_min is 0 at a singularity
    lam2 = adaptive_damping(s_min, lam2, damping_max, sigma_threshold)
    rank = sigma > max(J.shape) * np.finfo(float).eps * s_max  # numerically nonzero σ
    qdot = Vt.T @ (dls_filter(sigma, lam2, rank) * (U.T @ v))
    if nullspace_velocity is not None:
        vn = finite_array("nullspace velocity", nullspace_velocity, J.shape[1])
        Vr = Vt[rank]
        qdot = qdot + (vn - Vr.T @ (Vr @ vn))  # (I - J⁺J) vn with J⁺J = V_r V_rᵀ
    raw = float(np.abs(qdot).max()) if qdot.size else 0.0
    qdot, scaled = limit_joint_speed(qdot, max_joint_speed)
    info = DLSInfo(
        sigma_min=s_min,
        sigma_max=s_max,
        condition=s_max / s_min if s_min > 0 else float("inf"),
        damping=lam2,
        max_joint_speed=float(max_joint_speed) if scaled else raw,
        max_joint_speed_raw=raw,
        scaled=scaled,
        near_singular=s_min < sigma_threshold,
    )
    return qdot, info


def dls_filter(sigma: np.ndarray, damping: float, rank: np.ndarray) -> np.ndarray:
    """The damped inverse's singular values ``σ / (σ² + λ²)``.

    With ``damping = 0`` this is the Moore-Penrose ``1/σ`` on the numerical
    range (``rank`` marks the nonzero σ) and 0 elsewhere.
    """
    if damping > 0:
        return sigma / (sigma * sigma + damping)
    return np.divide(1.0, sigma, out=np.zeros_like(sigma), where=rank)


def limit_joint_speed(qdot: np.ndarray, max_joint_speed: float | None) -> tuple[np.ndarray, bool]:
    """Rescale ``qdot`` uniformly so no joint exceeds ``max_joint_speed`` (as mjctrl).

    Returns the velocity and whether it was scaled; ``None`` means no limit.
    """
    if max_joint_speed is None:
        return qdot, False
    limit = positive("max_joint_speed", max_joint_speed)
    fastest = float(np.abs(qdot).max()) if qdot.size else 0.0
    if fastest <= limit:
        return qdot, False
    return qdot * (limit / fastest), True


# ---------------------------------------------------------------- the controller


@dataclass(frozen=True)
class DiffIKParams:
    """Parameters of :func:`diffik` (defaults: mjctrl's ``diffik_nullspace.py``).

    Each field declares its bounds, slider range, unit, symbol and doc
    (:func:`labkit.params.declared.declared`; the table is in
    docs/parameters.md). ``nullspace_gain`` is a scalar or one gain per
    joint. ``output`` is :attr:`Command.POSITION` (targets for position
    servos, integrated with ``mj_integratePos``) or :attr:`Command.VELOCITY`.
    """

    damping: float = declared(
        1e-4,
        strict=True,
        slider=(1e-8, 1.0),
        log=True,
        symbol="λ²",
        doc="λ² of the damped inverse Jᵀ(JJᵀ + λ²I)⁻¹",
    )
    integration_dt: float = declared(
        0.1,
        strict=True,
        slider=(0.01, 1.0),
        log=True,
        unit="s",
        symbol="Δt",
        doc="twist v = K e / Δt; targets q + q̇ Δt",
    )
    pos_gain: float = declared(
        0.95, slider=(0.05, 1.0), symbol="K_pos", doc="fraction of the position error per Δt"
    )
    ori_gain: float = declared(
        0.95, slider=(0.05, 1.0), symbol="K_ori", doc="fraction of the orientation error per Δt"
    )
    max_joint_speed: float | None = declared(
        0.785,
        strict=True,
        optional=True,
        slider=(0.05, 3.0),
        unit="rad/s",
        symbol="q̇_max",
        doc="uniform rescale so no joint is faster",
    )
    nullspace_gain: float | Sequence[float] | None = declared(
        None,
        optional=True,
        slider=(0.0, 50.0),
        unit="1/s",
        symbol="K_n",
        doc="posture gain of (I − J⁺J) K_n (q₀ − q); None: off",
    )
    posture: Sequence[float] | None = declared(
        None, None, optional=True, unit="rad", symbol="q₀", doc="posture; None: home keyframe"
    )
    damping_max: float = declared(0.0, symbol="λ²_max", doc="adaptive damping at σ_min = 0")
    sigma_threshold: float = declared(
        0.05, strict=True, symbol="ε", doc="σ_min below which adaptive damping grows"
    )
    output: Command | str = Command.POSITION

    def __post_init__(self) -> None:
        check_declared(self)  # every declared field, against its bounds, once
        out = Command(self.output)
        if out is Command.TORQUE:
            raise InvalidInputError(
                "differential IK outputs joint positions or velocities, not torques; "
                "use labkit.controllers.opspace for torque-controlled arms"
            )
        object.__setattr__(self, "output", out)

    @classmethod
    def mjctrl_diffik(cls, **overrides: Any) -> DiffIKParams:
        """mjctrl's plain ``diffik.py``: ``integration_dt = 1``, unit gains, no limit."""
        base = cls(integration_dt=1.0, pos_gain=1.0, ori_gain=1.0, max_joint_speed=None)
        return replace(base, **overrides)

    @classmethod
    def mjctrl_nullspace(cls, **overrides: Any) -> DiffIKParams:
        """mjctrl's ``diffik_nullspace.py``: the defaults plus ``Kn = [10]*4 + [5]*3``."""
        return replace(cls(nullspace_gain=MJCTRL_KN), **overrides)


_DEFAULT = DiffIKParams()  # built once: the defaults are validated at import


@dataclass(frozen=True)
class DiffIKResult:
    """One differential-IK step.

    Attributes
    ----------
    command, kind
        What to send (position targets or joint velocity) and its kind; pass
        both to :meth:`labkit.robot.Arm.apply`.
    qdot
        The joint velocity (rad/s), after the speed limit.
    q_target
        ``q`` integrated over ``integration_dt`` and clipped to joint ranges.
    error
        Task error (3 or 6 entries) before the step.
    twist
        The commanded task velocity.
    info
        :class:`DLSInfo`: smallest singular value, condition number, damping
        used, largest joint speed, whether it was rescaled.
    """

    command: np.ndarray
    kind: Command
    qdot: np.ndarray
    q_target: np.ndarray
    error: np.ndarray
    twist: np.ndarray
    info: DLSInfo

    @property
    def sigma_min(self) -> float:
        """Smallest singular value of the task Jacobian."""
        return self.info.sigma_min

    @property
    def condition(self) -> float:
        """Condition number of the task Jacobian."""
        return self.info.condition

    @property
    def max_joint_speed(self) -> float:
        """Largest joint speed of ``qdot``."""
        return self.info.max_joint_speed


def velocity_to_position_targets(
    arm: Arm, data: mujoco.MjData, qdot: ArrayLike, dt: float, *, clip: bool = True
) -> np.ndarray:
    """Position-servo targets ``q ⊕ qdot·dt`` for the arm joints, clipped to the ranges.

    :meth:`labkit.robot.Arm.integrated` on ``data.qpos`` (not modified): right
    when ``nq != nv`` (free or ball joints elsewhere in the model).
    """
    return arm.integrated(data.qpos, qdot, dt, clip=clip)


def diffik(
    arm: Arm,
    data: mujoco.MjData,
    target_pos: ArrayLike,
    target_quat: ArrayLike | None = None,
    params: DiffIKParams | None = None,
) -> DiffIKResult:
    """One differential-IK step towards a target pose (pure; never writes ``data``).

    Parameters
    ----------
    arm
        The arm (joints and tool site).
    data
        Current state; kinematics must be up to date (after ``mj_forward`` or
        ``mj_step``).
    target_pos
        Target site position (3,).
    target_quat
        Target orientation (w, x, y, z); ``None`` makes the task position-only.
    params
        :class:`DiffIKParams` (mjctrl defaults when omitted).

    Returns
    -------
    DiffIKResult

    Raises
    ------
    InvalidInputError
        NaN/inf target or a nullspace gain / posture of the wrong length;
        ``data`` is untouched.
    """
    p = params or _DEFAULT
    e = task_error(arm, data, target_pos, target_quat)
    rows = len(e)
    K = np.array([p.pos_gain] * 3 + [p.ori_gain] * 3)[:rows]
    twist = K * e / p.integration_dt  # v = K e / integration_dt
    J = arm.jacobian(data, rows=rows)
    null = None
    if p.nullspace_gain is not None:  # K_n (q₀ - q), projected by dls_velocity
        Kn = gains("nullspace_gain", p.nullspace_gain, arm.n)
        null = Kn * (posture(arm, p.posture) - arm.q(data))
    qdot, info = dls_velocity(
        J,
        twist,
        damping=p.damping,
        damping_max=p.damping_max,
        sigma_threshold=p.sigma_threshold,
        max_joint_speed=p.max_joint_speed,
        nullspace_velocity=null,
    )
    q_target = velocity_to_position_targets(arm, data, qdot, p.integration_dt)
    command = q_target if p.output is Command.POSITION else qdot
    return DiffIKResult(command.copy(), p.output, qdot, q_target, e, twist, info)
