"""Pushes: applied-force pulses on bodies and joints, validated before they are posted.

``xfrc_applied`` and ``qfrc_applied`` are cleared every step and the active
pulses added again, so nothing lingers after a pulse ends.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

from labkit.checks import finite_array
from labkit.errors import InvalidInputError
from labkit.robot import body_id, joint_id


@dataclass
class Pulse:
    """An applied-force pulse active for ``steps_left`` more steps."""

    kind: str  # "body" (xfrc_applied) or "joint" (qfrc_applied)
    index: int  # body id or dof address
    wrench: np.ndarray  # (6,) for a body, (1,) for a joint
    steps_left: int
    id: int = 0  # the command that started it


class Pushes:
    """The active pulses of one simulation."""

    def __init__(self) -> None:
        self.active: list[Pulse] = []

    def add(self, pulse: Pulse) -> None:
        """Start ``pulse`` at the next step."""
        self.active.append(pulse)

    def clear(self) -> None:
        """Drop every pulse (a reset)."""
        self.active.clear()

    def apply(self, data: mujoco.MjData) -> None:
        """Clear the applied forces, then add every active pulse."""
        xfrc, qfrc = data.xfrc_applied, data.qfrc_applied
        xfrc.fill(0.0)
        qfrc.fill(0.0)
        for p in self.active:
            if p.kind == "body":
                xfrc[p.index] += p.wrench
            else:
                qfrc[p.index] += p.wrench[0]

    def advance(self) -> None:
        """One step was committed: each pulse has one step less to go."""
        if self.active:
            for p in self.active:
                p.steps_left -= 1
            self.active = [p for p in self.active if p.steps_left > 0]


def duration_steps(duration: float, timestep: float) -> int:
    """``max(1, round(duration / timestep))``; raise for a non-positive duration."""
    d = float(finite_array("duration", duration))
    if d <= 0:
        raise InvalidInputError(f"push duration must be > 0 s, got {d}")
    return max(1, int(round(d / timestep)))


def body_pulse(
    model: mujoco.MjModel,
    body: str,
    force: Any = None,
    *,
    magnitude: float | None = None,
    direction: Any = None,
    torque: Any = None,
    duration: float = 0.1,
) -> tuple[Pulse, dict[str, Any]]:
    """A validated push on ``body`` and its loggable description.

    Give ``force`` (world frame, N) or ``magnitude`` and ``direction``.

    Raises
    ------
    UnknownNameError
        No body of that name (the message lists the bodies).
    InvalidInputError
        The world body; NaN, infinite or ambiguous force; non-positive duration.
    """
    bid = body_id(model, body)
    if bid == 0:
        raise InvalidInputError("cannot push the world body; name a moving body")
    if force is not None and magnitude is not None:
        raise InvalidInputError("give either force or magnitude+direction, not both")
    if force is None:
        if magnitude is None:
            raise InvalidInputError("push needs force=(fx, fy, fz) or magnitude+direction")
        d = finite_array("push direction", direction if direction is not None else (1, 0, 0), 3)
        norm = float(np.linalg.norm(d))
        if norm < 1e-12:
            raise InvalidInputError("push direction has zero length")
        f = float(finite_array("push magnitude", magnitude)) * d / norm
    else:
        f = finite_array("push force", force, 3)
    t = np.zeros(3) if torque is None else finite_array("push torque", torque, 3)
    steps = duration_steps(duration, model.opt.timestep)
    value = {"force": f.tolist(), "torque": t.tolist(), "duration": float(duration)}
    return Pulse("body", bid, np.concatenate([f, t]), steps), value


def joint_pulse(
    model: mujoco.MjModel, joint: str, torque: float, duration: float = 0.1
) -> tuple[Pulse, dict[str, Any]]:
    """A validated generalized-force pulse on a hinge or slide joint, and its description."""
    j = joint_id(model, joint)
    if int(model.jnt_type[j]) not in (
        int(mujoco.mjtJoint.mjJNT_HINGE),
        int(mujoco.mjtJoint.mjJNT_SLIDE),
    ):
        raise InvalidInputError(f"joint {joint!r} is not a hinge or slide joint")
    tau = float(finite_array("joint torque", torque))
    steps = duration_steps(duration, model.opt.timestep)
    value = {"torque": tau, "duration": float(duration)}
    return Pulse("joint", int(model.jnt_dofadr[j]), np.array([tau]), steps), value
