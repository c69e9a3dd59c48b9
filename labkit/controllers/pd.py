"""Joint-space PD with bias compensation and torque limits (chapter S2.6).

.. math::

    \\tau = K_p (q_d - q) + K_d (\\dot q_d - \\dot q) + \\tau_{ff} + h(q, \\dot q)

with ``h`` the bias forces at the arm's dofs (``qfrc_bias``: gravity,
Coriolis, centrifugal; see :func:`joint_bias` for gravcomp and springs),
clipped to what the actuators can deliver (force range, control range times
gear). The bias is read at each arm joint's own dof through
``jnt_dofadr``, never as the tail of ``qfrc_bias``.

The default damping is ``K_d = 2 ζ sqrt(K_p M_ii(q))``: critical damping of
each joint treated as a single inertia ``M_ii`` (the diagonal of the
joint-space inertia, armature included). The chapter's ``K_d = 2 sqrt(K_p)``
is the special case ``M_ii = 1``, which is far off for a Panda wrist
(``M_ii`` ~ 0.01-0.1 kg m²) and overdamps it tenfold.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import mujoco
import numpy as np
from numpy.typing import ArrayLike

from labkit.checks import finite_array
from labkit.controllers.joint_space import derived, gains, torque_limits
from labkit.params.declared import check_declared, declared
from labkit.robot import Arm, Command, joint_bias, mass_matrix


@dataclass(frozen=True)
class PDParams:
    """Parameters of :func:`joint_pd`, declared once (docs/parameters.md has the table).

    Attributes
    ----------
    kp
        ``K_p``: stiffness, N m/rad (scalar or one per joint), >= 0.
    kd
        ``K_d``: damping, N m s/rad; ``None`` means ``2 ζ sqrt(K_p M_ii)``.
    damping_ratio
        ζ for the default damping.
    bias_compensation
        Add the bias forces ``h`` (gravity + Coriolis).
    clip
        Clip to the actuators' torque limits.
    """

    kp: float | Sequence[float] = declared(
        100.0, slider=(1.0, 1000.0), log=True, unit="N m/rad", symbol="K_p", doc="joint stiffness"
    )
    kd: float | Sequence[float] | None = declared(
        None, optional=True, unit="N m s/rad", symbol="K_d", doc="None: 2 ζ √(K_p M_ii)"
    )
    damping_ratio: float = declared(
        1.0, slider=(0.0, 2.0), symbol="ζ", doc="K_d = 2 ζ √(K_p M_ii), critical at 1"
    )
    bias_compensation: bool = declared(
        True, symbol="h", doc="add qfrc_bias (gravity + Coriolis) at the arm's dofs"
    )
    clip: bool = declared(True, doc="clip to the actuators' torque limits")

    def __post_init__(self) -> None:
        check_declared(self)


_DEFAULT = PDParams()  # validated once, not at every step


@dataclass(frozen=True)
class PDResult:
    """One joint-PD step.

    Attributes
    ----------
    command, kind
        Joint torques and :attr:`Command.TORQUE`.
    error
        ``q_d - q``.
    feedback
        The PD part ``K_p e + K_d ė``.
    bias
        The compensated bias (zeros when off).
    kd
        The damping actually used.
    unclipped, clipped
        The torque before clipping and whether clipping acted.
    """

    command: np.ndarray
    kind: Command
    error: np.ndarray
    feedback: np.ndarray
    bias: np.ndarray
    kd: np.ndarray
    unclipped: np.ndarray
    clipped: bool


def joint_pd(
    arm: Arm,
    data: mujoco.MjData,
    q_des: ArrayLike,
    params: PDParams | None = None,
    *,
    qd_des: ArrayLike | None = None,
    tau_ff: ArrayLike | None = None,
) -> PDResult:
    """Joint PD torque towards ``q_des`` (pure; never writes ``data``).

    Parameters
    ----------
    arm
        The arm (torque actuators).
    data
        Current state after ``mj_forward`` / ``mj_step``.
    q_des
        Desired joint positions, one per arm joint.
    params
        :class:`PDParams`.
    qd_des
        Desired joint velocities (default zero).
    tau_ff
        Feed-forward torque added before clipping.

    Raises
    ------
    InvalidInputError
        NaN/inf or wrong-length inputs; ``data`` is untouched.
    """
    p = params or _DEFAULT
    qd = finite_array("desired joint positions", q_des, arm.n)
    vd = np.zeros(arm.n) if qd_des is None else finite_array("desired velocities", qd_des, arm.n)
    ff = np.zeros(arm.n) if tau_ff is None else finite_array("feed-forward torque", tau_ff, arm.n)
    kp = derived((p, arm), lambda: gains("kp", p.kp, arm.n).copy())  # built once
    if p.kd is None:
        m_ii = np.diag(mass_matrix(arm.model, data))[arm.dof_adr]
        kd = p.damping_ratio * 2.0 * np.sqrt(kp * m_ii)
    else:
        kd = derived((p, arm, "kd"), lambda: gains("kd", p.kd, arm.n).copy())
    err = qd - arm.q(data)
    fb = kp * err + kd * (vd - arm.qdot(data))
    bias = joint_bias(arm.model, data)[arm.dof_adr] if p.bias_compensation else np.zeros(arm.n)
    tau = fb + bias + ff
    out = np.clip(tau, *torque_limits(arm)) if p.clip else tau.copy()
    return PDResult(
        command=out,
        kind=Command.TORQUE,
        error=err,
        feedback=fb,
        bias=bias,
        kd=kd,
        unclipped=tau,
        clipped=bool(np.any(out != tau)),
    )
