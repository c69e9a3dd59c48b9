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
* the solver layer (:mod:`~labkit.controllers.qp_solver`): DAQP directly, or
  any qpsolvers back end.

:class:`QPIK` only strings them together; the returned velocity is
``dq / dt``. ``task_error`` is the frame task's body twist ``log(T_site⁻¹
T_target)``.
"""

from __future__ import annotations

import mujoco
import numpy as np

from labkit.controllers.qp_limits import (
    CollisionPair,
    ConfigurationLimit,
    VelocityLimit,
    limit_rows,
)
from labkit.controllers.qp_settings import QPIKResult, QPIKSettings, check_targets
from labkit.controllers.qp_solver import (
    active_rows,
    conflicting_bounds,
    installed_solvers,
    objective,
    solve_qp,
)
from labkit.controllers.qp_tasks import FrameTask, IKStep, PostureTask
from labkit.errors import InfeasibleError
from labkit.robot import Command

__all__ = [
    "CollisionPair",
    "FrameTask",
    "QPIKResult",
    "PostureTask",
    "QPIK",
    "installed_solvers",
]


class QPIK(QPIKSettings):
    """Labkit's own QP IK (mink's formulation, solved with DAQP or qpsolvers).

    Takes the keyword arguments of
    :class:`~labkit.controllers.qp_settings.QPIKSettings` (``joints``,
    ``frame``, ``posture``, ``joint_limits``, ``limit_gain``,
    ``joint_ranges``, ``velocity_limits``, ``collision_pairs``, ``damping``,
    ``solver``, ``output``).

    Attributes
    ----------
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

    def __init__(self, model: mujoco.MjModel, **settings) -> None:
        super().__init__(model, **settings)
        names = self.joint_names
        self.limits: list = []
        if self.joint_limits:
            lo, hi = self.joint_range.T
            self.limits.append(ConfigurationLimit(names, lo, hi, self.limit_gain))
        self.limits.append(VelocityLimit(names, self.velocity_limits))
        self.limits.extend(self.collision_pairs)

    @property
    def n_inequalities(self) -> int:
        """Rows of all limits in mink's stacked form."""
        return sum(limit.rows for limit in self.limits)

    def solve(
        self,
        data: mujoco.MjData,
        target_pos,
        target_quat=None,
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
        dq = solve_qp(H, c, G, h, self.solver)
        if dq is None:
            self._raise_infeasible(G, h, step)
        velocity = dq / dt
        return QPIKResult(
            command=step.q + dq if self.output is Command.POSITION else velocity,
            kind=self.output,
            velocity=velocity,
            dq=dq,
            active=tuple(dict.fromkeys(names[i] for i in active_rows(G, h, dq))),
            solver=self.solver,
            n_variables=self.n,
            n_inequalities=self.n_inequalities,
            n_bounds=0,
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
        raise InfeasibleError(f"QP IK is infeasible ({self.solver} found no solution): {why}.")
