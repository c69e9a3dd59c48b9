"""A real browser (Debian's chromium driven by Playwright) against labs on loopback.

Checks that the page connects, the 3-D canvas is not blank, the GUI controls
exist, the Pause button stops sim time, a slider changes the session's
parameter, and that a notebook run in JupyterLab shows a connected viewer.
Skipped, with the reason, when chromium or Playwright is missing.
"""

from __future__ import annotations

import io
import shutil
import time
from pathlib import Path

import numpy as np
import pytest
from jupyterlab_driver import (
    connected_viewer,
    free_port,
    jupyterlab_cmd,
    kernel_env,
    run_all_cells,
    running,
    wait_for,
    write_first_lab,
)

from labkit.viewer.headless import CHROMIUM

if not Path(CHROMIUM).exists():
    pytest.skip(f"chromium not found at {CHROMIUM} (apt install chromium)", allow_module_level=True)
sync_api = pytest.importorskip("playwright.sync_api", reason="Playwright for Python is missing")

from labkit import labs  # noqa: E402

# One chromium at a time (xdist group): two at once on 2 cores starve the renderers.
pytestmark = [pytest.mark.timeout(300), pytest.mark.xdist_group("browser")]


def _canvas_std(scope, page=None) -> float:
    """Brightness spread of the 3-D canvas in ``scope`` (a page or a frame of ``page``).

    A clipped page screenshot, not an element screenshot: Playwright waits for an
    element to be "stable" over two animation frames, which a canvas redrawing
    at a few frames per second on a busy 2-core machine may never be.
    """
    from PIL import Image

    page = scope if page is None else page
    # three.js, not uPlot; a long limit: a software renderer on a busy 2-core machine is slow.
    box = scope.locator("canvas[data-engine]").first.bounding_box(timeout=90_000)
    if box is None or box["width"] < 2 or box["height"] < 2:
        return 0.0
    png = page.screenshot(clip=box, timeout=90_000)
    img = np.asarray(Image.open(io.BytesIO(png)).convert("L"), dtype=float)
    return float(img.std())


def test_lab_page_renders_and_gui_reaches_the_session(browser):
    lab = labs.open("opspace")
    page = browser.new_page(viewport={"width": 960, "height": 640})
    try:
        page.goto(lab.url)
        page.get_by_role("button", name="Pause").wait_for(timeout=40_000)
        assert len(lab.viewer.server.get_clients()) == 1
        # The canvas shows the robot and floor, not a blank page.
        wait_for(lambda: _canvas_std(page) > 10.0, 20, "a non-blank canvas", poll=0.5)
        for name in ("Step", "Reset", "Push"):
            assert page.get_by_role("button", name=name, exact=True).count() == 1
        assert page.get_by_role("slider").count() >= 4
        assert page.get_by_text("tracking error").count() >= 1

        # Pause stops sim time.
        page.get_by_role("button", name="Pause").click()
        # The first snapshot published as paused comes after the last step.
        snap = wait_for(
            lambda: (lambda s: s if s.paused else None)(lab.session.snapshot()),
            10,
            "the session to pause",
            poll=0.02,
        )
        later = lab.session.wait_snapshot(snap.version, timeout=0.5)  # any newer frame
        assert later.time == snap.time and lab.session.time == snap.time
        page.get_by_role("button", name="Resume").wait_for(timeout=10_000)

        # A slider edit reaches the session (through its command buffer).
        thumb = page.get_by_role("slider").first
        thumb.focus()
        for _ in range(5):
            page.keyboard.press("ArrowRight")
        wait_for(lambda: lab.params["pos_stiffness"] > 100.0, 10, "the stiffness to change")
        assert any(e["kind"] == "param" for e in lab.session.events)

        # The space hotkey (viser's command palette) toggles pause: resume now.
        page.mouse.click(200, 300)  # focus the 3-D view
        page.keyboard.press("Space")
        wait_for(lambda: not lab.session.paused, 10, "the space key to resume")
    finally:
        page.close()
        lab.stop()


def test_hotkeys_do_not_fire_from_a_focused_slider_and_small_frames_dock_the_panel(browser):
    lab = labs.open("opspace")
    page = browser.new_page(viewport={"width": 960, "height": 800})
    try:
        page.goto(lab.url)
        page.get_by_role("button", name="Pause").wait_for(timeout=60_000)
        assert not lab.session.paused
        # Arrow right on a focused slider moves the slider, not the simulation.
        thumb = page.get_by_role("slider").first
        thumb.focus()
        before = lab.params["pos_stiffness"]
        for _ in range(3):
            page.keyboard.press("ArrowRight")
        wait_for(lambda: lab.params["pos_stiffness"] > before, 20, "the slider to move")
        time.sleep(1.0)  # a step command would have been applied by now
        assert not lab.session.paused
        assert not [e for e in lab.session.events if e["kind"] in ("step", "pause")]
        # Out of the slider the same key single-steps (the hotkey still works).
        page.mouse.click(200, 300)
        page.keyboard.press("ArrowRight")
        wait_for(lambda: lab.session.paused, 20, "the arrow key to single-step")
        page.close()

        # The notebook's 520 px frame: the panel starts open, docked beside the
        # scene (the canvas ends where the panel begins), never over it.
        page = browser.new_page(viewport={"width": 900, "height": 520})
        page.goto(lab.url)
        pause = page.get_by_role("button", name="Resume")
        pause.wait_for(timeout=60_000)
        canvas = page.locator("canvas[data-engine]").first.bounding_box(timeout=90_000)
        panel = pause.bounding_box(timeout=90_000)
        assert canvas["x"] + canvas["width"] <= panel["x"] + 1, (canvas, panel)
    finally:
        page.close()
        lab.stop()


def test_notebook_in_jupyterlab_shows_a_connected_viewer(browser, tmp_path):
    """S2.2 run through JupyterLab in chromium embeds a viewer that connects."""
    pytest.importorskip("nbformat")
    if shutil.which("jupyter") is None:
        pytest.skip("jupyter is not installed")
    # The course's S2.2 notebook, up to and including its first live-lab cell:
    # what a student runs first when they open the section.
    write_first_lab(tmp_path / "lab.ipynb")
    port, token = free_port(), "labkit-test-token"
    cmd = jupyterlab_cmd(tmp_path, port, token)
    env = kernel_env(LABKIT_EMBED="local")
    with running(cmd, port, cwd=tmp_path, env=env, log=tmp_path / "lab.log"):
        page = browser.new_page(viewport={"width": 1200, "height": 900})
        try:
            page.goto(f"http://127.0.0.1:{port}/lab/tree/lab.ipynb?token={token}")
            run_all_cells(page, timeout_s=40)
            assert connected_viewer(page, timeout_s=60).startswith("http://127.0.0.1:")
        except BaseException:
            page.screenshot(path=str(tmp_path / "jupyterlab.png"))
            print("screenshot:", tmp_path / "jupyterlab.png")
            raise
        finally:
            page.close()
