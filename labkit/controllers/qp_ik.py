"""QP inverse kinematics: labkit's own solver, with mink's formulation (S2.3, S2.12).

Differential IK as a quadratic program over a joint *displacement* ``dq``
(the arm's dofs only), built exactly as mink's ``solve_ik`` builds it:

.. math::

    \\min_{dq} \\sum_i \\tfrac12 \\|W_i (J_i\\, dq + g_i e_i)\\|^2
    + \\tfrac{\\mu}{2} \\|dq\\|^2 \\quad \\text{s.t.} \\quad G\\, dq \\le h

The pieces live in one module each, in mink's shape:

* tasks (:mod:`~labkit.controllers.qp_tasks`): :class:`FrameTask` (body-frame
  SE(3) error, mink's ``FrameTask``) and :class:`PostureTask`, each returning
  its cost rows;
* limits (:mod:`~labkit.controllers.qp_limits`): joint ranges, velocity
  limits and :class:`CollisionPair` rows, each returning its ``G dq <= h``
  rows with one name per row;
* the solver layer (:mod:`~labkit.controllers.qp_solver`): DAQP, called directly.

:class:`QPIK` only strings them together; the returned velocity is
``dq / dt``. ``task_error`` is the frame task's body twist ``log(T_site⁻¹
T_target)``.

Where the course teaches mink itself (S2.3, S2.12, exercises 3 and 8), the
notebooks and the ``mink-ik`` lab call ``mink.solve_ik`` directly; the tests
hold this class to mink's answer on the course Panda and Menagerie's Panda.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import mujoco
import numpy as np
from numpy.typing import ArrayLike

from labkit.checks import finite_array, positive
from labkit.controllers.joint_space import home_posture
from labkit.controllers.qp_limits import (
    CollisionPair,
    ConfigurationLimit,
    VelocityLimit,
    limit_rows,
)
from labkit.controllers.qp_solver import (
    active_rows,
    conflicting_bounds,
    installed_solvers,
    objective,
    solve_qp,
)
from labkit.controllers.qp_tasks import FrameTask, IKStep, PostureTask, unit_gain
from labkit.errors import InfeasibleError, InvalidInputError, UnknownNameError
from labkit.robot import Arm, Command

__all__ = [
    "CollisionPair",
    "FrameTask",
    "QPIKResult",
    "PostureTask",
    "QPIK",
    "installed_solvers",
]


@dataclass(frozen=True)
class QPIKResult:
    """The outcome of one QP IK step.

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
    n_variables
        Decision variables: the arm's dofs.
    n_inequalities
        Inequality rows in mink's stacked form (2 per limited joint, 2 per
        velocity-limited joint, 1 per collision pair).
    n_rows
        Rows of ``G dq <= h`` as handed to DAQP (a row with ``h = inf`` never binds).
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
    n_variables: int
    n_inequalities: int
    n_rows: int
    task_error: np.ndarray
    joint_names: tuple[str, ...]


def check_targets(
    target_pos: ArrayLike, target_quat: ArrayLike | None, dt: float
) -> tuple[np.ndarray, np.ndarray | None, float]:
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


class QPIK:
    """Labkit's own QP IK: mink's formulation, solved with DAQP.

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
    limits
        The limit objects, in row order; a new constraint is one more object
        with an ``inequalities(step)`` method (see :mod:`~labkit.controllers.qp_limits`).
    n_inequalities
        Rows of the joint and velocity limits plus one per collision pair.

    Notes
    -----
    ``solve`` needs ``data`` with current kinematics (after ``mj_forward`` or
    ``mj_kinematics`` + ``mj_comPos``), as ``mj_jacSite`` does. It only reads
    ``data``, and keeps no state between calls.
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
        output: Command | str = Command.POSITION,
    ) -> None:
        self.model = model
        self.frame = frame if frame is not None else FrameTask()
        self.arm = Arm(model, joints, site=self.frame.site)
        self.n = self.arm.n
        self.joint_names: tuple[str, ...] = tuple(self.arm.joint_names)
        self.output = output_kind(output)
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
        names = self.joint_names
        self.limits: list = []
        if self.joint_limits:
            lo, hi = self.joint_range.T
            self.limits.append(ConfigurationLimit(names, lo, hi, self.limit_gain))
        self.limits.append(VelocityLimit(names, self.velocity_limits))
        self.limits.extend(self.collision_pairs)

    def _arm_index(self, what: str, name: str) -> int:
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
            rng[self._arm_index("joint_ranges", name)] = (lo, hi)
        return rng

    def _speeds(self, velocity_limits: float | Mapping[str, float] | None) -> np.ndarray:
        vmax = np.full(self.n, np.inf)
        if isinstance(velocity_limits, Mapping):
            for name, v in velocity_limits.items():
                vmax[self._arm_index("velocity_limits", name)] = positive(
                    f"velocity limit of {name}", v
                )
        elif velocity_limits is not None:
            vmax[:] = positive("velocity limit", velocity_limits)
        return vmax

    @property
    def n_inequalities(self) -> int:
        """Rows of all limits in mink's stacked form."""
        return sum(limit.rows for limit in self.limits)

    def solve(
        self,
        data: mujoco.MjData,
        target_pos: ArrayLike,
        target_quat: ArrayLike | None = None,
        dt: float = 0.002,
    ) -> QPIKResult:
        """One QP IK step towards a site pose.

        Parameters
        ----------
        data
            Current state, with kinematics computed; only read.
        target_pos
            Target site position (3,), world frame.
        target_quat
            Target site orientation (w, x, y, z); ``None`` makes the step
            position-only (orientation weight 0, as in :func:`diffik`).
        dt
            Integration step (s): velocity limits become ``dt * vmax`` and the
            returned velocity is ``dq / dt``.

        Raises
        ------
        InvalidInputError
            A target or dt holds NaN/inf or has the wrong shape.
        InfeasibleError
            The constraints admit no displacement (e.g. the arm starts further
            outside a joint range than its velocity limit recovers in one step).
        """
        tp, tq, dt = check_targets(target_pos, target_quat, dt)
        step = IKStep(self.arm, data, self.arm.q(data), dt)
        frame = self.frame.residual(step, (tp, tq))
        residuals = [frame]
        if self.posture is not None:
            residuals.append(self.posture.residual(step, self.posture_target))
        H, c = objective(residuals, self.n, self.damping)
        G, h, names = limit_rows(self.limits, step)
        dq = solve_qp(H, c, G, h)
        if dq is None:
            self._raise_infeasible(G, h, step)
        velocity = dq / dt
        return QPIKResult(
            command=step.q + dq if self.output is Command.POSITION else velocity,
            kind=self.output,
            velocity=velocity,
            dq=dq,
            active=tuple(dict.fromkeys(names[i] for i in active_rows(G, h, dq))),
            n_variables=self.n,
            n_inequalities=self.n_inequalities,
            n_rows=len(h),
            task_error=frame.error,
            joint_names=self.joint_names,
        )

    def _raise_infeasible(self, G: np.ndarray, h: np.ndarray, step: IKStep) -> None:
        parts = [
            f"{self.joint_names[j]} at {step.q[j]:.4f} (range [{self.joint_range[j, 0]:.4f}, "
            f"{self.joint_range[j, 1]:.4f}], at most {self.velocity_limits[j] * step.dt:.4g} "
            f"per step: needs dq in [{lo:.4g}, {hi:.4g}])"
            for j, lo, hi in conflicting_bounds(G, h)
        ]
        if parts:
            why = (
                "joint limits and velocity limits cannot both hold for "
                + "; ".join(parts)
                + ". The arm is further outside its range than one step at the velocity "
                "limit recovers: start inside the range (e.g. the home keyframe), raise the "
                "velocity limit or dt, or widen joint_ranges"
            )
        elif self.collision_pairs:
            why = (
                "collision rows may contradict the joint limits: lower d_min, drop a pair, "
                "or move the arm away from contact"
            )
        else:
            why = "check that the joint ranges and velocity limits leave room to move"
        raise InfeasibleError(f"QP IK is infeasible (DAQP found no solution): {why}.")
