"""The viser scene bridge mirrors every geom type and follows the data."""

from __future__ import annotations

import socket

import mujoco
import numpy as np
import pytest
from conftest import MENAGERIE_ROOT, needs_menagerie_panda

viser = pytest.importorskip("viser")

from labkit.viewer.geometry import geom_rgba, moving_bodies  # noqa: E402
from labkit.viewer.scene import SceneBridge  # noqa: E402


def sent_poses(bridge: SceneBridge) -> tuple[np.ndarray, np.ndarray]:
    """The last poses the bridge sent to viser, per instance, in the order of ``body_ids``."""
    pos = [np.asarray(s.handle.batched_positions) for s in bridge.shapes]
    quat = [np.asarray(s.handle.batched_wxyzs) for s in bridge.shapes]
    if not pos:
        return np.zeros((0, 3)), np.zeros((0, 4))
    return np.concatenate(pos), np.concatenate(quat)


ALL_GEOMS = """
<mujoco>
  <asset>
    <hfield name="hf" nrow="4" ncol="5" size="0.5 0.5 0.1 0.05"/>
    <mesh name="tet" vertex="0 0 0  0.1 0 0  0 0.1 0  0 0 0.1"/>
    <material name="red" rgba="1 0 0 1"/>
  </asset>
  <worldbody>
    <geom name="floor" type="plane" size="2 2 0.1" rgba="0.8 0.8 0.8 1"/>
    <geom name="terrain" type="hfield" hfield="hf" pos="1 1 0"/>
    <geom name="post" type="box" size="0.05 0.05 0.3" pos="-1 0 0.3"/>
    <body name="a" pos="0 0 1">
      <freejoint/>
      <geom type="sphere" size="0.1"/>
      <geom type="capsule" size="0.05 0.2" pos="0.2 0 0" material="red"/>
      <geom type="ellipsoid" size="0.1 0.2 0.05" pos="0 0.3 0" rgba="0 1 0 0.5"/>
      <body name="b" pos="0 0 0.5">
        <joint type="hinge" axis="0 1 0"/>
        <geom type="cylinder" size="0.05 0.1"/>
        <geom type="mesh" mesh="tet" pos="0.1 0 0" quat="0.7071 0 0.7071 0"/>
        <geom type="box" size="0.1 0.1 0.1" group="3"/>
      </body>
    </body>
    <body name="twin1" pos="1 0 1"><freejoint/><geom type="box" size="0.1 0.2 0.3"/></body>
    <body name="twin2" pos="1 1 1"><freejoint/><geom type="box" size="0.1 0.2 0.3"/></body>
    <body name="target" mocap="true" pos="0.5 0.5 0.5">
      <geom type="sphere" size="0.03" rgba="1 0 0 0.5" contype="0" conaffinity="0"/>
    </body>
    <body name="marker" mocap="true" pos="0.5 0 0.5">
      <site name="dot" type="box" size="0.01 0.02 0.03" rgba="0 0 1 1"/>
    </body>
    <body name="ghost" pos="0 0 2">
      <freejoint/><geom type="sphere" size="0.1" rgba="1 1 1 0"/>
    </body>
  </worldbody>
</mujoco>
"""


@pytest.fixture(scope="module")
def model() -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_string(ALL_GEOMS)


@pytest.fixture()
def server():
    srv = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    yield srv
    srv.stop()


def test_every_geom_type_is_mirrored(model, server):
    bridge = SceneBridge(server, model)
    # Every geom type in the model except the invisible one is rendered.
    types = {int(model.geom_type[g]) for g in range(model.ngeom) if geom_rgba(model, g)[3] > 0}
    assert len(types) == 8
    assert bridge.skipped_geoms == [model.ngeom - 1]  # the transparent ghost
    # Moving shapes: a, b (group 0), b (group 3), twins share one handle, target,
    # and the site-only marker.
    assert len(bridge.shapes) == 6
    assert any(s.geoms == [-1] for s in bridge.shapes)  # the site, encoded -(id + 1)
    twins = [s for s in bridge.shapes if s.bodies.size == 2]
    assert len(twins) == 1
    assert sorted(twins[0].bodies) == [model.body("twin1").id, model.body("twin2").id]
    # Static: floor grid, hfield+post merged per (world, group 0).
    assert len(bridge.statics) == 2
    assert bridge.n_handles == 8
    assert bridge.n_instances == 7
    assert len(SceneBridge(server, model, root="/nosites", sites=False).shapes) == 5
    names = {s.handle.name for s in bridge.shapes} | {s.handle.name for s in bridge.statics}
    assert len(names) == bridge.n_handles  # one node per handle, no duplicates


def test_poses_equal_data_after_update(model, server):
    bridge = SceneBridge(server, model, groups_visible=[True] * 6)
    data = mujoco.MjData(model)
    rng = np.random.default_rng(0)
    for _ in range(3):
        data.qpos[:] = rng.normal(size=model.nq)
        mujoco.mj_normalizeQuat(model, data.qpos)
        data.mocap_pos[:] = rng.normal(size=(model.nmocap, 3))
        mujoco.mj_kinematics(model, data)
        sent = bridge.update(data.xpos.copy(), data.xquat.copy())
        assert sent == len(bridge.shapes)
        pos, quat = sent_poses(bridge)
        ids = bridge.body_ids
        np.testing.assert_allclose(pos, data.xpos[ids], atol=1e-6)
        np.testing.assert_allclose(quat, data.xquat[ids], atol=1e-6)
    # Unchanged poses send nothing (a paused simulation costs no messages).
    assert bridge.update(data.xpos.copy(), data.xquat.copy()) == 0


@pytest.mark.parametrize("fast", [True, False], ids=["private-message", "public-setters"])
def test_both_send_paths_deliver_the_poses(model, server, monkeypatch, fast):
    """The private one-message path and the public-setter fallback agree."""
    from labkit.viewer import viser_fastpath

    if fast and not viser_fastpath.AVAILABLE:
        pytest.skip("this viser has no SceneNodeUpdateMessage: only the fallback runs")
    bridge = SceneBridge(server, model, groups_visible=[True] * 6)
    bridge.fast_path = fast
    sent_messages: list[object] = []
    queue = server.scene._queue_scene_message

    def spy(message):
        sent_messages.append(message)
        return queue(message)

    monkeypatch.setattr(server.scene, "_queue_scene_message", spy)
    data = mujoco.MjData(model)
    data.qpos[:] = np.random.default_rng(1).normal(size=model.nq)
    mujoco.mj_normalizeQuat(model, data.qpos)
    mujoco.mj_kinematics(model, data)
    assert bridge.update(data.xpos.copy(), data.xquat.copy()) == len(bridge.shapes)
    assert bridge.fast_path is fast  # the fast path did not silently fall back
    pos, quat = sent_poses(bridge)
    np.testing.assert_allclose(pos, data.xpos[bridge.body_ids], atol=1e-6)
    np.testing.assert_allclose(quat, data.xquat[bridge.body_ids], atol=1e-6)
    # One message per handle on the fast path (mjviser and the setters send two).
    per_handle = len(sent_messages) / len(bridge.shapes)
    if fast:
        assert per_handle == 1
    else:  # positions and orientations separately; unchanged values are skipped
        assert 1 <= per_handle <= 2


def test_mocap_override_and_static_pose(model, server):
    bridge = SceneBridge(server, model)
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    mocap = np.array([[0.1, 0.2, 0.3], [0.4, 0.5, 0.6]])
    bridge.update(data.xpos.copy(), data.xquat.copy(), mocap_pos=mocap)
    pos, _ = sent_poses(bridge)
    row = list(bridge.body_ids).index(model.body("target").id)
    np.testing.assert_allclose(pos[row], mocap[0], atol=1e-6)
    assert moving_bodies(model)[model.body("target").id]
    assert not moving_bodies(model)[0]


def test_group_visibility(model, server):
    bridge = SceneBridge(server, model)
    hidden = [s for s in bridge.shapes if s.group == 3]
    assert hidden and not hidden[0].handle.visible
    bridge.set_group_visible(3, True)
    assert hidden[0].handle.visible
    bridge.set_group_visible(0, False)
    assert all(not s.handle.visible for s in bridge.shapes + bridge.statics if s.group == 0)
    from labkit.errors import InvalidInputError

    with pytest.raises(InvalidInputError):
        bridge.set_group_visible(7, True)


def test_builtin_panda_scene(server):
    from labkit import models

    m = models.load("panda_scene")
    bridge = SceneBridge(server, m)
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    assert bridge.update(d.xpos.copy(), d.xquat.copy()) > 0


def test_server_binds_loopback_and_frees_port(model):
    srv = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    port = srv.get_port()
    SceneBridge(srv, model)
    with socket.socket() as s, pytest.raises(OSError):  # taken while the server runs
        s.bind(("127.0.0.1", port))
    srv.stop()
    with socket.socket() as s:  # the port is free again
        s.bind(("127.0.0.1", port))


@needs_menagerie_panda
def test_menagerie_panda_meshes(server):
    xml = MENAGERIE_ROOT / "franka_emika_panda" / "scene.xml"
    m = mujoco.MjModel.from_xml_path(str(xml))
    bridge = SceneBridge(server, m, groups_visible=[True] * 6)

    def is_mesh(g: int) -> bool:
        return g >= 0 and m.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH

    rendered = sum(sum(map(is_mesh, s.geoms)) * s.bodies.size for s in bridge.shapes)
    rendered += sum(sum(map(is_mesh, s.geoms)) for s in bridge.statics)
    expected = sum(1 for g in range(m.ngeom) if is_mesh(g) and m.geom_rgba[g, 3] > 0)
    assert rendered == expected  # every visible mesh geom, fingers as two instances
    assert bridge.n_handles < expected  # merged per body, not one node per geom
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    mujoco.mj_kinematics(m, d)
    bridge.update(d.xpos, d.xquat)
    pos, quat = sent_poses(bridge)
    np.testing.assert_allclose(pos, d.xpos[bridge.body_ids], atol=1e-6)
    np.testing.assert_allclose(quat, d.xquat[bridge.body_ids], atol=1e-6)
