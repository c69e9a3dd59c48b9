"""Helpers shared by the controllers: parameter checks, task errors, limits.

Private to :mod:`labkit.controllers`; the public names are re-exported from
the package.
"""

from __future__ import annotations

import weakref

import mujoco
import numpy as np

from labkit.checks import finite_array
from labkit.errors import InvalidInputError
from labkit.robot import ActuatorKind, Arm, pose_error


def gains(name: str, value, n: int, *, allow_zero: bool = True) -> np.ndarray:
    """Return a gain (scalar or length-``n`` vector) as a finite ``(n,)`` array.

    Raises
    ------
    InvalidInputError
        If it holds NaN/inf, has the wrong length, or is negative (or zero
        when ``allow_zero`` is False).
    """
    arr = finite_array(name, value)
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    if arr.shape != (n,):
        raise InvalidInputError(
            f"{name} must be a scalar or have {n} entries, got shape {arr.shape}"
        )
    bad = arr < 0 if allow_zero else arr <= 0
    if np.any(bad):
        bound = ">= 0" if allow_zero else "> 0"
        raise InvalidInputError(f"{name} must be {bound}, got {arr}")
    return arr


def optional_gains(name: str, value, n: int) -> np.ndarray | None:
    """Like :func:`gains` but passes ``None`` through (meaning "use the default")."""
    return None if value is None else gains(name, value, n)


def task_error(arm: Arm, data: mujoco.MjData, target_pos, target_quat) -> np.ndarray:
    """Task error of the arm's site: 3-D position error, or 6-D pose error.

    ``target_quat=None`` makes the task position-only (3 rows); otherwise the
    error is ``[target_pos - pos, quat2vel(target * conj(quat))]`` as in
    :func:`labkit.robot.pose_error`, which pairs with the world-aligned
    Jacobian of ``mj_jacSite``.
    """
    if arm.site_id < 0:
        raise InvalidInputError("this controller needs a tool site: build the Arm with site=...")
    sid = arm.site_id
    pos = data.site_xpos[sid]
    if target_quat is None:
        tp = finite_array("target position", target_pos, 3)
        return tp - pos
    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, data.site_xmat[sid])
    return pose_error(pos, quat, target_pos, target_quat)


def task_error_fast(
    arm: Arm,
    data: mujoco.MjData,
    tp: np.ndarray,
    tq: np.ndarray | None,
    scratch: tuple[np.ndarray, np.ndarray, np.ndarray],
) -> np.ndarray:
    """:func:`task_error` for targets already checked (float, finite, right shape).

    ``tq`` must be C-contiguous with a non-zero norm; ``scratch`` holds three
    4-vectors the caller owns (current quaternion, its conjugate, the
    difference). Same arithmetic as :func:`labkit.robot.pose_error`; the
    returned error is a new array.
    """
    sid = arm.site_id
    pos = data.site_xpos[sid]
    if tq is None:
        return tp - pos
    quat, conj, diff = scratch
    err = np.empty(6)
    np.subtract(tp, pos, out=err[:3])
    mujoco.mju_mat2Quat(quat, data.site_xmat[sid])
    mujoco.mju_negQuat(conj, quat)
    mujoco.mju_mulQuat(diff, tq, conj)
    if diff[0] < 0:  # take the short way round
        np.negative(diff, out=diff)
    mujoco.mju_quat2Vel(err[3:], diff, 1.0)
    return err


def task_jacobian(arm: Arm, data: mujoco.MjData, rows: int, full: bool = False) -> np.ndarray:
    """The site Jacobian, 3 (position) or 6 rows, over the arm dofs or all ``nv`` dofs."""
    jac = np.zeros((6, arm.model.nv))
    mujoco.mj_jacSite(arm.model, data, jac[:3], jac[3:], arm.site_id)
    jac = jac[:rows]
    return jac if full else jac[:, arm.dof_adr]


_LIMITS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
_HOME: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def torque_limits(arm: Arm) -> tuple[np.ndarray, np.ndarray]:
    """Cached :func:`compute_torque_limits` (an Arm's actuators never change)."""
    if arm not in _LIMITS:
        _LIMITS[arm] = compute_torque_limits(arm)
    return _LIMITS[arm]


def compute_torque_limits(arm: Arm) -> tuple[np.ndarray, np.ndarray]:
    """Joint torque bounds of the arm's actuators, ``(lo, hi)``, one entry per joint.

    MuJoCo clamps the actuator force ``gain * ctrl`` to ``forcerange`` and
    applies ``gear * force`` at the joint, so both the force range and the
    control range (through ``gain``, for torque actuators) are scaled by the
    gear; the joint's own ``actuatorfrcrange`` then clamps the total at the
    joint. ``-inf``/``inf`` where nothing limits the torque.
    """
    model = arm.model
    lo = np.full(arm.n, -np.inf)
    hi = np.full(arm.n, np.inf)
    for k, (a, j) in enumerate(zip(arm.actuator_ids, arm.joint_ids, strict=True)):
        info = arm.actuators[a]
        bounds = []
        if info.force_range is not None:
            bounds.append(info.force_range)
        # ctrl * gain is a force only for a torque actuator (a servo's ctrl is a target).
        if info.ctrl_range is not None and info.kind is ActuatorKind.TORQUE:
            bounds.append((info.ctrl_range[0] * info.gain, info.ctrl_range[1] * info.gain))
        for f_lo, f_hi in bounds:
            t_lo, t_hi = sorted((f_lo * info.gear, f_hi * info.gear))
            lo[k] = max(lo[k], t_lo)
            hi[k] = min(hi[k], t_hi)
        if model.jnt_actfrclimited[j]:
            lo[k] = max(lo[k], float(model.jnt_actfrcrange[j, 0]))
            hi[k] = min(hi[k], float(model.jnt_actfrcrange[j, 1]))
    return lo, hi


def posture(arm: Arm, value) -> np.ndarray:
    """A nullspace posture target: ``None`` means the model's ``home`` key, else ``qpos0``."""
    if value is not None:
        return finite_array("posture", value, arm.n)
    if arm not in _HOME:
        if mujoco.mj_name2id(arm.model, mujoco.mjtObj.mjOBJ_KEY, "home") >= 0:
            _HOME[arm] = arm.keyframe_q("home")
        else:
            _HOME[arm] = arm.q_home.copy()
    return _HOME[arm]


def solve_m(model: mujoco.MjModel, data: mujoco.MjData, rhs: np.ndarray) -> np.ndarray:
    """``M^-1 rhs`` for ``rhs`` of shape (nv, k) via ``mj_solveM`` (no explicit inverse).

    ``mj_solveM`` reuses the sparse L^T D L factor that ``mj_forward`` /
    ``mj_step`` already computed; it works on rows, hence the transposes.
    """
    y = np.ascontiguousarray(np.asarray(rhs, dtype=float).T)
    x = np.empty_like(y)
    mujoco.mj_solveM(model, data, x, y)
    return x.T
