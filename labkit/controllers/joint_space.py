"""Joint-space facts the controllers share: gain vectors, torque limits, the posture target."""

from __future__ import annotations

import weakref
from collections.abc import Callable
from typing import Any

import mujoco
import numpy as np
from numpy.typing import ArrayLike

from labkit.checks import finite_array
from labkit.errors import InvalidInputError
from labkit.robot import ActuatorKind, Arm


def gains(name: str, value: ArrayLike, n: int, *, allow_zero: bool = True) -> np.ndarray:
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


# Arrays derived from a parameter set (gain vectors, the posture target), built
# on their first use and kept: the parameter objects are frozen, so the arrays
# cannot go stale, and a control loop calls its controller with the same
# parameters every step (rebuilding them each time cost more than the law).
# Keyed by the owners' identities; an entry holds its owners, so their ids
# cannot be reused while it lives. Bounded.
_DERIVED: dict[tuple[int, ...], tuple[tuple, object]] = {}


def derived(owners: tuple, build: Callable[[], Any]) -> Any:
    """``build()`` once per ``owners`` (compared by identity); its arrays are made read-only.

    ``owners`` are the immutable objects the value is computed from (a frozen
    parameter set, an :class:`~labkit.robot.Arm`); ``build`` returns an array
    or a tuple of arrays.
    """
    slot = tuple(map(id, owners))
    hit = _DERIVED.get(slot)
    if hit is not None:  # the entry keeps its owners alive, so these ids are theirs
        return hit[1]
    if len(_DERIVED) > 256:
        _DERIVED.clear()
    value = build()
    for arr in value if isinstance(value, tuple) else (value,):
        arr.setflags(write=False)
    _DERIVED[slot] = (owners, value)
    return value


_LIMITS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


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


def home_posture(arm: Arm) -> np.ndarray:
    """The default posture target: the model's ``home`` keyframe, else ``qpos0``."""
    if mujoco.mj_name2id(arm.model, mujoco.mjtObj.mjOBJ_KEY, "home") >= 0:
        return arm.keyframe_q("home")
    return arm.q_home.copy()


def posture(arm: Arm, value: ArrayLike) -> np.ndarray:
    """A nullspace posture target: ``None`` means :func:`home_posture`, else ``value`` checked."""
    if value is not None:
        return finite_array("posture", value, arm.n)
    return home_posture(arm)
