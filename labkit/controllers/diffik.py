"""Differential IK: damped least squares, adaptive damping, nullspace posture.

The velocity-level IK of the chapter's S2.2 / S2.10 and of mjctrl's
``diffik.py`` and ``diffik_nullspace.py``. One step solves

.. math::

    \\min_{\\dot q} \\tfrac12 \\|J \\dot q - v\\|^2 + \\tfrac{\\lambda^2}{2} \\|\\dot q\\|^2
    \\quad\\Rightarrow\\quad
    \\dot q = J^T (J J^T + \\lambda^2 I)^{-1} v = (J^T J + \\lambda^2 I)^{-1} J^T v

(:mod:`labkit.controllers.dls`: :func:`~labkit.controllers.dls.damped_pinv`
factors the smaller of the two equal matrices), where ``v`` is the commanded task twist
``K e / integration_dt``. Optionally it adds a posture term projected into
the Jacobian's nullspace, ``(I - J^+ J) K_n (q_0 - q)``
(:func:`~labkit.controllers.dls.nullspace_projector`), and rescales the whole joint velocity
uniformly so no joint exceeds a speed limit (as mjctrl does). The controller
runs exactly these two lines (:func:`~labkit.controllers.dls.dls_velocity`); it equals mjctrl's
``diffik_nullspace.py`` to rounding. The diagnostics (σ_min, condition
number) are computed beside the law, from the same ``J``, only when read
(:class:`~labkit.controllers.dls.DLSInfo`).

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

from labkit.controllers.dls import DLSInfo, damped_least_squares
from labkit.controllers.joint_space import derived, gains, posture
from labkit.controllers.task_space import task_error
from labkit.errors import InvalidInputError
from labkit.params.declared import check_declared, declared
from labkit.robot import Arm, Command

#: mjctrl's nullspace posture gains for the 7-joint Panda (``diffik_nullspace.py``).
MJCTRL_KN = (10.0, 10.0, 10.0, 10.0, 5.0, 5.0, 5.0)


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
        :class:`~labkit.controllers.dls.DLSInfo`: damping used, largest joint
        speed, whether it was rescaled; the smallest singular value and the
        condition number are computed from the step's ``J`` when first read.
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
    twist = _twist_gain(p)[: len(e)] * e / p.integration_dt  # v = K e / integration_dt
    J = arm.jacobian(data, rows=len(e))
    null = None
    if p.nullspace_gain is not None:  # K_n (q₀ - q), projected by dls_velocity
        Kn, q0 = _posture_terms(p, arm)
        null = Kn * (q0 - arm.q(data))
    # The parameters were checked when they were built, J and v are finite
    # whenever the state and the target are: run the law without re-checking.
    qdot, info = damped_least_squares(
        J, twist, p.damping, p.damping_max, p.sigma_threshold, p.max_joint_speed, null
    )
    q_target = arm.integrated(data.qpos, qdot, p.integration_dt, clip=True)
    command = q_target if p.output is Command.POSITION else qdot
    return DiffIKResult(command.copy(), p.output, qdot, q_target, e, twist, info)


def _twist_gain(p: DiffIKParams) -> np.ndarray:
    """``K = [pos_gain]*3 + [ori_gain]*3`` of the twist ``v = K e / integration_dt``."""
    return derived((p,), lambda: np.array([p.pos_gain] * 3 + [p.ori_gain] * 3))


def _posture_terms(p: DiffIKParams, arm: Arm) -> tuple[np.ndarray, np.ndarray]:
    """``K_n`` (one gain per joint) and ``q₀`` for this arm, checked once per (params, arm)."""

    def build() -> tuple[np.ndarray, np.ndarray]:
        kn = gains("nullspace_gain", p.nullspace_gain, arm.n)
        return np.array(kn), np.array(posture(arm, p.posture))  # copies: made read-only

    return derived((p, arm), build)
