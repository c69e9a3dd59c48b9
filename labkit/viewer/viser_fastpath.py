"""Batched-pose updates for viser: the private one-message path and the public fallback.

viser's public setters (``handle.batched_positions = ...``, then
``handle.batched_wxyzs = ...``) send two scene messages per handle. Its
internal ``SceneNodeUpdateMessage`` carries both in one, halving the
messages per frame. That import is private API, so it lives here alone:
when it is missing or viser's internals change, :func:`send_poses` returns
``False`` and callers use :func:`set_poses` (tests/test_viewer_scene.py
runs both paths and checks they deliver the same poses).
"""

from __future__ import annotations

from typing import Any

import numpy as np

try:
    from viser._messages import SceneNodeUpdateMessage
except Exception:  # noqa: BLE001 - any failure means: use the public setters
    SceneNodeUpdateMessage = None

#: Whether this viser offers the one-message path.
AVAILABLE = SceneNodeUpdateMessage is not None


def send_poses(handle: Any, pos: np.ndarray, quat: np.ndarray) -> bool:
    """Send a batched handle's positions and orientations in one message.

    Returns ``False`` (nothing sent) when this viser has no such path.
    """
    if SceneNodeUpdateMessage is None:
        return False
    try:
        impl = handle._impl
        if impl.removed:
            return True
        # Keep the server-side props (what late-joining clients and the scene
        # serializer replay) in step, then send ONE message.
        impl.props.batched_positions = pos
        impl.props.batched_wxyzs = quat
        impl.api._queue_scene_message(
            SceneNodeUpdateMessage(impl.name, {"batched_positions": pos, "batched_wxyzs": quat})
        )
        return True
    except (AttributeError, TypeError):
        return False


def set_poses(handle: Any, pos: np.ndarray, quat: np.ndarray) -> None:
    """The public way: two setters, two messages."""
    handle.batched_positions = pos
    handle.batched_wxyzs = quat
