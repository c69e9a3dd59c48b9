"""The fault lab's catalogue: constants, the faults, the drawn scenario, an episode's result."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from labkit.errors import InvalidInputError, UnknownNameError
from labkit.i18n import t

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


def check_name(name: str) -> str:
    """``name`` if it is a fault's name or ``\"none\"``, else :class:`UnknownNameError`."""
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


def scenario_rng(seed: int, stream: int) -> np.random.Generator:
    """The generator of one random stream of ``seed`` (0: named labs, 1: mysteries)."""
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
