"""The viewer server: loopback binding, lifecycle, clients, embedding."""

from __future__ import annotations

import asyncio
import socket
import threading
import time

import mujoco
import numpy as np
import pytest

viser = pytest.importorskip("viser")

from labkit import labs  # noqa: E402
from labkit.viewer import embed  # noqa: E402
from labkit.viewer.headless import HeadlessClient  # noqa: E402


def _port_free(port: int) -> bool:
    with socket.socket() as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def _outside_ip() -> str | None:
    """A non-loopback address of this machine, if it has one."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.connect(("10.255.255.255", 1))
            ip = s.getsockname()[0]
        except OSError:
            return None
    return None if ip.startswith("127.") else ip


def test_binds_loopback_and_port_freed_after_stop():
    lab = labs.open("joint-pd")
    try:
        assert lab.viewer.host == "127.0.0.1"
        assert lab.url == f"http://127.0.0.1:{lab.viewer.port}/"
        port = lab.viewer.port
        assert not _port_free(port)
        ip = _outside_ip()
        if ip is not None:  # not reachable from another interface
            with socket.socket() as s:
                s.settimeout(1.0)
                assert s.connect_ex((ip, port)) != 0
    finally:
        lab.stop()
    assert _port_free(port)


def test_lifecycle_cycles_leak_no_threads_or_ports():
    before = threading.active_count()
    ports = []
    for _ in range(12):  # what re-running a notebook cell does
        lab = labs.open("opspace")
        ports.append(lab.viewer.port)
    labs.stop_all()
    deadline = time.monotonic() + 5.0  # wait for the condition, not a fixed time
    while threading.active_count() > before + 1 and time.monotonic() < deadline:
        time.sleep(0.02)
    assert threading.active_count() <= before + 1, [t.name for t in threading.enumerate()]
    assert all(_port_free(p) for p in ports)


def test_reopen_stops_the_previous_lab():
    a = labs.open("joint-pd")
    b = labs.open("joint-pd")
    try:
        assert not a.session.running and a.viewer is not None and not a.viewer.running
        assert b.session.running
    finally:
        b.stop()


def test_reopen_with_bad_input_leaves_the_open_lab_running():
    from labkit.errors import InvalidInputError

    a = labs.open("joint-pd")
    try:
        with pytest.raises(InvalidInputError, match="render_hz"):
            labs.open("joint-pd", render_hz=0)
        with pytest.raises(InvalidInputError, match="no option"):
            labs.open("joint-pd", bogus=1)
        assert a.session.running and a.viewer.running
        assert not _port_free(a.viewer.port)
    finally:
        a.stop()


def test_client_sees_frames_and_buttons_post_commands():
    lab = labs.open("opspace")
    try:
        clients = [HeadlessClient(lab.viewer.port), HeadlessClient(lab.viewer.port)]  # two tabs
        t0 = lab.session.time
        deadline = time.time() + 10
        while lab.session.time < t0 + 0.3 and time.time() < deadline:
            time.sleep(0.05)
        assert lab.viewer.frames > 3
        assert all(c.messages > 0 for c in clients)
        assert lab.viewer.error is None
        lab.viewer.push()
        lab.viewer.scale_gain(1.1)
        deadline = time.time() + 5
        while lab.params["pos_stiffness"] == 100.0 and time.time() < deadline:
            time.sleep(0.02)
        assert lab.params["pos_stiffness"] == pytest.approx(110.0)
        kinds = [e["kind"] for e in lab.session.events]
        assert "push" in kinds and "param" in kinds
        for c in clients:
            c.close()
    finally:
        lab.stop()


def test_target_gizmo_posts_set_mocap():
    lab = labs.open("opspace")
    try:
        g = lab.viewer.gizmo
        assert g is not None
        g.handle.position = (0.4, 0.1, 0.45)

        class Ev:
            phase = "end"

        asyncio.run(g._on_gizmo(Ev()))
        deadline = time.time() + 5
        while time.time() < deadline:
            if abs(lab.session.snapshot().mocap_pos[g.mocap][1] - 0.1) < 1e-9:
                break
            time.sleep(0.02)
        assert lab.session.snapshot().mocap_pos[g.mocap] == pytest.approx([0.4, 0.1, 0.45])
    finally:
        lab.stop()


def test_show_modes(monkeypatch):
    lab = labs.open("joint-pd")
    try:
        monkeypatch.delenv("JUPYTERHUB_SERVICE_PREFIX", raising=False)
        monkeypatch.delenv("LABKIT_EMBED", raising=False)
        assert embed.embed_mode() == "auto"
        frame = lab.show()
        assert frame.src == f"http://127.0.0.1:{lab.viewer.port}/"
        monkeypatch.setenv("JUPYTERHUB_SERVICE_PREFIX", "/user/ada")
        assert embed.embed_mode() == "proxy"  # jupyter-server-proxy is installed
        assert lab.show().src == f"/user/ada/proxy/{lab.viewer.port}/"
        html = lab.show(mode="static")._repr_html_()
        assert "srcdoc" in html and "__VISER_EMBED_DATA__" in html
        lab.viewer.start_recording()
        time.sleep(0.3)
        page = lab.viewer.stop_recording()
        assert "__VISER_EMBED_DATA__" in page
    finally:
        lab.stop()


def test_host_from_environment(monkeypatch):
    monkeypatch.setenv("LABKIT_HOST", "127.0.0.1")
    assert embed.default_host() == "127.0.0.1"
    assert embed.default_host("0.0.0.0") == "0.0.0.0"
    assert embed.browser_url("0.0.0.0", 8080) == "http://localhost:8080/"


def test_mpc_lab_draws_traces_and_plots():
    lab = labs.open("mpc", task="cartpole-swingup", planner="sampling")
    try:
        client = HeadlessClient(lab.viewer.port)
        deadline = time.time() + 15
        while lab.session.time < 0.5 and time.time() < deadline:
            time.sleep(0.05)
        assert lab.viewer.error is None
        assert lab.viewer.traces is not None
        assert np.asarray(lab.viewer.traces.best.points).shape[0] > 10
        assert np.asarray(lab.viewer.traces.samples.points).shape[0] > 10
        assert set(lab.plots) == {"cost", "actions", "planner [ms/iteration]"}
        assert lab.plots["cost"]._n > 0
        client.close()
    finally:
        lab.stop()


BOXES = """
<mujoco>
  <worldbody>
    <geom type="plane" size="1 1 0.1"/>
    <body name="box" pos="0 0 0.2">
      <freejoint/><geom type="box" size="0.05 0.05 0.05" mass="1"/>
    </body>
  </worldbody>
</mujoco>
"""


def test_contacts_overlay_shows_points_and_forces():
    import mujoco

    from labkit.sim import Session
    from labkit.viewer import Viewer

    session = Session(mujoco.MjModel.from_xml_string(BOXES))
    with Viewer(session, start=False) as viewer:
        session.run_for(1.0)  # the box lands and rests: 4 corner contacts
        snap = session.snapshot()
        assert snap.ncon >= 4
        viewer.render(snap)
        assert viewer.contacts.points.visible
        pts = np.asarray(viewer.contacts.points.points)
        np.testing.assert_allclose(pts, snap.contact_pos[: len(pts)], atol=1e-6)
        seg = np.asarray(viewer.contacts.arrows.points)
        forces = (seg[:, 1] - seg[:, 0]) / viewer.contacts.force_scale
        # The contact forces hold the 1 kg box up: they sum to its weight.
        assert abs(abs(forces[:, 2].sum()) - 9.81) < 0.3
    session.stop()


def test_widgets_and_html_recording():
    lab = labs.open("joint-pd")
    try:
        panel = lab.widgets()
        panel.controls["kp"].value = 150.0  # an ipywidgets edit posts set_param
        deadline = time.time() + 5
        while lab.params["kp"] != 150.0 and time.time() < deadline:
            time.sleep(0.02)
        assert lab.params["kp"] == 150.0
        # Re-running the cell: the old panel stops following the parameters.
        again = lab.widgets()
        lab.session.set_param("kp", 120.0)  # applied by the sim thread
        deadline = time.time() + 5
        while again.controls["kp"].value != 120.0 and time.time() < deadline:
            time.sleep(0.02)
        assert again.controls["kp"].value == 120.0
        assert panel.controls["kp"].value == 150.0
        lab.viewer.start_recording()  # the static edition's recording of a live lab
        time.sleep(0.3)
        assert "__VISER_EMBED_DATA__" in lab.viewer.stop_recording()
    finally:
        lab.stop()


def test_replay_log_in_the_viewer(tmp_path):
    from labkit.viewer import replay_log

    lab = labs.open("opspace", serve=False, log=True)
    lab.run(0.5)
    path = lab.save_log(tmp_path / "ep.npz")
    lab.stop()
    viewer = replay_log(path, block=False, control=True)
    src = viewer.session
    try:
        client = HeadlessClient(viewer.port)
        deadline = time.time() + 10
        while src.time < 0.2 and time.time() < deadline:
            time.sleep(0.05)
        assert src.time >= 0.2 and viewer.error is None
        src.set_param("t", 0.1)  # the timeline slider seeks
        deadline = time.time() + 5
        src.pause()
        while abs(src.time - 0.1) > 0.01 and time.time() < deadline:
            time.sleep(0.02)
        assert abs(src.time - 0.1) <= 0.01
        t = src.time
        src.step_once(5)
        deadline = time.time() + 5
        while src.time <= t and time.time() < deadline:
            time.sleep(0.02)
        assert src.time > t and src.paused
        client.close()
    finally:
        viewer.stop()
        src.stop()


def test_push_shows_an_applied_force_arrow():
    lab = labs.open("joint-pd", serve=False)
    try:
        lab.serve()
        lab.session.pause()
        lab.viewer.push()  # 40 N along +y on link7 for 0.1 s
        lab.session.step_once(1)
        deadline = time.time() + 5
        while not lab.viewer.applied.arrows.visible and time.time() < deadline:
            time.sleep(0.02)
        seg = np.asarray(lab.viewer.applied.arrows.points)
        assert lab.viewer.applied.arrows.visible
        np.testing.assert_allclose(seg[0, 1] - seg[0, 0], [0, 0.4, 0], atol=1e-5)
    finally:
        lab.stop()


def _moving_points(model, snap) -> np.ndarray:
    """Surface bounds of every geom on a body that moves (the reference, from the snapshot).

    With the model's limited slide joints at either end of their range too:
    a cart can be sent to the end of its rail (a raised goal), and must stay
    in view there.
    """
    body = model.geom_bodyid
    keep = (model.body_weldid[body] != 0) & (model.geom_rbound > 0)
    states = [snap.geom_xpos]
    data = mujoco.MjData(model)
    for j in range(model.njnt):
        if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_SLIDE and model.jnt_limited[j]:
            for end in model.jnt_range[j]:
                data.qpos[:] = snap.qpos
                data.qpos[model.jnt_qposadr[j]] = end
                mujoco.mj_kinematics(model, data)
                states.append(data.geom_xpos.copy())
    pos = np.concatenate([x[keep] for x in states])
    r = np.tile(model.geom_rbound[keep], len(states))
    up = np.array([0.0, 0.0, 1.0])
    return np.concatenate([pos + r[:, None] * up, pos - r[:, None] * up])


@pytest.mark.parametrize(
    ("name", "kw"),
    [("mpc", {"task": "cartpole-balance"}), ("mpc", {"task": "particle"}), ("opspace", {})],
)
def test_camera_frames_what_moves_and_small_scenes_do_not_look_tiny(name, kw):
    lab = labs.open(name, serve=False, **kw)
    try:
        lab.serve()
        cam = lab.viewer.server.initial_camera
        eye, look = np.asarray(cam.position), np.asarray(cam.look_at)
        half_fov = 0.5 * float(cam.fov)
        axis = (look - eye) / np.linalg.norm(look - eye)
        pts = _moving_points(lab.session.model, lab.session.snapshot())
        rays = (pts - eye) / np.linalg.norm(pts - eye, axis=1)[:, None]
        angles = np.arccos(np.clip(rays @ axis, -1.0, 1.0))
        assert angles.max() < half_fov  # all of it in view
        # And not tiny: what moves, over its travel, spans at least a third of the
        # half field of view (a floor's or rail's extent would make it a sixth).
        mid = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
        size = np.linalg.norm(pts - mid, axis=1).max()
        assert np.arcsin(size / np.linalg.norm(mid - eye)) > half_fov / 3
        if lab.viewer.gizmo is not None:
            # Handles of a fixed size on the screen; the grab ball grows with the scene.
            handle = lab.viewer.gizmo.handle
            assert handle.fixed and handle.scale >= 100 and handle.line_width >= 5
            assert lab.viewer.gizmo.ball.radius > 0.05 * size
    finally:
        lab.stop()
