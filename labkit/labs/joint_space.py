"""Joint-space lab: joint PD with bias compensation on the torque Panda (S2.5-S2.6)."""

from __future__ import annotations

import math

import mujoco
import numpy as np

from labkit import models
from labkit.labs.common import PANDA_HIDDEN, quantity_reader, side_push
from labkit.labs.registry import register
from labkit.labs.spec import LabSpec, PlotSpec, SessionSpec, ViewSpec
from labkit.params import ParamSet, bool_param, float_param
from labkit.robot import Arm


class JointPD:
    """``tau = Kp (q_d - q) - Kd qdot + h(q, qdot)`` tracking a slow joint-target wave."""

    def __init__(self, arm: Arm, home: np.ndarray, params: ParamSet) -> None:
        self.arm, self.home, self.params = arm, home, params
        self.q_des = home.copy()
        self.values = {"err_j1": 0.0, "err_j4": 0.0, "tau_j1": 0.0, "tau_j4": 0.0, "err_norm": 0.0}

    def slow(self, m: mujoco.MjModel, d: mujoco.MjData) -> None:
        """The slow layer (100 Hz) only moves the target (S2.5's multi-rate loop)."""
        p = self.params
        w = p["amp"] * math.sin(2 * math.pi * p["freq"] * d.time)
        q_des = self.home.copy()
        q_des[0] += w
        q_des[3] += 0.5 * w
        self.q_des = q_des

    def policy(self, m: mujoco.MjModel, d: mujoco.MjData) -> np.ndarray:
        """The control law, every 2 ms."""
        arm, p = self.arm, self.params
        kp = float(p["kp"])
        kd = float(p["zeta"]) * 2.0 * math.sqrt(kp)
        e = self.q_des - arm.q(d)
        tau = kp * e - kd * arm.qdot(d)
        if p["bias_comp"]:
            tau = tau + arm.bias(d)
        self.values.update(
            err_j1=float(e[0]),
            err_j4=float(e[3]),
            tau_j1=float(tau[0]),
            tau_j4=float(tau[3]),
            err_norm=float(np.linalg.norm(e)),
        )
        return arm.ctrl_for(tau, "torque", d.ctrl)

    def quantities(self, m: mujoco.MjModel, d: mujoco.MjData) -> dict[str, float]:
        """What the last control step computed (logged and plotted)."""
        return dict(self.values)


@register(
    "joint-pd", "joint PD with bias compensation, a slow joint-target wave, pushes (S2.5-S2.6)"
)
def joint_pd_lab() -> LabSpec:
    """Joint PD on the torque Panda: ``tau = Kp (q_d - q) - Kd qdot + h(q, qdot)``."""
    model = models.load("panda_scene")
    arm = Arm(model, site="attachment_site")
    params = ParamSet(
        [
            float_param("kp", 100.0, 1.0, 1000.0, log=True, unit="N m/rad", doc="joint stiffness"),
            float_param("zeta", 1.0, 0.0, 2.0, doc="Kd = zeta 2 sqrt(Kp) (I_eff = 1)"),
            bool_param("bias_comp", True, doc="add qfrc_bias (gravity + Coriolis)"),
            float_param("amp", 0.3, 0.0, 0.8, unit="rad", doc="target wave on joints 1 and 4"),
            float_param("freq", 0.2, 0.05, 2.0, unit="Hz", doc="target wave frequency"),
        ]
    )
    law = JointPD(arm, arm.keyframe_q("home"), params)
    return LabSpec(
        SessionSpec(
            model,
            "panda_scene",
            params,
            policy=law.policy,
            control_dt=0.002,
            slow=law.slow,
            slow_dt=0.01,
            quantities=law.quantities,
            keyframe="home",
        ),
        ViewSpec(
            target=None,
            # Joint targets only: the scene's task-space target and obstacle are not used.
            hidden_bodies=("target", *PANDA_HIDDEN),
            push=side_push("link7"),
            gain_param="kp",
            plots=[
                PlotSpec(
                    "joint error [rad]", ["joint1", "joint4"], quantity_reader("err_j1", "err_j4")
                ),
                PlotSpec("torque [N m]", ["joint1", "joint4"], quantity_reader("tau_j1", "tau_j4")),
            ],
        ),
    )
