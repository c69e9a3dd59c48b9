"""Standing control of a legged robot: joint PD plus gravity compensation through the feet.

A fixed-base arm cancels gravity with its own joint torques, ``tau = h``. A
standing quadruped cannot: its trunk hangs on a free joint that no motor
drives, so the trunk's weight reaches the motors only through the ground
reaction forces ``f`` at the feet. With all feet on the ground and the robot
at rest (``qacc = 0``) the equations of motion split into

.. math::

    h_b = J_b^T f                 \\quad\\text{(the 6 base rows)}\\\\
    h_l = \\tau + J_l^T f           \\quad\\text{(the 12 leg rows)}

with ``J = [J_b  J_l]`` the stacked 3-D foot Jacobians (12 x nv) split into
base and leg columns. The standing controller picks the smallest forces
that carry the base, ``f = pinv(J_b^T) (h_b + w)``, and sends

.. math::

    \\tau = K_p (q_d - q) - K_d \\dot q + h_l - J_l^T f

i.e. :func:`labkit.controllers.joint_pd` with bias compensation and the
feed-forward ``-J_l^T f``. Without the feed-forward the PD spring alone must
carry the trunk and the robot sags by ``tau_weight / K_p``.

The optional base layer ``w`` (generalized force on the free joint) is a
spring-damper on trunk height and attitude plus damping of its sideways
velocity: the legs push on the ground so that the ground pushes the trunk
back upright. Attitude is roll and pitch only; yaw is left free.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property

import mujoco
import numpy as np
from numpy.typing import ArrayLike

from labkit.checks import finite_array
from labkit.controllers.pd import PDParams, PDResult, joint_pd
from labkit.errors import ActuatorError, InvalidInputError
from labkit.params.declared import check_declared, declared
from labkit.robot import Arm, Command, body_id, joint_bias

#: The feet of the built-in quadruped.
QUADRUPED_FEET = ("FL_foot", "FR_foot", "RL_foot", "RR_foot")


class Legs:
    """A floating-base robot's legs: the actuated joints, the trunk and the feet.

    Parameters
    ----------
    model
        The compiled model; its root body must hang on a free joint.
    feet
        Names of the foot bodies (the points that carry the robot).
    trunk
        The floating body (default: the body of the first free joint).

    Attributes
    ----------
    arm
        The 12 (or however many) actuated leg joints, as an :class:`Arm`.
    trunk_id, base_qpos, base_dof
        The trunk body and the addresses of its free joint in qpos (7) and qvel (6).
    foot_ids
        Body id of each foot.

    Raises
    ------
    ActuatorError
        The model has no free joint.
    UnknownNameError
        A foot or trunk name does not exist.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        feet: Sequence[str] = QUADRUPED_FEET,
        trunk: str | None = None,
    ) -> None:
        free = [j for j in range(model.njnt) if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE]
        if not free:
            raise ActuatorError("a standing controller needs a floating base (a free joint)")
        j = free[0]
        self.model = model
        self.trunk_id = body_id(model, trunk) if trunk is not None else int(model.jnt_bodyid[j])
        self.base_qpos = int(model.jnt_qposadr[j])
        self.base_dof = int(model.jnt_dofadr[j])
        self.foot_ids = np.array([body_id(model, f) for f in feet], dtype=int)
        self.feet = list(feet)
        self.arm = Arm(model, site=None)
        self._jac = np.zeros((3 * len(feet), model.nv))
        # Per geom: on this robot? which foot (-1: none)?
        root = model.body_rootid[self.trunk_id]
        self._robot_geom = model.body_rootid[model.geom_bodyid] == root
        self._foot_of_geom = np.full(model.ngeom, -1)
        for k, b in enumerate(self.foot_ids):
            self._foot_of_geom[model.geom_bodyid == b] = k

    def ground_contacts(self, data: mujoco.MjData) -> tuple[int, bool]:
        """How many feet touch the world, and whether any other robot geom does.

        A contact counts when exactly one of its two geoms belongs to the
        robot (the robot's own geoms do not collide with each other anyway).
        """
        ncon = int(data.ncon)
        if ncon == 0:
            return 0, False
        g = data.contact.geom[:ncon]
        mine = self._robot_geom[g]
        outside = mine[:, 0] != mine[:, 1]
        ours = np.where(mine[:, 0], g[:, 0], g[:, 1])[outside]
        foot = self._foot_of_geom[ours]
        return int(np.unique(foot[foot >= 0]).size), bool(np.any(foot < 0))

    def foot_jacobian(self, data: mujoco.MjData) -> np.ndarray:
        """Stacked world-frame translational Jacobians of the feet (3 n_feet x nv), a copy."""
        for k, b in enumerate(self.foot_ids):
            mujoco.mj_jacBody(self.model, data, self._jac[3 * k : 3 * k + 3], None, int(b))
        return self._jac.copy()

    def height(self, data: mujoco.MjData) -> float:
        """Trunk height (world z of the trunk body's origin)."""
        return float(data.xpos[self.trunk_id, 2])

    def up_in_trunk(self, data: mujoco.MjData) -> np.ndarray:
        """The world's up direction in trunk coordinates (``R^T e_z``: (0, 0, 1) when level)."""
        return data.xmat[self.trunk_id].reshape(3, 3)[2].copy()


@dataclass(frozen=True)
class StanceParams:
    """Parameters of :func:`stance_control`, declared once (docs/parameters.md)."""

    kp: float = declared(
        60.0, slider=(5.0, 300.0), log=True, unit="N m/rad", symbol="K_p", doc="joint stiffness"
    )
    damping_ratio: float = declared(1.0, symbol="ζ", doc="K_d = 2 ζ √(K_p M_ii) (PDParams)")
    kd: float | None = declared(
        None,
        optional=True,
        slider=(0.0, 10.0),
        unit="N m s/rad",
        symbol="K_d",
        doc="joint damping; None: from ζ",
    )
    bias_compensation: bool = declared(
        True, symbol="h", doc="feed forward h_l − J_lᵀ f (the feet carry the weight)"
    )
    base_layer: bool = declared(True, doc="trunk height / roll-pitch spring-damper w")
    height: float = declared(0.28, strict=True, unit="m", doc="trunk height the base layer holds")
    height_stiffness: float = declared(1000.0, unit="N/m", doc="vertical spring on the trunk")
    height_damping: float = declared(100.0, unit="N s/m", doc="vertical damper on the trunk")
    lateral_damping: float = declared(50.0, unit="N s/m", doc="horizontal damper on the trunk")
    attitude_stiffness: float = declared(300.0, unit="N m/rad", doc="roll/pitch spring")
    attitude_damping: float = declared(15.0, unit="N m s/rad", doc="roll/pitch damper")

    def __post_init__(self) -> None:
        check_declared(self)

    @cached_property
    def pd(self) -> PDParams:
        """The joint-PD part (built once per parameter set)."""
        return PDParams(
            kp=self.kp,
            kd=self.kd,
            damping_ratio=self.damping_ratio,
            bias_compensation=self.bias_compensation,
        )


@dataclass(frozen=True)
class StanceResult:
    """One standing-control step.

    Attributes
    ----------
    command, kind
        Joint torques (one per leg joint) and :attr:`Command.TORQUE`.
    foot_forces
        The planned ground reaction force at each foot, (n_feet, 3), N, world frame.
    base_wrench
        The base layer's generalized force ``w`` on the free joint (world
        force, then trunk-frame torque), zeros when off.
    pd
        The underlying :class:`PDResult` (error, feedback, clipping).
    """

    command: np.ndarray
    kind: Command
    foot_forces: np.ndarray
    base_wrench: np.ndarray
    pd: PDResult


def base_wrench(legs: Legs, data: mujoco.MjData, p: StanceParams) -> np.ndarray:
    """The base layer ``w``: height and roll/pitch spring-damper, lateral damping.

    Free-joint coordinates: the first three entries are a world-frame force,
    the last three a torque in the trunk frame (MuJoCo's free-joint velocity
    convention). The attitude error is the rotation, in the trunk frame, that
    turns the trunk's z axis onto the world's up direction ``u = R^T e_z``:
    axis ``e_z x u``, angle ``acos(u_z)``.
    """
    v = data.qvel[legs.base_dof : legs.base_dof + 6]
    w = np.zeros(6)
    w[:2] = -p.lateral_damping * v[:2]
    w[2] = p.height_stiffness * (p.height - legs.height(data)) - p.height_damping * v[2]
    u = legs.up_in_trunk(data)
    axis = np.array([-u[1], u[0], 0.0])  # e_z x u
    s = math.hypot(u[0], u[1])
    rot = axis / s * math.atan2(s, u[2]) if s > 1e-12 else np.zeros(3)
    w[3:5] = p.attitude_stiffness * rot[:2] - p.attitude_damping * v[3:5]
    return w


def stance_control(
    legs: Legs, data: mujoco.MjData, q_des: ArrayLike, params: StanceParams | None = None
) -> StanceResult:
    """Standing torques towards the leg posture ``q_des`` (pure; never writes ``data``).

    Parameters
    ----------
    legs
        The robot's :class:`Legs`.
    data
        Current state after ``mj_forward`` / ``mj_step``.
    q_des
        Desired leg joint positions, in ``legs.arm`` order.
    params
        :class:`StanceParams`.

    Raises
    ------
    InvalidInputError
        NaN/inf or wrong-length ``q_des``, or feet that cannot carry the trunk
        (kinematics not computed, feet on one line); ``data`` is untouched.
    """
    p = params or StanceParams()
    q_des = finite_array("desired joint positions", q_des, legs.arm.n)
    n_feet = len(legs.foot_ids)
    w = base_wrench(legs, data, p) if p.base_layer else np.zeros(6)
    if p.bias_compensation or p.base_layer:
        jac = legs.foot_jacobian(data)
        b = slice(legs.base_dof, legs.base_dof + 6)
        h_b = joint_bias(legs.model, data)[b] if p.bias_compensation else np.zeros(6)
        # The smallest foot forces whose generalized force on the base is h_b + w:
        # f = A^T (A A^T)^-1 (h_b + w) with A = J_b^T (6 x 3 n_feet, full row
        # rank for three or more feet not on one line).
        a = jac[:, b].T
        try:
            f = a.T @ np.linalg.solve(a @ a.T, h_b + w)
        except np.linalg.LinAlgError:
            raise InvalidInputError(
                "the feet cannot carry the trunk: their Jacobians are rank-deficient; "
                "run mj_forward before the controller, and use at least three feet "
                "not on one line"
            ) from None
        tau_ff = -jac[:, legs.arm.dof_adr].T @ f
    else:
        f = np.zeros(3 * n_feet)
        tau_ff = np.zeros(legs.arm.n)
    pd = joint_pd(legs.arm, data, q_des, p.pd, tau_ff=tau_ff)
    return StanceResult(
        command=pd.command,
        kind=pd.kind,
        foot_forces=f.reshape(n_feet, 3),
        base_wrench=w,
        pd=pd,
    )
