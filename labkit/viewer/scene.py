"""The viser scene bridge: mirror any ``MjModel`` in a viser scene.

Design (why it is fast)
-----------------------
* Geometry is built **once** from the compiled model
  (:mod:`labkit.viewer.geometry`); planes become a grid (static) or a thin
  slab (moving).
* The geoms of one body and one geom group are merged into **one GLB** that
  keeps each geom's own material (colour, transparency), and bodies whose
  merged geometry is identical (the two Panda fingers, the links of a
  multi-pendulum) share **one batched handle** as instances.
* Per frame, every moving handle gets exactly **one** scene message that
  carries both its instance positions and orientations, inside one
  ``server.atomic()`` block, and handles whose pose did not change send
  nothing (:mod:`labkit.viewer.viser_fastpath`).  mjviser sends two
  messages per handle and converts rotation matrices each frame; the
  bridge reads ``xquat`` directly.
* Bodies welded to the world are static nodes; they never cost a message.

The bridge never reads a live ``MjData``: :meth:`SceneBridge.update` takes
arrays (copies published by the simulation thread), so it may run on any
thread.
"""

from __future__ import annotations

import threading
from collections.abc import Sequence
from dataclasses import dataclass, field

import mujoco
import numpy as np
import viser

from labkit.viewer import viser_fastpath
from labkit.viewer.geometry import (
    DEFAULT_GROUPS_VISIBLE,
    NGROUPS,
    SUPPORTED_GEOMS,
    body_label,
    geom_rgba,
    glb_bytes,
    moving_bodies,
    placed_mesh,
    plane_color,
    shape_fingerprint,
)


@dataclass
class ShapeHandle:
    """One batched handle: a merged body shape drawn at several bodies."""

    handle: viser.BatchedGlbHandle
    bodies: np.ndarray  # (N,) body ids, one per instance
    group: int
    geoms: list[int]  # geoms of the first instance
    start: int = 0  # slice into the bridge's gathered instance arrays
    last_pos: np.ndarray | None = None
    last_quat: np.ndarray | None = None
    visible: bool = True


@dataclass
class StaticHandle:
    """A node that never moves (bodies welded to the world, ground planes)."""

    handle: object
    body: int
    group: int
    geoms: list[int] = field(default_factory=list)


class SceneBridge:
    """Mirror an ``MjModel`` in a viser scene and update it per frame.

    Parameters
    ----------
    server
        A :class:`viser.ViserServer` (every tab sees the scene) or a
        :class:`viser.ClientHandle` (one tab only).
    model
        The compiled model; only read while building the scene.
    root
        Scene-tree prefix of every node the bridge adds.
    groups_visible
        Which geom groups (0-5) start visible; MuJoCo's default is 0-2.
        Sites follow the same group toggles.
    sites
        Draw sites (spheres, boxes ... as MuJoCo does); textures are not
        mirrored, materials give colour and reflectance.
    hidden_bodies
        Names of bodies whose geoms and sites are not drawn at all.

    Examples
    --------
    >>> bridge = SceneBridge(server, model)          # doctest: +SKIP
    >>> bridge.update(data.xpos.copy(), data.xquat.copy())  # doctest: +SKIP
    """

    def __init__(
        self,
        server: viser.ViserServer | viser.ClientHandle,
        model: mujoco.MjModel,
        *,
        root: str = "/mujoco",
        groups_visible: Sequence[bool] = DEFAULT_GROUPS_VISIBLE,
        sites: bool = True,
        hidden_bodies: Sequence[str] = (),
    ) -> None:
        from labkit.errors import UnknownNameError

        self.server = server
        self.hidden_bodies: set[int] = set()
        for name in hidden_bodies:
            bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)
            if bid < 0:
                raise UnknownNameError(f"hidden_bodies: no body named {name!r} in this model")
            self.hidden_bodies.add(int(bid))
        self.sites = bool(sites)
        self.scene = server.scene
        self.root = root.rstrip("/")
        self.nbody = int(model.nbody)
        self.groups_visible = [bool(g) for g in groups_visible][:NGROUPS]
        self.groups_visible += [False] * (NGROUPS - len(self.groups_visible))
        self.shapes: list[ShapeHandle] = []
        self.statics: list[StaticHandle] = []
        self.skipped_geoms: list[int] = []
        self._mocap_of_body = np.asarray(model.body_mocapid, dtype=np.int64)
        #: Send poses through viser's private one-message path (see viser_fastpath).
        self.fast_path = viser_fastpath.AVAILABLE
        # update() runs on the render thread, set_group_visible() on viser's
        # callback threads: a lock keeps visibility and "last sent" consistent.
        self._lock = threading.Lock()
        self._build(model)

    # -- building -----------------------------------------------------------

    def _build(self, model: mujoco.MjModel) -> None:
        data = mujoco.MjData(model)
        mujoco.mj_kinematics(model, data)  # poses of the static bodies
        moving = moving_bodies(model)
        per_key: dict[tuple[int, int], list[int]] = {}
        for g in range(model.ngeom):
            if (
                int(model.geom_type[g]) not in SUPPORTED_GEOMS
                or geom_rgba(model, g)[3] <= 0
                or int(model.geom_bodyid[g]) in self.hidden_bodies
            ):
                self.skipped_geoms.append(g)
                continue
            per_key.setdefault((int(model.geom_bodyid[g]), int(model.geom_group[g])), []).append(g)
        if self.sites:
            # Sites are drawn like MuJoCo does (groups 0-2 by default), merged into
            # their body's shape, so they cost no extra message per frame.
            for site in range(model.nsite):
                if model.site_rgba[site, 3] <= 0 or model.site_bodyid[site] in self.hidden_bodies:
                    continue
                key = (int(model.site_bodyid[site]), int(model.site_group[site]))
                per_key.setdefault(key, []).append(-site - 1)

        shared: dict[tuple, tuple[list[int], list[int], int]] = {}
        with self.server.atomic():
            for (body, group), geoms in per_key.items():
                visible = group >= NGROUPS or self.groups_visible[group]
                if not moving[body]:
                    self._add_static(model, data, body, group, geoms, visible)
                    continue
                key = (bool(model.body_mocapid[body] >= 0), group, shape_fingerprint(model, geoms))
                if key in shared:
                    shared[key][0].append(body)
                else:
                    shared[key] = ([body], geoms, group)
            start = 0
            for bodies, geoms, group in shared.values():
                meshes = [m for m in (placed_mesh(model, g) for g in geoms) if m is not None]
                if not meshes:
                    continue
                n = len(bodies)
                name = f"{self.root}/bodies/{body_label(model, bodies[0])}/group{group}"
                handle = self.scene.add_batched_glb(
                    name,
                    glb_bytes(meshes),
                    batched_wxyzs=np.tile(np.array([1.0, 0, 0, 0], np.float32), (n, 1)),
                    batched_positions=np.zeros((n, 3), np.float32),
                    lod="off",
                    visible=group >= NGROUPS or self.groups_visible[group],
                )
                sh = ShapeHandle(handle, np.array(bodies, dtype=np.int64), group, geoms, start)
                sh.visible = group >= NGROUPS or self.groups_visible[group]
                start += n
                self.shapes.append(sh)
        self._ids = (
            np.concatenate([s.bodies for s in self.shapes])
            if self.shapes
            else np.zeros(0, np.int64)
        )
        mids = self._mocap_of_body[self._ids]
        self._mocap_rows = np.nonzero(mids >= 0)[0]
        self._mocap_ids = mids[self._mocap_rows]

    def _add_static(
        self,
        model: mujoco.MjModel,
        data: mujoco.MjData,
        body: int,
        group: int,
        geoms: list[int],
        visible: bool,
    ) -> None:
        bname = body_label(model, body)
        solid: list[int] = []
        for g in geoms:
            if g >= 0 and int(model.geom_type[g]) == int(mujoco.mjtGeom.mjGEOM_PLANE):
                # A ground plane: viser's grid, in world coordinates.
                size = model.geom_size[g]
                width = 2 * float(size[0]) if size[0] > 0 else 20.0
                height = 2 * float(size[1]) if size[1] > 0 else 20.0
                quat = np.zeros(4)
                mujoco.mju_mat2Quat(quat, data.geom_xmat[g])
                handle = self.scene.add_grid(
                    f"{self.root}/static/{bname}/plane{g}",
                    width=width,
                    height=height,
                    cell_size=0.1 if width <= 4 else 0.5,
                    section_size=1.0,
                    plane_color=plane_color(model, g),
                    plane_opacity=0.6,
                    shadow_opacity=0.2,
                    position=data.geom_xpos[g].copy(),
                    wxyz=quat,
                    visible=visible,
                )
                self.statics.append(StaticHandle(handle, body, group, [g]))
            else:
                solid.append(g)
        meshes = [m for m in (placed_mesh(model, g) for g in solid) if m is not None]
        if not meshes:
            return
        handle = self.scene.add_glb(
            f"{self.root}/static/{bname}/group{group}",
            glb_bytes(meshes),
            position=data.xpos[body].copy(),
            wxyz=data.xquat[body].copy(),
            visible=visible,
        )
        self.statics.append(StaticHandle(handle, body, group, solid))

    # -- per frame ----------------------------------------------------------

    @property
    def n_handles(self) -> int:
        """Number of scene handles the bridge owns (moving + static)."""
        return len(self.shapes) + len(self.statics)

    @property
    def n_instances(self) -> int:
        """Number of moving body instances updated per frame."""
        return int(self._ids.size)

    def update(
        self,
        xpos: np.ndarray,
        xquat: np.ndarray,
        mocap_pos: np.ndarray | None = None,
        mocap_quat: np.ndarray | None = None,
        *,
        flush: bool = True,
    ) -> int:
        """Move every body to its pose in one atomic batched update.

        Parameters
        ----------
        xpos, xquat
            Body positions ``(nbody, 3)`` and orientations ``(nbody, 4)``
            (w, x, y, z), e.g. copies of ``data.xpos`` / ``data.xquat``.
        mocap_pos, mocap_quat
            Optional mocap poses; when given they override the mocap bodies'
            rows (useful while the simulation is paused and a target is
            dragged, before kinematics ran again).
        flush
            Send now rather than at the end of viser's 1/60 s message window
            (lower latency; pass False when more updates of the same frame
            follow and flush once after them).

        Returns
        -------
        int
            The number of handles that changed (messages sent).
        """
        if not self.shapes:
            return 0
        pos = np.asarray(xpos, dtype=np.float32)[self._ids]
        quat = np.asarray(xquat, dtype=np.float32)[self._ids]
        if mocap_pos is not None and self._mocap_rows.size:
            pos[self._mocap_rows] = np.asarray(mocap_pos, dtype=np.float32)[self._mocap_ids]
        if mocap_quat is not None and self._mocap_rows.size:
            quat[self._mocap_rows] = np.asarray(mocap_quat, dtype=np.float32)[self._mocap_ids]
        sent = 0
        with self._lock, self.server.atomic():
            for sh in self.shapes:
                if not sh.visible:
                    continue  # hidden groups (collision geoms) cost nothing
                n = sh.bodies.size
                p = pos[sh.start : sh.start + n]
                q = quat[sh.start : sh.start + n]
                if (
                    sh.last_pos is not None
                    and np.array_equal(p, sh.last_pos)
                    and np.array_equal(q, sh.last_quat)
                ):
                    continue  # a paused or static part sends nothing
                sh.last_pos, sh.last_quat = p, q
                self._send(sh.handle, p, q)
                sent += 1
        if flush and sent:
            self.server.flush()
        return sent

    def _send(self, handle: viser.BatchedGlbHandle, pos: np.ndarray, quat: np.ndarray) -> None:
        if self.fast_path and viser_fastpath.send_poses(handle, pos, quat):
            return
        self.fast_path = False  # viser's internals changed: the public setters from now on
        viser_fastpath.set_poses(handle, pos, quat)

    # -- visibility ---------------------------------------------------------

    def set_group_visible(self, group: int, visible: bool) -> None:
        """Show or hide every geom of one geom group (0-5)."""
        if not 0 <= group < NGROUPS:
            from labkit.errors import InvalidInputError

            raise InvalidInputError(f"geom group must be in 0..5, got {group}")
        with self._lock:
            self._set_group_visible(group, visible)

    def _set_group_visible(self, group: int, visible: bool) -> None:
        self.groups_visible[group] = bool(visible)
        for h in [*self.shapes, *self.statics]:
            if h.group == group:
                h.handle.visible = bool(visible)
                if isinstance(h, ShapeHandle):
                    h.visible = bool(visible)
                    h.last_pos = None  # resend the current pose on the next frame

    @property
    def body_ids(self) -> np.ndarray:
        """Body id of every moving instance, in update order."""
        return self._ids.copy()

    def remove(self) -> None:
        """Remove every node the bridge added."""
        for h in [*self.shapes, *self.statics]:
            try:
                h.handle.remove()
            except Exception:  # already gone with its server
                pass
        self.shapes.clear()
        self.statics.clear()
        self._ids = np.zeros(0, np.int64)
        self._mocap_rows = np.zeros(0, np.int64)
