"""SO(3) and SE(3) maths for task errors: log maps and their Jacobians.

A pose ``T = (q, p)`` is a unit quaternion ``q = (w, x, y, z)`` (MuJoCo's
order) and a position ``p``. A twist ``ξ = [v, ω]`` (translation first, as
mink orders it) is an element of the tangent space; ``log`` maps a pose to
the twist that reaches it in unit time, and ``jlog`` is the derivative of
``log`` under a small right perturbation (``log(T exp(δ)) ≈ log(T) + jlog(T) δ``).

The formulas are Sola, Deray and Atchuthan, "A micro Lie theory for state
estimation in robotics" (2018): the SO(3) left-Jacobian inverse (eq. 146)
and the SE(3) one with its translation block ``Q`` (eq. 180, Barfoot's form).
Below ``θ² < 1e-10`` the series limits are used, and ``jlog`` is the
identity as in mink (``lie/se3.py``), so labkit's QP IK and mink build the
same rows.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

#: Below this squared angle the small-angle limits are used (mink's epsilon).
SMALL_ANGLE2 = 1e-10


def skew(v: np.ndarray) -> np.ndarray:
    """The cross-product matrix ``[v]×`` with ``[v]× u = v × u``."""
    x, y, z = v
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def so3_log(quat: np.ndarray) -> np.ndarray:
    """Rotation vector ``ω = θ u`` of a unit quaternion, taking the short way round."""
    q = np.asarray(quat, dtype=float)
    w, v = (q[0], q[1:]) if q[0] >= 0 else (-q[0], -q[1:])
    s = float(np.linalg.norm(v))
    if s < SMALL_ANGLE2:
        return np.zeros(3)
    return (2.0 * math.atan2(s, w) / s) * v


def so3_left_jacobian_inverse(omega: np.ndarray) -> np.ndarray:
    """``J_l⁻¹(ω) = I - ½[ω]× + β [ω]×²`` with ``β = (1 - (θ/2) cot(θ/2)) / θ²``."""
    t2 = float(omega @ omega)
    if t2 < SMALL_ANGLE2:
        beta = 1.0 / 12.0
    else:
        theta = math.sqrt(t2)
        beta = (1.0 - theta * math.sin(theta) / (2.0 * (1.0 - math.cos(theta)))) / t2
    w = skew(omega)
    return np.eye(3) - 0.5 * w + beta * (w @ w)


def se3_log(quat: np.ndarray, pos: np.ndarray) -> np.ndarray:
    """Twist ``[v, ω]`` of the pose ``(quat, pos)``: ``ω = log(q)``, ``v = J_l⁻¹(ω) p``."""
    omega = so3_log(quat)
    return np.concatenate([so3_left_jacobian_inverse(omega) @ pos, omega])


def _se3_q(rho: np.ndarray, omega: np.ndarray) -> np.ndarray:
    """The translation block ``Q(ρ, θ)`` of the SE(3) left Jacobian (Sola eq. 180)."""
    t2 = float(omega @ omega)
    theta, sin, cos = math.sqrt(t2), math.sin(math.sqrt(t2)), math.cos(math.sqrt(t2))
    b = (theta - sin) / (t2 * theta)
    c = (1.0 - 0.5 * t2 - cos) / (t2 * t2)
    d = (2.0 * theta - 3.0 * sin + theta * cos) / (2.0 * t2 * t2 * theta)
    r, w = skew(rho), skew(omega)
    wr, rw, wrw = w @ r, r @ w, w @ r @ w
    rww = rw @ w
    return 0.5 * r + b * (wr + rw + wrw) - c * (rww - rww.T - 3.0 * wrw) + d * (wrw @ w + w @ wrw)


def se3_left_jacobian_inverse(xi: np.ndarray) -> np.ndarray:
    """``J_l⁻¹(ξ) = [[J⁻¹, -J⁻¹ Q J⁻¹], [0, J⁻¹]]`` with ``J⁻¹ = J_l⁻¹(ω)`` (6 x 6)."""
    rho, omega = xi[:3], xi[3:]
    if float(omega @ omega) < SMALL_ANGLE2:
        return np.eye(6)  # mink drops the -½[ρ]× coupling here too
    jinv = so3_left_jacobian_inverse(omega)
    out = np.zeros((6, 6))
    out[:3, :3] = out[3:, 3:] = jinv
    out[:3, 3:] = -jinv @ _se3_q(rho, omega) @ jinv
    return out


def relative_pose(
    quat_a: np.ndarray, pos_a: np.ndarray, quat_b: np.ndarray, pos_b: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """``T_a⁻¹ T_b``: pose ``b`` seen from frame ``a``, as ``(quat, pos)``."""
    conj = np.empty(4)
    mujoco.mju_negQuat(conj, np.asarray(quat_a, dtype=float))
    quat = np.empty(4)
    mujoco.mju_mulQuat(quat, conj, np.asarray(quat_b, dtype=float))
    pos = np.empty(3)
    mujoco.mju_rotVecQuat(pos, np.asarray(pos_b, dtype=float) - pos_a, conj)
    return quat, pos
