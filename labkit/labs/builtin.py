"""The course's labs, one builder each (registered on import).

Every builder returns a :class:`~labkit.labs.base.LabSpec`: a model, a pure
controller wrapped as the session's policy (it reads ``data`` and returns
``ctrl``; the session writes it), the parameters a student tunes, and what
the viewer shows. Quantities published to the viewer and the log are cheap
copies of what the controller already computed.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import mujoco
import numpy as np

from labkit import models
from labkit.labs.base import LabSpec, PlotSpec, register
from labkit.params import ParamSet, bool_param, choice_param, float_param
from labkit.robot import Arm

TOOL = "attachment_site"


def _mocap(model: mujoco.MjModel, body: str) -> int:
    return int(model.body_mocapid[model.body(body).id])


def _q_reader(*names: str) -> Callable[[Any], list[float] | None]:
    def read(snap: Any) -> list[float] | None:
        q = snap.quantities
        if not q or names[0] not in q:
            return None
        return [float(q[n]) for n in names]

    return read


class _Cached:
    """Rebuild a params object only when the lab's parameter values change."""

    def __init__(self, params: ParamSet, make: Callable[[dict[str, Any]], Any]) -> None:
        self.params, self.make = params, make
        self._key: tuple | None = None
        self._value: Any = None

    def get(self) -> Any:
        values = self.params.as_dict()
        key = tuple(sorted(values.items()))
        if key != self._key:
            self._value, self._key = self.make(values), key
        return self._value


# ----------------------------------------------------------------- joint PD


@register(
    "joint-pd", "joint PD with bias compensation, a slow joint-target wave, pushes (S2.5-S2.6)"
)
def joint_pd_lab() -> LabSpec:
    """Joint PD on the torque Panda: ``tau = Kp (q_d - q) - Kd qdot + h(q, qdot)``."""
    model = models.load("panda_scene")
    arm = Arm(model, site=TOOL)
    home = model.key("home").qpos[arm.qpos_adr].copy()
    params = ParamSet(
        [
            float_param("kp", 100.0, 1.0, 1000.0, log=True, unit="N m/rad", doc="joint stiffness"),
            float_param("zeta", 1.0, 0.0, 2.0, doc="Kd = zeta 2 sqrt(Kp) (I_eff = 1)"),
            bool_param("bias_comp", True, doc="add qfrc_bias (gravity + Coriolis)"),
            float_param("amp", 0.3, 0.0, 0.8, unit="rad", doc="target wave on joints 1 and 4"),
            float_param("freq", 0.2, 0.05, 2.0, unit="Hz", doc="target wave frequency"),
        ]
    )
    state = {"q_des": home.copy()}
    out = {"err_j1": 0.0, "err_j4": 0.0, "tau_j1": 0.0, "tau_j4": 0.0, "err_norm": 0.0}

    def slow(m: mujoco.MjModel, d: mujoco.MjData) -> None:
        # The slow layer (100 Hz) only moves the target (S2.5's multi-rate loop).
        w = params["amp"] * math.sin(2 * math.pi * params["freq"] * d.time)
        q_des = home.copy()
        q_des[0] += w
        q_des[3] += 0.5 * w
        state["q_des"] = q_des

    def policy(m: mujoco.MjModel, d: mujoco.MjData) -> np.ndarray:
        kp = float(params["kp"])
        kd = float(params["zeta"]) * 2.0 * math.sqrt(kp)
        e = state["q_des"] - arm.q(d)
        tau = kp * e - kd * arm.qdot(d)
        if params["bias_comp"]:
            tau = tau + arm.bias(d)
        out.update(
            err_j1=float(e[0]),
            err_j4=float(e[3]),
            tau_j1=float(tau[0]),
            tau_j4=float(tau[3]),
            err_norm=float(np.linalg.norm(e)),
        )
        return arm.ctrl_for(tau, "torque", d.ctrl)

    return LabSpec(
        model=model,
        model_name="panda_scene",
        params=params,
        policy=policy,
        control_dt=0.002,
        slow=slow,
        slow_dt=0.01,
        quantities=lambda m, d: dict(out),
        keyframe="home",
        target=None,
        push={"body": "link7", "magnitude": 40.0, "direction": (0.0, 1.0, 0.0), "duration": 0.1},
        gain_param="kp",
        plots=[
            PlotSpec("joint error [rad]", ["joint1", "joint4"], _q_reader("err_j1", "err_j4")),
            PlotSpec("torque [N m]", ["joint1", "joint4"], _q_reader("tau_j1", "tau_j4")),
        ],
    )


# ----------------------------------------------------------- task-space labs


def _pose_quantities(arm: Arm, mocap: int, out: dict[str, float]) -> Callable:
    """Position / orientation error of the tool against the mocap target, per step."""

    def quantities(m: mujoco.MjModel, d: mujoco.MjData) -> dict[str, float]:
        from labkit.robot import orientation_error, site_pose

        pos, quat = site_pose(m, d, arm.site_id)
        out["pos_err_mm"] = 1e3 * float(np.linalg.norm(d.mocap_pos[mocap] - pos))
        out["ori_err_deg"] = math.degrees(
            float(np.linalg.norm(orientation_error(quat, d.mocap_quat[mocap])))
        )
        return dict(out)

    return quantities


_ERR_PLOT = PlotSpec(
    "tracking error", ["pos [mm]", "ori [deg]"], _q_reader("pos_err_mm", "ori_err_deg")
)


@register("opspace", "operational-space control of the torque Panda to a draggable target (S2.11)")
def opspace_lab() -> LabSpec:
    """mjctrl's ``opspace.py`` on the Panda: ``tau = J^T Lambda a + N tau_0 + h``."""
    from labkit.controllers import OSCParams, opspace

    model = models.load("panda_scene")
    arm = Arm(model, site=TOOL)
    mocap = _mocap(model, "target")
    params = ParamSet(
        [
            float_param("pos_stiffness", 100.0, 5.0, 2000.0, log=True, unit="N/m"),
            float_param("ori_stiffness", 50.0, 2.0, 1000.0, log=True, unit="N m/rad"),
            float_param("damping_ratio", 1.0, 0.0, 2.0, doc="zeta; Kd = zeta 2 sqrt(Kp)"),
            float_param("null_scale", 1.0, 0.0, 5.0, doc="scale on mjctrl's posture stiffness"),
            choice_param("form", "bias", ["bias", "full"], doc="full adds mu + p and Jdot qdot"),
        ]
    )

    def make(v: dict[str, Any]) -> OSCParams:
        from labkit.controllers import MJCTRL_KP_NULL

        return OSCParams(
            pos_stiffness=v["pos_stiffness"],
            ori_stiffness=v["ori_stiffness"],
            damping_ratio=v["damping_ratio"],
            null_stiffness=tuple(v["null_scale"] * k for k in MJCTRL_KP_NULL),
            form=v["form"],
        )

    cached = _Cached(params, make)
    out = {"pos_err_mm": 0.0, "ori_err_deg": 0.0, "tau_norm": 0.0}

    def policy(m: mujoco.MjModel, d: mujoco.MjData) -> np.ndarray:
        res = opspace(arm, d, d.mocap_pos[mocap], d.mocap_quat[mocap], cached.get())
        out["tau_norm"] = float(np.linalg.norm(res.command))
        return arm.ctrl_for(res.command, res.kind, d.ctrl)

    return LabSpec(
        model=model,
        model_name="panda_scene",
        params=params,
        policy=policy,
        control_dt=0.002,
        quantities=_pose_quantities(arm, mocap, out),
        keyframe="home",
        target="target",
        sites=[TOOL],
        push={"body": "link7", "magnitude": 40.0, "direction": (0.0, 1.0, 0.0), "duration": 0.1},
        gain_param="pos_stiffness",
        plots=[_ERR_PLOT, PlotSpec("torque norm [N m]", ["|tau|"], _q_reader("tau_norm"))],
    )


def _diffik_spec(nullspace: bool) -> LabSpec:
    from labkit.controllers import DiffIKParams, diffik

    model = models.load("panda_position_scene")
    arm = Arm(model, site=TOOL)
    mocap = _mocap(model, "target")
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

    def make(v: dict[str, Any]) -> DiffIKParams:
        kw: dict[str, Any] = dict(
            damping=v["damping"],
            integration_dt=v["integration_dt"],
            pos_gain=v["gain"],
            ori_gain=v["gain"],
            max_joint_speed=v["max_joint_speed"],
        )
        if nullspace:
            kw["nullspace_gain"] = tuple(v["null_scale"] * kn)
        return _replace(preset, **kw)

    cached = _Cached(params, make)
    out = {"pos_err_mm": 0.0, "ori_err_deg": 0.0}

    def policy(m: mujoco.MjModel, d: mujoco.MjData) -> np.ndarray:
        res = diffik(arm, d, d.mocap_pos[mocap], d.mocap_quat[mocap], cached.get())
        return arm.ctrl_for(res.command, res.kind, d.ctrl)

    return LabSpec(
        model=model,
        model_name="panda_position_scene",
        params=params,
        policy=policy,
        control_dt=0.002,
        quantities=_pose_quantities(arm, mocap, out),
        keyframe="home",
        target="target",
        sites=[TOOL],
        push={"body": "link7", "magnitude": 40.0, "direction": (0.0, 1.0, 0.0), "duration": 0.1},
        plots=[_ERR_PLOT],
    )


def _replace(obj: Any, **kw: Any) -> Any:
    from dataclasses import fields, replace

    names = {f.name for f in fields(obj)}
    return replace(obj, **{k: v for k, v in kw.items() if k in names})


@register("diffik", "differential IK (damped least squares) on position servos (S2.2, S2.10)")
def diffik_lab() -> LabSpec:
    """mjctrl's ``diffik.py`` idea on the position-servo Panda."""
    return _diffik_spec(nullspace=False)


@register("diffik-nullspace", "differential IK with a nullspace posture task (mjctrl, S2.2)")
def diffik_nullspace_lab() -> LabSpec:
    """mjctrl's ``diffik_nullspace.py`` on the position-servo Panda."""
    return _diffik_spec(nullspace=True)
