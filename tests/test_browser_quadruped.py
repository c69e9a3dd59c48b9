"""The quadruped-push lab in a real browser (chromium through Playwright, on loopback).

The page connects, the canvas shows the robot (not a blank page), the lab's
panels and plots are there, the robot stands, and GUI input reaches the
simulation: the push-force slider changes the parameter and the Push button
then pushes the trunk with that force. Skipped, with the reason, when
chromium or Playwright is missing (the helpers' module skips itself).
"""

from __future__ import annotations

import pytest
from jupyterlab_driver import wait_for
from test_browser import _canvas_std

from labkit import labs

pytestmark = [pytest.mark.timeout(300), pytest.mark.xdist_group("browser")]


def test_quadruped_lab_renders_stands_and_pushes_with_the_slider_force(browser):  # noqa: F811
    lab = labs.open("quadruped-push", render_hz=30.0)  # half the frames: kinder to 2 cores
    page = browser.new_page(viewport={"width": 960, "height": 640})
    try:
        page.goto(lab.url)
        page.get_by_role("button", name="Pause").wait_for(timeout=40_000)
        wait_for(lambda: _canvas_std(page) > 10.0, 20, "a non-blank canvas", poll=0.5)
        for name in ("Step", "Reset", "Push"):
            assert page.get_by_role("button", name=name, exact=True).count() == 1
        assert page.get_by_role("slider").count() >= 4  # kp, kd, push force and duration
        for title in ("trunk height", "trunk tilt", "contacts"):
            assert page.get_by_text(title).count() >= 1

        # It stands while the page watches.
        wait_for(lambda: lab.session.time > 0.5, 20, "half a second of sim time")
        q = lab.session.snapshot().quantities
        assert 0.27 < q["height"] < 0.30 and q["body_contact"] == 0.0

        # The push-force slider (the third: kp, kd, push_force, push_duration) ...
        thumb = page.get_by_role("slider").nth(2)
        assert float(thumb.get_attribute("aria-valuenow")) == lab.params["push_force"]
        thumb.focus()
        for _ in range(5):
            page.keyboard.press("ArrowRight")
        # Every key press has reached the session when the parameter equals what the
        # slider shows and the slider has moved well past its start.
        wait_for(
            lambda: (
                float(thumb.get_attribute("aria-valuenow")) > 100.0
                and lab.params["push_force"] == float(thumb.get_attribute("aria-valuenow"))
            ),
            20,
            "the push force to change",
        )
        force = float(lab.params["push_force"])
        # ... reaches the session, and the Push button then pushes sideways with it.
        page.get_by_role("button", name="Push", exact=True).click(timeout=90_000)
        pushes = wait_for(lambda: _pushes(lab), 10, "the push to be applied")
        assert pushes[-1]["name"] == "trunk"
        assert pushes[-1]["value"]["force"] == pytest.approx([0.0, force, 0.0])
    finally:
        page.close()
        lab.stop()


def _pushes(lab) -> list:
    return [e for e in lab.session.events if e["kind"] == "push"]
