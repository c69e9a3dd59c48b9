"""IK labs on the position-servo Panda: differential IK (mjctrl) and QP IK with mink."""

from __future__ import annotations

from dataclasses import fields, replace
from typing import Any

import mujoco
import numpy as np

from labkit import models
from labkit.labs.common import (
    ERROR_PLOT,
    PANDA_HIDDEN,
    TOOL,
    FromParams,
    ToolError,
    mocap_index,
    panda_legend,
    quantity_reader,
    side_push,
)
from labkit.labs.registry import register
from labkit.labs.spec import LabSpec, PlotSpec, SessionSpec, ViewSpec
from labkit.params import ParamSet, bool_param, choice_param, float_param
from labkit.robot import Arm
from labkit.sim import controller_policy


def _diffik_spec(nullspace: bool) -> LabSpec:
    from labkit.controllers import DiffIKParams, diffik

    model = models.load("panda_position_scene")
    arm, target = Arm(model, site=TOOL), mocap_index(model, "target")
    preset = DiffIKParams.mjctrl_nullspace() if nullspace else DiffIKParams()
    decls = [
        float_param("damping", 1e-4, 1e-8, 1.0, log=True, doc="lambda^2 of the damped inverse"),
        float_param("integration_dt", 0.1, 0.01, 1.0, log=True, unit="s", doc="twist = K e / dt"),
        float_param("gain", 0.95, 0.05, 1.0, doc="Kpos = Kori"),
        float_param("max_joint_speed", 0.785, 0.05, 3.0, unit="rad/s", doc="uniform rescale"),
    ]
    if nullspace:
        decls.append(float_param("null_scale", 1.0, 0.0, 5.0, doc="scale on mjctrl's Kn"))
    params = ParamSet(decls)
    kn = np.asarray(preset.nullspace_gain) if nullspace else None
    known = {f.name for f in fields(preset)}

    def make(v: dict[str, Any]) -> Any:
        kw: dict[str, Any] = dict(
            damping=v["damping"],
            integration_dt=v["integration_dt"],
            pos_gain=v["gain"],
            ori_gain=v["gain"],
            max_joint_speed=v["max_joint_speed"],
        )
        if nullspace:
            kw["nullspace_gain"] = tuple(v["null_scale"] * kn)
        return replace(preset, **{k: x for k, x in kw.items() if k in known})

    gains = FromParams(params, make)
    policy = controller_policy(
        arm, lambda d: diffik(arm, d, d.mocap_pos[target], d.mocap_quat[target], gains.get())
    )
    return LabSpec(
        SessionSpec(
            model,
            "panda_position_scene",
            params,
            policy=policy,
            control_dt=0.002,
            quantities=ToolError(arm, target),
            keyframe="home",
        ),
        ViewSpec(
            target="target",
            hidden_bodies=PANDA_HIDDEN,
            legend=panda_legend(),
            sites=[TOOL],
            push=side_push("link7"),
            plots=[ERROR_PLOT],
        ),
    )


@register("diffik", "differential IK (damped least squares) on position servos (S2.2, S2.10)")
def diffik_lab() -> LabSpec:
    """mjctrl's ``diffik.py`` idea on the position-servo Panda."""
    return _diffik_spec(nullspace=False)


@register("diffik-nullspace", "differential IK with a nullspace posture task (mjctrl, S2.2)")
def diffik_nullspace_lab() -> LabSpec:
    """mjctrl's ``diffik_nullspace.py`` on the position-servo Panda."""
    return _diffik_spec(nullspace=True)


class MinkPolicy:
    """mink's ``solve_ik`` once per control period; its displacement becomes servo targets.

    ``dt`` is the session's control period (the velocity limits hold over
    it); :func:`mink_ik_lab` sets it once the lab's periods are settled.
    """

    def __init__(self, arm: Arm, target: int, solver: FromParams, dt: float) -> None:
        self.arm, self.target, self.solver, self.dt = arm, target, solver, dt
        self.active_rows = 0

    def __call__(self, m: mujoco.MjModel, d: mujoco.MjData) -> np.ndarray:
        t = self.target
        res = self.solver.get().solve(d, d.mocap_pos[t], d.mocap_quat[t], self.dt)
        self.active_rows = len(res.active)
        return self.arm.ctrl_for(res.command, res.kind, d.ctrl)


@register("mink-ik", "QP IK with mink (joint and velocity limits) on position servos (S2.3, S2.12)")
def mink_ik_lab() -> LabSpec:
    """mink's ``solve_ik`` every 10 ms; its displacement becomes servo targets."""
    from labkit.controllers import FrameTask, MinkIK, PostureTask, installed_solvers

    model = models.load("panda_position_scene")
    arm, target = Arm(model, site=TOOL), mocap_index(model, "target")
    solvers = [s for s in installed_solvers() if s in ("daqp", "osqp", "quadprog", "proxqp")]
    params = ParamSet(
        [
            float_param("gain", 0.5, 0.05, 1.0, doc="fraction of the pose error removed per solve"),
            float_param("posture_cost", 1e-2, 1e-4, 1.0, log=True, doc="posture task weight"),
            float_param("velocity_limit", 1.5, 0.1, 3.0, unit="rad/s", doc="per-joint |qdot|"),
            bool_param("joint_limits", True, doc="ConfigurationLimit rows"),
            choice_param("solver", solvers[0] if solvers else "daqp", solvers or ["daqp"]),
        ]
    )
    solver = FromParams(
        params,
        lambda v: MinkIK(
            model,
            frame=FrameTask(site=TOOL, gain=v["gain"]),
            posture=PostureTask(cost=v["posture_cost"]),
            joint_limits=v["joint_limits"],
            velocity_limits=v["velocity_limit"],
            solver=v["solver"],
        ),
    )
    policy = MinkPolicy(arm, target, solver, dt=0.01)
    errors = ToolError(arm, target, active=0.0)

    def quantities(m: mujoco.MjModel, d: mujoco.MjData) -> dict[str, float]:
        errors.values["active"] = float(policy.active_rows)
        return errors(m, d)

    def settle_period(lab: Any) -> None:  # labs.open(..., control_dt=...) may change it
        policy.dt = lab.session.stepper.control_rate.period

    return LabSpec(
        SessionSpec(
            model,
            "panda_position_scene",
            params,
            policy=policy,
            control_dt=policy.dt,
            quantities=quantities,
            keyframe="home",
        ),
        ViewSpec(
            target="target",
            hidden_bodies=PANDA_HIDDEN,
            legend=panda_legend(),
            sites=[TOOL],
            push=side_push("hand"),
            plots=[ERROR_PLOT, PlotSpec("active limit rows", ["rows"], quantity_reader("active"))],
        ),
        on_open=settle_period,
    )
