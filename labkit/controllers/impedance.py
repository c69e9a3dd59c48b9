"""Cartesian impedance control (chapter S2.6).

The tool site behaves like a spring-damper pulled towards the target:

.. math::

    F = K (x_d \\ominus x) + D (\\dot x_d - J \\dot q), \\qquad
    \\tau = J^T F + h(q, \\dot q)

with position and orientation stiffness/damping (the orientation error is
the world-frame rotation vector of :func:`labkit.robot.pose_error`, paired
with the world-aligned Jacobian), ``h`` the bias forces at the arm's dofs
and a clip to the actuator limits. Unlike operational-space control there is
no task inertia ``Λ`` in the law, so the closed-loop response varies with
the configuration.

The default damping is critical *for each task axis's apparent inertia*:
``D_i = 2 ζ sqrt(K_i Λ_ii)`` with ``Λ = (J M⁻¹ Jᵀ)⁻¹``. The usual
``2 sqrt(K)`` assumes a unit mass; on the iiwa14 wrist (apparent rotational
inertia ~1e-3 kg m²) it is so large that the explicit control loop becomes
unstable at a 2 ms step.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import mujoco
import numpy as np
from numpy.typing import ArrayLike

from labkit.checks import finite_array
from labkit.controllers.joint_space import derived, gains, torque_limits
from labkit.controllers.task_space import damped_task_inertia, task_error
from labkit.errors import InvalidInputError
from labkit.params.declared import check_declared, declared
from labkit.robot import Arm, Command, joint_bias


@dataclass(frozen=True)
class ImpedanceParams:
    """Parameters of :func:`cartesian_impedance`, declared once (docs/parameters.md).

    Stiffness and damping are a scalar or three values (x, y, z).
    """

    pos_stiffness: float | Sequence[float] = declared(
        300.0,
        slider=(10.0, 3000.0),
        log=True,
        unit="N/m",
        symbol="K_pos",
        doc="translational stiffness",
    )
    ori_stiffness: float | Sequence[float] = declared(
        30.0,
        slider=(1.0, 300.0),
        log=True,
        unit="N m/rad",
        symbol="K_ori",
        doc="rotational stiffness",
    )
    pos_damping: float | Sequence[float] | None = declared(
        None, optional=True, unit="N s/m", symbol="D_pos", doc="None: 2 ζ √(K Λ_ii)"
    )
    ori_damping: float | Sequence[float] | None = declared(
        None, optional=True, unit="N m s/rad", symbol="D_ori", doc="None: 2 ζ √(K Λ_ii)"
    )
    damping_ratio: float = declared(
        1.0, slider=(0.0, 2.0), symbol="ζ", doc="ζ of D = 2 ζ √(K Λ_ii)"
    )
    bias_compensation: bool = declared(True, symbol="h", doc="add the bias forces h(q, q̇)")
    clip: bool = declared(True, doc="clip to the actuators' torque limits")

    def __post_init__(self) -> None:
        check_declared(self)
        for name in ("pos_stiffness", "ori_stiffness", "pos_damping", "ori_damping"):
            value = getattr(self, name)
            if isinstance(value, tuple) and len(value) != 3:
                raise InvalidInputError(f"{name} must be a scalar or 3 values, got {value}")


_DEFAULT = ImpedanceParams()  # validated once, not at every step


@dataclass(frozen=True)
class ImpedanceResult:
    """One Cartesian-impedance step.

    Attributes
    ----------
    command, kind
        Joint torques and :attr:`Command.TORQUE`.
    error
        Task error (3 or 6 entries).
    force
        The task wrench ``F``.
    stiffness, damping
        The gains used (3 or 6 entries).
    unclipped, clipped
        The torque before clipping and whether clipping acted.
    """

    command: np.ndarray
    kind: Command
    error: np.ndarray
    force: np.ndarray
    stiffness: np.ndarray
    damping: np.ndarray
    unclipped: np.ndarray
    clipped: bool


def cartesian_impedance(
    arm: Arm,
    data: mujoco.MjData,
    target_pos: ArrayLike,
    target_quat: ArrayLike | None = None,
    params: ImpedanceParams | None = None,
    *,
    target_vel: ArrayLike | None = None,
) -> ImpedanceResult:
    """Cartesian impedance torque (pure; never writes ``data``).

    Parameters
    ----------
    arm
        The arm (torque actuators, tool site).
    data
        Current state after ``mj_forward`` / ``mj_step``.
    target_pos, target_quat
        Target position and orientation (w, x, y, z); ``target_quat=None``
        controls the position only (3 rows), as in the chapter's example.
    params
        :class:`ImpedanceParams`.
    target_vel
        Desired task velocity (3 or 6 entries), default zero.

    Raises
    ------
    InvalidInputError
        NaN/inf target or wrong-length inputs; ``data`` is untouched.
    """
    p = params or _DEFAULT
    e = task_error(arm, data, target_pos, target_quat)
    rows = len(e)
    xd_d = (
        np.zeros(rows) if target_vel is None else finite_array("target velocity", target_vel, rows)
    )
    J = arm.jacobian(data, rows=rows)
    K, D = impedance_gains(arm, data, p, rows)
    F = K * e + D * (xd_d - J @ arm.qdot(data))
    # Map through the arm's own dofs. The chapter's example takes
    # (J^T F + qfrc_bias)[-nu:], which silently picks the wrong entries as soon
    # as nv != nu (the Menagerie Panda: 9 dofs, 8 actuators, one a tendon).
    tau = J.T @ F
    if p.bias_compensation:
        tau = tau + joint_bias(arm.model, data)[arm.dof_adr]
    command = np.clip(tau, *torque_limits(arm)) if p.clip else tau.copy()
    return ImpedanceResult(
        command=command,
        kind=Command.TORQUE,
        error=e,
        force=F,
        stiffness=K,
        damping=D,
        unclipped=tau,
        clipped=bool(np.any(command != tau)),
    )


def impedance_gains(
    arm: Arm, data: mujoco.MjData, p: ImpedanceParams, rows: int
) -> tuple[np.ndarray, np.ndarray]:
    """Stiffness ``K`` and damping ``D`` (3 or 6 entries) of :func:`cartesian_impedance`.

    A damping left ``None`` is ``2 ζ sqrt(K_i Λ_ii)``: critical damping of
    each task axis alone, with ``Λ`` from :func:`task_space_inertia`.
    """
    blocks = [("pos", p.pos_stiffness, p.pos_damping), ("ori", p.ori_stiffness, p.ori_damping)]
    blocks = blocks[: rows // 3]
    # K and the given dampings depend on the frozen parameters only: built once.
    K, given = derived((p, rows), lambda: _fixed_gains(blocks))
    if not any(d is None for _, _, d in blocks):
        return K, given
    jac = arm.jacobian(data, rows=rows, full=True)
    lam = damped_task_inertia(arm.model, data, jac, 1e-3).inertia
    D = p.damping_ratio * 2.0 * np.sqrt(K * np.maximum(np.diag(lam), 0.0))
    return K, np.where(np.isnan(given), D, given)  # given damping overrides block by block


def _fixed_gains(blocks: list) -> tuple[np.ndarray, np.ndarray]:
    """``K`` and the given damping of each block (NaN where it defaults to critical)."""
    K = np.concatenate([gains(f"{name}_stiffness", k, 3) for name, k, _ in blocks])
    given = np.full(len(K), np.nan)
    for k, (name, _, d) in enumerate(blocks):
        if d is not None:
            given[3 * k : 3 * k + 3] = gains(f"{name}_damping", d, 3)
    return K, given
