"""The ``quadruped-push`` lab: a standing quadruped, pushed sideways (chapter-end exercise 5).

The built-in quadruped (Unitree Go2 figures, ``quadruped_scene``) stands on
joint PD with gravity compensation through the feet, optionally with the
trunk height / attitude layer (:mod:`labkit.controllers.stance`). The Push
button (or P) pushes the trunk sideways (+y) with ``push_force`` for
``push_duration``; both are sliders, and the push is logged with its force
and duration like every push.

Per-step quantities (viewer plots and the log's ``q_<name>`` keys):
``height`` (m), ``tilt_deg``, ``roll_deg``, ``body_contact`` (1 while a robot
geom other than a foot touches the ground), ``feet_contact`` (feet on the
ground) and ``tau_max`` (largest joint torque, N m).
:func:`labkit.log.quadruped_metrics.push_recovery` judges a push from
these series.
"""

from __future__ import annotations

import math
from typing import Any

import mujoco
import numpy as np

from labkit import models
from labkit.controllers.stance import Legs, StanceParams, stance_control
from labkit.labs.common import law_params, quantity_reader
from labkit.labs.registry import register
from labkit.labs.spec import LabSpec, PlotSpec, SessionSpec, ViewSpec
from labkit.log.quadruped_metrics import roll_pitch, tilt
from labkit.params import float_param
from labkit.sim import controller_policy

MODEL = "quadruped_scene"
#: Trunk height the base layer holds: where the home keyframe settles on the floor.
STAND_HEIGHT = 0.285
#: The Push button's default: 100 N for 0.15 s (15 N s; the chapter's 0.15 s pulse),
#: a push the default controller recovers from (it falls from about 250 N).
PUSH_FORCE = 100.0
PUSH_DURATION = 0.15


class StanceReadout:
    """Per-step quantities of the standing quadruped (logged and plotted)."""

    def __init__(self, legs: Legs) -> None:
        self.legs = legs
        self.tau_max = 0.0

    def record(self, res: Any) -> None:
        """Keep the largest joint torque of the last control step."""
        self.tau_max = float(np.max(np.abs(res.command)))

    def __call__(self, m: mujoco.MjModel, d: mujoco.MjData) -> dict[str, float]:
        quat = d.xquat[self.legs.trunk_id][None]  # the metrics the log is judged with
        feet, body = self.legs.ground_contacts(d)
        return {
            "height": self.legs.height(d),
            "tilt_deg": math.degrees(float(tilt(quat)[0])),
            "roll_deg": math.degrees(float(roll_pitch(quat)[0, 0])),
            "body_contact": float(body),
            "feet_contact": float(feet),
            "tau_max": self.tau_max,
        }


@register(
    "quadruped-push",
    "a standing quadruped (Go2 figures): joint PD + gravity compensation through the feet, "
    "an optional height/attitude layer; push it sideways (chapter-end exercise 5)",
)
def quadruped_push_lab() -> LabSpec:
    """Joint PD + ``h_l - J_l^T f`` (+ base layer) on the quadruped; sideways pushes."""
    model = models.load(MODEL)
    legs = Legs(model)
    home = model.key("home").qpos[legs.arm.qpos_adr].copy()
    params, gains = law_params(
        StanceParams(kd=1.5, height=STAND_HEIGHT),
        ("kp", "kd", "bias_compensation", "base_layer"),
        float_param("push_force", PUSH_FORCE, 5.0, 600.0, unit="N", doc="sideways (+y)"),
        float_param("push_duration", PUSH_DURATION, 0.02, 0.5, unit="s", doc="push length"),
    )
    readout = StanceReadout(legs)
    policy = controller_policy(
        legs.arm, lambda d: stance_control(legs, d, home, gains.get()), on_result=readout.record
    )
    view = ViewSpec(
        target=None,
        push={
            "body": "trunk",
            "magnitude": PUSH_FORCE,
            "direction": (0.0, 1.0, 0.0),
            "duration": PUSH_DURATION,
        },
        gain_param="kp",
        plots=[
            PlotSpec("trunk height [m]", ["height"], quantity_reader("height")),
            PlotSpec("trunk tilt [deg]", ["tilt", "roll"], quantity_reader("tilt_deg", "roll_deg")),
            PlotSpec("contacts", ["feet", "body"], quantity_reader("feet_contact", "body_contact")),
        ],
    )

    def push_follows_sliders(name: str, value: Any) -> None:
        key = {"push_force": "magnitude", "push_duration": "duration"}.get(name)
        if key is not None:
            view.push[key] = float(value)  # the viewer's Push button reads this dict

    params.observe(push_follows_sliders)
    return LabSpec(
        SessionSpec(
            model,
            MODEL,
            params,
            policy=policy,
            control_dt=0.002,
            quantities=readout,
            keyframe="home",
        ),
        view,
    )
