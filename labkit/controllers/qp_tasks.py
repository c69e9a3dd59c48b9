"""QP IK tasks in mink's shape: each task returns its own weighted cost rows.

A task ``i`` adds ``½ ‖W_i (J_i dq + g_i e_i)‖² + ½ μ_i ‖dq‖²`` to the QP
objective, where ``e_i`` is its error, ``J_i = ∂e_i/∂q`` over the arm's
joints, ``W_i`` its cost weights, ``g_i`` its gain and ``μ_i`` its
Levenberg-Marquardt damping. :meth:`residual` returns the rows
``A_i = W_i J_i`` and ``b_i = -g_i W_i e_i`` of that least-squares term, so
the solver layer sums ``H = Σ A_iᵀ A_i + (Σ μ_i + damping) I`` and
``c = -Σ A_iᵀ b_i`` exactly as mink's ``solve_ik`` does. A new task is one new
class with a ``residual(step, target)`` method.

The settings dataclasses are checked by :meth:`check` when a solver is built
(:class:`labkit.controllers.QPIK`), not when written, so a
list of settings can be assembled before any model exists.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import mujoco
import numpy as np

from labkit.checks import finite_array, positive
from labkit.controllers.joint_space import gains
from labkit.errors import InvalidInputError
from labkit.robot import Arm
from labkit.spatial import relative_pose, se3_left_jacobian_inverse, se3_log


class IKStep(NamedTuple):
    """What every task and limit reads in one QP IK step.

    Attributes
    ----------
    arm
        The arm whose joints are the decision variables.
    data
        Current state with kinematics computed (only read).
    q
        Arm joint positions.
    dt
        Step duration (s): the velocity is ``dq / dt``.
    """

    arm: Arm
    data: mujoco.MjData
    q: np.ndarray
    dt: float


class Residual(NamedTuple):
    """One task's least-squares term ``½ ‖A dq - b‖² + ½ damping ‖dq‖²``, and its error ``e``."""

    A: np.ndarray
    b: np.ndarray
    damping: float
    error: np.ndarray


def unit_gain(name: str, value: float, *, allow_zero: bool = True) -> float:
    """A gain in [0, 1] (or (0, 1] when ``allow_zero`` is False)."""
    g = float(finite_array(name, value))
    if not ((0.0 <= g if allow_zero else 0.0 < g) and g <= 1.0):
        raise InvalidInputError(f"{name} must be in {'[0' if allow_zero else '(0'}, 1], got {g}")
    return g


@dataclass(frozen=True)
class FrameTask:
    """The end-effector (site) pose task, mink's ``FrameTask``.

    Error ``e = log(T_site⁻¹ T_target)`` (the body-frame twist from the site
    to the target), Jacobian ``J = -jlog(T_target⁻¹ T_site) J_body`` (mink's
    ``FrameTask``), where ``jlog(T_target⁻¹ T_site) = J_l⁻¹(e)`` because
    ``T_target⁻¹ T_site`` is the inverse of ``T_site⁻¹ T_target``.

    Parameters
    ----------
    site
        The MuJoCo site to drive.
    position_cost, orientation_cost
        Weights of the position and orientation error (scalar or 3 values);
        0 turns that part off.
    gain
        Task gain in [0, 1]: the fraction of the error to remove per step.
    lm_damping
        Levenberg-Marquardt damping scaled by the squared weighted error.
    """

    site: str = "attachment_site"
    position_cost: float | Sequence[float] = 1.0
    orientation_cost: float | Sequence[float] = 1.0
    gain: float = 1.0
    lm_damping: float = 0.0

    def check(self) -> None:
        """Raise :class:`InvalidInputError` for a negative cost or a gain outside [0, 1]."""
        gains("position_cost", self.position_cost, 3)
        gains("orientation_cost", self.orientation_cost, 3)
        unit_gain("frame task gain", self.gain)
        positive("lm_damping", self.lm_damping, allow_zero=True)

    def cost(self, orientation: bool) -> np.ndarray:
        """``W``'s diagonal (6,); ``orientation=False`` zeroes the rotation part.

        Plain conversion: :meth:`check` has validated the costs once.
        """
        pos = np.full(3, self.position_cost, dtype=float)
        ori = np.full(3, self.orientation_cost, dtype=float)
        return np.concatenate([pos, ori if orientation else np.zeros(3)])

    def error_and_jacobian(
        self, step: IKStep, target_pos: np.ndarray, target_quat: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """``e`` (6,) and ``J`` (6, n) at the current state."""
        model, data, sid = step.arm.model, step.data, step.arm.site_id
        jac = np.zeros((6, model.nv))
        mujoco.mj_jacSite(model, data, jac[:3], jac[3:], sid)
        rot = data.site_xmat[sid].reshape(3, 3)
        j_world = jac[:, step.arm.dof_adr].reshape(2, 3, -1)  # [linear, angular] blocks
        j_body = (rot.T @ j_world).reshape(6, -1)  # both blocks into the site frame
        quat = np.empty(4)
        mujoco.mju_mat2Quat(quat, data.site_xmat[sid])
        pos = data.site_xpos[sid]
        error = se3_log(*relative_pose(quat, pos, target_quat, target_pos))
        return error, -se3_left_jacobian_inverse(error) @ j_body

    def residual(self, step: IKStep, target: tuple[np.ndarray, np.ndarray | None]) -> Residual:
        """Rows ``A = W J``, ``b = -gain W e``; ``target = (pos, quat or None)``.

        ``quat=None`` is a position-only step: the current orientation as the
        target, orientation weight 0.
        """
        target_pos, target_quat = target
        cost = self.cost(orientation=target_quat is not None)
        if target_quat is None:
            target_quat = np.empty(4)
            mujoco.mju_mat2Quat(target_quat, step.data.site_xmat[step.arm.site_id])
        error, jac = self.error_and_jacobian(step, target_pos, target_quat)
        b = -self.gain * cost * error
        return Residual(cost[:, None] * jac, b, self.lm_damping * float(b @ b), error)


@dataclass(frozen=True)
class PostureTask:
    """The joint-space posture (regularisation) task, mink's ``PostureTask``.

    Error ``e = q - q_target``, Jacobian ``I``.

    Parameters
    ----------
    cost
        Weight per arm joint (scalar or one per joint).
    target
        Posture to pull towards, one value per arm joint; ``None`` uses the
        model's ``home`` keyframe, else its ``qpos0``.
    gain
        Task gain in [0, 1].
    """

    cost: float | Sequence[float] = 1e-2
    target: Sequence[float] | None = None
    gain: float = 1.0

    def check(self, n: int) -> None:
        """Raise :class:`InvalidInputError` for bad costs, gain or target length."""
        gains("posture cost", self.cost, n)
        unit_gain("posture gain", self.gain)
        if self.target is not None:
            finite_array("posture target", self.target, n)

    def residual(self, step: IKStep, target: np.ndarray) -> Residual:
        """Rows ``A = W``, ``b = -gain W (q - target)`` (costs validated by :meth:`check`)."""
        cost = np.full(step.arm.n, self.cost, dtype=float)
        error = step.q - target
        return Residual(np.diag(cost), -self.gain * cost * error, 0.0, error)
