"""The robot layer: actuator semantics, arm joints, frames, errors, Jacobians.

Controllers never index ``qpos[-nu:]``: they go actuator -> joint ->
``jnt_qposadr`` / ``jnt_dofadr`` through an :class:`Arm`, which also maps a
controller's output (joint torque, joint position target or joint velocity)
onto ``data.ctrl`` according to each actuator's real semantics.
"""

from __future__ import annotations

import enum
from collections.abc import Sequence
from dataclasses import dataclass

import mujoco
import numpy as np
from numpy.typing import ArrayLike

from labkit.checks import finite_array, positive
from labkit.errors import ActuatorError, InvalidInputError, UnknownNameError


class ActuatorKind(str, enum.Enum):
    """What an actuator does with its control signal."""

    TORQUE = "torque"  # force = gain * ctrl, no bias: a motor
    POSITION = "position"  # force = kp * (ctrl - q) - kv * qdot: a position servo
    VELOCITY = "velocity"  # force = kv * (ctrl - qdot): a velocity servo
    OTHER = "other"  # anything else (muscles, general affine maps, dynamics)


class Command(str, enum.Enum):
    """What a controller outputs, one value per arm joint."""

    TORQUE = "torque"
    POSITION = "position"
    VELOCITY = "velocity"

    @classmethod
    def _missing_(cls, value: object) -> Command:
        # Command("tourque") raises a labkit error (a ValueError) naming the choices.
        raise InvalidInputError(
            f"unknown command kind {value!r}; use one of: {', '.join(c.value for c in cls)}"
        )


_FITS = {
    Command.TORQUE: ActuatorKind.TORQUE,
    Command.POSITION: ActuatorKind.POSITION,
    Command.VELOCITY: ActuatorKind.VELOCITY,
}

_SCALAR_JOINTS = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))

_TRN_NAMES = {
    mujoco.mjtTrn.mjTRN_JOINT: "joint",
    mujoco.mjtTrn.mjTRN_JOINTINPARENT: "joint",
    mujoco.mjtTrn.mjTRN_TENDON: "tendon",
    mujoco.mjtTrn.mjTRN_SITE: "site",
    mujoco.mjtTrn.mjTRN_SLIDERCRANK: "slider-crank",
    mujoco.mjtTrn.mjTRN_BODY: "body",
}


@dataclass(frozen=True)
class ActuatorInfo:
    """One actuator as the controllers see it."""

    id: int
    name: str
    transmission: str  # "joint", "tendon", "site", "body", "slider-crank"
    joint: str | None  # the driven joint's name, for joint transmissions
    joint_id: int  # -1 when not a joint transmission
    qpos_adr: int  # -1 when not a joint transmission
    dof_adr: int  # -1 when not a joint transmission
    kind: ActuatorKind
    gear: float
    kp: float  # position gain (position servos), else 0
    kv: float  # velocity gain (servos), else 0
    ctrl_range: tuple[float, float] | None  # None when unlimited
    force_range: tuple[float, float] | None
    gain: float = 1.0  # force per unit ctrl of a torque actuator (1 for <motor>)

    @property
    def joint_space(self) -> bool:
        """True when the actuator drives one scalar (hinge or slide) joint."""
        return self.joint_id >= 0


def _classify(model: mujoco.MjModel, i: int) -> tuple[ActuatorKind, float, float]:
    if model.actuator_gear[i, 0] == 0:  # transmits nothing (and would divide by zero)
        return ActuatorKind.OTHER, 0.0, 0.0
    gain_t = int(model.actuator_gaintype[i])
    bias_t = int(model.actuator_biastype[i])
    dyn_t = int(model.actuator_dyntype[i])
    gain = model.actuator_gainprm[i]
    bias = model.actuator_biasprm[i]
    if dyn_t != int(mujoco.mjtDyn.mjDYN_NONE) or gain_t != int(mujoco.mjtGain.mjGAIN_FIXED):
        return ActuatorKind.OTHER, 0.0, 0.0
    if bias_t == int(mujoco.mjtBias.mjBIAS_NONE):
        # A zero gain makes no force at all: not something a torque can be sent to.
        kind = ActuatorKind.TORQUE if gain[0] != 0 else ActuatorKind.OTHER
        return kind, 0.0, 0.0
    if bias_t == int(mujoco.mjtBias.mjBIAS_AFFINE) and bias[0] == 0:
        g = gain[0]
        # Position servo: gain kp, bias (0, -kp, -kv).
        if g > 0 and np.isclose(bias[1], -g) and bias[2] <= 0:
            return ActuatorKind.POSITION, float(g), float(-bias[2])
        # Velocity servo: gain kv, bias (0, 0, -kv).
        if g > 0 and bias[1] == 0 and np.isclose(bias[2], -g):
            return ActuatorKind.VELOCITY, 0.0, float(g)
    return ActuatorKind.OTHER, 0.0, 0.0


def actuator_map(model: mujoco.MjModel) -> list[ActuatorInfo]:
    """Describe every actuator of ``model`` (transmission, joint, semantics, ranges)."""
    out = []
    for i in range(model.nu):
        trn = mujoco.mjtTrn(model.actuator_trntype[i])
        kind, kp, kv = _classify(model, i)
        joint_id = qadr = dadr = -1
        joint_name = None
        if _TRN_NAMES.get(trn) == "joint":
            j = int(model.actuator_trnid[i, 0])
            jtype = int(model.jnt_type[j])
            joint_name = model.joint(j).name
            if jtype in _SCALAR_JOINTS:
                joint_id, qadr, dadr = j, int(model.jnt_qposadr[j]), int(model.jnt_dofadr[j])
        ctrl = (
            tuple(map(float, model.actuator_ctrlrange[i]))
            if model.actuator_ctrllimited[i]
            else None
        )
        force = (
            tuple(map(float, model.actuator_forcerange[i]))
            if model.actuator_forcelimited[i]
            else None
        )
        out.append(
            ActuatorInfo(
                id=i,
                name=model.actuator(i).name or f"actuator{i}",
                transmission=_TRN_NAMES.get(trn, str(trn)),
                joint=joint_name,
                joint_id=joint_id,
                qpos_adr=qadr,
                dof_adr=dadr,
                kind=kind,
                gear=float(model.actuator_gear[i, 0]),
                kp=kp,
                kv=kv,
                ctrl_range=ctrl,  # type: ignore[arg-type]
                force_range=force,  # type: ignore[arg-type]
                gain=float(model.actuator_gainprm[i, 0]),
            )
        )
    return out


def _name2id(model: mujoco.MjModel, objtype: mujoco.mjtObj, name: str, what: str) -> int:
    i = mujoco.mj_name2id(model, objtype, name)
    if i < 0:
        count = {
            mujoco.mjtObj.mjOBJ_SITE: model.nsite,
            mujoco.mjtObj.mjOBJ_BODY: model.nbody,
            mujoco.mjtObj.mjOBJ_JOINT: model.njnt,
            mujoco.mjtObj.mjOBJ_ACTUATOR: model.nu,
        }[objtype]
        valid = [mujoco.mj_id2name(model, objtype, k) for k in range(count)]
        valid = [v for v in valid if v]
        raise UnknownNameError(f"no {what} named {name!r}; the model has: {', '.join(valid)}")
    return i


def site_id(model: mujoco.MjModel, name: str) -> int:
    """Return a site's id, or raise :class:`UnknownNameError` listing the sites."""
    return _name2id(model, mujoco.mjtObj.mjOBJ_SITE, name, "site")


def body_id(model: mujoco.MjModel, name: str) -> int:
    """Return a body's id, or raise :class:`UnknownNameError` listing the bodies."""
    return _name2id(model, mujoco.mjtObj.mjOBJ_BODY, name, "body")


def joint_id(model: mujoco.MjModel, name: str) -> int:
    """Return a joint's id, or raise :class:`UnknownNameError` listing the joints."""
    return _name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name, "joint")


def mocap_id(model: mujoco.MjModel, body: str) -> int:
    """Return the mocap index of a mocap body (for ``data.mocap_pos``)."""
    b = body_id(model, body)
    m = int(model.body_mocapid[b])
    if m < 0:
        raise UnknownNameError(f"body {body!r} is not a mocap body; mark it mocap='true'")
    return m


class Arm:
    """The actuated scalar joints a joint-space controller drives.

    Parameters
    ----------
    model
        The compiled model.
    joints
        Joint names, in the order the controller's vectors use. ``None`` takes
        every joint driven by a joint-transmission actuator, in actuator order
        (so the Menagerie Panda's tendon gripper is left out).
    site
        The tool site for task-space controllers (may be ``None``).

    Attributes
    ----------
    joint_names, qpos_adr, dof_adr, actuator_ids
        One entry per arm joint. A joint driven by several joint actuators
        (say a position and a velocity servo) uses the first of them.

    Raises
    ------
    UnknownNameError
        A joint or site name does not exist.
    ActuatorError
        A joint is not a hinge/slide joint or has no joint-space actuator.
    InvalidInputError
        ``joints`` names a joint twice.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        joints: Sequence[str] | None = None,
        site: str | None = "attachment_site",
    ) -> None:
        self.model = model
        self.actuators = actuator_map(model)
        # One actuator per joint: the first in actuator order (a joint driven by
        # several, e.g. a position and a velocity servo, is listed once).
        by_joint: dict[int, ActuatorInfo] = {}
        for a in self.actuators:
            if a.joint_space:
                by_joint.setdefault(a.joint_id, a)
        if joints is None:
            joints = [a.joint for a in by_joint.values()]  # type: ignore[misc]
            if not joints:
                others = ", ".join(f"{a.name} ({a.transmission})" for a in self.actuators)
                raise ActuatorError(
                    f"the model has no actuator on a hinge or slide joint (actuators: "
                    f"{others or 'none'}); joint-space controllers need joint actuators"
                )
        if isinstance(joints, str):  # one joint name, not a sequence of characters
            joints = [joints]
        ids = [joint_id(model, j) for j in joints]
        if len(set(ids)) != len(ids):
            raise InvalidInputError(f"joints lists a joint twice: {list(joints)}")
        for name, j in zip(joints, ids, strict=True):
            if int(model.jnt_type[j]) not in _SCALAR_JOINTS:
                raise ActuatorError(
                    f"joint {name!r} is not a hinge or slide joint; an Arm holds scalar joints only"
                )
            if j not in by_joint:
                tendon_like = [a.name for a in self.actuators if not a.joint_space]
                raise ActuatorError(
                    f"joint {name!r} has no joint-space actuator"
                    + (f" (not joint-space: {', '.join(tendon_like)})" if tendon_like else "")
                )
        self.joint_names: list[str] = list(joints)
        self.joint_ids = np.array(ids, dtype=int)
        self.qpos_adr = model.jnt_qposadr[self.joint_ids].astype(int)
        self.dof_adr = model.jnt_dofadr[self.joint_ids].astype(int)
        self.actuator_ids = np.array([by_joint[j].id for j in ids], dtype=int)
        self.kinds = [by_joint[j].kind for j in ids]
        # Per-joint actuator constants for ctrl_for (unlimited ctrl: +-inf).
        acts = [by_joint[j] for j in ids]
        self._gear = np.array([a.gear for a in acts])
        self._gear_gain = np.array([a.gear * a.gain for a in acts])
        self._ctrl_lo = np.array([a.ctrl_range[0] if a.ctrl_range else -np.inf for a in acts])
        self._ctrl_hi = np.array([a.ctrl_range[1] if a.ctrl_range else np.inf for a in acts])
        # The arm actuators each command kind does not fit, for ctrl_for's error.
        self._misfits = {
            c: [f"{a.name} ({a.kind.value})" for a in acts if a.kind != _FITS[c]] for c in Command
        }
        self.site = site
        self.site_id = site_id(model, site) if site is not None else -1
        limited = model.jnt_limited[self.joint_ids].astype(bool)
        rng = model.jnt_range[self.joint_ids].copy()
        rng[~limited] = (-np.inf, np.inf)
        self.joint_range = rng
        self.q_home = model.qpos0[self.qpos_adr].copy()

    @property
    def n(self) -> int:
        """Number of arm joints."""
        return len(self.joint_names)

    def q(self, data: mujoco.MjData) -> np.ndarray:
        """Arm joint positions (a copy)."""
        return data.qpos[self.qpos_adr].copy()

    def qdot(self, data: mujoco.MjData) -> np.ndarray:
        """Arm joint velocities (a copy)."""
        return data.qvel[self.dof_adr].copy()

    def keyframe_q(self, key: str) -> np.ndarray:
        """Arm joint positions stored in a named keyframe."""
        k = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_KEY, key)
        if k < 0:
            names = [self.model.key(i).name for i in range(self.model.nkey)]
            raise UnknownNameError(f"no keyframe named {key!r}; the model has: {', '.join(names)}")
        return self.model.key_qpos[k][self.qpos_adr].copy()

    def jacobian(
        self, data: mujoco.MjData, site: str | None = None, *, rows: int = 6, full: bool = False
    ) -> np.ndarray:
        """World-aligned Jacobian of ``site`` (default: the tool), linear rows first.

        ``rows`` 3 (position) or 6; ``full=False`` gives ``rows x n`` over the
        arm's dofs, ``full=True`` ``rows x nv`` with the columns outside the
        arm zeroed (only the arm is commanded; other dofs enter through ``M⁻¹``).
        Needs kinematics (``mj_forward``, or ``mj_kinematics`` + ``mj_comPos``).
        """
        if rows not in (3, 6):
            raise InvalidInputError(f"a site Jacobian has 3 or 6 rows, got rows={rows}")
        sid = self.site_id if site is None else site_id(self.model, site)
        jac = np.zeros((6, self.model.nv))
        mujoco.mj_jacSite(self.model, data, jac[:3], jac[3:], sid)
        if not full:
            return jac[:rows, self.dof_adr]
        out = np.zeros((rows, self.model.nv))
        out[:, self.dof_adr] = jac[:rows, self.dof_adr]
        return out

    def bias(self, data: mujoco.MjData, *, springs: bool = True) -> np.ndarray:
        """Bias forces the arm's actuators must supply to hold still, at the arm dofs.

        :func:`joint_bias` at the arm's dofs: ``qfrc_bias`` (gravity, Coriolis,
        centrifugal) less the gravity compensation the model already applies
        itself (``qfrc_gravcomp``, non-zero only for bodies compiled with
        ``gravcomp``; adding raw ``qfrc_bias`` would compensate gravity twice)
        and, with ``springs=True``, less the joint and tendon spring forces.
        """
        return joint_bias(self.model, data, springs=springs)[self.dof_adr]

    def mass_matrix(self, data: mujoco.MjData) -> np.ndarray:
        """The arm's block of the joint-space inertia matrix (after ``mj_forward``)."""
        return mass_matrix(self.model, data)[np.ix_(self.dof_adr, self.dof_adr)]

    def ctrl_for(self, command: ArrayLike, kind: Command | str, ctrl: np.ndarray) -> np.ndarray:
        """Return a new ``ctrl`` vector with the arm's actuators set from ``command``.

        Parameters
        ----------
        command
            One value per arm joint: torque (N m or N), position target or
            velocity target.
        kind
            What ``command`` is (:class:`Command`).
        ctrl
            The current ``data.ctrl``; actuators outside the arm keep their value.

        Raises
        ------
        ActuatorError
            When an arm actuator's semantics do not fit ``kind`` (for example
            torques sent to position servos).
        InvalidInputError
            When ``command`` has the wrong length or holds NaN.
        """
        kind = Command(kind)
        cmd = finite_array(f"{kind.value} command", command, self.n)
        want = _FITS[kind]
        wrong = self._misfits[kind]
        if wrong:
            raise ActuatorError(
                f"a {kind.value} command needs {want.value} actuators, but these arm actuators "
                f"are not: {', '.join(wrong)}; load the model variant with {want.value} "
                f"actuators or use a controller that outputs what they take"
            )
        if kind is Command.TORQUE:
            # joint torque = gear * gain * ctrl (gain is 1 for a <motor>)
            u = cmd / self._gear_gain
        else:
            # A servo acts on the actuator length gear * q, so its target
            # (position or velocity) is in those units too.
            u = cmd * self._gear
        out = np.array(ctrl, dtype=float, copy=True)
        out[self.actuator_ids] = np.minimum(np.maximum(u, self._ctrl_lo), self._ctrl_hi)
        return out

    def apply(self, data: mujoco.MjData, command: ArrayLike, kind: Command | str) -> None:
        """Write ``command`` into ``data.ctrl`` (the session's thread calls this)."""
        data.ctrl[:] = self.ctrl_for(command, kind, data.ctrl)

    def integrated(
        self, qpos: ArrayLike, qdot: ArrayLike, dt: float, *, clip: bool = False
    ) -> np.ndarray:
        """Arm joint positions ``q ⊕ qdot·dt`` (``clip``: to the ranges); ``qpos`` is not modified.

        ``mj_integratePos`` on a copy of the full ``qpos``, ``qdot`` at the arm's
        dofs and zeros elsewhere: right when free or ball joints sit elsewhere.
        """
        qvel = np.zeros(self.model.nv)
        qvel[self.dof_adr] = finite_array("joint velocity", qdot, self.n)
        out = np.array(qpos, dtype=float)
        mujoco.mj_integratePos(self.model, out, qvel, positive("dt", dt))
        q = out[self.qpos_adr]
        return np.clip(q, self.joint_range[:, 0], self.joint_range[:, 1]) if clip else q

    def integrate(self, data: mujoco.MjData, qdot: ArrayLike, dt: float) -> None:
        """:meth:`integrated` into ``data``, then ``mj_forward`` (mink's ``integrate_inplace``)."""
        data.qpos[self.qpos_adr] = self.integrated(data.qpos, qdot, dt)
        mujoco.mj_forward(self.model, data)


def site_pose(
    model: mujoco.MjModel, data: mujoco.MjData, site: int | str
) -> tuple[np.ndarray, np.ndarray]:
    """Return a site's world position (3,) and quaternion (4, w x y z), as copies."""
    sid = site_id(model, site) if isinstance(site, str) else site
    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, data.site_xmat[sid])
    return data.site_xpos[sid].copy(), quat


def orientation_error(quat: ArrayLike, target_quat: ArrayLike) -> np.ndarray:
    """Rotation vector (world frame) that turns ``quat`` into ``target_quat``.

    It is ``quat2vel(target * conj(quat))``, the world-frame angular error, so
    it pairs with the world-aligned rotational Jacobian of ``mj_jacSite``.
    The quaternions need not be unit: ``mju_quat2Vel`` takes the angle as
    ``2 atan2(|v|, w)``, which a positive scale does not change.
    """
    conj = np.empty(4)
    mujoco.mju_negQuat(conj, np.ascontiguousarray(quat, dtype=float))
    diff = np.empty(4)
    mujoco.mju_mulQuat(diff, np.ascontiguousarray(target_quat, dtype=float), conj)
    if diff[0] < 0:  # take the short way round
        diff = -diff
    err = np.empty(3)
    mujoco.mju_quat2Vel(err, diff, 1.0)
    return err


def pose_error(
    pos: ArrayLike, quat: ArrayLike, target_pos: ArrayLike, target_quat: ArrayLike
) -> np.ndarray:
    """6-D pose error [target_pos - pos, orientation_error(quat, target_quat)].

    Raises
    ------
    InvalidInputError
        If the target holds NaN or infinity or has the wrong shape.
    """
    tp = finite_array("target position", target_pos, 3)
    tq = finite_array("target quaternion", target_quat, 4)
    if tq @ tq < 1e-18:  # |q| < 1e-9
        raise InvalidInputError("target quaternion has zero norm; pass a unit quaternion")
    err = np.empty(6)
    err[:3] = tp - np.asarray(pos, dtype=float)
    err[3:] = orientation_error(quat, tq)
    return err


def mass_matrix(model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
    """Dense nv x nv joint-space inertia ``M(q)`` from ``mj_fullM`` (after ``mj_forward``)."""
    full = np.zeros((model.nv, model.nv))
    try:
        mujoco.mj_fullM(model, data, full)  # mujoco >= 4 reads the inertia from data
    except TypeError:  # mujoco 3: mj_fullM(model, dst, qM)
        mujoco.mj_fullM(model, full, data.qM)
    return full


def joint_bias(
    model: mujoco.MjModel, data: mujoco.MjData, *, springs: bool = True, damping: bool = False
) -> np.ndarray:
    """The forces a controller must cancel, ``h`` (nv,), so that ``M q̈ ≈ τ`` at rest.

    ``qfrc_bias`` (gravity, Coriolis, centrifugal), minus the passive forces
    MuJoCo already applies or that the controller should cancel:

    * always the gravity-compensation force ``qfrc_gravcomp`` (a model compiled
      with gravcomp already cancels gravity, so adding all of ``qfrc_bias``
      would compensate it twice);
    * with ``springs=True`` the joint and tendon spring forces
      ``qfrc_spring`` (potential forces, like gravity: the Menagerie iiwa14
      copy used in the course has two spring tendons that pull the arm off a
      static target otherwise);
    * with ``damping=True`` the passive damping ``qfrc_damper`` (usually left
      alone: it only helps, and the integrator treats it implicitly).
    """
    h = data.qfrc_bias.copy()
    if model.ngravcomp:
        h -= data.qfrc_gravcomp
    if springs:
        h -= data.qfrc_spring
    if damping:
        h -= data.qfrc_damper
    return h
