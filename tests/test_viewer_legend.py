"""Every object in a lab's scene is explained or not drawn; drag handles post commands.

In-process (no browser): which bodies the scene bridge skips, what the
panel's *In the scene* list says, the cart-pole's goal marker bound to
``p_goal``, the grab ball's drag arithmetic, and the widgets' echo rule.
The browser side is in ``tests/test_browser_scene.py`` and
``tests/test_browser_widgets.py``.
"""

from __future__ import annotations

import asyncio
import time
from types import SimpleNamespace

import numpy as np
import pytest

from labkit import labs
from labkit.params import float_param
from labkit.viewer.widgets import _echo


def _geoms_of(model, body: str) -> set[int]:
    bid = model.body(body).id
    return {g for g in range(model.ngeom) if model.geom_bodyid[g] == bid}


def _wait(cond, timeout: float = 10.0) -> None:
    deadline = time.time() + timeout
    while not cond():
        assert time.time() < deadline, "timed out"
        time.sleep(0.02)


@pytest.mark.parametrize("name", ["opspace", "impedance-push", "diffik", "mink-ik", "joint-pd"])
def test_panda_labs_do_not_draw_the_unused_obstacle_and_explain_the_target(name):
    lab = labs.open(name)
    try:
        model, bridge = lab.session.model, lab.viewer.bridge
        assert _geoms_of(model, "obstacle") <= set(bridge.skipped_geoms)
        legend = lab.viewer.controls["legend"].content
        if name == "joint-pd":  # joint targets only: the task-space target is not drawn either
            assert _geoms_of(model, "target") <= set(bridge.skipped_geoms)
            assert "red cube" not in legend
        else:
            assert not _geoms_of(model, "target") & set(bridge.skipped_geoms)
            assert "translucent red cube: the target pose" in legend
            assert "orange ball and arrows on the target" in legend
        assert "contact forces (5 mm per N)" in legend  # the quadruped's red lines, too
        assert "yellow arrow: a push" in legend
    finally:
        lab.stop()


def test_the_cart_pole_goal_is_a_marker_bound_to_p_goal():
    lab = labs.open("mpc", task="cartpole-balance")
    try:
        v = lab.viewer
        g = v.param_gizmo
        assert v.gizmo is None and g is not None and g.param == "p_goal"
        # The model's goal body (fixed at x = 0) is hidden; the marker takes its place.
        assert _geoms_of(lab.session.model, "goal") <= set(v.bridge.skipped_geoms)
        assert "green ball: `p_goal`" in v.controls["legend"].content
        # The slider (or code) moves the marker ...
        lab.session.set_param("p_goal", 0.7)
        _wait(lambda: abs(g.handle.position[0] - 0.7) < 1e-9)
        assert g.handle.position[1:] == pytest.approx(g.origin[1:])
        # ... and a drag of the ball moves the parameter, clipped to its range.
        start = np.asarray(g.handle.position, float)

        def ev(phase: str, dx: float) -> SimpleNamespace:
            return SimpleNamespace(
                phase=phase,
                start_position=tuple(start + [0.0, 0.0, 0.05]),
                end_position=tuple(start + [dx, 0.3, 0.05]),
            )

        asyncio.run(g._on_ball(ev("start", 0.0)))
        asyncio.run(g._on_ball(ev("update", -0.4)))
        _wait(lambda: abs(lab.params["p_goal"] - 0.3) < 1e-9)
        assert g.handle.position == pytest.approx([0.3, g.origin[1], g.origin[2]])  # on its line
        asyncio.run(g._on_ball(ev("end", 5.0)))
        _wait(lambda: lab.params["p_goal"] == lab.params.spec("p_goal").high)
    finally:
        lab.stop()


def test_a_drag_on_the_target_ball_moves_the_mocap_target_by_the_pointer_move():
    lab = labs.open("opspace")
    try:
        g = lab.viewer.gizmo
        p0 = lab.session.snapshot().mocap_pos[g.mocap].copy()
        caught = p0 + [0.0, 0.0, 0.04]  # a point on the ball, above the centre
        moves = [
            ("start", [0.0, 0.0, 0.0]),
            ("update", [0.0, 0.05, 0.0]),
            ("end", [0.0, 0.1, 0.02]),
        ]
        for phase, d in moves:
            asyncio.run(
                g._on_ball(
                    SimpleNamespace(
                        phase=phase,
                        start_position=tuple(caught),
                        end_position=tuple(caught + np.asarray(d)),
                    )
                )
            )
        want = p0 + [0.0, 0.1, 0.02]
        _wait(lambda: np.allclose(lab.session.snapshot().mocap_pos[g.mocap], want, atol=1e-9))
        assert [e["kind"] for e in lab.session.events].count("mocap") == 3
    finally:
        lab.stop()


def test_a_browser_echo_is_not_an_edit_and_a_move_is():
    log = float_param("k", 300.0, 10.0, 3000.0, log=True)
    lin = float_param("f", 40.0, 5.0, 200.0)
    assert _echo(log, 10 ** np.log10(300.0), 300.0)  # the exponent's round trip
    assert not _echo(log, 10**2.48, 300.0)  # the old snap to the 0.01 grid: 301.995
    assert _echo(lin, 40.0 + 1e-12, 40.0)
    assert not _echo(lin, 40.1, 40.0)  # the old snap of the linear slider
    assert not _echo(lin, 40.0 + 1e-4, 40.0)  # the smallest drag a hand makes is an edit
