"""IK labs on the position-servo Panda: differential IK (mjctrl) and QP IK with mink."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

from labkit import models
from labkit.controllers.qp_solver import active_rows
from labkit.errors import InfeasibleError
from labkit.labs.common import (
    ERROR_PLOT,
    PANDA_HIDDEN,
    TOOL,
    FromParams,
    ToolError,
    law_params,
    panda_legend,
    quantity_reader,
    side_push,
)
from labkit.labs.registry import register
from labkit.labs.spec import LabSpec, PlotSpec, SessionSpec, ViewSpec
from labkit.params import ParamSet, bool_param, choice_param, float_param
from labkit.robot import Arm, Command, mocap_id
from labkit.sim import controller_policy

#: The diffik lab's sliders: :class:`~labkit.controllers.DiffIKParams` fields, by their own names.
DIFFIK_SLIDERS = ("damping", "integration_dt", "pos_gain", "ori_gain", "max_joint_speed")


def _diffik_spec(nullspace: bool) -> LabSpec:
    from labkit.controllers import DiffIKParams, diffik

    model = models.load("panda_position_scene")
    arm, target = Arm(model, site=TOOL), mocap_id(model, "target")
    if nullspace:  # one K_n for every joint (mjctrl: 10 on joints 1-4, 5 on the wrist)
        params, gains = law_params(
            DiffIKParams(nullspace_gain=10.0), (*DIFFIK_SLIDERS, "nullspace_gain")
        )
    else:
        params, gains = law_params(DiffIKParams(), DIFFIK_SLIDERS)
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
    """``mink.solve_ik`` once per control period; its displacement becomes servo targets.

    The mink objects (``Configuration``, tasks, limits, solver name) come from
    the lab's sliders through ``problem``; this policy only copies the state
    and the target in, as the chapter's loop does. ``dt`` is the session's
    control period (the velocity limits hold over it); :func:`mink_ik_lab`
    sets it once the lab's periods are settled.
    """

    def __init__(self, arm: Arm, target: int, problem: FromParams, dt: float) -> None:
        self.arm, self.target, self.problem, self.dt = arm, target, problem, dt
        self.active_rows = 0
        #: The library glue (tests check every lab's policy goes through it).
        self.controller = controller_policy(arm, self._solve, on_result=self._record)

    def _solve(self, d: mujoco.MjData) -> _MinkStep:
        import mink

        cfg, tasks, limits, solver = self.problem.get()
        cfg.update(d.qpos)
        t = self.target
        tasks[0].set_target(mink.SE3(np.concatenate([d.mocap_quat[t], d.mocap_pos[t]])))
        try:
            v = mink.solve_ik(cfg, tasks, self.dt, solver, limits=limits)
        except mink.NoSolutionFound as exc:
            raise InfeasibleError(
                f"mink found no QP IK solution ({exc}): raise the velocity limit"
            ) from exc
        dq = v * self.dt
        active = sum(
            len(active_rows(con.G, con.h, dq))
            for con in (lim.compute_qp_inequalities(cfg, self.dt) for lim in limits)
            if not con.inactive
        )
        q = d.qpos[self.arm.qpos_adr] + dq[self.arm.dof_adr]
        return _MinkStep(q, Command.POSITION, active)

    def _record(self, step: _MinkStep) -> None:
        self.active_rows = step.active

    def __call__(self, m: mujoco.MjModel, d: mujoco.MjData) -> np.ndarray:
        return self.controller(m, d)


@dataclass(frozen=True)
class _MinkStep:
    """One mink step as :func:`~labkit.sim.controller_policy` reads a controller's result."""

    command: np.ndarray  #: the servo targets q + dq
    kind: Command
    active: int  #: limit rows active at the step (the lab's plot)


def _mink_problem(model: mujoco.MjModel, arm: Arm, v: dict[str, Any]) -> tuple:
    """The chapter's mink set-up from the sliders: tool frame, posture, limits, solver."""
    import mink

    frame = mink.FrameTask(TOOL, "site", position_cost=1.0, orientation_cost=1.0, gain=v["gain"])
    posture = mink.PostureTask(model, cost=v["posture_cost"])
    posture.set_target(model.key("home").qpos)
    speeds = {name: v["velocity_limit"] for name in arm.joint_names}
    limits = [mink.VelocityLimit(model, speeds)]
    if v["joint_limits"]:
        limits.insert(0, mink.ConfigurationLimit(model))
    return mink.Configuration(model), [frame, posture], limits, v["solver"]


@register("mink-ik", "QP IK with mink (joint and velocity limits) on position servos (S2.3, S2.12)")
def mink_ik_lab() -> LabSpec:
    """mink's ``solve_ik`` every 10 ms; its displacement becomes servo targets."""
    from labkit.controllers import installed_solvers

    model = models.load("panda_position_scene")
    arm, target = Arm(model, site=TOOL), mocap_id(model, "target")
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
    problem = FromParams(params, lambda v: _mink_problem(model, arm, v))
    policy = MinkPolicy(arm, target, problem, dt=0.01)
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
