"""What a student sees in the notebook's viewer frame, checked in a real browser.

Chromium (Playwright) shows a lab the way a notebook does: the frame HTML of
``lab.show()`` (a 520 px iframe as wide as the page) in a page of a
notebook's width. The tests project the scene's bodies through the camera
the browser reports (``client.camera``) and compare with the boxes of the
canvas and of the panel's buttons:

* the controlled object stays in view beside the panel: the cart after
  ``p_goal`` is raised to the top of its range (S2.1) and the hand while it
  is pushed (S2.6) project inside the canvas, and the canvas ends where the
  panel begins;
* a drag on the target's grab ball moves the target and leaves the camera
  where it was (no orbit); a drag on the cart-pole's goal ball moves
  ``p_goal``;
* in Chinese the panel's title, status line, legend, choice labels and the
  note under the frame are Chinese.
"""

from __future__ import annotations

import time
from pathlib import Path

import mujoco
import numpy as np
import pytest
from jupyterlab_driver import wait_for

from labkit.viewer.headless import CHROMIUM

if not Path(CHROMIUM).exists():
    pytest.skip(f"chromium not found at {CHROMIUM} (apt install chromium)", allow_module_level=True)
sync_api = pytest.importorskip("playwright.sync_api", reason="Playwright for Python is missing")

from labkit import labs  # noqa: E402

pytestmark = [pytest.mark.timeout(300), pytest.mark.xdist_group("browser")]

#: A notebook's output width in JupyterLab at 1200 px beside the file browser.
NOTEBOOK_WIDTH = 880


def _frame_page(browser, lab):
    """A page that shows ``lab`` as a notebook cell does; returns (page, frame)."""
    page = browser.new_page(viewport={"width": NOTEBOOK_WIDTH, "height": 700})
    page.set_default_timeout(90_000)
    html = lab.show(mode="local")._repr_html_()
    page.set_content(f"<html><body style='margin:8px'>{html}</body></html>")
    frame = page.frame_locator(".labkit-viewer iframe").first
    frame.locator("canvas[data-engine]").first.wait_for()
    return page, frame


def _client_camera(lab):
    """The camera of the one browser connected to the lab, once it reported its size."""

    def camera():
        clients = list(lab.viewer.server.get_clients().values())
        if len(clients) != 1:
            return None
        cam = clients[0].camera
        return cam if cam.image_width > 0 and cam.image_height > 0 else None

    return wait_for(camera, 60, "the browser's camera")


def _project(cam, points: np.ndarray) -> np.ndarray:
    """Pixel coordinates ``(N, 2)`` in the canvas of world points (viser's OpenCV camera)."""
    rot = np.empty(9)
    mujoco.mju_quat2Mat(rot, np.asarray(cam.wxyz, dtype=float))  # camera -> world
    rot = rot.reshape(3, 3)
    p_cam = (np.asarray(points, dtype=float) - np.asarray(cam.position)) @ rot
    f = 0.5 * cam.image_height / np.tan(0.5 * cam.fov)
    assert np.all(p_cam[:, 2] > 0), "a point behind the camera"
    u = f * p_cam[:, 0] / p_cam[:, 2] + 0.5 * cam.image_width
    v = f * p_cam[:, 1] / p_cam[:, 2] + 0.5 * cam.image_height
    return np.stack([u, v], axis=1)


def _moving_bodies(model) -> np.ndarray:
    return np.array(
        [
            b
            for b in range(1, model.nbody)
            if model.body_weldid[b] != 0 and model.body_mocapid[b] < 0
        ]
    )


def _assert_in_view_beside_the_panel(frame, lab, what: str) -> None:
    canvas = frame.locator("canvas[data-engine]").first.bounding_box()
    pause = frame.get_by_role("button", name="Pause").or_(
        frame.get_by_role("button", name="Resume")
    )
    panel = pause.first.bounding_box()
    assert panel is not None, "the panel is not shown (collapsed?)"
    # The canvas ends where the panel begins: nothing of the panel covers the scene.
    assert canvas["x"] + canvas["width"] <= panel["x"] + 1, (canvas, panel)
    cam = _client_camera(lab)
    assert abs(cam.image_width - canvas["width"]) <= 2, (cam.image_width, canvas)
    # The camera model is right: the point it looks at is the canvas centre.
    centre = _project(cam, np.asarray(cam.look_at)[None])[0]
    assert np.allclose(centre, [0.5 * cam.image_width, 0.5 * cam.image_height], atol=2)
    snap = lab.session.snapshot()
    uv = _project(cam, snap.xpos[_moving_bodies(lab.session.model)])
    inside = (uv[:, 0] > 0) & (uv[:, 0] < cam.image_width) & (uv[:, 1] > 0)
    inside &= uv[:, 1] < cam.image_height
    assert inside.all(), f"{what}: bodies out of the canvas at {uv[~inside].round()}"


def test_cart_at_its_raised_goal_and_pushed_hand_stay_beside_the_panel(browser):
    lab = labs.open("mpc", task="cartpole-balance", render_hz=10.0)
    try:
        page, frame = _frame_page(browser, lab)
        try:
            top = lab.params.spec("p_goal").high
            lab.session.set_param("p_goal", top)  # S2.1: raise the goal, the cart follows
            wait_for(lambda: lab.session.snapshot().qpos[0] > 0.8 * top, 120, "the cart to go")
            _assert_in_view_beside_the_panel(frame, lab, "cart-pole at its raised goal")
        finally:
            page.close()
    finally:
        lab.stop()
    lab = labs.open("impedance-push", render_hz=10.0)
    try:
        page, frame = _frame_page(browser, lab)
        try:
            _client_camera(lab)
            lab.viewer.push()  # S2.6: push the hand (what the Push button does)
            wait_for(lambda: any(e["kind"] == "push" for e in lab.session.events), 20, "a push")
            t0 = lab.session.time
            wait_for(lambda: lab.session.time > t0 + 0.1, 20, "the push to act")
            _assert_in_view_beside_the_panel(frame, lab, "pushed hand")
        finally:
            page.close()
    finally:
        lab.stop()


def _drag(page, frame, start_uv: np.ndarray, dx: float) -> None:
    canvas = frame.locator("canvas[data-engine]").first.bounding_box()
    x, y = canvas["x"] + start_uv[0], canvas["y"] + start_uv[1]
    page.mouse.move(x, y)
    page.mouse.down()
    for k in range(1, 16):  # slow enough for a software renderer to see every move
        page.mouse.move(x + dx * k / 15, y, steps=2)
        time.sleep(0.1)
    page.mouse.up()


def test_a_drag_on_the_grab_ball_moves_the_target_and_not_the_camera(browser):
    lab = labs.open("opspace", render_hz=10.0)
    try:
        page, frame = _frame_page(browser, lab)
        try:
            cam = _client_camera(lab)
            time.sleep(2.0)  # the camera settles
            eye = np.asarray(cam.position).copy()
            mocap = lab.viewer.gizmo.mocap
            before = lab.session.snapshot().mocap_pos[mocap].copy()
            # Grab the ball near its rim, not at the target's centre (the gizmo's hub).
            rim = before + np.array([0.0, 0.0, 0.7 * lab.viewer.gizmo.ball.radius])
            _drag(page, frame, _project(cam, rim[None])[0], dx=-80.0)
            moved = wait_for(
                lambda: np.linalg.norm(lab.session.snapshot().mocap_pos[mocap] - before) > 0.03,
                20,
                "the target to move",
            )
            assert moved
            assert any(e["kind"] == "mocap" for e in lab.session.events)
            assert np.allclose(np.asarray(cam.position), eye, atol=1e-6), "the camera orbited"
        finally:
            page.close()
    finally:
        lab.stop()

    lab = labs.open("mpc", task="cartpole-balance", render_hz=10.0)
    try:
        page, frame = _frame_page(browser, lab)
        try:
            cam = _client_camera(lab)
            time.sleep(2.0)
            g = lab.viewer.param_gizmo
            assert g is not None and lab.viewer.gizmo is None  # S2.1: the goal is the ball
            ball = g.origin + np.array([lab.params["p_goal"], 0.0, 0.6 * g.ball.radius])
            uv = _project(cam, ball[None])[0]
            # Drag it to the right by about 0.5 m on the screen.
            right = _project(cam, (ball + [0.5, 0.0, 0.0])[None])[0]
            _drag(page, frame, uv, dx=float(right[0] - uv[0]))
            wait_for(lambda: lab.params["p_goal"] > 0.25, 20, "p_goal to follow the drag")
            assert [e for e in lab.session.events if e["kind"] == "param"][-1]["name"] == "p_goal"
        finally:
            page.close()
    finally:
        lab.stop()


def test_the_chinese_viewer_names_its_panel_status_legend_and_choices_in_chinese(browser):
    from labkit import i18n
    from labkit.i18n.fonts import cjk_font

    if cjk_font() is None:
        pytest.skip("no CJK font: labels fall back to English by design")
    i18n.set_language("zh")
    try:
        lab = labs.open("opspace", render_hz=10.0)
        try:
            page, frame = _frame_page(browser, lab)
            try:
                frame.get_by_role("button", name="暂停").wait_for()
                frame.get_by_text("控制面板").first.wait_for()  # viser's "Connected" bar
                wait_for(lambda: frame.get_by_text("仿真时间").count() >= 1, 30, "the status line")
                assert frame.get_by_text("实时因子").count() >= 1
                assert frame.get_by_text("场景中的物体").count() >= 1
                assert frame.get_by_text("半透明红色立方体").count() >= 1
                assert frame.get_by_text("Connected", exact=True).count() == 0
                assert frame.get_by_text("偏置项 bias").count() >= 1  # the form dropdown
                assert page.get_by_text("三维视图右侧的面板").count() == 1  # under the frame
            finally:
                page.close()
        finally:
            lab.stop()
    finally:
        i18n.set_language(None)
