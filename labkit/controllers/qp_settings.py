"""What both QP IK back ends share: their settings, the step's inputs, the result.

:class:`~labkit.controllers.qp_ik.QPIK` (labkit's own QP) and
:class:`~labkit.controllers.mink_ik.MinkIK` (mink) derive from
:class:`QPIKSettings`, so the two accept the same keyword arguments, reject
the same bad input with the same :mod:`labkit.errors` (never mink's own
exceptions), read joint ranges, velocity limits and posture targets the same
way, and return the same :class:`QPIKResult`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import mujoco
import numpy as np

from labkit.checks import finite_array, positive
from labkit.controllers.joint_space import home_posture
from labkit.controllers.qp_limits import CollisionPair
from labkit.controllers.qp_solver import check_solver
from labkit.controllers.qp_tasks import FrameTask, PostureTask, unit_gain
from labkit.errors import InvalidInputError, UnknownNameError
from labkit.robot import Arm, Command


@dataclass(frozen=True)
class QPIKResult:
    """The outcome of one QP IK step (own solver or mink).

    Attributes
    ----------
    command
        What to send to the arm with ``arm.apply(data, res.command, res.kind)``:
        joint position targets ``q + dq`` (``kind`` POSITION, for position
        servos) or the joint velocity (``kind`` VELOCITY), by the solver's
        ``output`` setting.
    kind
        :class:`labkit.robot.Command` of ``command``.
    velocity
        Joint velocity ``dq / dt``, one per arm joint (rad/s or m/s).
    dq
        The displacement the QP solved for.
    active
        Names of the constraints that hold with equality: ``"<joint>:upper"``,
        ``"<joint>:lower"`` (joint limits), ``"<joint>:velocity+"``,
        ``"<joint>:velocity-"`` (velocity limits), ``"collision:<g1>|<g2>"``.
    solver
        The QP solver's name.
    n_variables
        Decision variables (arm dofs for QPIK, every dof for mink).
    n_inequalities
        Inequality rows in mink's stacked form (2 per limited joint, 2 per
        velocity-limited joint, 1 per collision pair).
    n_bounds, n_rows
        Box bounds and general rows of the QP as it was handed to the solver.
    task_error
        The frame task's body-frame twist error ``[v, w]`` before the step.
    joint_names
        The arm joints, in the order of ``velocity``.
    """

    command: np.ndarray
    kind: Command
    velocity: np.ndarray
    dq: np.ndarray
    active: tuple[str, ...]
    solver: str
    n_variables: int
    n_inequalities: int
    n_bounds: int
    n_rows: int
    task_error: np.ndarray
    joint_names: tuple[str, ...]


def check_targets(target_pos, target_quat, dt) -> tuple[np.ndarray, np.ndarray | None, float]:
    """A step's target position, unit target quaternion (or None) and dt, validated.

    Raises
    ------
    InvalidInputError
        NaN/inf, wrong shapes, a zero quaternion or a non-positive dt.
    """
    tp = finite_array("target position", target_pos, 3)
    tq = None
    if target_quat is not None:
        tq = finite_array("target quaternion", target_quat, 4)
        norm = np.linalg.norm(tq)
        if norm < 1e-9:
            raise InvalidInputError("target quaternion has zero norm; pass a unit quaternion")
        tq = tq / norm
    return tp, tq, positive("dt", dt)


def output_kind(kind: Command | str) -> Command:
    """POSITION or VELOCITY; a torque output is refused (QP IK is kinematic)."""
    out = Command(kind)
    if out is Command.TORQUE:
        raise InvalidInputError(
            "QP IK outputs joint position targets or velocities, not torques; use "
            "labkit.controllers.opspace for torque-controlled arms"
        )
    return out


class QPIKSettings:
    """The settings both back ends take, validated once with labkit's errors.

    Parameters
    ----------
    model
        The compiled model.
    joints
        Arm joint names (the decision variables); ``None`` takes every joint
        with a joint-space actuator (see :class:`labkit.robot.Arm`).
    frame, posture
        The end-effector task and the posture task (``None`` for none).
    joint_limits, limit_gain
        Add joint-limit rows, closing at most ``limit_gain`` (0, 1] of the
        distance to a limit per step (mink's ``ConfigurationLimit``).
    joint_ranges
        Override ranges by joint name, e.g. ``{"joint4": (-2.0, -1.0)}``.
    velocity_limits
        ``None`` for none, a scalar for every arm joint, or ``{joint: vmax}``.
    collision_pairs
        :class:`CollisionPair` entries (or ``(geom1, geom2)`` tuples).
    damping
        Levenberg-Marquardt damping on the Hessian's diagonal (mink: 1e-12).
    solver
        A qpsolvers name; ``"daqp"`` (default) is called directly.
    output
        ``"position"`` (``command`` is ``q + dq``) or ``"velocity"``.

    Attributes
    ----------
    arm, n, joint_names
        The arm, its size and joint names.
    joint_range
        ``(n, 2)``: the model's ranges with the overrides applied.
    velocity_limits
        ``(n,)`` speed limits, ``inf`` where none.
    posture_target
        ``q₀`` of the posture task (the ``home`` keyframe unless given).
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        *,
        joints: Sequence[str] | None = None,
        frame: FrameTask | None = None,
        posture: PostureTask | None = None,
        joint_limits: bool = True,
        limit_gain: float = 0.95,
        joint_ranges: Mapping[str, tuple[float, float]] | None = None,
        velocity_limits: float | Mapping[str, float] | None = None,
        collision_pairs: Sequence[CollisionPair | tuple[str, str]] = (),
        damping: float = 1e-12,
        solver: str = "daqp",
        output: Command | str = Command.POSITION,
    ) -> None:
        self.model = model
        self.frame = frame if frame is not None else FrameTask()
        self.arm = Arm(model, joints, site=self.frame.site)
        self.n = self.arm.n
        self.joint_names: tuple[str, ...] = tuple(self.arm.joint_names)
        self.output = output_kind(output)
        self.solver = check_solver(solver)
        self.damping = positive("damping", damping, allow_zero=True)
        self.frame.check()
        self.posture = posture
        self.posture_target = home_posture(self.arm).copy()
        if posture is not None:
            posture.check(self.n)
            if posture.target is not None:
                self.posture_target = finite_array("posture target", posture.target, self.n)
        self.joint_limits = bool(joint_limits)
        self.limit_gain = unit_gain("limit_gain", limit_gain, allow_zero=False)
        self.joint_range = self._ranges(joint_ranges or {})
        self.velocity_limits = self._speeds(velocity_limits)
        pairs = [p if isinstance(p, CollisionPair) else CollisionPair(*p) for p in collision_pairs]
        for p in pairs:
            p.check(model)
        self.collision_pairs = tuple(pairs)

    def arm_index(self, what: str, name: str) -> int:
        """Position of arm joint ``name``; :class:`UnknownNameError` names ``what`` asked."""
        if name not in self.joint_names:
            raise UnknownNameError(
                f"{what} names {name!r}, not an arm joint; arm joints: "
                f"{', '.join(self.joint_names)}"
            )
        return self.joint_names.index(name)

    def _ranges(self, overrides: Mapping[str, tuple[float, float]]) -> np.ndarray:
        rng = self.arm.joint_range.copy()
        for name, (lo, hi) in overrides.items():
            lo, hi = float(lo), float(hi)
            if not lo < hi:
                raise InvalidInputError(f"range of {name!r} must have lower < upper, got {lo, hi}")
            rng[self.arm_index("joint_ranges", name)] = (lo, hi)
        return rng

    def _speeds(self, velocity_limits) -> np.ndarray:
        vmax = np.full(self.n, np.inf)
        if isinstance(velocity_limits, Mapping):
            for name, v in velocity_limits.items():
                vmax[self.arm_index("velocity_limits", name)] = positive(
                    f"velocity limit of {name}", v
                )
        elif velocity_limits is not None:
            vmax[:] = positive("velocity limit", velocity_limits)
        return vmax
