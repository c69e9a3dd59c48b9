"""Push recovery of a floating base (a standing quadruped), from signals or an episode log.

The chapter's last exercise pushes a standing quadruped and asks whether,
and how well, it recovers. These are the reference definitions (SI units:
metres, radians, seconds):

====================  ======================================================
quantity              definition
====================  ======================================================
trunk height          world z of the free joint's position, ``qpos[base + 2]``
tilt                  angle between the trunk's z axis and the world's up,
                      ``acos(1 - 2 (x^2 + y^2))`` of the trunk quaternion
                      ``(w, x, y, z)``
roll, pitch           ZYX Euler angles of the trunk quaternion
fallen                height below ``min_height``, or tilt above ``max_tilt``,
                      or a robot geom other than a foot touching the ground
success               not fallen at any sample from the push on (until the
                      next push or the end), and at least ``min_feet`` feet
                      on the ground at the last sample (when known)
recovery time         seconds from the push until height and tilt are back
                      within ``height_tol`` / ``tilt_tol`` of their values
                      before the push and stay there; ``inf`` after a fall
peak tilt             largest tilt from the push on
peak height drop      pre-push height minus the lowest height after the push
roll overshoot        how far the roll swings past its pre-push value on the
                      other side of its first excursion, as a fraction of
                      that excursion (0: no swing back past the baseline)
====================  ======================================================

"Values before the push" are medians over the 0.5 s before it (the first
sample when the push comes earlier).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from labkit.errors import InvalidInputError
from labkit.log.metrics import recovery_time

#: Default bounds of "not fallen" for the course's quadruped (standing height 0.285 m).
MIN_HEIGHT = 0.15
MAX_TILT = math.radians(45.0)


def _quat(quat: Any) -> np.ndarray:
    q = np.asarray(quat, dtype=float)
    if q.ndim != 2 or q.shape[1] != 4:
        raise InvalidInputError(f"quaternions must have shape (T, 4), got {q.shape}")
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def tilt(quat: Any) -> np.ndarray:
    """Angle (rad) between the body's z axis and the world's up, per row of (T, 4) quaternions.

    The body z axis in world coordinates has z component ``1 - 2 (x^2 + y^2)``.
    """
    q = _quat(quat)
    cz = 1.0 - 2.0 * (q[:, 1] ** 2 + q[:, 2] ** 2)
    return np.arccos(np.clip(cz, -1.0, 1.0))


def roll_pitch(quat: Any) -> np.ndarray:
    """ZYX Euler roll and pitch (rad), (T, 2), of (T, 4) quaternions ``(w, x, y, z)``."""
    q = _quat(quat)
    w, x, y, z = q.T
    roll = np.arctan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2.0 * (w * y - z * x), -1.0, 1.0))
    return np.stack([roll, pitch], axis=1)


def fallen(
    height: Any,
    tilt_angle: Any,
    body_contact: Any = None,
    *,
    min_height: float = MIN_HEIGHT,
    max_tilt: float = MAX_TILT,
) -> np.ndarray:
    """Per sample: has the robot fallen? (bool array, see the module table)."""
    h = np.asarray(height, dtype=float)
    a = np.asarray(tilt_angle, dtype=float)
    if h.shape != a.shape or h.ndim != 1:
        raise InvalidInputError(f"height {h.shape} and tilt {a.shape} must be equal 1-D arrays")
    out = (h < min_height) | (a > max_tilt)
    if body_contact is not None:
        c = np.asarray(body_contact)
        if c.shape != h.shape:
            raise InvalidInputError(f"body_contact has shape {c.shape}, expected {h.shape}")
        out |= c.astype(bool)
    return out


def pre_push_baseline(t: np.ndarray, x: np.ndarray, push_time: float) -> float:
    """The median of ``x`` over the 0.5 s before ``push_time`` (its first sample if none)."""
    before = (t < push_time) & (t >= push_time - 0.5)
    return float(np.median(x[before])) if before.any() else float(x[0])


def overshoot(time: Any, signal: Any, push_time: float, *, until: float | None = None) -> float:
    """Swing past the pre-push value, as a fraction of the first excursion.

    The first excursion is the sample of largest ``|x - x0|`` in the window
    from the push to ``until``; the overshoot is the largest deviation on the
    other side of ``x0`` after it, divided by the excursion (0 when there is
    none, ``nan`` when the signal never leaves ``x0``).
    """
    t = np.asarray(time, dtype=float)
    x = np.asarray(signal, dtype=float)
    end = np.inf if until is None else until
    idx = np.flatnonzero((t >= push_time) & (t < end))
    if idx.size == 0:
        return float("nan")
    dev = x[idx] - pre_push_baseline(t, x, push_time)
    k = int(np.argmax(np.abs(dev)))
    peak = dev[k]
    if peak == 0:
        return float("nan")
    back = -np.sign(peak) * dev[k:]
    return float(max(0.0, back.max()) / abs(peak))


@dataclass(frozen=True)
class PushRecovery:
    """How one push went (see the module table; SI units).

    Attributes
    ----------
    push_time
        When the push started, s.
    success
        Not fallen from the push on, and standing on enough feet at the end.
    fell_at
        Time of the first fallen sample (``nan`` when it never fell).
    recovery_time
        Seconds until height and tilt are back within tolerance for good
        (``inf`` when it fell or never settled).
    peak_tilt
        Largest tilt after the push, rad.
    peak_height_drop
        Pre-push height minus the lowest height after the push, m.
    roll_overshoot
        See :func:`overshoot` (``nan`` without roll).
    """

    push_time: float
    success: bool
    fell_at: float
    recovery_time: float
    peak_tilt: float
    peak_height_drop: float
    roll_overshoot: float

    def as_dict(self) -> dict[str, Any]:
        """The fields as a plain dict."""
        return asdict(self)


def push_recovery(
    time: Any,
    height: Any,
    tilt_angle: Any,
    push_time: float,
    *,
    body_contact: Any = None,
    feet_contact: Any = None,
    roll: Any = None,
    until: float | None = None,
    min_height: float = MIN_HEIGHT,
    max_tilt: float = MAX_TILT,
    min_feet: int = 3,
    height_tol: float = 0.005,
    tilt_tol: float = math.radians(1.0),
) -> PushRecovery:
    """Judge one push from per-sample signals (see the module table).

    Parameters
    ----------
    time, height, tilt_angle
        (T,) sample times (s), trunk height (m) and tilt (rad).
    push_time
        When the push started.
    body_contact
        (T,) truthy where a robot geom other than a foot touches the ground.
    feet_contact
        (T,) number of feet on the ground.
    roll
        (T,) roll angle (rad), for the overshoot.
    until
        End of the window (the next push); default: the end.
    min_height, max_tilt
        Bounds of "not fallen".
    min_feet
        Feet that must be on the ground at the end (when ``feet_contact`` is given).
    height_tol, tilt_tol
        The band around the pre-push height and tilt that counts as recovered.

    Raises
    ------
    InvalidInputError
        Arrays of different lengths, or no sample at or after the push.
    """
    t = np.asarray(time, dtype=float)
    h = np.asarray(height, dtype=float)
    a = np.asarray(tilt_angle, dtype=float)
    if not (t.shape == h.shape == a.shape) or t.ndim != 1:
        raise InvalidInputError(
            f"time {t.shape}, height {h.shape} and tilt {a.shape} must be equal 1-D arrays"
        )
    end = np.inf if until is None else until
    window = (t >= push_time) & (t < end)
    if not window.any():
        raise InvalidInputError(f"no sample at or after the push at t = {push_time} s")
    down = fallen(h, a, body_contact, min_height=min_height, max_tilt=max_tilt) & window
    fell_at = float(t[np.argmax(down)]) if down.any() else float("nan")
    standing = True
    if feet_contact is not None:
        feet = np.asarray(feet_contact, dtype=float)
        if feet.shape != t.shape:
            raise InvalidInputError(f"feet_contact has shape {feet.shape}, expected {t.shape}")
        standing = bool(feet[np.flatnonzero(window)[-1]] >= min_feet)
    success = bool(not down.any() and standing)
    # Normalised error: 1 at the edge of the recovered band.
    err = np.maximum(
        np.abs(h - pre_push_baseline(t, h, push_time)) / height_tol,
        np.abs(a - pre_push_baseline(t, a, push_time)) / tilt_tol,
    )
    rec = recovery_time(t, err, push_time, 1.0, until=until) if success else math.inf
    ov = float("nan") if roll is None else overshoot(t, roll, push_time, until=until)
    return PushRecovery(
        push_time=float(push_time),
        success=success,
        fell_at=fell_at,
        recovery_time=float(rec),
        peak_tilt=float(a[window].max()),
        peak_height_drop=float(pre_push_baseline(t, h, push_time) - h[window].min()),
        roll_overshoot=ov,
    )
