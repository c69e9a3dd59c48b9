"""Fault-injection lab for the four causal chains (notebook S2.13, exercise 15).

A correct Cartesian impedance controller drives the torque Panda through one
scripted episode: hold, a target step that presses the fingers onto a plate
(a contact), a push on the hand, recovery. One *fault* sits at one stage of
a causal chain; the student finds it by walking the chain with the evidence
the lab shows (plots, the log, the controller's trace, a Jacobian check, a
control replay, the 3-D viewer), then checks the diagnosis with
:meth:`FaultLab.check`, which counts the attempts.

API summary
-----------
``names() -> list[str]``; ``FAULTS`` (name -> :class:`Fault`: chain, stage,
symptom).
``lab = mystery(seed)``: a lab whose fault *and* scenario are drawn from
``seed``; ``FaultLab(fault, seed)``: a named fault (``"none"``: the correct
controller) on a scenario drawn from ``seed`` (another stream than the
mystery's, so a named lab never reproduces a mystery).
``lab.scenario`` (:class:`Scenario`: step, push, gains, plate);
``result = lab.run()`` -> :class:`Result` (``log``, ``trace``, ``metrics``);
``lab.reference()``: the correct controller on the same scenario;
evidence: :meth:`FaultLab.tool_poses`, :meth:`~FaultLab.trace_lag`,
:meth:`~FaultLab.jacobian_check`, :meth:`~FaultLab.torque_split`,
:meth:`~FaultLab.contact`, :meth:`~FaultLab.push_windows`,
:meth:`~FaultLab.replay_departure`, :meth:`~FaultLab.control_updates`,
:meth:`~FaultLab.plot`, :meth:`~FaultLab.watch` (the viewer, with the tool
and target frames); ``lab.check(name) -> bool`` and ``lab.attempts``.

The controller (one stage of chain 1 per line; a fault changes one)::

    target    p_d, q_d   = mocap pose of body ``target`` (world frame)
    error     e          = [p_d - p, log(q_d q^-1)]           (6,)
    Jacobian  J          = world-aligned site Jacobian of ``attachment_site``
    dynamics  tau        = J^T (K e - D J qdot) + N tau_0 + h(q, qdot)
    write     data.ctrl  = Arm.ctrl_for(tau, "torque")  (checks actuator kinds)
    integrate mj_step    (the plate's contact: solref within the time step)

What the lab hides: the fault's name. The lab keeps no name, flag, salt or
hash of it; :meth:`FaultLab.check` decides by running the named fault on the
same scenario and comparing the evidence bit for bit. The controller's
parameters (a frame, a site, a gain on the bias, a period, a contact's
stiffness) are there to be inspected: that is what walking the chain means.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import mujoco
import numpy as np

from labkit.errors import InvalidInputError, UnknownNameError
from labkit.i18n import t
from labkit.robot import Arm, orientation_error, site_pose
from labkit.sim import Session

SITE = "attachment_site"
TARGET = "target"
PLATE = "fault_plate"
DURATION = 2.4  # seconds of sim per episode
LOW_RATE_DT = 0.05  # the control period of fault "low_rate" (20 Hz)
STALE_STEPS = 20  # how many steps old the state of fault "stale_state" is (40 ms)
SPEED_LIMIT = 0.6  # rad/s: the joint-speed clamp of fault "unlogged_clamp"
FINGER_TIP = 0.0014  # m: the fingertips lie this far beyond the tool site (panda_body.xml)
STIFF_SOLREF = (-1.0e6, -5.0)  # N/m, N s/m: the plate's contact in fault "stiff_contact"

#: Ranges the scenario's free parameters are drawn from (uniformly).
RANGES: dict[str, tuple[float, float]] = {
    "t_step": (0.15, 0.3),  # s
    "step_y": (0.08, 0.14),  # m, sideways (either sign)
    "step_z": (0.08, 0.12),  # m, down
    "press": (0.006, 0.014),  # m: the stepped target lies this far below the plate
    "t_push": (1.1, 1.3),  # s
    "push": (25.0, 45.0),  # N, horizontal, in a drawn direction
    "gain": (0.75, 1.25),  # scales the stiffness (damping by its square root)
}
#: The nominal gains that ``gain`` scales: stiffness (N/m, N m/rad), damping (N s/m, N m s/rad).
KP, KR, DP, DR = 600.0, 60.0, 60.0, 4.0
KN, DN = 10.0, 1.0  # posture stiffness and damping in the nullspace
PUSH_S = 0.1  # s: how long the push lasts


@dataclass(frozen=True)
class Fault:
    """One injectable fault: where it sits and what it looks like.

    What reveals it is the student's to find; the worked solution of Exercise 15
    has the key.
    """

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
            "the tool settles calmly far from the target box",
        ),
        Fault(
            "euler_error",
            1,
            "error",
            "the wrist twists the long way; the orientation error stays large",
        ),
        Fault(
            "wrong_site",
            1,
            "kinematic map",
            "the arm moves but the tool does not converge",
        ),
        Fault(
            "gravity_twice",
            1,
            "dynamic map",
            "the tool floats above the plate, short of the target",
        ),
        Fault(
            "torque_to_position",
            1,
            "actuator write",
            "the arm buzzes in place; ctrl flips between two extremes",
        ),
        Fault(
            "stiff_contact",
            1,
            "integration",
            "the fingers chatter on the plate",
        ),
        Fault(
            "stale_state",
            2,
            "derived quantities",
            "after the step the arm oscillates and does not settle",
        ),
        Fault(
            "low_rate",
            2,
            "control rate",
            "the step overshoots and the arm oscillates",
        ),
        Fault(
            "push_not_cleared",
            3,
            "disturbance",
            "after the push the tool stays pushed aside",
        ),
        Fault(
            "unlogged_clamp",
            4,
            "inputs logged",
            "the step is a little slower; nothing else shows",
        ),
        Fault(
            "log_views",
            4,
            "log copies",
            "nothing: the control is correct",
        ),
    )
}


def names() -> list[str]:
    """Every fault name, in the order of the chains."""
    return list(FAULTS)


def _known(name: str) -> str:
    if name != "none" and name not in FAULTS:
        raise UnknownNameError(
            f"no fault named {name!r}; choose one of: {', '.join(names())}, or 'none'"
        )
    return name


@dataclass(frozen=True)
class Scenario:
    """The episode's free parameters, drawn from a seed (all public: they are the experiment).

    Attributes
    ----------
    t_step, step
        When the target steps (s) and by how much (m, world frame; down onto the plate).
    press
        How far the stepped target lies below the plate's top (m): the fingers press
        on the plate with about ``kp * press``.
    t_push, push
        When the push on the hand starts (s) and its force (N, world, horizontal);
        it lasts :data:`PUSH_S`.
    kp, kr, dp, dr
        Translational and rotational stiffness and damping of the impedance.
    """

    t_step: float
    step: tuple[float, float, float]
    press: float
    t_push: float
    push: tuple[float, float, float]
    kp: float
    kr: float
    dp: float
    dr: float

    @classmethod
    def draw(cls, rng: np.random.Generator) -> Scenario:
        """One scenario with every free parameter uniform in :data:`RANGES`."""

        def u(key: str) -> float:
            return float(rng.uniform(*RANGES[key]))

        t_step = round(u("t_step"), 2)  # on the 10 ms grid (whole steps, whole slow periods)
        side = 1.0 if rng.random() < 0.5 else -1.0
        step = (0.0, side * u("step_y"), -u("step_z"))
        press = u("press")
        t_push = round(u("t_push"), 2)
        ang = float(rng.uniform(0, 2 * np.pi))
        mag = u("push")
        push = (mag * np.cos(ang), mag * np.sin(ang), 0.0)
        g = u("gain")
        return cls(t_step, step, press, t_push, push, KP * g, KR * g, DP * g**0.5, DR * g**0.5)

    def describe(self) -> str:
        """One line for people (the numbers the student's experiment is made of)."""
        s, f = np.array(self.step), np.array(self.push)
        return t(
            "target step {step} mm at t = {t_step:.2f} s (onto the plate, {press:.0f} mm "
            "below its top); push {push:.0f} N at {ang:.0f} deg for {dur:.1f} s at "
            "t = {t_push:.2f} s; K = {kp:.0f} N/m, D = {dp:.0f} N s/m",
            step=np.round(1e3 * s).astype(int).tolist(),
            t_step=self.t_step,
            press=1e3 * self.press,
            push=float(np.linalg.norm(f)),
            ang=float(np.degrees(np.arctan2(f[1], f[0]))),
            dur=PUSH_S,
            t_push=self.t_push,
            kp=self.kp,
            dp=self.dp,
        )


def _scenario_rng(seed: int, stream: int) -> np.random.Generator:
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise InvalidInputError(f"seed must be a non-negative integer, got {seed!r}")
    return np.random.default_rng([int(seed), stream])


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


def _rotation_error(quat, target_quat) -> np.ndarray:
    return orientation_error(quat, target_quat)


def _euler_difference(quat, target_quat) -> np.ndarray:
    return euler_xyz(target_quat) - euler_xyz(quat)


_RZ90 = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])


class _Controller:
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


def _knobs(fault: str) -> dict[str, Any]:
    """The controller's stage parameters with ``fault`` built in."""
    k = {
        "frame": np.eye(3),
        "orient": _rotation_error,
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
        "wrong_frame": {"frame": _RZ90},
        "euler_error": {"orient": _euler_difference},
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


def _home_site(model: mujoco.MjModel) -> tuple[np.ndarray, np.ndarray]:
    d = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, d, model.key("home").id)
    mujoco.mj_forward(model, d)
    return site_pose(model, d, SITE)


def _scene(name: str, sc: Scenario, solref: tuple[float, float] | None) -> mujoco.MjModel:
    """The Panda scene with a plate under the stepped target (the episode's contact)."""
    from labkit.models import load, spec

    home, _ = _home_site(load(name))
    s = spec(name)
    goal = home + np.array(sc.step)
    top = goal[2] + sc.press - FINGER_TIP  # the fingertips reach the top at press above goal
    g = s.worldbody.add_geom()
    g.name = PLATE
    g.type = mujoco.mjtGeom.mjGEOM_BOX
    g.size = [0.12, 0.12, 0.01]
    g.pos = [goal[0], goal[1], top - 0.01]
    g.rgba = [0.55, 0.5, 0.45, 1.0]
    g.contype, g.conaffinity = 1, 0  # touches the arm (conaffinity 1), not the floor
    g.friction = [0.3, 0.005, 0.0001]
    if solref is not None:
        g.solref = list(solref)
        s.option.disableflags |= mujoco.mjtDisableBit.mjDSBL_REFSAFE
    return s.compile()


class FaultLab:
    """The correct controller with at most one fault, on a drawn scenario.

    Parameters
    ----------
    fault
        A name from :func:`names`, or ``"none"`` for the correct controller.
        (A hidden fault comes from :func:`mystery`.)
    seed
        Draws the scenario (and seeds the session).

    Raises
    ------
    UnknownNameError
        ``fault`` is not a fault name.
    InvalidInputError
        ``seed`` is not a non-negative integer.
    """

    def __init__(self, fault: str = "none", seed: int = 0) -> None:
        if fault is None:
            raise InvalidInputError(
                "FaultLab(fault) takes a fault's name; for a hidden fault use faults.mystery(seed)"
            )
        sc = Scenario.draw(_scenario_rng(seed, 0))
        self._setup(_known(fault), sc, int(seed))

    @classmethod
    def _with(cls, fault: str, scenario: Scenario, seed: int) -> FaultLab:
        lab = cls.__new__(cls)
        lab._setup(fault, scenario, seed)
        return lab

    def _setup(self, fault: str, sc: Scenario, seed: int) -> None:
        knobs = _knobs(fault)
        self.scenario = sc
        self.seed = seed
        self.attempts = 0
        self.solved_at: int | None = None
        self._own: Result | None = None
        self.model = _scene(knobs["model"], sc, knobs["solref"])
        self.arm = Arm(self.model, site=SITE)
        self.home_pos, self.home_quat = _home_site(self.model)
        self._mid = int(self.model.body_mocapid[self.model.body(TARGET).id])
        self._plate = self.model.geom(PLATE).id
        self._policy = _Controller(self.model, self.arm, sc, knobs)
        self._control_dt = knobs["control_dt"]
        self.session = self._new_session()

    def _new_session(self) -> Session:
        """A fresh session (and log) on the lab's model and controller."""
        self._policy.reset()
        return Session(
            self.model,
            policy=self._policy,
            control_dt=self._control_dt,
            slow=self._move_target,
            slow_dt=0.01,
            log=True,
            lab="faults",
            seed=self.seed,
            on_reset=self._target_home,
        )

    def __repr__(self) -> str:
        return f"FaultLab(seed={self.seed}, {self.scenario.describe()})"

    def __reduce__(self):
        raise TypeError(
            "a FaultLab cannot be pickled; save result.log (log.save(path)) to keep the evidence"
        )

    # ------------------------------------------------------------------
    # the scenario
    def _target_home(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        data.mocap_pos[self._mid] = self.home_pos
        data.mocap_quat[self._mid] = self.home_quat

    def _move_target(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        if data.time >= self.scenario.t_step:  # the step target (chain 3's first disturbance)
            data.mocap_pos[self._mid] = self.home_pos + np.array(self.scenario.step)

    def run(self, duration: float | None = None) -> Result:
        """Run one episode from the home keyframe and return its evidence.

        Parameters
        ----------
        duration
            Seconds of sim time (default :data:`DURATION`; at least 0.3 s past
            the push's end so the push and its aftermath are in it).
        """
        sc = self.scenario
        duration = DURATION if duration is None else float(duration)
        least = round(sc.t_push + PUSH_S + 0.3, 2)
        if not np.isfinite(duration) or duration < least:
            raise InvalidInputError(
                f"duration must be at least {least} s so the episode holds the push and "
                f"its aftermath, got {duration}"
            )
        self.session.stop()
        s = self.session = self._new_session()  # every episode has a log of its own
        s.reset("home")
        s.run_for(sc.t_push)
        s.push("hand", np.array(sc.push), duration=PUSH_S)
        s.run_for(duration - sc.t_push)
        log = s.episode()
        trace = {k: np.array(v) for k, v in self._policy.trace.items()}
        return Result(log, trace, self.metrics(log))

    def reference(self, duration: float | None = None) -> Result:
        """The correct controller on this lab's scenario: what "working" looks like here."""
        return FaultLab._with("none", self.scenario, self.seed).run(duration)

    # ------------------------------------------------------------------
    # evidence, each computed from the log independently of the controller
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

    def control_rows(self, result: Result) -> np.ndarray:
        """The log row of each control step: ``trace[k]`` belongs to ``log[control_rows()[k]]``."""
        rows = np.searchsorted(result.log.time, result.trace["time"] - 1e-9)
        return np.clip(rows, 0, result.log.T - 1)

    def trace_lag(self, result: Result, max_lag: int = 40) -> int | None:
        """How many rows behind the true tool position the controller's own one is.

        0: the controller saw the current state; ``k``: the state ``k`` steps
        old; ``None``: no lag up to ``max_lag`` fits (the trace is not a record
        of the states at all).
        """
        true, _ = self.tool_poses(result.log)
        rows = self.control_rows(result)
        seen = result.trace["tool_pos"]
        for lag in range(max_lag + 1):
            ok = rows >= lag
            if ok.sum() < 2:
                break
            if np.allclose(seen[ok], true[rows[ok] - lag], atol=1e-9):
                return lag
        return None

    def jacobian_check(self, result: Result) -> np.ndarray:
        """Per control step, how far the controller's ``J qdot`` is from the tool's motion.

        The tool's linear velocity comes from a central finite difference of
        the tool positions recomputed from the logged ``qpos``; the
        controller's from its traced Jacobian times the logged ``qvel``.
        Returns ``|J qdot - dp/dt| / |dp/dt|`` at the steps where the tool
        moves faster than 5 cm/s (an empty array if it never does).
        """
        log = result.log
        pos, _ = self.tool_poses(log)
        dt = self.model.opt.timestep
        vel = np.gradient(pos, dt, axis=0)
        rows = self.control_rows(result)
        inner = (rows > 0) & (rows < log.T - 1)
        rows = rows[inner]
        jac = result.trace["jac"][inner][:, :3]
        qd = log.qvel[rows][:, self.arm.dof_adr]
        # The logged qvel of row r is the velocity over step r; average rows r-1, r like
        # the central difference does.
        qd = 0.5 * (qd + log.qvel[rows - 1][:, self.arm.dof_adr])
        pred = np.einsum("tij,tj->ti", jac, qd)
        v = vel[rows]
        fast = np.linalg.norm(v, axis=1) > 0.05
        return np.linalg.norm(pred - v, axis=1)[fast] / np.linalg.norm(v, axis=1)[fast]

    def torque_split(self, result: Result, window: float = 0.2) -> dict[str, np.ndarray]:
        """The controller's torque split into feedback and feedforward, against ``h(q, qdot)``.

        Averages over the ``window`` seconds before the push of ``tau`` (the
        controller's whole command), ``feedforward`` (its compensation term, from
        its trace) and ``bias`` (``h`` recomputed from the logged state with
        ``Arm.bias``). A correct controller's feedforward equals ``bias``.
        """
        log, sc = result.log, self.scenario
        d = mujoco.MjData(self.model)
        rows = self.control_rows(result)
        tt = result.trace["time"]
        sel = (tt > sc.t_push - window) & (tt < sc.t_push)
        h = []
        for r in rows[sel]:
            d.qpos[:], d.qvel[:] = log.qpos[r], log.qvel[r]
            mujoco.mj_forward(self.model, d)
            h.append(self.arm.bias(d))
        tr = result.trace
        return {
            "tau": tr["tau"][sel].mean(axis=0),
            "feedforward": tr["tau_ff"][sel].mean(axis=0),
            "bias": np.mean(h, axis=0),
        }

    def contact(self, result: Result) -> dict[str, np.ndarray]:
        """The plate contact per log row, recomputed from the logged state and inputs.

        Returns ``time``, ``contacts`` (how many with the plate), ``force``
        (their summed normal force, N) and ``depth`` (the deepest
        penetration, m), from ``mj_forward`` at each row's ``qpos``, ``qvel``,
        ``ctrl`` and applied forces.
        """
        lg, model = result.log, self.model
        d = mujoco.MjData(model)
        n = np.zeros(lg.T)
        force = np.zeros(lg.T)
        depth = np.zeros(lg.T)
        f6 = np.zeros(6)
        xfrc, qfrc = lg.xfrc_applied, lg.qfrc_applied
        for r in range(lg.T):
            d.qpos[:], d.qvel[:], d.ctrl[:] = lg.qpos[r], lg.qvel[r], lg.ctrl[r]
            d.xfrc_applied[:], d.qfrc_applied[:] = xfrc[r], qfrc[r]
            d.mocap_pos[:], d.mocap_quat[:] = lg.mocap_pos[r], lg.mocap_quat[r]
            mujoco.mj_forward(model, d)
            for i in range(d.ncon):
                c = d.contact[i]
                if self._plate in (c.geom1, c.geom2):
                    n[r] += 1
                    mujoco.mj_contactForce(model, d, i, f6)
                    force[r] += f6[0]
                    depth[r] = max(depth[r], -c.dist)
        return {"time": lg.time, "contacts": n, "force": force, "depth": depth}

    def push_windows(self, result: Result) -> dict[str, Any]:
        """The pushes the log's events announce, and the force ``xfrc_applied`` held outside them.

        Returns ``events`` (``(start, duration, |force|)`` per push event) and
        ``outside`` (the largest force on the hand, N, at rows outside every
        announced window).
        """
        lg = result.log
        dt = self.model.opt.timestep
        hand = self.model.body("hand").id
        force = np.linalg.norm(lg.xfrc_applied[:, hand, :3], axis=1)
        inside = np.zeros(lg.T, bool)
        events = []
        for ev in lg.events:
            if ev["kind"] != "push":
                continue
            val = ev.get("value") or {}
            dur = float(val.get("duration", PUSH_S)) if isinstance(val, dict) else PUSH_S
            t0 = float(ev["time"])
            mag = float(np.linalg.norm(val.get("force", [0, 0, 0]))) if isinstance(val, dict) else 0
            events.append((t0, dur, mag))
            inside |= (lg.time >= t0 - 1e-9) & (lg.time < t0 + dur - 0.5 * dt)
        out = force[~inside]
        return {"events": events, "outside": float(out.max()) if out.size else 0.0}

    def replay_departure(self, result: Result) -> Any:
        """Re-simulate the log from its inputs (``labkit.log.control_replay``).

        Returns the :class:`labkit.log.replay.ReplayResult`: ``exact``, and
        where it first departs (``first_step``, ``first_time``).
        """
        from labkit.log.replay import control_replay

        return control_replay(result.log, self.model)

    def control_updates(self, result: Result) -> float:
        """How many times a second ``ctrl`` changed (the controller's real rate, at most)."""
        lg = result.log
        return float(np.diff(lg.ctrl, axis=0).any(axis=1).sum() / lg.time[-1])

    def metrics(self, log: Any) -> dict[str, float]:
        """The numbers the notebook reads: errors, saturation, speed, leftover force, contact."""
        model, sc = self.model, self.scenario
        t = log.time
        pos, quat = self.tool_poses(log)
        err = np.linalg.norm(log.mocap_pos[:, self._mid] - pos, axis=1)
        goal_quat = log.mocap_quat[:, self._mid]
        ang = np.array(
            [np.linalg.norm(orientation_error(q, g)) for q, g in zip(quat, goal_quat, strict=True)]
        )
        lo, hi = model.actuator_ctrlrange[:, 0], model.actuator_ctrlrange[:, 1]
        sat = (log.ctrl <= lo + 1e-9) | (log.ctrl >= hi - 1e-9)
        end = t >= t[-1] - 0.3
        before_push = (t > sc.t_push - 0.3) & (t < sc.t_push)
        after_push = t > sc.t_push + PUSH_S + 0.5
        hand = model.body("hand").id
        xfrc = np.linalg.norm(log.xfrc_applied[:, hand, :3], axis=1)
        return {
            "error_before_push": float(err[before_push].mean()),
            "final_error": float(err[end].mean()),
            "peak_error": float(err.max()),
            "final_angle_error": float(ang[end].mean()),
            "saturation": float(sat.mean()),
            "speed_end": float(np.abs(log.qvel[end]).mean()),
            "force_after_push": float(xfrc[after_push].max()) if after_push.any() else 0.0,
        }

    def plot(self, result: Result, title: str = "") -> Any:
        """Four panels of evidence, one per question the chains ask; returns the figure.

        Errors (true, from the log, and the controller's own), controls as a
        fraction of their range, the force on the hand with the announced
        push windows and the plate's contact force, and the tool position the
        controller recorded against the true one.
        """
        import matplotlib.pyplot as plt

        from labkit.i18n.fonts import tl, use_cjk_font

        use_cjk_font()  # Chinese labels need a font with the glyphs (else tl() keeps English)
        log, trace = result.log, result.trace
        t_ = log.time
        pos, _ = self.tool_poses(log)
        fig, ax = plt.subplots(2, 2, figsize=(12, 6), sharex=True)
        ax[0, 0].plot(
            t_, 1e3 * np.linalg.norm(log.mocap_pos[:, self._mid] - pos, axis=1), label=tl("true")
        )
        if len(trace["time"]):
            own = 1e3 * np.linalg.norm(trace["error"][:, :3], axis=1)
            ax[0, 0].plot(trace["time"], own, "--", label=tl("controller's own"))
        ax[0, 0].set(ylabel=tl("position error [mm]"), title=tl("chain 1: target -> error"))
        ax[0, 0].legend(fontsize=8)
        lo, hi = self.model.actuator_ctrlrange.T
        ax[0, 1].plot(t_, (log.ctrl - lo) / (hi - lo) * 2 - 1, lw=0.8)
        ax[0, 1].set(
            ylabel=tl("ctrl / range (+-1: saturated)"), title=tl("chain 1-2: what reached ctrl")
        )
        force = np.linalg.norm(log.xfrc_applied[:, self.model.body("hand").id, :3], axis=1)
        ax[1, 0].plot(t_, force, label=tl("|xfrc_applied| on hand [N]"))
        ax[1, 0].plot(
            t_, self.contact(result)["force"], lw=0.8, label=tl("plate contact force [N]")
        )
        for t0, dur, _ in self.push_windows(result)["events"]:
            ax[1, 0].axvspan(t0, t0 + dur, color="0.9")
        ax[1, 0].set(xlabel=tl("time [s]"), ylabel=tl("force [N]"), title=tl("chain 3"))
        ax[1, 0].legend(fontsize=8)
        ax[1, 1].plot(t_, pos, lw=2, alpha=0.4)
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

    def watch(self, result: Result, **kwargs: Any) -> Any:
        """Play the episode in the 3-D viewer with the tool and target frames drawn.

        A state replay of ``result.log`` (:func:`labkit.viewer.replay_log`,
        timeline slider included) with coordinate axes at the tool site and at
        the target; returns the running viewer (``viewer.show()`` embeds it).
        """
        from labkit.viewer import replay_log

        return replay_log(result.log, sites=[SITE, TARGET], block=False, **kwargs)

    # ------------------------------------------------------------------
    @staticmethod
    def _same(a: Result, b: Result) -> bool:
        """Whether two episodes left the same evidence, bit for bit."""
        fields = ("qpos", "qvel", "ctrl", "xfrc_applied", "mocap_pos")
        same_log = all(np.array_equal(getattr(a.log, f), getattr(b.log, f)) for f in fields)
        same_trace = all(
            np.array_equal(a.trace[k], b.trace[k]) for k in ("tool_pos", "tau", "error")
        )
        return same_log and same_trace

    def check(self, name: str) -> bool:
        """Tell whether ``name`` is this lab's fault; count the attempt; print a verdict.

        The verdict comes from evidence, not from a stored answer: the named
        fault is run on this lab's scenario and its episode compared with this
        lab's, bit for bit.

        Raises
        ------
        UnknownNameError
            ``name`` is not a fault name (nothing is counted as an attempt).
        """
        _known(name)
        self.attempts += 1
        candidate = FaultLab._with(name, self.scenario, self.seed)
        if self._own is None:  # this lab's own episode, the evidence the verdict compares
            self._own = self.run()
        right = candidate.model.nu == self.model.nu and self._same(self._own, candidate.run())
        if right:
            if self.solved_at is None:
                self.solved_at = self.attempts
            f = FAULTS.get(name)
            where = (
                t("chain {chain}, stage '{stage}'", chain=f.chain, stage=f.stage)
                if f
                else t("no fault")
            )
            print(
                t(
                    "Right: {name} ({where}), on attempt {n}.",
                    name=name,
                    where=where,
                    n=self.attempts,
                )
            )
        else:
            print(
                t(
                    "Not {name} (attempt {n}): walk the chain again (which stage's evidence is "
                    "wrong first?).",
                    name=name,
                    n=self.attempts,
                )
            )
        return right

    def stop(self) -> None:
        """Stop the session (frees nothing else: the lab has no server)."""
        self.session.stop()


def mystery(seed: int) -> FaultLab:
    """A lab with a hidden fault: the fault and the scenario are both drawn from ``seed``.

    One name in ``["none", *names()]`` is drawn, each equally likely, so the
    correct controller can be the answer too.
    """
    sc, fault = _mystery_draw(seed)
    return FaultLab._with(fault, sc, int(seed))


def _mystery_draw(seed: int) -> tuple[Scenario, str]:
    """The scenario and the fault of ``mystery(seed)`` (the grader's answer key)."""
    rng = _scenario_rng(seed, 1)
    sc = Scenario.draw(rng)
    pool = ["none", *names()]
    return sc, pool[int(rng.integers(len(pool)))]
