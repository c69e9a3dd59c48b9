"""Turn a controller into a session policy.

A controller returns a result with ``command`` and ``kind`` (joint torque,
position target or velocity); :meth:`labkit.robot.Arm.ctrl_for` maps that
onto ``data.ctrl`` through the actuator map. :func:`controller_policy` is
that glue, written once.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import mujoco
import numpy as np

from labkit.robot import Arm


def controller_policy(
    arm: Arm,
    control: Callable[[mujoco.MjData], Any],
    *,
    on_result: Callable[[Any], None] | None = None,
) -> Callable[[mujoco.MjModel, mujoco.MjData], np.ndarray]:
    """A ``policy(model, data) -> ctrl`` from one controller call.

    Parameters
    ----------
    arm
        The arm whose actuators take the command.
    control
        ``control(data) -> result`` with ``result.command`` and
        ``result.kind``, e.g. ``lambda d: opspace(arm, d, pos, quat, params)``.
    on_result
        Called with each result (to publish a torque norm, active rows ...).

    Examples
    --------
    >>> policy = controller_policy(arm, lambda d: joint_pd(arm, d, home, gains))
    >>> session = Session(model, policy=policy, control_dt=0.002)
    """

    def policy(m: mujoco.MjModel, d: mujoco.MjData) -> np.ndarray:
        res = control(d)
        if on_result is not None:
            on_result(res)
        return arm.ctrl_for(res.command, res.kind, d.ctrl)

    policy.controller = control  # type: ignore[attr-defined]  # what it runs, for tests
    return policy
