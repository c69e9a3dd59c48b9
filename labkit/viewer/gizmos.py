"""Handles a student drags in the scene; every move only posts a session command.

* :class:`TargetGizmo` -- a draggable transform gizmo and grab ball on a
  mocap body; drags post ``session.set_mocap`` through the session's command
  buffer.
* :class:`ParamGizmo` -- a goal marker on a line bound to a scalar parameter;
  drags post ``session.set_param``.

Both follow the state on the viewer's render thread (``sync(snapshot)``)
except while a drag is under way.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Sequence
from typing import Any

import mujoco
import numpy as np
import viser


class _DragHandle:
    """A gizmo plus a grab ball: two ways to drag one point of the scene.

    * the transform gizmo (arrows, planes and rings of viser's transform
      controls) is drawn at a fixed size on the screen (``fixed``; ``scale``
      is in pixels), so its handles are as easy to hit on the particle as on
      the arm, zoomed in or out; its invisible hit cylinders are about
      ``0.18 * scale`` pixels wide;
    * the grab ball (``grab_radius`` metres, translucent) is a scene node with
      a drag callback: a press on it claims the pointer (viser holds the
      camera still for the whole drag), so a grab that would have missed the
      thin handles moves the point instead of orbiting the camera. Its drag
      moves the point in the plane facing the camera.

    Subclasses say what a move does (:meth:`_moved`) and where the point is
    now (:meth:`_current`); every move only posts a session command.
    """

    def __init__(
        self,
        server: viser.ViserServer,
        name: str,
        position: np.ndarray,
        wxyz: np.ndarray,
        *,
        scale: float,
        line_width: float,
        grab_radius: float,
        color: tuple[int, int, int],
        rotations: bool = True,
        active_axes: tuple[bool, bool, bool] = (True, True, True),
        disable_sliders: bool = False,
    ) -> None:
        self._dragging = False
        self._drag_end = 0.0
        self._lock = threading.Lock()
        self._grab: tuple[np.ndarray, np.ndarray] | None = None
        self.moves = 0
        self.handle = server.scene.add_transform_controls(
            name,
            scale=scale,
            fixed=True,  # scale in screen pixels: the same size at any zoom
            line_width=line_width,
            active_axes=active_axes,
            disable_sliders=disable_sliders,
            disable_rotations=not rotations,
            depth_test=False,
            position=position,
            wxyz=wxyz,
        )
        # A child of the gizmo: it moves with it, in the browser too, while dragged.
        self.ball = server.scene.add_icosphere(
            f"{name}/grab",
            radius=float(grab_radius),
            color=color,
            opacity=0.35,
            subdivisions=2,
        )
        self.handle.on_update(self._on_gizmo)
        self.ball.on_drag("left")(self._on_ball)

    def _set_dragging(self, phase: str) -> None:
        with self._lock:
            self._dragging = phase != "end"
            if phase == "end":
                self._drag_end = time.perf_counter()

    async def _on_gizmo(self, event: Any) -> None:
        # async: viser awaits it on its event loop, so start/update/end arrive
        # in order (thread-pool callbacks may not). It only posts a command.
        self._set_dragging(getattr(event, "phase", "update"))
        self._post(np.asarray(self.handle.position, float), np.asarray(self.handle.wxyz, float))

    async def _on_ball(self, event: Any) -> None:
        phase = event.phase
        if phase == "start":
            # Where the point was and where the ball was caught: the point then
            # follows the pointer's move on the plane facing the camera.
            self._grab = (
                np.asarray(self.handle.position, float).copy(),
                np.asarray(event.start_position, float).copy(),
            )
        self._set_dragging(phase)
        if self._grab is None:
            return
        start, caught = self._grab
        pos = start + (np.asarray(event.end_position, float) - caught)
        pos = self._constrain(start, pos)
        self.handle.position = pos
        self._post(pos, np.asarray(self.handle.wxyz, float))
        if phase == "end":
            self._grab = None

    def _constrain(self, start: np.ndarray, pos: np.ndarray) -> np.ndarray:
        return pos

    def _post(self, pos: np.ndarray, quat: np.ndarray) -> None:
        try:
            self._moved(pos, quat)
            self.moves += 1
        except Exception:  # a bad drag value must never kill the GUI thread
            pass

    def _moved(self, pos: np.ndarray, quat: np.ndarray) -> None:
        raise NotImplementedError

    def _busy(self) -> bool:
        """Whether a user drags the point (or just let go of it)."""
        with self._lock:
            return self._dragging or time.perf_counter() - self._drag_end < 0.3

    def _follow(self, pos: np.ndarray, quat: np.ndarray | None = None) -> None:
        """Move the gizmo to where the point is."""
        self.handle.position = pos
        if quat is not None:
            self.handle.wxyz = quat

    def remove(self) -> None:
        """Remove the gizmo and its grab ball."""
        self.ball.remove()
        self.handle.remove()


class TargetGizmo(_DragHandle):
    """A transform gizmo and a grab ball bound to a mocap body.

    Parameters
    ----------
    server
        The viser server.
    session
        A :class:`labkit.sim.Session`; drags call ``session.set_mocap``.
    body
        Name of the mocap body.
    scale
        Length of the gizmo's arrows in screen pixels.
    grab_radius
        Radius of the grab ball in metres (the viewer sizes it with the
        scene: a tenth of the framed radius).
    rotations
        Allow rotating the target (orientation tasks).
    line_width
        Width of its handles in pixels.

    Notes
    -----
    The gizmo follows the mocap body when something else moves it (a script,
    a reset), but never while a user is dragging, so the two cannot fight.
    """

    def __init__(
        self,
        server: viser.ViserServer,
        session: Any,
        body: str,
        *,
        scale: float = 120.0,
        grab_radius: float = 0.06,
        rotations: bool = True,
        line_width: float = 6.0,
    ) -> None:
        model = session.model
        bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, body)
        self.mocap = int(model.body_mocapid[bid]) if bid >= 0 else -1
        if self.mocap < 0:
            from labkit.errors import UnknownNameError

            raise UnknownNameError(f"{body!r} is not a mocap body of this model")
        self.session = session
        self.body = body
        snap = session.snapshot()
        self._last = (snap.mocap_pos[self.mocap].copy(), snap.mocap_quat[self.mocap].copy())
        super().__init__(
            server,
            f"/overlays/target/{body}",
            self._last[0],
            self._last[1],
            scale=scale,
            line_width=line_width,
            grab_radius=grab_radius,
            color=(255, 170, 0),
            rotations=rotations,
        )

    def _moved(self, pos: np.ndarray, quat: np.ndarray) -> None:
        self.session.set_mocap(self.body, pos=pos, quat=quat)

    def sync(self, snapshot: Any) -> None:
        """Follow the mocap body when it moved for another reason."""
        if self._busy():
            return
        pos = snapshot.mocap_pos[self.mocap]
        quat = snapshot.mocap_quat[self.mocap]
        if np.allclose(pos, self._last[0], atol=1e-6) and np.allclose(quat, self._last[1]):
            return
        self._last = (pos.copy(), quat.copy())
        self._follow(pos, quat)


class ParamGizmo(_DragHandle):
    """A goal marker on a line, bound to a scalar parameter (the cart-pole's ``p_goal``).

    The marker sits at ``origin + value * e_axis``; dragging it (its one
    arrow, or the ball, which is the marker) posts ``session.set_param``
    with the new coordinate, clipped to the parameter's range, and it
    follows the parameter when the slider or code changes it.

    Parameters
    ----------
    server
        The viser server.
    session
        A :class:`labkit.sim.Session` with the parameter.
    param
        The parameter's name.
    origin
        Where the marker is when the parameter is 0.
    axis
        The world axis (0, 1, 2) the parameter moves it along.
    radius
        Radius of the marker ball in metres.
    color
        Its colour.
    """

    def __init__(
        self,
        server: viser.ViserServer,
        session: Any,
        param: str,
        origin: Sequence[float],
        axis: int = 0,
        *,
        radius: float = 0.06,
        color: tuple[int, int, int] = (0, 200, 0),
        scale: float = 90.0,
    ) -> None:
        from labkit.errors import InvalidInputError

        if axis not in (0, 1, 2):
            raise InvalidInputError(f"axis must be 0, 1 or 2 (x, y, z), got {axis!r}")
        self.session, self.param, self.axis = session, param, int(axis)
        self.spec = session.params.spec(param)  # unknown name: the ParamSet's clear error
        self.origin = np.asarray(origin, dtype=float).reshape(3)
        self._value = float(session.params[param])
        active = tuple(i == self.axis for i in range(3))
        super().__init__(
            server,
            f"/overlays/param/{param}",
            self._where(self._value),
            np.array([1.0, 0.0, 0.0, 0.0]),
            scale=scale,
            line_width=6.0,
            grab_radius=radius,
            color=color,
            rotations=False,
            active_axes=active,  # type: ignore[arg-type]
            disable_sliders=True,
        )

    def _where(self, value: float) -> np.ndarray:
        pos = self.origin.copy()
        pos[self.axis] += value
        return pos

    def _clip(self, value: float) -> float:
        lo, hi = self.spec.low, self.spec.high
        if lo is not None:
            value = max(value, float(lo))
        if hi is not None:
            value = min(value, float(hi))
        return value

    def _constrain(self, start: np.ndarray, pos: np.ndarray) -> np.ndarray:
        # The ball moves only along the axis, inside the parameter's range.
        return self._where(self._clip(float(pos[self.axis] - self.origin[self.axis])))

    def _moved(self, pos: np.ndarray, quat: np.ndarray) -> None:
        value = self._clip(float(pos[self.axis] - self.origin[self.axis]))
        if value != float(self.session.params[self.param]):
            self.session.set_param(self.param, value)

    def sync(self, snapshot: Any) -> None:
        """Follow the parameter when the slider or code changed it."""
        if self._busy():
            return
        value = float(self.session.params[self.param])
        if value != self._value:
            self._value = value
            self._follow(self._where(value))
