"""Input checks for session commands, run in the caller's thread before anything is posted."""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np

from labkit.checks import finite_array
from labkit.errors import InvalidInputError, UnknownNameError
from labkit.robot import mocap_id


def check_speed(speed: float) -> float:
    """A pacing factor in ``(0, 1000]``."""
    s = float(finite_array("speed", speed))
    if not 0 < s <= 1000:
        raise InvalidInputError(f"speed must be in (0, 1000], got {s}")
    return s


def check_timeout(timeout: float) -> float:
    """A finite, non-negative number of wall seconds."""
    t = float(finite_array("timeout", timeout))
    if t < 0:
        raise InvalidInputError(f"timeout must be >= 0 s, got {t}")
    return t


def keyframe_id(model: mujoco.MjModel, keyframe: str | int) -> int:
    """The index of a keyframe given by name or index (the error lists the keyframes)."""
    if isinstance(keyframe, int | np.integer):
        if not 0 <= int(keyframe) < model.nkey:
            raise UnknownNameError(
                f"keyframe index {keyframe} out of range; the model has {model.nkey}"
            )
        return int(keyframe)
    if not isinstance(keyframe, str):
        raise InvalidInputError(
            f"reset takes a keyframe name or index, got {type(keyframe).__name__} {keyframe!r}"
        )
    k = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_KEY, keyframe)
    if k < 0:
        names = [model.key(i).name for i in range(model.nkey)]
        raise UnknownNameError(
            f"no keyframe named {keyframe!r}; the model has: {', '.join(names) or 'none'}"
        )
    return k


def mocap_target(
    model: mujoco.MjModel, body: str, pos: Any = None, quat: Any = None
) -> tuple[int, np.ndarray | None, np.ndarray | None, dict[str, Any]]:
    """A validated mocap move: mocap index, position, unit quaternion, loggable value."""
    mid = mocap_id(model, body)
    p = None if pos is None else finite_array("mocap position", pos, 3)
    q = None
    if quat is not None:
        q = finite_array("mocap quaternion", quat, 4)
        n = float(np.linalg.norm(q))
        if n < 1e-9:
            raise InvalidInputError("mocap quaternion has zero norm; pass a unit quaternion")
        q = q / n
    value = {
        "pos": None if p is None else p.tolist(),
        "quat": None if q is None else q.tolist(),
    }
    return mid, p, q, value
