"""Task-space torque labs on the Panda: operational-space control and Cartesian impedance."""

from __future__ import annotations

import math
from typing import Any

import mujoco
import numpy as np

from labkit import models
from labkit.labs.common import (
    ERROR_PLOT,
    PANDA_HIDDEN,
    TOOL,
    ToolError,
    law_params,
    panda_legend,
    quantity_reader,
    side_push,
)
from labkit.labs.registry import register
from labkit.labs.spec import LabSpec, PlotSpec, SessionSpec, ViewSpec
from labkit.params import float_param
from labkit.robot import Arm, mocap_id
from labkit.sim import controller_policy


@register("opspace", "operational-space control of the torque Panda to a draggable target (S2.11)")
def opspace_lab() -> LabSpec:
    """mjctrl's ``opspace.py`` on the Panda: ``tau = J^T Lambda a + N tau_0 + h``."""
    from labkit.controllers import OSCParams, opspace

    model = models.load("panda_scene")
    arm, target = Arm(model, site=TOOL), mocap_id(model, "target")
    # One posture stiffness for every joint (mjctrl's vector is 75, 75, 50, 50, 40, 25, 25).
    params, gains = law_params(
        OSCParams(null_stiffness=50.0),
        ("pos_stiffness", "ori_stiffness", "damping_ratio", "null_stiffness", "form"),
    )
    errors = ToolError(arm, target, tau_norm=0.0)

    def publish(res: Any) -> None:
        errors.values["tau_norm"] = math.sqrt(float(res.command @ res.command))

    policy = controller_policy(
        arm,
        lambda d: opspace(arm, d, d.mocap_pos[target], d.mocap_quat[target], gains.get()),
        on_result=publish,
    )
    return LabSpec(
        SessionSpec(
            model,
            "panda_scene",
            params,
            policy=policy,
            control_dt=0.002,
            quantities=errors,
            keyframe="home",
        ),
        ViewSpec(
            target="target",
            hidden_bodies=PANDA_HIDDEN,
            legend=panda_legend(),
            sites=[TOOL],
            push=side_push("link7"),
            gain_param="pos_stiffness",
            plots=[
                ERROR_PLOT,
                PlotSpec("torque norm [N m]", ["|tau|"], quantity_reader("tau_norm")),
            ],
        ),
    )


@register(
    "impedance-push",
    "Cartesian impedance (torque Panda): push it, watch it recover; the target starts "
    "(and resets) at the tool, so it holds still until you drag or push (S2.6)",
)
def impedance_push_lab() -> LabSpec:
    """``tau = J^T (K e - D J qdot) + h``: a spring-damper at the tool, pushed from outside.

    The mocap target is put at the tool's pose at the start and after every
    reset (:attr:`SessionSpec.on_reset`): the scene's default target sits
    about 90 mm from the home tool pose, which made the lab open with a
    transient that hid the push response. Drag the target for a step response.
    """
    from labkit.controllers import ImpedanceParams, cartesian_impedance

    model = models.load("panda_scene")
    arm, target = Arm(model, site=TOOL), mocap_id(model, "target")
    params, gains = law_params(
        ImpedanceParams(),
        ("pos_stiffness", "ori_stiffness", "damping_ratio", "bias_compensation"),
        float_param("push_force", 40.0, 5.0, 200.0, unit="N", doc="force of the Push button"),
    )
    errors = ToolError(arm, target, force_N=0.0)

    def publish(res: Any) -> None:
        errors.values["force_N"] = float(np.linalg.norm(res.force[:3]))

    policy = controller_policy(
        arm,
        lambda d: cartesian_impedance(
            arm, d, d.mocap_pos[target], d.mocap_quat[target], gains.get()
        ),
        on_result=publish,
    )
    tool_quat = np.empty(4)

    def target_at_tool(m: mujoco.MjModel, d: mujoco.MjData) -> None:
        # Runs after mj_forward of the reset state (the session's on_reset hook).
        mujoco.mju_mat2Quat(tool_quat, d.site_xmat[arm.site_id])
        d.mocap_pos[target] = d.site_xpos[arm.site_id]
        d.mocap_quat[target] = tool_quat
        mujoco.mj_forward(m, d)

    view = ViewSpec(
        target="target",
        hidden_bodies=PANDA_HIDDEN,
        legend=panda_legend(),
        sites=[TOOL],
        push=side_push("hand", duration=0.15),
        gain_param="pos_stiffness",
        plots=[ERROR_PLOT, PlotSpec("task force [N]", ["|F|"], quantity_reader("force_N"))],
    )

    def push_follows_slider(name: str, value: Any) -> None:
        if name == "push_force" and view.push is not None:
            view.push["magnitude"] = float(value)

    params.observe(push_follows_slider)
    return LabSpec(
        SessionSpec(
            model,
            "panda_scene",
            params,
            policy=policy,
            control_dt=0.002,
            quantities=errors,
            keyframe="home",
            on_reset=target_at_tool,
        ),
        view,
    )
