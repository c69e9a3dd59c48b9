"""Snapshots: the copies a viewer or plot reads, and the publisher that hands them out.

The simulation thread is the only writer of ``MjData`` (rule 2 of
docs/architecture.md). Everything another thread sees is a
:class:`Snapshot`, built by :func:`take_snapshot` and handed out by a
:class:`SnapshotPublisher`. A :class:`labkit.sim.Session` and the viewer's
log replay source publish through the same two pieces.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

from labkit.observers import Observers


@dataclass
class Snapshot:
    """A copy of what a viewer or plot needs, taken by the simulation thread.

    Geometry (``xpos`` ... ``site_xmat``) comes from ``mj_kinematics`` of
    exactly this ``qpos`` (see :func:`take_snapshot`).
    """

    version: int
    time: float
    step: int
    qpos: np.ndarray
    qvel: np.ndarray
    ctrl: np.ndarray
    xpos: np.ndarray
    xquat: np.ndarray
    geom_xpos: np.ndarray
    geom_xmat: np.ndarray
    site_xpos: np.ndarray
    site_xmat: np.ndarray
    mocap_pos: np.ndarray
    mocap_quat: np.ndarray
    xfrc_applied: np.ndarray
    ncon: int
    contact_pos: np.ndarray  # (ncon, 3)
    contact_normal: np.ndarray  # (ncon, 3), first axis of the contact frame
    contact_dist: np.ndarray  # (ncon,), negative = penetration
    quantities: dict[str, Any]
    params: dict[str, Any]
    paused: bool
    rtf: float
    speed: float
    wall_time: float
    error: str | None = None


def contact_arrays(data: mujoco.MjData) -> tuple[int, np.ndarray, np.ndarray, np.ndarray]:
    """Copies of the active contacts: count, positions, normals, distances.

    Returns
    -------
    ncon, pos (ncon, 3), normal (ncon, 3), dist (ncon,)
        The normal is the first axis of each contact frame; a negative
        distance is a penetration.
    """
    ncon = int(data.ncon)
    if not ncon:
        return 0, np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0)
    con = data.contact
    return ncon, np.array(con.pos[:ncon]), np.array(con.frame[:ncon, :3]), np.array(con.dist[:ncon])


def take_snapshot(
    data: mujoco.MjData,
    geometry: mujoco.MjData,
    *,
    version: int,
    step: int,
    quantities: dict[str, Any],
    params: dict[str, Any],
    paused: bool,
    rtf: float,
    speed: float,
    error: str | None,
    xfrc_applied: np.ndarray | None = None,
) -> Snapshot:
    """Copy ``data`` (state, controls, contacts) and ``geometry`` (poses) into a snapshot.

    Parameters
    ----------
    data
        The state to copy.
    geometry
        An ``MjData`` whose kinematics match ``data.qpos`` (the session keeps
        a private one and runs ``mj_kinematics`` on it; a replay passes
        ``data`` itself, already forwarded).
    xfrc_applied
        Applied body wrenches to show; default ``data.xfrc_applied``.
    """
    ncon, cpos, cnorm, cdist = contact_arrays(data)
    q = {
        k: (np.array(v, copy=True) if isinstance(v, np.ndarray) else v)
        for k, v in quantities.items()
    }
    return Snapshot(
        version=version,
        time=float(data.time),
        step=int(step),
        qpos=data.qpos.copy(),
        qvel=data.qvel.copy(),
        ctrl=data.ctrl.copy(),
        xpos=geometry.xpos.copy(),
        xquat=geometry.xquat.copy(),
        geom_xpos=geometry.geom_xpos.copy(),
        geom_xmat=geometry.geom_xmat.copy(),
        site_xpos=geometry.site_xpos.copy(),
        site_xmat=geometry.site_xmat.copy(),
        mocap_pos=data.mocap_pos.copy(),
        mocap_quat=data.mocap_quat.copy(),
        xfrc_applied=(data.xfrc_applied if xfrc_applied is None else xfrc_applied).copy(),
        ncon=ncon,
        contact_pos=cpos,
        contact_normal=cnorm,
        contact_dist=cdist,
        quantities=q,
        params=params,
        paused=bool(paused),
        rtf=float(rtf),
        speed=float(speed),
        wall_time=time.time(),
        error=error,
    )


class SnapshotPublisher:
    """The latest snapshot, a version counter, waiters and subscribers.

    :meth:`publish` is called by the one thread that owns the state; any
    thread may call :meth:`latest`, :meth:`wait` and :meth:`subscribe`.
    """

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self._latest: Snapshot | None = None
        self._version = 0
        self._subscribers = Observers()

    def publish(
        self,
        make: Callable[[int], Snapshot],
        *,
        before_subscribers: Callable[[], None] | None = None,
        on_error: Callable[[Exception], None] | None = None,
    ) -> Snapshot:
        """Build the next snapshot with ``make(version)``, wake waiters, call subscribers.

        Parameters
        ----------
        make
            Builds the snapshot from the new version number.
        before_subscribers
            Runs after waiters are woken and before subscribers are called.
        on_error
            Receives an exception a subscriber raised (the others still run);
            by default it is dropped, so a broken subscriber never stops the
            publishing thread.
        """
        with self._cond:
            self._version += 1
            snap = make(self._version)
            self._latest = snap
            self._cond.notify_all()
        if before_subscribers is not None:
            before_subscribers()
        for fn in self._subscribers.current():
            try:
                fn(snap)
            except Exception as exc:
                if on_error is not None:
                    on_error(exc)
        return snap

    def latest(self) -> Snapshot | None:
        """The latest snapshot (``None`` before the first publish)."""
        with self._cond:
            return self._latest

    def wait(self, after_version: int = -1, timeout: float | None = None) -> Snapshot | None:
        """Block until a snapshot newer than ``after_version`` exists; return the latest.

        Returns the latest snapshot (possibly not newer) on timeout.
        """
        with self._cond:
            self._cond.wait_for(
                lambda: self._latest is not None and self._latest.version > after_version,
                timeout,
            )
            return self._latest

    def subscribe(self, fn: Callable[[Snapshot], None]) -> Callable[[], None]:
        """Call ``fn(snapshot)`` after each publish (in the publishing thread).

        Returns
        -------
        unsubscribe
            Removes ``fn``; safe to call twice.
        """
        return self._subscribers.add(fn)
