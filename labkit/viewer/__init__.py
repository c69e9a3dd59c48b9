"""The viser viewer: scene bridge, overlays, GUI panels, live plots, embedding.

API summary
-----------
``SceneBridge(server, model, root="/mujoco", groups_visible=...)``
    Mirrors any ``MjModel`` in a viser scene (every geom type, materials,
    geom-group visibility). ``bridge.update(xpos, xquat, mocap_pos=None,
    mocap_quat=None)`` moves every body in one atomic batched update (one
    message per moving shape; unchanged shapes send nothing).
    ``bridge.set_group_visible(group, visible)``, ``bridge.n_handles``.
"""

from labkit.viewer.scene import SceneBridge

__all__ = ["SceneBridge"]
