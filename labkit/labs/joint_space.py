"""Joint-space lab: the library's joint PD (``pd.joint_pd``) on the torque Panda (S2.5-S2.6)."""

from __future__ import annotations

import math
from typing import Any

import mujoco
import numpy as np

from labkit import models
from labkit.labs.common import PANDA_HIDDEN, law_params, quantity_reader, side_push
from labkit.labs.registry import register
from labkit.labs.spec import LabSpec, PlotSpec, SessionSpec, ViewSpec
from labkit.params import ParamSet, float_param
from labkit.robot import Arm
from labkit.sim import controller_policy


class JointWave:
    """The slow layer's joint target (a wave on joints 1 and 4) and what the law did with it."""

    def __init__(self, home: np.ndarray, params: ParamSet) -> None:
        self.home, self.params = home, params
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

    def record(self, res: Any) -> None:
        """Keep the error and torque of the last :func:`~labkit.controllers.joint_pd` step."""
        e, tau = res.error, res.command
        self.values.update(
            err_j1=float(e[0]),
            err_j4=float(e[3]),
            tau_j1=float(tau[0]),
            tau_j4=float(tau[3]),
            err_norm=float(np.linalg.norm(e)),
        )

    def quantities(self, m: mujoco.MjModel, d: mujoco.MjData) -> dict[str, float]:
        """What the last control step computed (logged and plotted)."""
        return dict(self.values)


@register(
    "joint-pd", "joint PD with bias compensation, a slow joint-target wave, pushes (S2.5-S2.6)"
)
def joint_pd_lab() -> LabSpec:
    """:func:`labkit.controllers.joint_pd` on the torque Panda, every 2 ms.

    ``tau = K_p (q_d - q) - K_d qdot + h``, ``K_d = 2 ζ sqrt(K_p M_ii)``,
    clipped to the actuators' limits: the library's law, with its own
    parameter names (:class:`~labkit.controllers.PDParams`).
    """
    from labkit.controllers import PDParams, joint_pd

    model = models.load("panda_scene")
    arm = Arm(model, site="attachment_site")
    params, gains = law_params(
        PDParams(),
        ("kp", "damping_ratio", "bias_compensation"),
        float_param("amp", 0.3, 0.0, 0.8, unit="rad", doc="target wave on joints 1 and 4"),
        float_param("freq", 0.2, 0.05, 2.0, unit="Hz", doc="target wave frequency"),
    )
    wave = JointWave(arm.keyframe_q("home"), params)
    policy = controller_policy(
        arm, lambda d: joint_pd(arm, d, wave.q_des, gains.get()), on_result=wave.record
    )
    return LabSpec(
        SessionSpec(
            model,
            "panda_scene",
            params,
            policy=policy,
            control_dt=0.002,
            slow=wave.slow,
            slow_dt=0.01,
            quantities=wave.quantities,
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
