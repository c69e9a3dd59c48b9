"""Operational-space control (Khatib 1987), as in the chapter's S2.11 and mjctrl.

The task-space inertia ``Λ = (J M⁻¹ Jᵀ)⁻¹`` turns a desired task acceleration
``a = Kp e + Kd (ẋ_d - ẋ) + ẍ_d`` into a task force ``F = Λ a``; the torque is
``τ = Jᵀ F + N τ₀ + (bias terms)``, where the dynamically consistent
nullspace projector ``N = I - Jᵀ J̄ᵀ`` with ``J̄ = M⁻¹ Jᵀ Λ`` keeps the posture
torque ``τ₀`` from producing any task acceleration (``J M⁻¹ N = 0``).

Two forms (DESIGN section 9: say which terms are included):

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

Near a singularity ``Λ⁻¹`` loses rank and ``Λ`` blows up. Λ is computed from
the eigen-decomposition ``Λ⁻¹ = V diag(μ_i) Vᵀ`` as
``V diag(μ_i / (μ_i² + ε²)) Vᵀ``: the damped-least-squares filter of the
diffik module applied to ``Λ⁻¹``. For ``μ_i >> ε`` this is the exact inverse
(relative error ``(ε/μ_i)²``); in a singular direction (``μ_i -> 0``) the
task force goes to zero instead of infinity, and it is never larger than
``1 / (2ε)``. ``ε = 0`` gives the exact inverse (used by the tests). mjctrl
instead switches to ``pinv(Λ⁻¹, rcond=1e-2)`` when ``det(Λ⁻¹) < 1e-2``.

``M⁻¹ Jᵀ`` comes from ``mj_solveM`` (the sparse factor MuJoCo already has),
never from an explicit inverse. Defaults are mjctrl's: stiffness 100 N/m and
50 N m/rad, damping ``2 ζ sqrt(Kp)`` with ζ = 1 (critical for unit task
inertia, which Λ makes true), error scaled by ``Kpos = Kori = 0.95``,
nullspace stiffness ``Kp_null = [75, 75, 50, 50, 40, 25, 25]`` with critical
damping, gravity compensation on. The controller is pure: it reads ``data``
(after ``mj_forward`` / ``mj_step``) and returns joint torques.
"""

from __future__ import annotations

import math
import threading
import weakref
from collections.abc import Sequence
from dataclasses import dataclass, field

import mujoco
import numpy as np

from labkit.checks import finite_array, positive
from labkit.controllers._common import (
    gains,
    optional_gains,
    posture,
    solve_m,
    task_error_fast,
    torque_limits,
)
from labkit.errors import InvalidInputError
from labkit.robot import Arm, Command, joint_bias

#: mjctrl's nullspace stiffness for the 7-joint iiwa14 (``opspace.py``).
MJCTRL_KP_NULL = (75.0, 75.0, 50.0, 50.0, 40.0, 25.0, 25.0)


@dataclass(frozen=True)
class OSCParams:
    """Parameters of :func:`opspace` (defaults: mjctrl's ``opspace.py``).

    Attributes
    ----------
    pos_stiffness, ori_stiffness
        Task stiffness, N/m and N m/rad (scalar or 3 values); mjctrl 100, 50.
    pos_damping, ori_damping
        Task damping; ``None`` means ``damping_ratio * 2 sqrt(stiffness)``.
    damping_ratio
        ζ used for every ``None`` damping (mjctrl: 1, critical).
    error_gain
        Scale on the pose error before the stiffness (mjctrl's
        ``Kpos = Kori = 0.95`` with ``integration_dt = 1``); 1 for the textbook law.
    null_stiffness
        Posture stiffness ``Kp_null`` (scalar or one per joint), ``None`` for no
        posture task. The default is mjctrl's 7-joint vector.
    null_damping
        ``None`` means ``damping_ratio * 2 sqrt(null_stiffness)``.
    posture
        ``q₀``; ``None`` uses the model's ``home`` keyframe (else ``qpos0``).
    form
        ``"bias"`` (mjctrl) or ``"full"`` (adds the task-space bias and J̇q̇);
        see the module docstring.
    singular_damping
        ε of the damped inverse of ``Λ⁻¹`` (>= 0; 0 is the exact inverse).
    gravity_compensation
        Add the bias ``h`` (both forms); False drops it.
    compensate_springs
        Also cancel joint/tendon spring forces ``qfrc_spring`` (a no-op on
        models without springs, such as mjctrl's iiwa).
    compensate_damping
        Also cancel passive damping ``qfrc_damper`` (off: it only helps, and
        cancelling it explicitly while the integrator applies it implicitly
        can destabilise light links: the iiwa14 copy's tendon damping of 20
        makes its wrist diverge at a 2 ms step when this is on).
    jdot
        ``"jacdot"`` (``mj_jacDot``) or ``"fd"`` (central finite difference)
        for ``J̇ q̇`` in the full form.
    clip
        Clip torques to the actuators' force / control ranges.
    """

    pos_stiffness: float | Sequence[float] = 100.0
    ori_stiffness: float | Sequence[float] = 50.0
    pos_damping: float | Sequence[float] | None = None
    ori_damping: float | Sequence[float] | None = None
    damping_ratio: float = 1.0
    error_gain: float = 0.95
    null_stiffness: float | Sequence[float] | None = MJCTRL_KP_NULL
    null_damping: float | Sequence[float] | None = None
    posture: Sequence[float] | None = None
    form: str = "bias"
    singular_damping: float = 1e-3
    gravity_compensation: bool = True
    compensate_springs: bool = True
    compensate_damping: bool = False
    jdot: str = "jacdot"
    clip: bool = True
    _gains: dict = field(init=False, repr=False, compare=False)
    _null: dict = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        for name in ("pos_stiffness", "ori_stiffness", "pos_damping", "ori_damping"):
            value = getattr(self, name)
            if value is not None:
                gains(name, value, 3)  # scalar or 3 values, finite, >= 0
        positive("damping_ratio", self.damping_ratio, allow_zero=True)
        positive("error_gain", self.error_gain, allow_zero=True)
        positive("singular_damping", self.singular_damping, allow_zero=True)
        for name in ("null_stiffness", "null_damping"):
            value = getattr(self, name)
            if value is not None:
                arr = finite_array(name, value)
                if np.any(arr < 0):
                    raise InvalidInputError(f"{name} must be >= 0, got {arr}")
        if self.posture is not None:
            finite_array("posture", self.posture)
        if self.form not in ("bias", "full"):
            raise InvalidInputError(f"form must be 'bias' or 'full', got {self.form!r}")
        if self.jdot not in ("jacdot", "fd"):
            raise InvalidInputError(f"jdot must be 'jacdot' or 'fd', got {self.jdot!r}")
        # Frozen: the gain vectors can be worked out once.
        object.__setattr__(self, "_gains", {3: self._task_gains(3), 6: self._task_gains(6)})
        object.__setattr__(self, "_null", {})  # posture gains by arm size, filled on use

    def task_gains(self, rows: int) -> tuple[np.ndarray, np.ndarray]:
        """Stiffness and damping vectors for a 3- or 6-row task (copies)."""
        kp, kd = self._gains[rows]
        return kp.copy(), kd.copy()

    def _null_gains(self, n: int) -> tuple[np.ndarray, np.ndarray] | None:
        """Posture stiffness and damping for an ``n``-joint arm (cached), or None."""
        if self.null_stiffness is None:
            return None
        if n not in self._null:
            if np.ndim(self.null_stiffness) and len(self.null_stiffness) != n:
                raise InvalidInputError(
                    f"null_stiffness has {len(self.null_stiffness)} entries but the arm has {n} "
                    f"joints (the default is mjctrl's 7-joint iiwa vector); pass a scalar or "
                    f"{n} values, or None for no posture task"
                )
            knp = gains("null_stiffness", self.null_stiffness, n)
            knd = optional_gains("null_damping", self.null_damping, n)
            knd = self.damping_ratio * 2.0 * np.sqrt(knp) if knd is None else knd
            self._null[n] = (knp, knd)
        return self._null[n]

    def _task_gains(self, rows: int) -> tuple[np.ndarray, np.ndarray]:
        kp = gains("pos_stiffness", self.pos_stiffness, 3)
        kd = optional_gains("pos_damping", self.pos_damping, 3)
        kd = self.damping_ratio * 2.0 * np.sqrt(kp) if kd is None else kd
        if rows == 3:
            return kp, kd
        kr = gains("ori_stiffness", self.ori_stiffness, 3)
        dr = optional_gains("ori_damping", self.ori_damping, 3)
        dr = self.damping_ratio * 2.0 * np.sqrt(kr) if dr is None else dr
        return np.concatenate([kp, kr]), np.concatenate([kd, dr])


_DEFAULT = OSCParams()


@dataclass(frozen=True)
class TaskInertia:
    """``Λ`` and what it took to compute it.

    Attributes
    ----------
    inertia
        Λ (rows x rows), damped near singularities.
    inverse
        ``Λ⁻¹ = J M⁻¹ Jᵀ``.
    minv_jt
        ``M⁻¹ Jᵀ`` (nv x rows), from ``mj_solveM``.
    eig_min
        Smallest eigenvalue of ``Λ⁻¹`` (0 at a singularity).
    damped
        True when ε changed some direction by more than 1 %.
    """

    inertia: np.ndarray
    inverse: np.ndarray
    minv_jt: np.ndarray
    eig_min: float
    damped: bool


def task_space_inertia(
    model: mujoco.MjModel, data: mujoco.MjData, jac, singular_damping: float = 0.0
) -> TaskInertia:
    """``Λ = (J M⁻¹ Jᵀ)⁻¹`` for a task Jacobian over all ``nv`` dofs (rows x nv).

    ``M⁻¹ Jᵀ`` via ``mj_solveM``; the inverse is damped as described in the
    module docstring (``singular_damping`` = ε, 0 for the exact inverse).
    """
    j = finite_array("Jacobian", jac)
    if j.ndim != 2 or j.shape[1] != model.nv:
        raise InvalidInputError(f"Jacobian must have shape (m, nv={model.nv}), got {j.shape}")
    eps = positive("singular_damping", singular_damping, allow_zero=True)
    return _task_inertia(model, data, j, eps)


# Public NumPy only: its private eigh kernel would save ~4 us a call but can
# move between releases.
_eigh = np.linalg.eigh


def _task_inertia(model, data, j: np.ndarray, eps: float) -> TaskInertia:
    """Unchecked :func:`task_space_inertia`."""
    minv_jt = solve_m(model, data, j.T)
    lam, inv, eig_min, damped = _damped_inverse(j @ minv_jt, eps)
    return TaskInertia(lam, inv, minv_jt, eig_min, damped)


def _damped_inverse(inv: np.ndarray, eps: float) -> tuple[np.ndarray, np.ndarray, float, bool]:
    """``(Λ, Λ⁻¹ symmetrised, eig_min, damped)`` from ``Λ⁻¹ = J M⁻¹ Jᵀ`` (module docstring).

    The eigen-decomposition gives the damped inverse and ``eig_min`` in one
    go. A Cholesky route (``Λ = (Λ⁻² + ε² I)⁻¹ Λ⁻¹`` through ``mju_cholSolve``,
    plus a Cholesky of ``Λ⁻¹ - 10 ε I`` for the ``damped`` flag) was measured
    no faster on 6 x 6 once Λ is formed explicitly, and would have needed a
    second computation for ``eig_min``.
    """
    inv = 0.5 * (inv + inv.T)  # symmetric up to rounding; make eigh see it exactly
    mu, vecs = _eigh(inv)
    mu = np.maximum(mu, 0.0)  # PSD in exact arithmetic
    if eps > 0:
        filt = mu / (mu * mu + eps * eps)
        damped = bool(mu[0] < 10.0 * eps)  # (ε/μ)² > 1 % (eigh sorts ascending)
    else:
        if mu[0] <= 1e-12 * max(mu[-1], 1e-300):
            raise InvalidInputError(
                "the task Jacobian is singular here, so Λ = (J M⁻¹ Jᵀ)⁻¹ does not exist; "
                "use singular_damping > 0"
            )
        filt = 1.0 / mu
        damped = False
    lam = (vecs * filt) @ vecs.T
    return lam, inv, float(mu[0]), damped


def dynamic_nullspace(jac, minv_jt, inertia) -> np.ndarray:
    """Dynamically consistent nullspace projector ``N = I - Jᵀ J̄ᵀ``, ``J̄ = M⁻¹ Jᵀ Λ``.

    Torques ``N τ₀`` produce no task acceleration: ``J M⁻¹ N = 0`` (with the
    exact Λ). Contrast the kinematic ``I - J⁺ J``, which ignores the inertia.
    """
    j = np.asarray(jac, dtype=float)
    jbar = np.asarray(minv_jt) @ np.asarray(inertia)
    return np.eye(j.shape[1]) - j.T @ jbar.T


def _project(jac: np.ndarray, ti: TaskInertia, x: np.ndarray) -> np.ndarray:
    """``N x = x - Jᵀ Λ J M⁻¹ x`` (the dynamically consistent projection of a torque)."""
    return x - jac.T @ (ti.inertia @ (ti.minv_jt.T @ x))


class _Work:
    """Scratch arrays of one arm for :func:`opspace` (one per thread: the controller
    stays pure and re-entrant; nothing in here is ever returned)."""

    def __init__(self, arm: Arm) -> None:
        nv = arm.model.nv
        dofs = np.asarray(arm.dof_adr, dtype=int)
        self.jac = np.zeros((6, nv))
        # Columns that are not arm dofs get zeroed (none on a bare arm).
        self.other = np.setdiff1d(np.arange(nv), dofs)
        self.jminv = {3: np.empty((3, nv)), 6: np.empty((6, nv))}
        self.quat = np.empty(4)
        self.conj = np.empty(4)
        self.diff = np.empty(4)
        self.arm_is_all = self.other.size == 0 and np.array_equal(dofs, np.arange(nv))
        self.lo, self.hi = torque_limits(arm)
        self.clips = bool(np.isfinite(self.lo).any() or np.isfinite(self.hi).any())
        self.home = posture(arm, None)  # the default posture target (cached there too)


_LOCAL = threading.local()


def _work(arm: Arm) -> _Work:
    cache = getattr(_LOCAL, "cache", None)
    if cache is None:
        cache = _LOCAL.cache = weakref.WeakKeyDictionary()
    w = cache.get(arm)
    if w is None:
        w = cache[arm] = _Work(arm)
    return w


def _site_jacobian_full(arm: Arm, data: mujoco.MjData, rows: int) -> np.ndarray:
    """Site Jacobian over all nv dofs with the non-arm columns zeroed.

    Only the arm's joints are commanded, so the task is driven through them
    alone; the other dofs still enter through the full ``M⁻¹``.
    """
    jac = np.zeros((6, arm.model.nv))
    mujoco.mj_jacSite(arm.model, data, jac[:3], jac[3:], arm.site_id)
    out = np.zeros((rows, arm.model.nv))
    out[:, arm.dof_adr] = jac[:rows, arm.dof_adr]
    return out


def jac_dot_qdot(
    arm: Arm, data: mujoco.MjData, rows: int = 6, method: str = "jacdot"
) -> np.ndarray:
    """``J̇ q̇`` of the arm's site (rows,), over the arm's dofs.

    ``method="jacdot"`` uses ``mj_jacDot`` (needs ``cvel``, i.e. data after
    ``mj_forward``); ``"fd"`` differentiates ``J(q)`` along ``q̇`` by a central
    difference on a scratch ``MjData`` (the caller's data is not touched).
    """
    m = arm.model
    qvel = np.zeros(m.nv)
    qvel[arm.dof_adr] = data.qvel[arm.dof_adr]
    if method == "jacdot":
        jd = np.zeros((6, m.nv))
        sid = arm.site_id
        mujoco.mj_jacDot(
            m, data, jd[:3], jd[3:], data.site_xpos[sid].reshape(3, 1), int(m.site_bodyid[sid])
        )
        # mj_jacDot differentiates along the full qvel; restrict J̇ to the arm columns.
        return jd[:rows, arm.dof_adr] @ data.qvel[arm.dof_adr]
    if method != "fd":
        raise InvalidInputError(f"method must be 'jacdot' or 'fd', got {method!r}")
    speed = np.linalg.norm(qvel)
    if speed == 0:
        return np.zeros(rows)
    h = 1e-6 / speed
    scratch = mujoco.MjData(m)
    jacs = []
    for sign in (1.0, -1.0):
        scratch.qpos[:] = data.qpos
        mujoco.mj_integratePos(m, scratch.qpos, qvel, sign * h)
        mujoco.mj_kinematics(m, scratch)
        mujoco.mj_comPos(m, scratch)
        jacs.append(_site_jacobian_full(arm, scratch, rows))
    return ((jacs[0] - jacs[1]) / (2 * h)) @ qvel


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
    eig_min
        Smallest eigenvalue of ``Λ⁻¹`` (0 at a singularity).
    near_singular
        True when the singularity damping of Λ was active.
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
    eig_min: float
    near_singular: bool
    unclipped: np.ndarray
    clipped: bool
    form: str


def opspace(
    arm: Arm,
    data: mujoco.MjData,
    target_pos,
    target_quat=None,
    params: OSCParams | None = None,
    *,
    target_vel=None,
    target_acc=None,
    null_torque=None,
) -> OSCResult:
    """Operational-space control torque for a target pose (pure; never writes ``data``).

    Parameters
    ----------
    arm
        The arm (torque actuators, tool site).
    data
        Current state after ``mj_forward`` / ``mj_step`` (the inertia factor, ``qfrc_bias``).
    target_pos, target_quat
        Target site position and orientation (w, x, y, z); ``target_quat=None``
        makes the task position-only (3 rows).
    params
        :class:`OSCParams` (mjctrl defaults when omitted).
    target_vel, target_acc
        Optional task velocity / acceleration feed-forward (3 or 6 entries).
    null_torque
        Extra joint torque (one per arm joint) added to the posture torque
        ``τ₀`` *before* the nullspace projection, e.g. an elbow repulsion
        ``J_elbowᵀ f`` (exercise 7); it cannot disturb the task.

    Returns
    -------
    OSCResult

    Raises
    ------
    InvalidInputError
        NaN/inf target or inputs of the wrong length; ``data`` is untouched.
    """
    p = params or _DEFAULT
    m = arm.model
    if arm.site_id < 0:
        raise InvalidInputError("this controller needs a tool site: build the Arm with site=...")
    tp, tq, xd, xdd, tau_extra = _checked_inputs(
        arm, target_pos, target_quat, target_vel, target_acc, null_torque
    )
    w = _work(arm)
    err = task_error_fast(arm, data, tp, tq, (w.quat, w.conj, w.diff))
    rows = err.shape[0]
    kp, kd = p._gains[rows]

    # The site Jacobian over all nv dofs, non-arm columns zero (scratch, reused).
    jac6 = w.jac
    mujoco.mj_jacSite(m, data, jac6[:3], jac6[3:] if rows == 6 else None, arm.site_id)
    if w.other.size:
        jac6[:, w.other] = 0.0
    jac = jac6[:rows]
    xdot = jac @ data.qvel  # the non-arm columns of jac are zero
    accel = kp * (p.error_gain * err)
    accel = accel - kd * xdot if xd is None else accel + kd * (xd - xdot)
    if xdd is not None:
        accel = accel + xdd
    # J M⁻¹ (rows x nv) from mj_solveM on J's rows; M⁻¹ Jᵀ is its transpose.
    jminv = w.jminv[rows]
    mujoco.mj_solveM(m, data, jminv, jac)
    lam, _, eig_min, damped = _damped_inverse(jac @ jminv.T, p.singular_damping)
    force = lam @ accel

    # Posture torque τ₀ (a joint-space PD, treated as a torque as in mjctrl).
    dofs = arm.dof_adr
    null = p._null_gains(arm.n)
    if null is None and tau_extra is None:
        tau_null = np.zeros(m.nv)  # N 0 = 0
    else:
        tau0 = np.zeros(m.nv)
        if null is not None:
            knp, knd = null
            q0 = _posture(arm, p, w)
            tau0[dofs] = knp * (q0 - data.qpos[arm.qpos_adr]) - knd * data.qvel[dofs]
        if tau_extra is not None:
            tau0[dofs] += tau_extra
        # N x = x - Jᵀ Λ J M⁻¹ x: applied without forming the nv x nv N.
        tau_null = tau0 - jac.T @ (lam @ (jminv @ tau0))

    h = (
        joint_bias(m, data, springs=p.compensate_springs, damping=p.compensate_damping)
        if p.gravity_compensation
        else None
    )
    if p.form == "bias":
        bias_task = np.zeros(rows)
        jdq = np.zeros(rows)
        tau = jac.T @ force + tau_null
        if h is not None:
            tau = tau + h
    else:
        jdq = jac_dot_qdot(arm, data, rows, p.jdot)
        bias_task = -lam @ jdq
        if h is not None:
            # μ + p: the task-space share of h, plus -Λ J̇ q̇.
            jminv_h = jminv @ h
            bias_task = bias_task + lam @ jminv_h
        force = force + bias_task
        if h is None:
            tau = jac.T @ force + tau_null
        else:
            tau = jac.T @ force + (tau_null + (h - jac.T @ (lam @ jminv_h)))
    tau_arm = tau if w.arm_is_all else tau[dofs]  # a new array either way
    clipped = False
    if p.clip and w.clips:
        out = np.minimum(np.maximum(tau_arm, w.lo), w.hi)  # np.clip, without its overhead
        clipped = bool((out != tau_arm).any())
        unclipped = tau_arm
    else:
        out, unclipped = tau_arm, tau_arm.copy()
    return OSCResult(
        command=out,
        kind=Command.TORQUE,
        error=err,
        task_accel=accel,
        task_force=force,
        task_bias=bias_task,
        jdot_qdot=jdq,
        nullspace_torque=tau_null if w.arm_is_all else tau_null[dofs],
        inertia=lam,
        eig_min=eig_min,
        near_singular=damped,
        unclipped=unclipped,
        clipped=clipped,
        form=p.form,
    )


def _posture(arm: Arm, p: OSCParams, w: _Work) -> np.ndarray:
    """The posture target ``q₀`` for this arm, checked once per (params, arm size)."""
    if p.posture is None:
        return w.home
    key = ("posture", arm.n)
    q0 = p._null.get(key)
    if q0 is None:
        q0 = p._null[key] = posture(arm, p.posture)
    return q0


def _checked_inputs(arm: Arm, target_pos, target_quat, target_vel, target_acc, null_torque):
    """The targets as float arrays, checked with one ``isfinite`` over all of them.

    Returns ``(target_pos, target_quat | None, target_vel | None,
    target_acc | None, null_torque | None)``. Anything unusual (a wrong
    shape, NaN/inf, a zero quaternion, a non-number) goes to
    :func:`_checked_inputs_slow`, which raises the usual per-input message.
    """
    try:
        tp = np.asarray(target_pos, dtype=float)
        ok = tp.shape == (3,)
        parts = [tp]
        tq = None
        if target_quat is not None:
            tq = np.ascontiguousarray(target_quat, dtype=float)
            ok = ok and tq.shape == (4,)
            parts.append(tq)
        rows = 3 if tq is None else 6
        xd = xdd = extra = None
        if target_vel is not None:
            xd = np.asarray(target_vel, dtype=float)
            ok = ok and xd.shape == (rows,)
            parts.append(xd)
        if target_acc is not None:
            xdd = np.asarray(target_acc, dtype=float)
            ok = ok and xdd.shape == (rows,)
            parts.append(xdd)
        if null_torque is not None:
            extra = np.asarray(null_torque, dtype=float)
            ok = ok and extra.shape == (arm.n,)
            parts.append(extra)
        ok = ok and bool(np.isfinite(np.concatenate(parts)).all())
        if ok and tq is not None:
            ok = math.sqrt(float(tq @ tq)) >= 1e-9  # np.linalg.norm's arithmetic
    except (TypeError, ValueError):
        ok = False
    if ok:
        return tp, tq, xd, xdd, extra
    return _checked_inputs_slow(arm, target_pos, target_quat, target_vel, target_acc, null_torque)


def _checked_inputs_slow(arm: Arm, target_pos, target_quat, target_vel, target_acc, null_torque):
    """The per-input checks, in order, with their messages (raises on bad input)."""
    tp = finite_array("target position", target_pos, 3)
    tq = None
    if target_quat is not None:
        tq = np.ascontiguousarray(finite_array("target quaternion", target_quat, 4))
        if np.linalg.norm(tq) < 1e-9:
            raise InvalidInputError("target quaternion has zero norm; pass a unit quaternion")
    rows = 3 if tq is None else 6
    xd = None if target_vel is None else finite_array("target velocity", target_vel, rows)
    xdd = None if target_acc is None else finite_array("target acceleration", target_acc, rows)
    extra = None if null_torque is None else finite_array("null torque", null_torque, arm.n)
    return tp, tq, xd, xdd, extra


def repulsion_torque(
    arm: Arm,
    data: mujoco.MjData,
    site: str,
    obstacle_pos,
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
    from labkit.robot import site_id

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
