"""The viser scene bridge: mirror any ``MjModel`` in a viser scene.

Design (why it is fast)
-----------------------
* Geometry is built **once** from the compiled model: mesh geoms from
  ``mesh_vert``/``mesh_face`` placed by the compiled ``geom_pos``/``geom_quat``
  (MuJoCo re-centres meshes at compile time), primitives (box, sphere,
  capsule, cylinder, ellipsoid) built with trimesh, height fields as a
  triangulated grid, planes as a grid (static) or a thin slab (moving).
* The geoms of one body and one geom group are merged into **one GLB** that
  keeps each geom's own material (colour, transparency), and bodies whose
  merged geometry is identical (the two Panda fingers, the links of a
  multi-pendulum) share **one batched handle** as instances.
* Per frame, every moving handle gets exactly **one** scene message that
  carries both its instance positions and orientations, inside one
  ``server.atomic()`` block, and handles whose pose did not change send
  nothing.  mjviser sends two messages per handle and converts rotation
  matrices each frame; the bridge reads ``xquat`` directly.
* Bodies welded to the world are static nodes; they never cost a message.

The bridge never reads a live ``MjData``: :meth:`SceneBridge.update` takes
arrays (copies published by the simulation thread), so it may run on any
thread.
"""

from __future__ import annotations

import io
import threading
from collections.abc import Sequence
from dataclasses import dataclass, field

import mujoco
import numpy as np
import trimesh
import viser

try:  # private fast path: one message per handle instead of two (see _send)
    from viser._messages import SceneNodeUpdateMessage as _UpdateMessage
except Exception:  # viser's internals changed: _send uses the public setters
    # (tests/test_viewer_scene.py runs both paths)
    _UpdateMessage = None

_T = mujoco.mjtGeom
#: Geom types the bridge renders (every type MuJoCo can draw as a solid).
SUPPORTED_GEOMS = (
    int(_T.mjGEOM_PLANE),
    int(_T.mjGEOM_HFIELD),
    int(_T.mjGEOM_SPHERE),
    int(_T.mjGEOM_CAPSULE),
    int(_T.mjGEOM_ELLIPSOID),
    int(_T.mjGEOM_CYLINDER),
    int(_T.mjGEOM_BOX),
    int(_T.mjGEOM_MESH),
    int(_T.mjGEOM_SDF),
)
#: MuJoCo's default geom groups shown: 0, 1, 2 visible; 3-5 (often collision) hidden.
DEFAULT_GROUPS_VISIBLE = (True, True, True, False, False, False)
_DEFAULT_RGBA = np.array([0.5, 0.5, 0.5, 1.0], dtype=np.float32)
_NGROUPS = 6


def geom_rgba(model: mujoco.MjModel, geom: int) -> np.ndarray:
    """Return the colour MuJoCo draws a geom in.

    A material's colour wins when the geom kept the default rgba, as in
    ``mjv_updateScene``.
    """
    rgba = np.asarray(model.geom_rgba[geom], dtype=np.float32)
    matid = int(model.geom_matid[geom])
    if matid >= 0 and np.allclose(rgba, _DEFAULT_RGBA):
        rgba = np.asarray(model.mat_rgba[matid], dtype=np.float32)
    return rgba


def geom_mesh(model: mujoco.MjModel, geom: int) -> trimesh.Trimesh | None:
    """Build a trimesh of one geom in its own frame (``None`` for planes).

    Parameters
    ----------
    model
        The compiled model.
    geom
        Geom id.
    """
    gtype = int(model.geom_type[geom])
    size = np.asarray(model.geom_size[geom], dtype=float)
    if gtype in (int(_T.mjGEOM_MESH), int(_T.mjGEOM_SDF)):
        mid = int(model.geom_dataid[geom])
        if mid < 0:
            return None
        v0, nv = int(model.mesh_vertadr[mid]), int(model.mesh_vertnum[mid])
        f0, nf = int(model.mesh_faceadr[mid]), int(model.mesh_facenum[mid])
        return trimesh.Trimesh(
            vertices=np.array(model.mesh_vert[v0 : v0 + nv], dtype=np.float64),
            faces=np.array(model.mesh_face[f0 : f0 + nf], dtype=np.int64),
            process=False,
        )
    if gtype == int(_T.mjGEOM_HFIELD):
        return _hfield_mesh(model, int(model.geom_dataid[geom]))
    return _primitive(gtype, size)


def _primitive(gtype: int, size: np.ndarray) -> trimesh.Trimesh | None:
    """Box, sphere, ellipsoid, capsule, cylinder or (moving) plane of MuJoCo sizes."""
    if gtype == int(_T.mjGEOM_BOX):
        return trimesh.creation.box(extents=2.0 * size)
    if gtype == int(_T.mjGEOM_SPHERE):
        return trimesh.creation.icosphere(subdivisions=2, radius=size[0])
    if gtype == int(_T.mjGEOM_ELLIPSOID):
        m = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
        m.apply_scale(size)
        return m
    if gtype == int(_T.mjGEOM_CAPSULE):
        # trimesh's height is the distance between the two cap centres.
        return trimesh.creation.capsule(height=2.0 * size[1], radius=size[0], count=[16, 16])
    if gtype == int(_T.mjGEOM_CYLINDER):
        return trimesh.creation.cylinder(radius=size[0], height=2.0 * size[1], sections=24)
    if gtype == int(_T.mjGEOM_PLANE):
        # Only used for planes on moving bodies: a thin slab of the plane's extent.
        ext = [2 * size[0] if size[0] > 0 else 20.0, 2 * size[1] if size[1] > 0 else 20.0, 1e-3]
        m = trimesh.creation.box(extents=ext)
        m.apply_translation([0.0, 0.0, -5e-4])
        return m
    return None


def _hfield_mesh(model: mujoco.MjModel, hid: int) -> trimesh.Trimesh | None:
    if hid < 0:
        return None
    nrow, ncol = int(model.hfield_nrow[hid]), int(model.hfield_ncol[hid])
    sx, sy, sz, _base = (float(x) for x in model.hfield_size[hid])
    adr = int(model.hfield_adr[hid])
    z = np.array(model.hfield_data[adr : adr + nrow * ncol]).reshape(nrow, ncol) * sz
    xs = np.linspace(-sx, sx, ncol)
    ys = np.linspace(-sy, sy, nrow)
    gx, gy = np.meshgrid(xs, ys)
    verts = np.stack([gx.ravel(), gy.ravel(), z.ravel()], axis=1)
    idx = np.arange(nrow * ncol).reshape(nrow, ncol)
    a, b = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel()
    c, d = idx[1:, :-1].ravel(), idx[1:, 1:].ravel()
    faces = np.concatenate([np.stack([a, b, d], 1), np.stack([a, d, c], 1)])
    return trimesh.Trimesh(vertices=verts, faces=faces, process=False)


def _site(item: int) -> int:
    """Items are geom ids (>= 0) or sites encoded as ``-(site + 1)``."""
    return -item - 1


def _item_rgba(model: mujoco.MjModel, item: int) -> np.ndarray:
    if item >= 0:
        return geom_rgba(model, item)
    return np.asarray(model.site_rgba[_site(item)], dtype=np.float32)


def _placed(model: mujoco.MjModel, item: int) -> trimesh.Trimesh | None:
    """A geom's (or site's) mesh in its body's frame, coloured with its material."""
    if item >= 0:
        mesh = geom_mesh(model, item)
        pos, quat, matid = model.geom_pos[item], model.geom_quat[item], int(model.geom_matid[item])
    else:
        sid = _site(item)
        mesh = _primitive(int(model.site_type[sid]), np.asarray(model.site_size[sid], float))
        pos, quat, matid = model.site_pos[sid], model.site_quat[sid], int(model.site_matid[sid])
    if mesh is None:
        return None
    tf = np.eye(4)
    mat = np.zeros(9)
    mujoco.mju_quat2Mat(mat, np.asarray(quat, dtype=float))
    tf[:3, :3] = mat.reshape(3, 3)
    tf[:3, 3] = pos
    mesh.apply_transform(tf)
    rgba = _item_rgba(model, item)
    metallic = float(model.mat_reflectance[matid]) if matid >= 0 else 0.0
    mesh.visual = trimesh.visual.TextureVisuals(
        material=trimesh.visual.material.PBRMaterial(
            baseColorFactor=(np.clip(rgba, 0, 1) * 255).astype(np.uint8),
            metallicFactor=min(metallic, 0.5),
            roughnessFactor=0.6,
            alphaMode="BLEND" if rgba[3] < 1.0 else "OPAQUE",
            doubleSided=bool(rgba[3] < 1.0),
        )
    )
    return mesh


def _glb(meshes: Sequence[trimesh.Trimesh]) -> bytes:
    scene = trimesh.Scene()
    for i, m in enumerate(meshes):
        scene.add_geometry(m, geom_name=f"g{i}", node_name=f"g{i}")
    with io.BytesIO() as buf:
        scene.export(buf, file_type="glb")
        return buf.getvalue()


def moving_bodies(model: mujoco.MjModel) -> np.ndarray:
    """Return a boolean mask over bodies: True where the body can move.

    A body moves when it or an ancestor has a joint or is a mocap body.
    """
    moving = np.zeros(model.nbody, dtype=bool)
    for b in range(1, model.nbody):  # parents come before children
        parent = int(model.body_parentid[b])
        moving[b] = moving[parent] or model.body_jntnum[b] > 0 or int(model.body_mocapid[b]) >= 0
    return moving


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
    ) -> None:
        self.server = server
        self.sites = bool(sites)
        self.scene = server.scene
        self.root = root.rstrip("/")
        self.nbody = int(model.nbody)
        self.groups_visible = [bool(g) for g in groups_visible][:_NGROUPS]
        self.groups_visible += [False] * (_NGROUPS - len(self.groups_visible))
        self.shapes: list[ShapeHandle] = []
        self.statics: list[StaticHandle] = []
        self.skipped_geoms: list[int] = []
        self._mocap_of_body = np.asarray(model.body_mocapid, dtype=np.int64)
        self._fast = _UpdateMessage is not None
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
            if int(model.geom_type[g]) not in SUPPORTED_GEOMS or geom_rgba(model, g)[3] <= 0:
                self.skipped_geoms.append(g)
                continue
            per_key.setdefault((int(model.geom_bodyid[g]), int(model.geom_group[g])), []).append(g)
        if self.sites:
            # Sites are drawn like MuJoCo does (groups 0-2 by default), merged into
            # their body's shape, so they cost no extra message per frame.
            for site in range(model.nsite):
                if model.site_rgba[site, 3] <= 0:
                    continue
                key = (int(model.site_bodyid[site]), int(model.site_group[site]))
                per_key.setdefault(key, []).append(-site - 1)

        shared: dict[tuple, tuple[list[int], list[int], int]] = {}
        with self.server.atomic():
            for (body, group), geoms in per_key.items():
                visible = group >= _NGROUPS or self.groups_visible[group]
                if not moving[body]:
                    self._add_static(model, data, body, group, geoms, visible)
                    continue
                key = (bool(model.body_mocapid[body] >= 0), group, _fingerprint(model, geoms))
                if key in shared:
                    shared[key][0].append(body)
                else:
                    shared[key] = ([body], geoms, group)
            start = 0
            for bodies, geoms, group in shared.values():
                meshes = [m for m in (_placed(model, g) for g in geoms) if m is not None]
                if not meshes:
                    continue
                n = len(bodies)
                name = f"{self.root}/bodies/{_body_name(model, bodies[0])}/group{group}"
                handle = self.scene.add_batched_glb(
                    name,
                    _glb(meshes),
                    batched_wxyzs=np.tile(np.array([1.0, 0, 0, 0], np.float32), (n, 1)),
                    batched_positions=np.zeros((n, 3), np.float32),
                    lod="off",
                    visible=group >= _NGROUPS or self.groups_visible[group],
                )
                sh = ShapeHandle(handle, np.array(bodies, dtype=np.int64), group, geoms, start)
                sh.visible = group >= _NGROUPS or self.groups_visible[group]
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
        bname = _body_name(model, body)
        solid: list[int] = []
        for g in geoms:
            if g >= 0 and int(model.geom_type[g]) == int(_T.mjGEOM_PLANE):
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
                    plane_color=_plane_color(model, g),
                    plane_opacity=0.6,
                    shadow_opacity=0.2,
                    position=data.geom_xpos[g].copy(),
                    wxyz=quat,
                    visible=visible,
                )
                self.statics.append(StaticHandle(handle, body, group, [g]))
            else:
                solid.append(g)
        meshes = [m for m in (_placed(model, g) for g in solid) if m is not None]
        if not meshes:
            return
        handle = self.scene.add_glb(
            f"{self.root}/static/{bname}/group{group}",
            _glb(meshes),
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

    def update_from_data(self, data: mujoco.MjData) -> int:
        """Update from an ``MjData`` the caller owns (copies are taken)."""
        return self.update(data.xpos.copy(), data.xquat.copy())

    def _send(self, handle: viser.BatchedGlbHandle, pos: np.ndarray, quat: np.ndarray) -> None:
        if self._fast:
            try:
                impl = handle._impl
                if impl.removed:
                    return
                # Keep the server-side props (what late-joining clients and the
                # scene serializer replay) in step, then send ONE message.
                impl.props.batched_positions = pos
                impl.props.batched_wxyzs = quat
                impl.api._queue_scene_message(
                    _UpdateMessage(impl.name, {"batched_positions": pos, "batched_wxyzs": quat})
                )
                return
            except (AttributeError, TypeError):  # viser internals changed: public setters
                self._fast = False
        handle.batched_positions = pos
        handle.batched_wxyzs = quat

    # -- visibility ---------------------------------------------------------

    def set_group_visible(self, group: int, visible: bool) -> None:
        """Show or hide every geom of one geom group (0-5)."""
        if not 0 <= group < _NGROUPS:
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

    def instance_poses(self) -> tuple[np.ndarray, np.ndarray]:
        """Return the last poses sent, per instance, in the order of ``body_ids``."""
        pos = [np.asarray(s.handle.batched_positions) for s in self.shapes]
        quat = [np.asarray(s.handle.batched_wxyzs) for s in self.shapes]
        if not pos:
            return np.zeros((0, 3)), np.zeros((0, 4))
        return np.concatenate(pos), np.concatenate(quat)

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


def _plane_color(model: mujoco.MjModel, geom: int) -> tuple[int, int, int]:
    """Grid colour of a plane: its rgba, or a dark blue-grey for textured floors.

    Textures are not mirrored; a textured floor's material rgba is usually
    white, which would hide a white robot, so it gets MuJoCo's usual dark tone.
    """
    matid = int(model.geom_matid[geom])
    if matid >= 0 and np.any(np.asarray(model.mat_texid[matid]) >= 0):
        return (51, 72, 92)
    return tuple(int(c * 255) for c in geom_rgba(model, geom)[:3])  # type: ignore[return-value]


def _fingerprint(model: mujoco.MjModel, geoms: list[int]) -> tuple:
    parts: list[tuple] = []
    for g in geoms:
        if g < 0:
            sid = _site(g)
            parts.append(
                (
                    -1,
                    int(model.site_type[sid]),
                    tuple(np.round(model.site_size[sid], 6)),
                    tuple(np.round(model.site_rgba[sid], 4)),
                    tuple(np.round(model.site_pos[sid], 6)),
                    tuple(np.round(model.site_quat[sid], 6)),
                )
            )
            continue
        parts.append(
            (
                int(model.geom_type[g]),
                int(model.geom_dataid[g]),
                int(model.geom_matid[g]),
                tuple(np.round(model.geom_size[g], 6)),
                tuple(np.round(geom_rgba(model, g), 4)),
                tuple(np.round(model.geom_pos[g], 6)),
                tuple(np.round(model.geom_quat[g], 6)),
            )
        )
    return tuple(sorted(parts))


def _body_name(model: mujoco.MjModel, body: int) -> str:
    name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, body)
    return (name or f"body{body}").replace("/", "_")
