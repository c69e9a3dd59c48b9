"""Reference kinematics of labkit's Panda for the arm exercises' checks (ex02, ex03, ex07, ex08).

The grader's own forward kinematics and damped least squares, written from
:mod:`labkit.robot` and NumPy only, so no student code and no controller
internals enter a reference.
"""

from __future__ import annotations

from functools import lru_cache
from typing import TYPE_CHECKING

import mujoco
import numpy as np

import labkit.models
from labkit.robot import Arm, pose_error, site_pose

if TYPE_CHECKING:
    from labkit.grading.judge import Judge


@lru_cache(maxsize=4)
def panda(name: str = "panda") -> tuple[mujoco.MjModel, Arm]:
    """A Panda model of labkit (``labkit.models.load(name)``) and its :class:`Arm`."""
    model = labkit.models.load(name)
    return model, Arm(model)


@lru_cache(maxsize=4)
def _scratch(name: str) -> mujoco.MjData:
    """One reused MjData per model for the kinematics below (allocating one is slow)."""
    return mujoco.MjData(panda(name)[0])


def tool(q: np.ndarray, name: str = "panda") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Tool position (3,), quaternion (4,) and world-aligned Jacobian (6, 7) at ``q``."""
    model, arm = panda(name)
    data = _scratch(name)
    data.qpos[arm.qpos_adr] = q
    mujoco.mj_kinematics(model, data)
    mujoco.mj_comPos(model, data)  # mj_jacSite reads the subtree centres of mass
    pos, quat = site_pose(model, data, arm.site)
    return pos, quat, arm.jacobian(data)


def dls(J: np.ndarray, e: np.ndarray, damping: float) -> np.ndarray:
    """Damped least squares ``J^T (J J^T + damping I)^-1 e`` (``damping`` is lambda^2)."""
    return J.T @ np.linalg.solve(J @ J.T + damping * np.eye(J.shape[0]), e)


def dls_track(
    q_start: np.ndarray, target_pos: np.ndarray, target_quat: np.ndarray, damping: float, steps: int
) -> tuple[float, float]:
    """Full DLS steps ``q += dls(J, e, damping)``: final position error [m], largest joint step."""
    q = np.array(q_start, float)
    peak = 0.0
    for _ in range(steps):
        pos, quat, J = tool(q)
        dq = dls(J, pose_error(pos, quat, target_pos, target_quat), damping)
        peak = max(peak, float(np.abs(dq).max()))
        q = q + dq
    pos, _, _ = tool(q)
    return float(np.linalg.norm(np.asarray(target_pos) - pos)), peak


#: The Panda's datasheet joint speed limits (rad/s), joint1..joint7.
PANDA_SPEEDS = np.array([2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61])


def limit_excess(qs: np.ndarray, joint_range: np.ndarray) -> float:
    """How far (rad) the worst configuration of ``qs`` lies outside ``joint_range`` (0: inside)."""
    lo, hi = np.asarray(joint_range).T
    qs = np.atleast_2d(qs)
    return float(np.max(np.maximum(lo - qs, 0.0) + np.maximum(qs - hi, 0.0)))


def mink_track(
    model: mujoco.MjModel,
    q0: np.ndarray,
    target_pos: np.ndarray,
    target_quat: np.ndarray,
    steps: int,
    dt: float,
    speeds: dict[str, float] | None = None,
) -> np.ndarray:
    """The grader's mink run: frame task (costs 1, LM damping 1), posture at ``q0`` (cost 1e-2),
    configuration limits and optional velocity limits, DAQP, damping 1e-3; ``(steps + 1, nq)``."""
    import mink

    cfg = mink.Configuration(model, np.array(q0, float))
    frame = mink.FrameTask(
        "attachment_site", "site", position_cost=1.0, orientation_cost=1.0, lm_damping=1.0
    )
    frame.set_target(
        mink.SE3.from_rotation_and_translation(mink.SO3(np.array(target_quat)), target_pos)
    )
    posture = mink.PostureTask(model, cost=1e-2)
    posture.set_target(np.array(q0, float))
    limits = [mink.ConfigurationLimit(model)]
    if speeds is not None:
        limits.append(mink.VelocityLimit(model, speeds))
    qs = [cfg.q.copy()]
    for _ in range(steps):
        v = mink.solve_ik(cfg, [frame, posture], dt, solver="daqp", damping=1e-3, limits=limits)
        cfg.integrate_inplace(v, dt)
        qs.append(cfg.q.copy())
    return np.array(qs)


def dls_trajectory(
    q0: np.ndarray,
    target_pos: np.ndarray,
    target_quat: np.ndarray,
    steps: int,
    gain: float,
    damping: float,
) -> np.ndarray:
    """Unconstrained DLS steps ``q += gain * dls(J, e, damping)``: ``(steps + 1, 7)``."""
    q = np.array(q0, float)
    qs = [q.copy()]
    for _ in range(steps):
        pos, quat, J = tool(q)
        q = q + gain * dls(J, pose_error(pos, quat, target_pos, target_quat), damping)
        qs.append(q.copy())
    return np.array(qs)


def clipped_dls_trajectory(
    q0: np.ndarray,
    target_pos: np.ndarray,
    target_quat: np.ndarray,
    steps: int,
    gain: float,
    damping: float,
    joint_range: np.ndarray,
) -> np.ndarray:
    """mjctrl's loop: the DLS step, then q clipped to ``joint_range`` (``np.clip`` in mjctrl's
    ``diffik.py``); ``(steps + 1, 7)``. It stays inside the ranges without knowing them."""
    lo, hi = np.asarray(joint_range).T
    q = np.array(q0, float)
    qs = [q.copy()]
    for _ in range(steps):
        pos, quat, J = tool(q)
        q = np.clip(
            q + gain * dls(J, pose_error(pos, quat, target_pos, target_quat), damping), lo, hi
        )
        qs.append(q.copy())
    return np.array(qs)


def trajectories(j: Judge, what: str):
    """``(k, case, qs)`` for each case of a trajectory probe, checked for shape and start.

    ``j`` is the check's :class:`~labkit.grading.judge.Judge`; its inputs hold
    ``steps`` and ``cases`` (each with ``q0``), its output one trajectory per case.
    """
    steps = j.inputs["steps"]
    outs = j.items(j.output, len(j.inputs["cases"]), "the probe")
    for k, (case, out) in enumerate(zip(j.inputs["cases"], outs, strict=True)):
        qs = j.array(out, what, (steps + 1, 7))
        if not np.allclose(qs[0], case["q0"], atol=1e-9):
            j.fail(f"{what}'s first row should be the start q0")
        yield k, case, qs
