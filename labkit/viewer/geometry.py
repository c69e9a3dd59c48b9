"""Geometry of a compiled ``MjModel`` as trimesh meshes (no viser here).

Mesh geoms come from ``mesh_vert``/``mesh_face`` placed by the compiled
``geom_pos``/``geom_quat`` (MuJoCo re-centres meshes at compile time);
primitives (box, sphere, capsule, cylinder, ellipsoid) are built with
trimesh, height fields as a triangulated grid. Sites are items with
negative ids (:func:`site_index`). :class:`labkit.viewer.scene.SceneBridge`
puts these meshes into a viser scene.
"""

from __future__ import annotations

import io
from collections.abc import Sequence

import mujoco
import numpy as np
import trimesh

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
DEFAULT_RGBA = np.array([0.5, 0.5, 0.5, 1.0], dtype=np.float32)
NGROUPS = 6


def geom_rgba(model: mujoco.MjModel, geom: int) -> np.ndarray:
    """Return the colour MuJoCo draws a geom in.

    A material's colour wins when the geom kept the default rgba, as in
    ``mjv_updateScene``.
    """
    rgba = np.asarray(model.geom_rgba[geom], dtype=np.float32)
    matid = int(model.geom_matid[geom])
    if matid >= 0 and np.allclose(rgba, DEFAULT_RGBA):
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


def site_index(item: int) -> int:
    """Items are geom ids (>= 0) or sites encoded as ``-(site + 1)``."""
    return -item - 1


def item_rgba(model: mujoco.MjModel, item: int) -> np.ndarray:
    if item >= 0:
        return geom_rgba(model, item)
    return np.asarray(model.site_rgba[site_index(item)], dtype=np.float32)


def placed_mesh(model: mujoco.MjModel, item: int) -> trimesh.Trimesh | None:
    """A geom's (or site's) mesh in its body's frame, coloured with its material."""
    if item >= 0:
        mesh = geom_mesh(model, item)
        pos, quat, matid = model.geom_pos[item], model.geom_quat[item], int(model.geom_matid[item])
    else:
        sid = site_index(item)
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
    rgba = item_rgba(model, item)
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


def glb_bytes(meshes: Sequence[trimesh.Trimesh]) -> bytes:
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


def plane_color(model: mujoco.MjModel, geom: int) -> tuple[int, int, int]:
    """Grid colour of a plane: its rgba, or a dark blue-grey for textured floors.

    Textures are not mirrored; a textured floor's material rgba is usually
    white, which would hide a white robot, so it gets MuJoCo's usual dark tone.
    """
    matid = int(model.geom_matid[geom])
    if matid >= 0 and np.any(np.asarray(model.mat_texid[matid]) >= 0):
        return (51, 72, 92)
    return tuple(int(c * 255) for c in geom_rgba(model, geom)[:3])  # type: ignore[return-value]


def shape_fingerprint(model: mujoco.MjModel, geoms: list[int]) -> tuple:
    parts: list[tuple] = []
    for g in geoms:
        if g < 0:
            sid = site_index(g)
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


def body_label(model: mujoco.MjModel, body: int) -> str:
    name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, body)
    return (name or f"body{body}").replace("/", "_")


def moving_bounds(
    model: mujoco.MjModel,
    xpos: np.ndarray,
    geom_xpos: np.ndarray,
    qpos: np.ndarray | None = None,
) -> tuple[np.ndarray, float] | None:
    """Centre and radius of a sphere the moving geoms stay in, whatever their joints do.

    Each geom that moves can reach, around the root body of its kinematic
    tree, as far as it is from that root now plus its bounding radius (a
    cart-pole's pole swings around the cart; an arm reaches around its
    base). Geoms welded to the world (floors, rails, walls) are left out and
    mocap bodies (targets, goals) kept: the camera frames what the lab is
    about. ``model.stat.extent`` also covers the static scene, so a one-metre
    cart-pole on a four-metre rail would look tiny. ``None`` when nothing
    moves.

    Parameters
    ----------
    xpos, geom_xpos
        Body and geom positions of one state (a snapshot's).
    qpos
        That state's joint positions: when given, each limited slide joint
        is also moved to both ends of its range (the others kept), so what a
        slide carries is framed wherever it can go (the cart at the end of
        its rail, where a raised goal sends it).
    """
    box = _moving_box(model, xpos, geom_xpos)
    if box is None:
        return None
    lo, hi = box
    if qpos is not None:
        slides = [
            j
            for j in range(model.njnt)
            if model.jnt_type[j] == int(mujoco.mjtJoint.mjJNT_SLIDE) and model.jnt_limited[j]
        ]
        data = mujoco.MjData(model) if slides else None
        for j in slides:
            for end in model.jnt_range[j]:
                data.qpos[:] = qpos
                data.qpos[model.jnt_qposadr[j]] = end
                mujoco.mj_kinematics(model, data)
                far = _moving_box(model, data.xpos, data.geom_xpos)
                if far is not None:
                    lo, hi = np.minimum(lo, far[0]), np.maximum(hi, far[1])
    center = 0.5 * (lo + hi)
    radius = 0.5 * float(np.max(hi - lo))  # the largest side fits the view
    return center, radius


def _moving_box(
    model: mujoco.MjModel, xpos: np.ndarray, geom_xpos: np.ndarray
) -> tuple[np.ndarray, np.ndarray] | None:
    """The box (low, high corners) of :func:`moving_bounds` for one state."""
    body = model.geom_bodyid
    keep = (model.body_weldid[body] != 0) | (model.body_mocapid[body] >= 0)
    keep &= model.geom_rbound > 0  # planes have no bound
    if not np.any(keep):
        return None
    root = np.asarray(xpos)[model.body_rootid[body[keep]]]
    reach = np.linalg.norm(np.asarray(geom_xpos)[keep] - root, axis=1) + model.geom_rbound[keep]
    lo = (root - reach[:, None]).min(axis=0)
    hi = (root + reach[:, None]).max(axis=0)
    floors = (model.geom_bodyid == 0) & (model.geom_type == int(_T.mjGEOM_PLANE))
    if np.any(floors):  # nothing reaches below the floor: frame what is above it
        lo[2] = min(max(lo[2], float(model.geom_pos[floors, 2].max())), hi[2])
    return lo, hi
