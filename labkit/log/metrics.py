"""Tuning metrics (S2.7's table) from signals or from an episode log.

Each function takes plain arrays so it can be checked by hand;
:func:`episode_metrics` applies them to a log.

=================  =========================================================
metric             definition
=================  =========================================================
RMS error          ``sqrt(mean_t ||e_t||^2)``
peak error         ``max_t ||e_t||``
saturation rate    fraction of (step, limited actuator) samples with
                   ``ctrl > 0.95 hi`` (hi > 0) or ``ctrl < 0.95 lo`` (lo < 0);
                   for a symmetric range that is ``|ctrl| > 0.95 limit``
recovery time      time from a push until ``||e||`` enters the threshold and
                   stays there (until the next push or the end)
HF energy          ``sqrt(mean_t ||u_{t+1} - u_t||^2)``, RMS of control
                   differences: chatter and actuator stress
contact anomalies  rising edges of "penetration deeper than ``tol``"
=================  =========================================================
"""

from __future__ import annotations

from typing import Any

import numpy as np

from labkit.errors import InvalidInputError


def _norms(err: Any) -> np.ndarray:
    e = np.asarray(err, dtype=float)
    if e.ndim == 0:
        raise InvalidInputError("an error signal needs one value per step")
    return np.abs(e) if e.ndim == 1 else np.linalg.norm(e.reshape(e.shape[0], -1), axis=1)


def rms_error(err: Any) -> float:
    """``sqrt(mean_t ||e_t||^2)`` of a (T,) or (T, k) error signal (NaN rows skipped)."""
    n = _norms(err)
    n = n[np.isfinite(n)]
    return float(np.sqrt(np.mean(n**2))) if n.size else float("nan")


def peak_error(err: Any) -> float:
    """``max_t ||e_t||`` (NaN rows skipped)."""
    n = _norms(err)
    n = n[np.isfinite(n)]
    return float(n.max()) if n.size else float("nan")


def saturation_rate(ctrl: Any, ctrl_range: Any, frac: float = 0.95) -> float:
    """Fraction of samples of limited actuators beyond ``frac`` of their limit.

    Parameters
    ----------
    ctrl
        (T, nu) controls.
    ctrl_range
        (nu, 2) ranges; a row of NaN (or ``None`` in a list) is unlimited.
    frac
        The fraction of the limit that counts as saturated.
    """
    u = np.asarray(ctrl, dtype=float)
    if u.ndim == 1:
        u = u[:, None]
    rng = np.array([[np.nan, np.nan] if r is None else r for r in ctrl_range], dtype=float).reshape(
        -1, 2
    )
    if rng.shape[0] != u.shape[1]:
        raise InvalidInputError(f"ctrl has {u.shape[1]} actuators, ctrl_range {rng.shape[0]}")
    limited = np.all(np.isfinite(rng), axis=1)
    if not limited.any() or u.shape[0] == 0:
        return 0.0
    lo, hi = rng[limited, 0], rng[limited, 1]
    v = u[:, limited]
    sat = ((hi > 0) & (v > frac * hi)) | ((lo < 0) & (v < frac * lo))
    return float(sat.mean())


def hf_energy(ctrl: Any) -> float:
    """RMS of control differences ``sqrt(mean_t ||u_{t+1} - u_t||^2)``."""
    u = np.asarray(ctrl, dtype=float)
    if u.ndim == 1:
        u = u[:, None]
    if u.shape[0] < 2:
        return 0.0
    du = np.diff(u, axis=0)
    return float(np.sqrt(np.mean(np.sum(du**2, axis=1))))


def recovery_time(
    time: Any,
    err: Any,
    push_time: float,
    threshold: float | None = None,
    *,
    until: float | None = None,
) -> float:
    """Seconds from ``push_time`` until ``||e||`` is within ``threshold`` for good.

    "For good" means for every later sample before ``until`` (the next push;
    default: the end). Returns ``inf`` if it never settles.

    ``threshold=None`` uses ``baseline + 0.1 (peak - baseline)`` where the
    baseline is the median error over the 0.5 s before the push and the peak
    is the largest error after it: "back within 10 % of the excursion".
    """
    t = np.asarray(time, dtype=float)
    n = _norms(err)
    end = np.inf if until is None else until
    after = (t >= push_time) & (t < end)
    if not after.any():
        return float("nan")
    if threshold is None:
        before = (t < push_time) & (t >= push_time - 0.5)
        base = float(np.median(n[before])) if before.any() else 0.0
        peak = float(np.nanmax(n[after]))
        threshold = base + 0.1 * (peak - base)
    idx = np.flatnonzero(after)
    outside = n[idx] > threshold
    if not outside.any():
        return 0.0
    last_out = idx[np.flatnonzero(outside)[-1]]
    if last_out == idx[-1]:
        return float("inf")
    return float(t[last_out + 1] - push_time)


def contact_anomalies(depth: Any, tol: float = 0.005) -> int:
    """Count the episodes where penetration depth exceeds ``tol`` (rising edges)."""
    above = np.asarray(depth, dtype=float) > tol
    if above.size == 0:
        return 0
    return int(above[0]) + int(np.count_nonzero(above[1:] & ~above[:-1]))


def pick_error_key(log: Any) -> str | None:
    """The per-step quantity to treat as the tracking error (first name with "err")."""
    names = list(log.quantities())
    for n in names:
        if "err" in n.lower():
            return n
    return None


def episode_metrics(
    log: Any,
    *,
    error: str | None = None,
    threshold: float | None = None,
    frac: float = 0.95,
    penetration_tol: float = 0.005,
) -> dict[str, Any]:
    """Every metric of an :class:`~labkit.log.EpisodeLog`.

    Parameters
    ----------
    log
        The episode.
    error
        Name of the per-step quantity (``q_<name>``) that is the tracking
        error; default: the first whose name contains "err".
    threshold
        Recovery threshold (see :func:`recovery_time`).

    Returns
    -------
    dict
        ``steps, duration, rms_error, peak_error, saturation_rate, hf_energy,
        pushes, recovery_time`` (mean over pushes), ``recovery_times``,
        ``contact_anomalies, max_penetration, error_key``.
    """
    t = log.clock  # monotonic across resets
    out: dict[str, Any] = {
        "steps": log.T,
        "duration": float(t[-1] - t[0] + log.meta.get("timestep", 0.0)) if log.T else 0.0,
    }
    key = error or pick_error_key(log)
    out["error_key"] = key
    e = log.quantities().get(key) if key else None
    out["rms_error"] = rms_error(e) if e is not None else float("nan")
    out["peak_error"] = peak_error(e) if e is not None else float("nan")
    rng = log.meta.get("ctrl_range") or [None] * log.ctrl.shape[1]
    out["saturation_rate"] = saturation_rate(log.ctrl, rng, frac) if log.ctrl.size else 0.0
    out["hf_energy"] = hf_energy(log.ctrl) if log.ctrl.size else 0.0
    pushes = [ev for ev in log.events if ev.get("kind") in ("push", "push_joint")]
    out["pushes"] = len(pushes)
    rec = []
    if e is not None:
        times = [log.event_clock(ev) for ev in pushes]
        for k, pt in enumerate(times):
            nxt = times[k + 1] if k + 1 < len(times) else None
            rec.append(recovery_time(t, e, pt, threshold, until=nxt))
    out["recovery_times"] = rec
    finite = [r for r in rec if np.isfinite(r)]
    out["recovery_time"] = float(np.mean(finite)) if finite else float("nan")
    if "contact_depth" in log:
        out["contact_anomalies"] = contact_anomalies(log["contact_depth"], penetration_tol)
        out["max_penetration"] = float(np.max(log["contact_depth"])) if log.T else 0.0
    return out
