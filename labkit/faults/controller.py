"""The lab's impedance controller: one parameter per stage of chain 1, and a fault's values."""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np
from numpy.typing import ArrayLike

from labkit.faults.catalogue import (
    DN,
    KN,
    LOW_RATE_DT,
    SITE,
    SPEED_LIMIT,
    STALE_STEPS,
    STIFF_SOLREF,
    TARGET,
    Scenario,
    euler_xyz,
)
from labkit.robot import Arm, orientation_error, site_pose


def rotation_error(quat: ArrayLike, target_quat: ArrayLike) -> np.ndarray:
    """The correct error stage: the rotation vector of ``q_d q^-1``."""
    return orientation_error(quat, target_quat)


def euler_difference(quat: ArrayLike, target_quat: ArrayLike) -> np.ndarray:
    """A difference of x-y-z Euler angles (wraps at +-pi; the ``euler_error`` fault)."""
    return euler_xyz(target_quat) - euler_xyz(quat)


#: A quarter turn about the world z axis (the ``wrong_frame`` fault's target frame).
QUARTER_TURN_Z = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])


class StageController:
    """The impedance controller with its stage parameters (see the module docstring).

    Every lab's controller has the same parameters; a fault changes their
    values, never which ones exist.
    """

    __slots__ = (
        "arm",
        "bias_gain",
        "clamp",
        "copies",
        "frame",
        "gains",
        "history",
        "jac_site",
        "latch",
        "latched",
        "orient",
        "raw_write",
        "scratch",
        "lag",
        "tool_site",
        "trace",
        "hand",
    )

    def __init__(self, model: mujoco.MjModel, arm: Arm, sc: Scenario, knobs: dict) -> None:
        self.arm = arm
        self.gains = (
            np.array([sc.kp] * 3 + [sc.kr] * 3),
            np.array([sc.dp] * 3 + [sc.dr] * 3),
        )
        self.frame = knobs["frame"]
        self.orient = knobs["orient"]
        self.jac_site = model.site(knobs["jac_site"]).id
        self.tool_site = model.site(SITE).id
        self.bias_gain = knobs["bias_gain"]
        self.raw_write = knobs["raw_write"]
        self.lag = knobs["lag"]
        self.latch = knobs["latch"]
        self.clamp = knobs["clamp"]
        self.copies = knobs["copies"]
        self.hand = model.body("hand").id
        self.scratch = mujoco.MjData(model)
        self.history: list[np.ndarray] = []
        self.latched: np.ndarray | None = None
        self.trace: dict[str, list] = {}
        self.reset()

    def __reduce__(self):
        raise TypeError("the fault lab's controller cannot be pickled")

    def reset(self) -> None:
        """Forget the state history, the latched force and the trace (a new episode)."""
        self.history = []
        self.latched = None
        self.trace = {
            k: [] for k in ("time", "tool_pos", "target_pos", "error", "jac", "tau", "tau_ff")
        }

    def _source(self, model: mujoco.MjModel, data: mujoco.MjData) -> mujoco.MjData:
        """The data the controller reads its state from (``lag`` steps old when lag > 0)."""
        if not self.lag:
            return data
        self.history.append(np.concatenate([data.qpos, data.qvel]))
        old = self.history[0]
        if len(self.history) > self.lag:
            self.history.pop(0)
        s = self.scratch
        s.qpos[:], s.qvel[:] = np.split(old, [model.nq])
        mujoco.mj_forward(model, s)
        return s

    def __call__(self, model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
        arm = self.arm
        # The disturbance module: whatever force it saw on the hand, it may keep.
        if self.latch:
            now = data.xfrc_applied[self.hand].copy()
            if now.any():
                self.latched = now
            elif self.latched is not None:
                data.xfrc_applied[self.hand] = self.latched
        src = self._source(model, data)
        pos, quat = site_pose(model, src, self.tool_site)
        jac = np.zeros((6, model.nv))
        mujoco.mj_jacSite(model, src, jac[:3], jac[3:], self.jac_site)
        jac = jac[:, arm.dof_adr]
        qdot = src.qvel[arm.dof_adr]
        mid = model.body_mocapid[model.body(TARGET).id]
        tp = self.frame @ data.mocap_pos[mid]
        tq = data.mocap_quat[mid].copy()
        e = np.concatenate([tp - pos, self.orient(quat, tq)])
        k, dmp = self.gains
        wrench = k * e - dmp * (jac @ qdot)
        # Posture in the nullspace of J (kinematic projector: N = I - J^T (J^+)^T).
        q = src.qpos[arm.qpos_adr]
        tau0 = KN * (arm.q_home - q) - DN * qdot
        null = np.eye(arm.n) - jac.T @ np.linalg.pinv(jac).T
        ff = self.bias_gain * arm.bias(src)  # the feedforward: the bias h(q, qdot)
        tau = jac.T @ wrench + null @ tau0 + ff
        tr = self.trace
        tr["time"].append(data.time)
        # The trace records what the controller saw: copies (or views, when not copies).
        xpos = src.site_xpos[self.tool_site]
        tr["tool_pos"].append(xpos.copy() if self.copies else xpos)
        tr["target_pos"].append(tp)
        tr["error"].append(e)
        tr["jac"].append(jac)
        tr["tau"].append(tau)
        tr["tau_ff"].append(ff)
        if self.clamp:  # a "safety" that writes the state behind the integrator's back
            v = data.qvel[arm.dof_adr]
            np.clip(v, -self.clamp, self.clamp, out=v)
            data.qvel[arm.dof_adr] = v
        if self.raw_write:  # the torque goes straight into ctrl, whatever the actuator
            return np.clip(tau, *model.actuator_ctrlrange.T)
        return arm.ctrl_for(tau, "torque", data.ctrl)


def stage_parameters(fault: str) -> dict[str, Any]:
    """The controller's stage parameters with ``fault`` built in."""
    k = {
        "frame": np.eye(3),
        "orient": rotation_error,
        "jac_site": SITE,
        "bias_gain": 1.0,
        "raw_write": False,
        "lag": 0,
        "latch": False,
        "clamp": 0.0,
        "copies": True,
        "control_dt": None,
        "solref": None,
        "model": "panda_scene",
    }
    change = {
        "wrong_frame": {"frame": QUARTER_TURN_Z},
        "euler_error": {"orient": euler_difference},
        "wrong_site": {"jac_site": "elbow_site"},
        "gravity_twice": {"bias_gain": 2.0},
        "torque_to_position": {"raw_write": True, "model": "panda_position_scene"},
        "stiff_contact": {"solref": STIFF_SOLREF},
        "stale_state": {"lag": STALE_STEPS},
        "low_rate": {"control_dt": LOW_RATE_DT},
        "push_not_cleared": {"latch": True},
        "unlogged_clamp": {"clamp": SPEED_LIMIT},
        "log_views": {"copies": False},
    }
    k.update(change.get(fault, {}))
    return k
