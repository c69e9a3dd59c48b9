"""Operational-space control (Khatib 1987), as in the chapter's S2.11 and mjctrl.

The task-space inertia ``Λ = (J M⁻¹ Jᵀ)⁻¹`` turns a desired task acceleration
``a = Kp e + Kd (ẋ_d - ẋ) + ẍ_d`` into a task force ``F = Λ a``; the torque is
``τ = Jᵀ F + N τ₀ + (bias terms)``, where the dynamically consistent
nullspace projector ``N = I - Jᵀ J̄ᵀ`` with ``J̄ = M⁻¹ Jᵀ Λ`` keeps the posture
torque ``τ₀`` from producing any task acceleration (``J M⁻¹ N = 0``).

Two forms (docs/architecture.md, section 7: say which terms are included):

``form="bias"`` (default, mjctrl's ``opspace.py``)
    ``τ = Jᵀ Λ a + N τ₀ + h``. Includes Λ, the dynamically consistent
    nullspace and joint-space bias compensation ``h`` (``qfrc_bias``:
    gravity + Coriolis/centrifugal). Leaves out the ``-Λ J̇ q̇`` term, so the
    closed loop is ``ẍ = a + J̇ q̇``: configuration independent only while the
    arm moves slowly.
``form="full"``
    ``τ = Jᵀ (Λ a + μ + p) + N (τ₀ + h)`` with the task-space bias
    ``μ + p = Λ J M⁻¹ h - Λ J̇ q̇`` (Coriolis/centrifugal and gravity seen at
    the task, plus the ``J̇ q̇`` term, from ``mj_jacDot`` or finite
    differences) and the nullspace share of ``h`` through ``N``. Algebraically
    ``τ = Jᵀ Λ (a - J̇ q̇) + h + N τ₀``, which gives exactly ``ẍ = a`` (away
    from singularities, without torque saturation or contacts). Never add
    ``qfrc_bias`` again on top of ``μ + p``: that compensates it twice.

``h = qfrc_bias - qfrc_gravcomp - qfrc_spring`` (a model compiled with
gravity compensation already cancels gravity; spring forces are potential
forces like gravity), optionally minus the passive damping ``qfrc_damper``.

Λ, ``N`` and ``J̇ q̇`` come from :mod:`labkit.controllers.task_space`
(``M⁻¹ Jᵀ`` from ``mj_solveM``, Λ damped near singularities). Defaults are
mjctrl's: stiffness 100 N/m and 50 N m/rad, damping ``2 ζ sqrt(Kp)`` with
ζ = 1 (critical for unit task inertia, which Λ makes true), error scaled by ``Kpos = Kori = 0.95``,
nullspace stiffness ``Kp_null = [75, 75, 50, 50, 40, 25, 25]`` with critical
damping, bias compensation on. The controller is pure: it reads ``data``
(after ``mj_forward`` / ``mj_step``) and returns joint torques.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import mujoco
import numpy as np
from numpy.typing import ArrayLike

from labkit.checks import finite_array, positive
from labkit.controllers.joint_space import derived, posture, torque_limits
from labkit.controllers.task_space import (
    TaskInertia,
    damped_task_inertia,
    jac_dot_qdot,
    project_nullspace,
    task_error,
)
from labkit.errors import InvalidInputError
from labkit.params.declared import check_declared, declared
from labkit.robot import Arm, Command, joint_bias, site_id

__all__ = [
    "MJCTRL_KP_NULL",
    "OSCParams",
    "OSCResult",
    "opspace",
    "repulsion_torque",
]

#: mjctrl's nullspace stiffness for the 7-joint iiwa14 (``opspace.py``).
MJCTRL_KP_NULL = (75.0, 75.0, 50.0, 50.0, 40.0, 25.0, 25.0)


@dataclass(frozen=True)
class OSCParams:
    """Parameters of :func:`opspace` (defaults: mjctrl's ``opspace.py``).

    Each field declares its bounds, slider range, unit, symbol and doc
    (:func:`labkit.params.declared.declared`; the table is in
    docs/parameters.md). Stiffness and damping are a scalar or three values;
    the posture gains a scalar or one per joint. ``error_gain`` is mjctrl's
    ``Kpos = Kori = 0.95`` with ``integration_dt = 1`` (1 is the textbook
    law). ``compensate_damping`` stays off: cancelling passive damping
    explicitly while the integrator applies it implicitly can destabilise
    light links (the iiwa14 copy's tendon damping of 20 makes its wrist
    diverge at a 2 ms step when it is on).
    """

    pos_stiffness: float | Sequence[float] = declared(
        100.0,
        slider=(5.0, 2000.0),
        log=True,
        unit="N/m",
        symbol="K_p,pos",
        doc="translational task stiffness",
    )
    ori_stiffness: float | Sequence[float] = declared(
        50.0,
        slider=(2.0, 1000.0),
        log=True,
        unit="N m/rad",
        symbol="K_p,ori",
        doc="rotational task stiffness",
    )
    pos_damping: float | Sequence[float] | None = declared(
        None, optional=True, unit="N s/m", symbol="K_d,pos", doc="None: 2 ζ √K_p"
    )
    ori_damping: float | Sequence[float] | None = declared(
        None, optional=True, unit="N m s/rad", symbol="K_d,ori", doc="None: 2 ζ √K_p"
    )
    damping_ratio: float = declared(
        1.0, slider=(0.0, 2.0), symbol="ζ", doc="K_d = 2 ζ √K_p (critical for unit Λ)"
    )
    error_gain: float = declared(0.95, symbol="K_e", doc="scale on the pose error e")
    null_stiffness: float | Sequence[float] | None = declared(
        MJCTRL_KP_NULL,
        optional=True,
        slider=(0.0, 200.0),
        unit="N m/rad",
        symbol="K_p,null",
        doc="posture stiffness of τ₀; None: no posture task",
    )
    null_damping: float | Sequence[float] | None = declared(
        None, optional=True, unit="N m s/rad", symbol="K_d,null", doc="None: 2 ζ √K_p,null"
    )
    posture: Sequence[float] | None = declared(
        None, None, optional=True, unit="rad", symbol="q₀", doc="posture; None: home keyframe"
    )
    form: str = declared(
        "bias", choices=("bias", "full"), doc="full adds μ + p and J̇q̇ (module docstring)"
    )
    singular_damping: float = declared(
        1e-3, symbol="ε", doc="damping of the inverse of Λ⁻¹ near singularities"
    )
    bias_compensation: bool = declared(True, symbol="h", doc="add the bias forces h")
    compensate_springs: bool = declared(True, doc="also cancel qfrc_spring")
    compensate_damping: bool = declared(False, doc="also cancel qfrc_damper")
    jdot: str = declared(
        "jacdot", choices=("jacdot", "fd"), doc="J̇q̇ from mj_jacDot or a central difference"
    )
    clip: bool = declared(True, doc="clip to the actuators' torque limits")

    def __post_init__(self) -> None:
        check_declared(self)  # every field, against its declared bounds, once
        for name in ("pos_stiffness", "ori_stiffness", "pos_damping", "ori_damping"):
            value = getattr(self, name)
            if isinstance(value, tuple) and len(value) != 3:
                raise InvalidInputError(f"{name} must be a scalar or 3 values, got {value}")

    def task_gains(self, rows: int) -> tuple[np.ndarray, np.ndarray]:
        """Stiffness ``Kp`` and damping ``Kd`` for a 3- or 6-row task.

        Plain conversion: ``__post_init__`` has validated every gain once.
        """
        kp = np.full(3, self.pos_stiffness, dtype=float)
        kd = _damping(self.pos_damping, kp, self.damping_ratio)
        if rows == 3:
            return kp, kd
        kr = np.full(3, self.ori_stiffness, dtype=float)
        dr = _damping(self.ori_damping, kr, self.damping_ratio)
        return np.concatenate([kp, kr]), np.concatenate([kd, dr])

    def null_gains(self, n: int) -> tuple[np.ndarray, np.ndarray] | None:
        """Posture stiffness ``Kp_null`` and damping for an ``n``-joint arm, or None."""
        if self.null_stiffness is None:
            return None
        for name in ("null_stiffness", "null_damping"):
            value = getattr(self, name)
            if np.ndim(value) and len(value) != n:
                raise InvalidInputError(
                    f"{name} has {len(value)} entries but the arm has {n} joints (the "
                    f"default is mjctrl's 7-joint iiwa vector); pass a scalar or {n} values, "
                    f"or null_stiffness=None for no posture task"
                )
        knp = np.full(n, self.null_stiffness, dtype=float)
        return knp, _damping(self.null_damping, knp, self.damping_ratio)


def _damping(value, stiffness: np.ndarray, ratio: float) -> np.ndarray:
    """A given damping, or ``2 ζ sqrt(K)`` (critical for unit inertia) when ``None``."""
    if value is None:
        return ratio * 2.0 * np.sqrt(stiffness)
    return np.full(len(stiffness), value, dtype=float)


_DEFAULT = OSCParams()  # built once: the defaults are validated at import


@dataclass(frozen=True)
class OSCResult:
    """One operational-space control step.

    Attributes
    ----------
    command, kind
        Joint torques (one per arm joint) and :attr:`Command.TORQUE`.
    error
        Task error (3 or 6 entries, before ``error_gain``).
    task_accel
        Desired task acceleration ``a``.
    task_force
        ``Λ a`` (plus ``μ + p`` in the full form).
    task_bias
        ``μ + p`` (zeros in the bias form).
    jdot_qdot
        ``J̇ q̇`` (zeros in the bias form).
    nullspace_torque
        ``N τ₀`` at the arm joints.
    inertia
        Λ.
    task_inertia
        The :class:`TaskInertia` Λ came from; its diagnostics ``eig_min``
        (smallest eigenvalue of ``Λ⁻¹``, 0 at a singularity) and
        ``near_singular`` (the singularity damping of Λ was active) are
        computed only when read (an eigen-decomposition the law does not need).
    unclipped
        The torque before clipping; ``clipped`` says whether clipping acted.
    form
        ``"bias"`` or ``"full"``.
    """

    command: np.ndarray
    kind: Command
    error: np.ndarray
    task_accel: np.ndarray
    task_force: np.ndarray
    task_bias: np.ndarray
    jdot_qdot: np.ndarray
    nullspace_torque: np.ndarray
    inertia: np.ndarray
    task_inertia: TaskInertia = field(repr=False)
    unclipped: np.ndarray
    clipped: bool
    form: str

    @property
    def eig_min(self) -> float:
        """Smallest eigenvalue of ``Λ⁻¹`` (0 at a singularity); computed when read."""
        return self.task_inertia.eig_min

    @property
    def near_singular(self) -> bool:
        """True when the singularity damping of Λ was active; computed when read."""
        return self.task_inertia.damped


def opspace(
    arm: Arm,
    data: mujoco.MjData,
    target_pos: ArrayLike,
    target_quat: ArrayLike | None = None,
    params: OSCParams | None = None,
    *,
    target_vel: ArrayLike | None = None,
    target_acc: ArrayLike | None = None,
    null_torque: ArrayLike | None = None,
) -> OSCResult:
    """Operational-space control torque for a target pose (pure; never writes ``data``).

    Parameters
    ----------
    arm, data, params
        Torque-driven arm with a tool site, its state after ``mj_forward``, :class:`OSCParams`.
    target_pos, target_quat
        Target site position and orientation (w, x, y, z); ``None``: position only.
    target_vel, target_acc, null_torque
        Optional ``ẋ_d``, ``ẍ_d`` (3 or 6 entries) and a joint torque added to ``τ₀`` before
        the nullspace projection (exercise 7). Bad input: :class:`InvalidInputError`.
    """
    p = params or _DEFAULT
    e = task_error(arm, data, target_pos, target_quat)
    rows = len(e)
    xd_d, xdd_d, tau_extra = _checked_extras(arm, rows, target_vel, target_acc, null_torque)
    J = arm.jacobian(data, rows=rows, full=True)  # rows x nv, zero outside the arm
    Kp, Kd = derived((p, rows), lambda: p.task_gains(rows))
    a = Kp * (p.error_gain * e) + Kd * (xd_d - J @ data.qvel) + xdd_d
    ti = damped_task_inertia(arm.model, data, J, p.singular_damping)
    Lam = ti.inertia  # Λ = (J M⁻¹ Jᵀ)⁻¹
    N_tau0 = project_nullspace(J, ti, _posture_torque(arm, data, p, tau_extra))  # N τ₀
    h = _bias(arm, data, p)  # h: gravity, Coriolis/centrifugal (and springs) to cancel
    if p.form == "bias":  # mjctrl: τ = Jᵀ Λ a + N τ₀ + h
        jdq, mu_p, F = np.zeros(rows), np.zeros(rows), Lam @ a
        tau = J.T @ F + N_tau0 + h
    else:  # τ = Jᵀ (Λ a + μ + p) + N τ₀ + N h, with μ + p = Λ J M⁻¹ h - Λ J̇ q̇
        jdq = jac_dot_qdot(arm, data, rows, p.jdot)
        mu_p = Lam @ (ti.minv_jt.T @ h) - Lam @ jdq
        F = Lam @ a + mu_p
        tau = J.T @ F + (N_tau0 + project_nullspace(J, ti, h))
    tau = tau[arm.dof_adr]
    command = np.clip(tau, *torque_limits(arm)) if p.clip else tau.copy()
    return OSCResult(
        command=command,
        kind=Command.TORQUE,
        error=e,
        task_accel=a,
        task_force=F,
        task_bias=mu_p,
        jdot_qdot=jdq,
        nullspace_torque=N_tau0[arm.dof_adr],
        inertia=Lam,
        task_inertia=ti,
        unclipped=tau,
        clipped=bool(np.any(command != tau)),
        form=p.form,
    )


def _checked_extras(arm: Arm, rows: int, target_vel, target_acc, null_torque):
    """``ẋ_d``, ``ẍ_d`` (zeros when omitted) and the extra posture torque, checked."""
    zeros = np.zeros(rows)
    xd = zeros if target_vel is None else finite_array("target velocity", target_vel, rows)
    xdd = zeros if target_acc is None else finite_array("target acceleration", target_acc, rows)
    extra = np.zeros(arm.n)
    if null_torque is not None:
        extra = finite_array("null torque", null_torque, arm.n)
    return xd, xdd, extra


def _bias(arm: Arm, data: mujoco.MjData, p: OSCParams) -> np.ndarray:
    """The compensated bias ``h`` (module docstring), zeros without bias compensation."""
    if not p.bias_compensation:
        return np.zeros(arm.model.nv)
    return joint_bias(arm.model, data, springs=p.compensate_springs, damping=p.compensate_damping)


def _posture_torque(arm: Arm, data: mujoco.MjData, p: OSCParams, extra: np.ndarray) -> np.ndarray:
    """``τ₀ = Kp_null (q₀ - q) - Kd_null q̇ + extra`` over all ``nv`` dofs (zero off the arm).

    The posture PD is treated as a torque, as in mjctrl; no posture task
    (``null_stiffness=None``) leaves only ``extra``.
    """
    tau0 = np.zeros(arm.model.nv)
    tau0[arm.dof_adr] = extra
    if p.null_stiffness is not None:
        knp, knd, q0 = derived(
            (p, arm), lambda: (*p.null_gains(arm.n), np.array(posture(arm, p.posture)))
        )
        tau0[arm.dof_adr] += knp * (q0 - arm.q(data)) - knd * arm.qdot(data)
    return tau0


def repulsion_torque(
    arm: Arm,
    data: mujoco.MjData,
    site: str,
    obstacle_pos: ArrayLike,
    *,
    influence: float = 0.3,
    gain: float = 10.0,
) -> np.ndarray:
    """Joint torque that pushes a site (e.g. the elbow) away from a point obstacle.

    The potential-field force of exercise 7,
    ``f = gain (1/d - 1/d₀) (x - o) / d`` for ``d < d₀`` (zero beyond the
    influence distance ``d₀``), mapped through the site's position Jacobian
    over the arm's joints, ``τ = J_siteᵀ f``. Pass it as
    ``opspace(..., null_torque=tau)``: the dynamically consistent projection
    keeps it from disturbing the end-effector task.

    Returns
    -------
    numpy.ndarray
        One torque per arm joint (zeros outside the influence distance).
    """
    o = finite_array("obstacle position", obstacle_pos, 3)
    d0 = positive("influence", influence)
    k = positive("gain", gain, allow_zero=True)
    sid = site_id(arm.model, site)
    diff = data.site_xpos[sid] - o
    dist = float(np.linalg.norm(diff))
    if dist >= d0 or dist == 0.0:
        return np.zeros(arm.n)
    force = k * (1.0 / dist - 1.0 / d0) * diff / dist
    jacp = np.zeros((3, arm.model.nv))
    mujoco.mj_jacSite(arm.model, data, jacp, None, sid)
    return jacp[:, arm.dof_adr].T @ force
