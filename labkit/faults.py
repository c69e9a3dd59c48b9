"""Fault-injection lab for the four causal chains (notebook S2.13).

A correct Cartesian impedance controller drives the torque Panda through one
scripted episode: hold, a target step, a sideways push, recovery. One *fault*
is switched on, hidden, at one stage of a causal chain; the student finds it
by walking the chain with the plots, the log and the viewer, then checks the
diagnosis with :meth:`FaultLab.check`.

API summary
-----------
``names() -> list[str]``; ``FAULTS`` (name -> :class:`Fault`: chain, stage,
symptom).
``lab = FaultLab(fault=None, seed=0)``: ``fault`` is a name, ``None`` picks
one at random with ``seed``, ``"none"`` runs the correct controller.
``result = lab.run(duration=None)`` -> :class:`Result` (``log`` the
:class:`labkit.log.EpisodeLog`, ``trace`` what the controller saw per
control step, ``metrics``); ``lab.session`` (the
:class:`labkit.sim.Session`, for the viewer); ``lab.check(name) -> bool``.

The controller (one function per stage of chain 1, so that a fault replaces
exactly one)::

    target    p_d, q_d   = mocap pose of body ``target`` (world frame)
    error     e          = [p_d - p, log(q_d q^-1)]           (6,)
    Jacobian  J          = world-aligned site Jacobian of ``attachment_site``
    force     F          = K e - D J qdot;  tau = J^T F + N tau_0 + h(q, qdot)
    write     data.ctrl  = Arm.ctrl_for(tau, "torque")  (checks actuator kinds)

The fault is kept as closures and a salted hash, so printing the lab's
attributes does not give it away (reading the source does, as it should).
"""

from __future__ import annotations

import hashlib
import secrets
from dataclasses import dataclass, field
from typing import Any

import mujoco
import numpy as np

from labkit.errors import InvalidInputError, UnknownNameError
from labkit.robot import Arm, orientation_error, site_pose
from labkit.sim import Session

SITE = "attachment_site"
TARGET = "target"
STEP = np.array([0.0, 0.12, -0.10])  # target step (m), world frame
PUSH = np.array([0.0, -40.0, 0.0])  # sideways push on the hand (N)
T_STEP, T_PUSH, PUSH_S = 0.2, 1.0, 0.1  # when the target steps, when and how long the push
DURATION = 2.0  # seconds of sim per episode (about 1 s of wall time)
KP, KR = 600.0, 60.0  # translational (N/m) and rotational (N m/rad) stiffness
DP, DR = 60.0, 4.0  # damping (N s/m, N m s/rad)
KN, DN = 10.0, 1.0  # posture stiffness and damping in the nullspace
LOW_RATE_DT = 0.05  # the control period of fault "low_rate" (20 Hz)


@dataclass(frozen=True)
class Fault:
    """One injectable fault: where it sits and what it looks like."""

    name: str
    chain: int  # 1 target -> force, 2 rate -> stability, 3 disturbance, 4 log -> evidence
    stage: str
    symptom: str


FAULTS: dict[str, Fault] = {
    f.name: f
    for f in (
        Fault(
            "wrong_frame",
            1,
            "target input",
            "the controller's own error goes to zero while the tool settles far from the "
            "target (the target was read in a frame turned 90 degrees about the base's z axis)",
        ),
        Fault(
            "euler_error",
            1,
            "error",
            "orientation error taken as a difference of Euler angles: near roll = +-pi it "
            "jumps by 2 pi, the wrist torque saturates and the tool twists the long way",
        ),
        Fault(
            "wrong_site",
            1,
            "Jacobian",
            "the Jacobian of the elbow site maps the tool's error onto the wrong joints: "
            "the tool does not converge",
        ),
        Fault(
            "torque_to_position",
            1,
            "actuator write",
            "torques written into position servos are read as joint angles: ctrl flips "
            "between two extremes every step and every servo's force sits at its limit",
        ),
        Fault(
            "stale_state",
            2,
            "derived quantities",
            "the controller reads the pose, Jacobian and velocity of one step earlier: in "
            "the trace its tool position equals the previous step's true position",
        ),
        Fault(
            "low_rate",
            2,
            "control rate",
            "the same gains at 20 Hz instead of 500 Hz: the zero-order hold adds phase lag, "
            "the step overshoots and the arm oscillates",
        ),
        Fault(
            "push_not_cleared",
            3,
            "disturbance",
            "the push is never cleared: xfrc_applied stays non-zero after the push window "
            "and the tool rests displaced by F / K",
        ),
        Fault(
            "log_views",
            4,
            "log",
            "the trace stores views of MjData, not copies: every row equals the last state",
        ),
    )
}


def names() -> list[str]:
    """Every fault name, in the order of the chains."""
    return list(FAULTS)


def _digest(salt: bytes, name: str) -> str:
    return hashlib.sha256(salt + name.encode()).hexdigest()


@dataclass
class Result:
    """One episode: the session's log, the controller's own trace, a few metrics."""

    log: Any
    trace: dict[str, np.ndarray]
    metrics: dict[str, float] = field(default_factory=dict)


def euler_xyz(quat: np.ndarray) -> np.ndarray:
    """Roll, pitch, yaw (x-y-z, radians) of a unit quaternion (w, x, y, z)."""
    w, x, y, z = quat
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return np.array([roll, pitch, yaw])


class FaultLab:
    """The correct controller with at most one hidden fault (see the module docstring).

    Parameters
    ----------
    fault
        A name from :func:`names`, ``"none"`` for the correct controller, or
        ``None`` to draw one at random with ``seed``.
    seed
        Seeds the random draw (and the session).

    Raises
    ------
    UnknownNameError
        ``fault`` is not a fault name.
    """

    def __init__(self, fault: str | None = None, seed: int = 0) -> None:
        if fault is None:
            fault = names()[int(np.random.default_rng(seed).integers(len(FAULTS)))]
        if fault != "none" and fault not in FAULTS:
            raise UnknownNameError(
                f"no fault named {fault!r}; choose one of: {', '.join(names())}, or 'none'"
            )
        self._salt = secrets.token_bytes(16)
        self._hash = _digest(self._salt, fault)
        model_name = "panda_position_scene" if fault == "torque_to_position" else "panda_scene"
        self.model = self._model(model_name)
        self.arm = Arm(self.model, site=SITE)
        self.trace: dict[str, list] = {}
        policy, push_s, control_dt = self._build(fault)
        self._push_s = push_s
        self.session = Session(
            self.model,
            policy=policy,
            control_dt=control_dt,
            slow=self._move_target,
            slow_dt=0.01,
            log=True,
            lab="faults",
            model_name=model_name,
            seed=seed,
            on_reset=self._target_home,
        )
        self.home_pos, self.home_quat = self._home_pose()

    # ------------------------------------------------------------------
    # the scenario
    @staticmethod
    def _model(name: str) -> mujoco.MjModel:
        from labkit.models import load

        return load(name)

    def _home_pose(self) -> tuple[np.ndarray, np.ndarray]:
        d = mujoco.MjData(self.model)
        mujoco.mj_resetDataKeyframe(self.model, d, self.model.key("home").id)
        mujoco.mj_forward(self.model, d)
        return site_pose(self.model, d, SITE)

    def _target_home(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        mid = model.body_mocapid[model.body(TARGET).id]
        data.mocap_pos[mid] = self.home_pos
        data.mocap_quat[mid] = self.home_quat

    def _move_target(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        if data.time >= T_STEP:  # the step target (chain 3's first disturbance)
            data.mocap_pos[model.body_mocapid[model.body(TARGET).id]] = self.home_pos + STEP

    def run(self, duration: float | None = None) -> Result:
        """Run one episode from the home keyframe and return its evidence.

        Parameters
        ----------
        duration
            Seconds of sim time (default :data:`DURATION`; at least
            ``T_PUSH + PUSH_S + 0.2`` so the push and its aftermath are in it).
        """
        duration = DURATION if duration is None else float(duration)
        if not np.isfinite(duration) or duration < T_PUSH + PUSH_S + 0.2:
            raise InvalidInputError(
                f"duration must be at least {T_PUSH + PUSH_S + 0.2} s so the episode holds "
                f"the push and its aftermath, got {duration}"
            )
        s = self.session
        self.trace = {k: [] for k in ("time", "tool_pos", "target_pos", "error")}
        s.reset("home")
        s.run_for(T_PUSH)
        s.push("hand", PUSH, duration=self._push_s)
        s.run_for(duration - T_PUSH)
        log = s.episode()
        trace = {k: np.array(v) for k, v in self.trace.items()}
        return Result(log, trace, self.metrics(log))

    def tool_poses(self, log: Any) -> tuple[np.ndarray, np.ndarray]:
        """The tool's true world position ``(T, 3)`` and quaternion ``(T, 4)`` per log row.

        Recomputed from the logged ``qpos`` (forward kinematics), independent
        of anything the controller computed.
        """
        model, d = self.model, mujoco.MjData(self.model)
        sid = model.site(SITE).id
        pos = np.empty((log.T, 3))
        quat = np.empty((log.T, 4))
        for i in range(log.T):
            d.qpos[:] = log.qpos[i]
            mujoco.mj_kinematics(model, d)
            pos[i], quat[i] = site_pose(model, d, sid)
        return pos, quat

    def metrics(self, log: Any) -> dict[str, float]:
        """The numbers the notebook reads: errors, saturation, leftover force."""
        model = self.model
        mid = model.body_mocapid[model.body(TARGET).id]
        t = log.time
        pos, quat = self.tool_poses(log)
        err = np.linalg.norm(log.mocap_pos[:, mid] - pos, axis=1)
        goal_quat = log.mocap_quat[:, mid]
        ang = np.array(
            [np.linalg.norm(orientation_error(q, g)) for q, g in zip(quat, goal_quat, strict=True)]
        )
        lo, hi = model.actuator_ctrlrange[:, 0], model.actuator_ctrlrange[:, 1]
        ctrl = log.ctrl
        sat = (ctrl <= lo + 1e-9) | (ctrl >= hi - 1e-9)
        end = t >= t[-1] - 0.3
        before_push = (t > T_PUSH - 0.3) & (t < T_PUSH)
        after_push = t > T_PUSH + PUSH_S + 0.5
        xfrc = log.xfrc_applied  # (T, nbody, 6), dense
        return {
            "error_before_push": float(err[before_push].mean()),
            "final_error": float(err[end].mean()),
            "peak_error": float(err.max()),
            "final_angle_error": float(ang[end].mean()),
            "peak_angle_error": float(ang.max()),
            "saturation": float(sat.mean()),
            "speed_end": float(np.abs(log.qvel[end]).mean()),
            "force_after_push": float(np.abs(xfrc[after_push]).max()) if after_push.any() else 0.0,
        }

    def plot(self, result: Result, title: str = "") -> Any:
        """Four panels of evidence, one per question the chains ask; returns the figure.

        Errors (true, from the log, and the controller's own), controls as a
        fraction of their range, the applied push force, and the tool
        position the controller recorded against the true one.
        """
        import matplotlib.pyplot as plt

        from labkit.i18n.fonts import tl, use_cjk_font

        use_cjk_font()  # Chinese labels need a font with the glyphs (else tl() keeps English)
        log, trace = result.log, result.trace
        t = log.time
        pos, _ = self.tool_poses(log)
        mid = self.model.body_mocapid[self.model.body(TARGET).id]
        fig, ax = plt.subplots(2, 2, figsize=(12, 6), sharex=True)
        ax[0, 0].plot(
            t, 1e3 * np.linalg.norm(log.mocap_pos[:, mid] - pos, axis=1), label=tl("true")
        )
        if len(trace["time"]):
            own = 1e3 * np.linalg.norm(trace["error"][:, :3], axis=1)
            ax[0, 0].plot(trace["time"], own, "--", label=tl("controller's own"))
        ax[0, 0].set(ylabel=tl("position error [mm]"), title=tl("chain 1: target -> error"))
        ax[0, 0].legend(fontsize=8)
        lo, hi = self.model.actuator_ctrlrange.T
        ax[0, 1].plot(t, (log.ctrl - lo) / (hi - lo) * 2 - 1, lw=0.8)
        ax[0, 1].set(
            ylabel=tl("ctrl / range (+-1: saturated)"), title=tl("chain 1-2: what reached ctrl")
        )
        force = np.linalg.norm(log.xfrc_applied[:, self.model.body("hand").id, :3], axis=1)
        ax[1, 0].plot(t, force)
        ax[1, 0].axvspan(T_PUSH, T_PUSH + PUSH_S, color="0.9", label=tl("push window"))
        ax[1, 0].set(
            xlabel=tl("time [s]"), ylabel=tl("|xfrc_applied| on hand [N]"), title=tl("chain 3")
        )
        ax[1, 0].legend(fontsize=8)
        ax[1, 1].plot(t, pos, lw=2, alpha=0.4)
        if len(trace["time"]):
            ax[1, 1].plot(trace["time"], trace["tool_pos"], "k:", lw=1)
        ax[1, 1].set(
            xlabel=tl("time [s]"),
            ylabel=tl("tool x, y, z [m]"),
            title=tl("chain 4: true (thick) vs recorded (dotted)"),
        )
        if title:
            fig.suptitle(title)
        fig.tight_layout()
        return fig

    # ------------------------------------------------------------------
    # the controller, one stage at a time; _build swaps in one faulty stage
    def _target(self, model: mujoco.MjModel, data: mujoco.MjData):
        mid = model.body_mocapid[model.body(TARGET).id]
        return data.mocap_pos[mid].copy(), data.mocap_quat[mid].copy()

    @staticmethod
    def _error(pos, quat, target_pos, target_quat) -> np.ndarray:
        return np.concatenate([target_pos - pos, orientation_error(quat, target_quat)])

    def _force(self, arm: Arm, data: mujoco.MjData, e, jac, qdot) -> np.ndarray:
        k = np.array([KP] * 3 + [KR] * 3)
        dmp = np.array([DP] * 3 + [DR] * 3)
        wrench = k * e - dmp * (jac @ qdot)
        # Posture in the nullspace of J (kinematic projector: N = I - J^T (J^+)^T).
        q = data.qpos[arm.qpos_adr]
        tau0 = KN * (arm.q_home - q) - DN * qdot
        null = np.eye(arm.n) - jac.T @ np.linalg.pinv(jac).T
        return jac.T @ wrench + null @ tau0

    def _build(self, fault: str):
        """Return ``(policy, push duration, control_dt)`` with ``fault`` built in."""
        arm, lab = self.arm, self
        site = SITE
        target = self._target
        error = self._error
        push_s = PUSH_S
        control_dt = None
        stale = fault == "stale_state"
        copy_log = fault != "log_views"
        scratch = mujoco.MjData(self.model)

        if fault == "wrong_frame":
            rz = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])

            def target(model, data, _t=self._target):  # noqa: F811 - the faulty stage
                p, q = _t(model, data)
                return rz @ p, q

        elif fault == "euler_error":

            def error(pos, quat, target_pos, target_quat):  # noqa: F811
                return np.concatenate([target_pos - pos, euler_xyz(target_quat) - euler_xyz(quat)])

        elif fault == "wrong_site":
            site = "elbow_site"
        elif fault == "low_rate":
            control_dt = LOW_RATE_DT
        elif fault == "push_not_cleared":
            push_s = DURATION  # outlives every episode
        sid_jac = self.model.site(site).id
        sid_tool = self.model.site(SITE).id
        write_raw = fault == "torque_to_position"
        previous: list[np.ndarray] = []

        def policy(model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
            src = data
            if stale:  # kinematics of the state one step earlier
                state = np.concatenate([data.qpos, data.qvel])
                if previous:
                    scratch.qpos[:], scratch.qvel[:] = np.split(previous[0], [model.nq])
                    mujoco.mj_forward(model, scratch)
                    src = scratch
                previous[:] = [state]
            pos, quat = site_pose(model, src, sid_tool)
            jac = np.zeros((6, model.nv))
            mujoco.mj_jacSite(model, src, jac[:3], jac[3:], sid_jac)
            jac = jac[:, arm.dof_adr]
            qdot = src.qvel[arm.dof_adr]
            tp, tq = target(model, data)
            e = error(pos, quat, tp, tq)
            tau = self._force(arm, src, e, jac, qdot) + arm.bias(src)
            lab.trace["time"].append(data.time)
            # The trace records what the controller saw: copies, or (fault) views.
            lab.trace["tool_pos"].append(
                src.site_xpos[sid_tool].copy() if copy_log else src.site_xpos[sid_tool]
            )
            lab.trace["target_pos"].append(tp)
            lab.trace["error"].append(e)
            if write_raw:  # the torque goes straight into ctrl, whatever the actuator
                return np.clip(tau, *model.actuator_ctrlrange.T)
            return arm.ctrl_for(tau, "torque", data.ctrl)

        return policy, push_s, control_dt

    # ------------------------------------------------------------------
    def check(self, name: str) -> bool:
        """Tell whether ``name`` is the hidden fault; print a short verdict.

        Raises
        ------
        UnknownNameError
            ``name`` is not a fault name (nothing is counted as a guess).
        """
        if name != "none" and name not in FAULTS:
            raise UnknownNameError(
                f"no fault named {name!r}; choose one of: {', '.join(names())}, or 'none'"
            )
        right = _digest(self._salt, name) == self._hash
        if right:
            f = FAULTS.get(name)
            where = f"chain {f.chain}, stage '{f.stage}'" if f else "no fault"
            print(f"Right: {name} ({where}).")
        else:
            print(f"Not {name}: walk the chain again (which stage's evidence is wrong first?).")
        return right

    def stop(self) -> None:
        """Stop the session (frees nothing else: the lab has no server)."""
        self.session.stop()
