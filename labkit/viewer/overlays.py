"""Overlays drawn on top of the mirrored scene: what the state shows.

Each overlay owns a few reused scene nodes (new node names each frame
would grow viser's message buffer) and is updated from a
:class:`labkit.sim.Snapshot` or from arrays, on the viewer's render thread.
The handles a student drags are in :mod:`labkit.viewer.gizmos`.

* :class:`Traces` -- planner traces: best trajectory (magenta) and sampled
  rollouts (white line segments).
* :class:`Contacts` -- contact points and force (or normal) arrows.
* :class:`SiteFrames` -- RGB axes at sites.
* :class:`AppliedForces` -- arrows for pushes (``xfrc_applied``).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import mujoco
import numpy as np
import viser

MAGENTA = (255, 0, 255)
WHITE = (255, 255, 255)
_EMPTY = np.zeros((1, 2, 3), np.float32)  # placeholder segment before the first update


def _segments(path: np.ndarray) -> np.ndarray:
    """Turn a polyline ``(T, 3)`` into segments ``(T-1, 2, 3)``."""
    path = np.asarray(path, dtype=np.float32).reshape(-1, 3)
    if path.shape[0] < 2:
        return np.zeros((1, 2, 3), np.float32)
    return np.stack([path[:-1], path[1:]], axis=1)


class Traces:
    """Planner traces: the best trajectory and sampled rollouts.

    Parameters
    ----------
    server
        The viser server.
    name
        Scene-tree name of the overlay.
    """

    def __init__(self, server: viser.ViserServer, name: str = "/overlays/traces") -> None:
        self.best = server.scene.add_line_segments(
            f"{name}/best",
            np.zeros((1, 2, 3), np.float32),
            MAGENTA,
            thickness=3.0,
            thickness_units="screen",
        )
        self.samples = server.scene.add_line_segments(
            f"{name}/samples",
            np.zeros((1, 2, 3), np.float32),
            WHITE,
            thickness=1.0,
            thickness_units="screen",
        )

    @property
    def visible(self) -> bool:
        """Whether the traces are shown."""
        return bool(self.best.visible)

    @visible.setter
    def visible(self, value: bool) -> None:
        self.best.visible = bool(value)
        self.samples.visible = bool(value)

    def update(self, best: np.ndarray | None, samples: Sequence[np.ndarray] | None = None) -> None:
        """Draw ``best`` ``(T, 3)`` and ``samples`` (each ``(T, 3)``)."""
        if best is not None and np.size(best) >= 6:
            self.best.points = _segments(best)
        if samples is not None and len(samples):
            segs = [_segments(s) for s in samples if np.size(s) >= 6]
            if segs:
                self.samples.points = np.concatenate(segs)

    def remove(self) -> None:
        """Remove the traces."""
        self.best.remove()
        self.samples.remove()


class Contacts:
    """Contact points and arrows.

    Arrows show the contact force (world frame, drawn at ``force_scale``
    m/N) when it is known -- from the snapshot's ``contact_force`` if the
    session provides it, else measured by :meth:`subscriber` in the
    simulation thread -- and the contact normal at a fixed length otherwise.
    """

    def __init__(
        self,
        server: viser.ViserServer,
        *,
        name: str = "/overlays/contacts",
        force_scale: float = 0.005,
        normal_length: float = 0.08,
        max_contacts: int = 64,
    ) -> None:
        self.force_scale = float(force_scale)
        self.normal_length = float(normal_length)
        self.max_contacts = int(max_contacts)
        self.points = server.scene.add_point_cloud(
            f"{name}/points",
            np.zeros((1, 3), np.float32),
            (230, 153, 51),
            point_size=0.02,
            point_shape="circle",
            precision="float32",  # float16 would move a contact by ~0.1 mm
            visible=False,
        )
        self.arrows = server.scene.add_line_segments(
            f"{name}/arrows",
            np.zeros((1, 2, 3), np.float32),
            (255, 40, 40),
            thickness=3.0,
            thickness_units="screen",
        )
        self.arrows.visible = False
        self._enabled = True
        self._n = -1
        self._forces: tuple[int, np.ndarray] | None = None

    def subscriber(self, session: Any) -> Callable[[Any], None]:
        """A ``session.subscribe`` callback that measures contact forces.

        Snapshots carry contact positions and normals but no forces; this
        callback runs in the simulation thread right after each publish (the
        one thread that may touch ``session.data``), reads the forces with
        ``mj_contactForce`` and keeps them, keyed by the snapshot's version.
        """
        model = session.model
        buf = np.zeros(6)

        def on_publish(snap: Any) -> None:
            if not self._enabled:
                return
            data = session.data
            n = min(int(data.ncon), self.max_contacts)
            if n == 0 or n != int(getattr(snap, "ncon", -1)):
                return
            out = np.empty((n, 3))
            for i in range(n):
                mujoco.mj_contactForce(model, data, i, buf)
                frame = np.asarray(data.contact.frame[i]).reshape(3, 3)
                out[i] = frame.T @ buf[:3]  # contact frame -> world
            self._forces = (snap.version, out)

        return on_publish

    @property
    def enabled(self) -> bool:
        """Whether contacts are drawn."""
        return self._enabled

    @enabled.setter
    def enabled(self, value: bool) -> None:
        self._enabled = bool(value)
        if not value:
            self.points.visible = False
            self.arrows.visible = False
            self._n = -1

    def update(self, snapshot: Any) -> None:
        """Draw the contacts of a snapshot."""
        if not self._enabled:
            return
        n = min(int(getattr(snapshot, "ncon", 0)), self.max_contacts)
        if n == 0:
            if self._n != 0:
                self.points.visible = False
                self.arrows.visible = False
            self._n = 0
            return
        pos = np.asarray(snapshot.contact_pos[:n], dtype=np.float32)
        force = getattr(snapshot, "contact_force", None)
        if force is None:
            got = self._forces
            if got is not None and got[0] == getattr(snapshot, "version", None):
                force = got[1]
        if force is not None and len(force) >= n:
            vec = np.asarray(force[:n], dtype=np.float32) * self.force_scale
        else:
            vec = np.asarray(snapshot.contact_normal[:n], dtype=np.float32) * self.normal_length
        self.points.points = pos
        self.arrows.points = np.stack([pos, pos + vec], axis=1)
        if self._n <= 0:
            self.points.visible = True
            self.arrows.visible = True
        self._n = n

    def remove(self) -> None:
        """Remove the overlay."""
        self.points.remove()
        self.arrows.remove()


class SiteFrames:
    """Coordinate axes at sites (end effector, targets).

    Parameters
    ----------
    server
        The viser server.
    model
        The model (site names are resolved here).
    sites
        Site names or ids; ``None``: every site.
    length
        Axis length in metres.
    """

    def __init__(
        self,
        server: viser.ViserServer,
        model: mujoco.MjModel,
        sites: Sequence[str | int] | None = None,
        *,
        length: float = 0.08,
        name: str = "/overlays/sites",
    ) -> None:
        if sites is None:
            ids = list(range(model.nsite))
        else:
            from labkit.robot import site_id

            ids = [s if isinstance(s, int) else site_id(model, s) for s in sites]
        self.ids = np.array(ids, dtype=np.int64)
        n = max(1, self.ids.size)
        self.handle = server.scene.add_batched_axes(
            name,
            batched_wxyzs=np.tile([1.0, 0.0, 0.0, 0.0], (n, 1)),
            batched_positions=np.zeros((n, 3)),
            axes_length=length,
            axes_radius=length * 0.06,
            visible=self.ids.size > 0,
        )
        self._quat = np.zeros((n, 4))

    def update(self, site_xpos: np.ndarray, site_xmat: np.ndarray) -> None:
        """Place the axes from ``site_xpos`` ``(nsite, 3)`` and ``site_xmat`` ``(nsite, 9)``."""
        if self.ids.size == 0 or not self.handle.visible:
            return
        for k, s in enumerate(self.ids):
            mujoco.mju_mat2Quat(self._quat[k], np.asarray(site_xmat[s], dtype=float))
        self.handle.batched_positions = np.asarray(site_xpos[self.ids], dtype=np.float32)
        self.handle.batched_wxyzs = self._quat.astype(np.float32)

    def remove(self) -> None:
        """Remove the axes."""
        self.handle.remove()


class AppliedForces:
    """Arrows for forces applied to bodies (pushes, ``xfrc_applied``), at the body origin."""

    def __init__(
        self,
        server: viser.ViserServer,
        *,
        name: str = "/overlays/applied",
        scale: float = 0.01,
    ) -> None:
        self.scale = float(scale)
        self.arrows = server.scene.add_line_segments(
            name, _EMPTY, (255, 200, 0), thickness=5.0, thickness_units="screen"
        )
        self.arrows.visible = False
        self._shown = False

    def update(self, snapshot: Any) -> None:
        """Draw the snapshot's applied forces (hidden when there are none)."""
        xfrc = getattr(snapshot, "xfrc_applied", None)
        force = None if xfrc is None else np.asarray(xfrc)[:, :3]
        rows = np.zeros(0, dtype=int) if force is None else np.flatnonzero(np.any(force, axis=1))
        if rows.size == 0:
            if self._shown:
                self.arrows.visible = False
                self._shown = False
            return
        start = np.asarray(snapshot.xpos, dtype=np.float32)[rows]
        end = start + self.scale * force[rows].astype(np.float32)
        self.arrows.points = np.stack([start, end], axis=1)
        if not self._shown:
            self.arrows.visible = True
            self._shown = True

    def remove(self) -> None:
        """Remove the arrows."""
        self.arrows.remove()


FrameHook = Callable[[Any, Any], None]
