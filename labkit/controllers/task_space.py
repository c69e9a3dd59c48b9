"""Task-space quantities the controllers share (chapter S2.6, S2.11).

* the task error of the tool site (:func:`task_error`; its Jacobian is
  :meth:`labkit.robot.Arm.jacobian`);
* the task-space inertia ``Λ = (J M⁻¹ Jᵀ)⁻¹`` (:func:`task_space_inertia`),
  damped near singularities;
* the dynamically consistent nullspace ``N = I - Jᵀ J̄ᵀ`` with
  ``J̄ = M⁻¹ Jᵀ Λ`` (:func:`dynamic_nullspace`, and :func:`project_nullspace`
  to apply it without forming ``N``);
* ``J̇ q̇`` (:func:`jac_dot_qdot`).

``M⁻¹ Jᵀ`` comes from ``mj_solveM`` (the sparse factor MuJoCo already has),
never from an explicit inverse.

Near a singularity ``Λ⁻¹`` loses rank and ``Λ`` blows up. With
``Λ⁻¹ = V diag(μ_i) Vᵀ``, Λ is ``V diag(μ_i / (μ_i² + ε²)) Vᵀ``: the
damped-least-squares filter of the diffik module applied to ``Λ⁻¹``,
computed without the eigen-decomposition as ``(Λ⁻² + ε² I)⁻¹ Λ⁻¹`` (the
same matrix function of the symmetric ``Λ⁻¹``). For ``μ_i >> ε`` this is the exact inverse
(relative error ``(ε/μ_i)²``); in a singular direction (``μ_i -> 0``) the
task force goes to zero instead of infinity, and it is never larger than
``1 / (2ε)``. ``ε = 0`` gives the exact inverse. mjctrl instead switches to
``pinv(Λ⁻¹, rcond=1e-2)`` when ``det(Λ⁻¹) < 1e-2``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import mujoco
import numpy as np
from numpy.typing import ArrayLike

from labkit.checks import finite_array, positive
from labkit.errors import InvalidInputError
from labkit.robot import Arm, pose_error


def task_error(
    arm: Arm, data: mujoco.MjData, target_pos: ArrayLike, target_quat: ArrayLike
) -> np.ndarray:
    """Task error of the arm's site: 3-D position error, or 6-D pose error.

    ``target_quat=None`` makes the task position-only (3 rows); otherwise the
    error is ``[target_pos - pos, quat2vel(target * conj(quat))]`` as in
    :func:`labkit.robot.pose_error`, which pairs with the world-aligned
    Jacobian of ``mj_jacSite``.
    """
    if arm.site_id < 0:
        raise InvalidInputError("this controller needs a tool site: build the Arm with site=...")
    pos = data.site_xpos[arm.site_id]
    if target_quat is None:
        return finite_array("target position", target_pos, 3) - pos
    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, data.site_xmat[arm.site_id])
    return pose_error(pos, quat, target_pos, target_quat)


def solve_m(model: mujoco.MjModel, data: mujoco.MjData, rhs: np.ndarray) -> np.ndarray:
    """``M⁻¹ rhs`` for ``rhs`` of shape (nv, k) via ``mj_solveM`` (no explicit inverse).

    ``mj_solveM`` reuses the sparse L^T D L factor that ``mj_forward`` /
    ``mj_step`` already computed; it works on rows, hence the transposes.
    """
    y = np.ascontiguousarray(np.asarray(rhs, dtype=float).T)
    x = np.empty_like(y)
    mujoco.mj_solveM(model, data, x, y)
    return x.T


@dataclass(frozen=True, eq=False)
class TaskInertia:
    """``Λ`` and what it took to compute it.

    The diagnostics (``eig_min``, ``damped``) need an eigen-decomposition
    the law does not: they are computed from ``inverse`` the first time one
    of them is read, then kept, so a control loop that never reads them
    never pays for them.

    Attributes
    ----------
    inertia
        Λ (rows x rows), damped near singularities.
    inverse
        ``Λ⁻¹ = J M⁻¹ Jᵀ``.
    minv_jt
        ``M⁻¹ Jᵀ`` (nv x rows), from ``mj_solveM``.
    singular_damping
        The ε Λ was damped with.
    """

    inertia: np.ndarray
    inverse: np.ndarray
    minv_jt: np.ndarray
    singular_damping: float = 0.0

    @cached_property
    def eig_min(self) -> float:
        """Smallest eigenvalue of ``Λ⁻¹`` (0 at a singularity)."""
        return max(float(np.linalg.eigvalsh(self.inverse)[0]), 0.0)

    @property
    def damped(self) -> bool:
        """True when ε changed some direction by more than 1 % (``μ_min < 10 ε``)."""
        eps = self.singular_damping
        return bool(eps > 0 and self.eig_min < 10.0 * eps)


def task_space_inertia(
    model: mujoco.MjModel, data: mujoco.MjData, jac: np.ndarray, singular_damping: float = 0.0
) -> TaskInertia:
    """``Λ = (J M⁻¹ Jᵀ)⁻¹`` for a task Jacobian over all ``nv`` dofs (rows x nv).

    ``singular_damping`` is ε of the damped inverse (module docstring); 0
    gives the exact inverse and raises where ``Λ⁻¹`` is singular.
    """
    J = finite_array("Jacobian", jac)
    if J.ndim != 2 or J.shape[1] != model.nv:
        raise InvalidInputError(f"Jacobian must have shape (m, nv={model.nv}), got {J.shape}")
    eps = positive("singular_damping", singular_damping, allow_zero=True)
    return damped_task_inertia(model, data, J, eps)


def damped_task_inertia(
    model: mujoco.MjModel, data: mujoco.MjData, J: np.ndarray, eps: float
) -> TaskInertia:
    """:func:`task_space_inertia` on a checked Jacobian (rows x nv) and ε >= 0.

    What the controllers call: their Jacobian comes from ``mj_jacSite`` and
    their ε was checked when their parameters were built.
    """
    minv_jt = solve_m(model, data, J.T)
    A = J @ minv_jt  # Λ⁻¹ = J M⁻¹ Jᵀ
    A = 0.5 * (A + A.T)  # symmetric up to rounding; make it exactly so
    if eps > 0:
        # V diag(μ/(μ² + ε²)) Vᵀ is the matrix function (A² + ε² I)⁻¹ A of the
        # symmetric A: one solve, no eigen-decomposition.
        lam = np.linalg.solve(A @ A + (eps * eps) * np.eye(len(A)), A)
        return TaskInertia(0.5 * (lam + lam.T), A, minv_jt, eps)
    ti = TaskInertia(np.empty_like(A), A, minv_jt, 0.0)
    if ti.eig_min <= 1e-12 * max(float(np.abs(A).max()), 1e-300):
        raise InvalidInputError(
            "the task Jacobian is singular here, so Λ = (J M⁻¹ Jᵀ)⁻¹ does not exist; "
            "use singular_damping > 0"
        )
    ti.inertia[:] = np.linalg.inv(A)
    return ti


def dynamic_nullspace(jac: np.ndarray, minv_jt: np.ndarray, inertia: np.ndarray) -> np.ndarray:
    """Dynamically consistent nullspace projector ``N = I - Jᵀ J̄ᵀ``, ``J̄ = M⁻¹ Jᵀ Λ``.

    Torques ``N τ₀`` produce no task acceleration: ``J M⁻¹ N = 0`` (with the
    exact Λ). Contrast the kinematic ``I - J⁺ J``, which ignores the inertia.
    """
    J = np.asarray(jac, dtype=float)
    jbar = np.asarray(minv_jt) @ np.asarray(inertia)
    return np.eye(J.shape[1]) - J.T @ jbar.T


def project_nullspace(jac: np.ndarray, ti: TaskInertia, tau: np.ndarray) -> np.ndarray:
    """``N τ = τ - Jᵀ Λ (J M⁻¹ τ)``: :func:`dynamic_nullspace` applied without forming N."""
    return tau - jac.T @ (ti.inertia @ (ti.minv_jt.T @ tau))


def jac_dot_qdot(
    arm: Arm, data: mujoco.MjData, rows: int = 6, method: str = "jacdot"
) -> np.ndarray:
    """``J̇ q̇`` of the arm's site (rows,), over the arm's dofs.

    ``method="jacdot"`` uses ``mj_jacDot`` (needs ``cvel``, i.e. data after
    ``mj_forward``); ``"fd"`` differentiates ``J(q)`` along ``q̇`` by a central
    difference on a scratch ``MjData`` (the caller's data is not touched).
    """
    m, dofs, sid = arm.model, arm.dof_adr, arm.site_id
    if method == "jacdot":
        jd = np.zeros((6, m.nv))
        body = int(m.site_bodyid[sid])
        mujoco.mj_jacDot(m, data, jd[:3], jd[3:], data.site_xpos[sid].reshape(3, 1), body)
        # mj_jacDot differentiates along the full qvel; restrict J̇ to the arm columns.
        return jd[:rows, dofs] @ data.qvel[dofs]
    if method != "fd":
        raise InvalidInputError(f"method must be 'jacdot' or 'fd', got {method!r}")
    qvel = np.zeros(m.nv)
    qvel[dofs] = data.qvel[dofs]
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
        jacs.append(arm.jacobian(scratch, rows=rows, full=True))
    return ((jacs[0] - jacs[1]) / (2 * h)) @ qvel
