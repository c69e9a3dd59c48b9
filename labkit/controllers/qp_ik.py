"""QP inverse kinematics: labkit's own solver, with mink's formulation (S2.3, S2.12).

Differential IK as a quadratic program over a joint *displacement* ``dq``
(the arm's dofs only), exactly as mink 1.3 builds it:

.. math::

    \\min_{dq} \\tfrac12 dq^T H dq + c^T dq \\quad
    H = \\sum_i (W_i J_i)^T (W_i J_i) + \\text{damping}\\, I

* frame task: body-frame twist error ``e = log(T_site^-1 T_target)`` (SE(3)
  right-minus), Jacobian ``-jlog(T_target^-1 T_site) J_body``, weights
  ``W = diag(position_cost x3, orientation_cost x3)``, feedback ``gain``
  (like mink, ``jlog`` is taken as the identity when the rotation error is
  below 1e-5 rad);
* posture task: ``e = q - q_posture``, ``J = I``, weight ``cost``;
* joint limits: ``-gain (q - q_min) <= dq <= gain (q_max - q)`` (gain 0.95);
* velocity limits: ``-dt v_max <= dq <= dt v_max``;
* collision pairs (optional): ``-n^T (J_2 - J_1) dq <= gain (d - d_min)`` from
  ``mujoco.mj_geomDistance``, only for pairs closer than a detection distance.

The returned velocity is ``dq / dt``. Joint and velocity limits are both box
constraints on ``dq``, so they are merged into one box (the tighter bound per
side wins); the feasible set is the same as mink's stacked rows, and the
active-constraint report still says which one binds.

One deliberate difference from mink: mink's ``CollisionAvoidanceLimit`` bounds
the displacement by ``gain (d - d_min) / dt``, which mixes a velocity into a
displacement bound and lets geoms approach ``1/dt`` times faster than the gain
suggests. Here the bound is ``gain (d - d_min)``, consistent with ``dq``.

API summary
-----------
``FrameTask(site, position_cost, orientation_cost, gain, lm_damping)``
    The end-effector task's settings.
``PostureTask(cost, target=None, gain)``
    Joint-space regulariser towards ``target`` (default: the ``home`` keyframe).
``CollisionPair(geom1, geom2, d_min, detection_distance, gain)``
    One geom pair kept apart by linearised rows.
``QPIK(model, *, joints, frame, posture, joint_limits, limit_gain, joint_ranges,
velocity_limits, collision_pairs, damping, solver)``
    Built once (arrays precomputed); ``QPIK.solve(data, target_pos,
    target_quat, dt) -> QPIKResult`` is the per-step call. Pure: it reads
    ``data`` and never writes it.
``qp_ik(model, data, target_pos, target_quat, dt, **settings) -> QPIKResult``
    One-shot convenience (builds a :class:`QPIK` each call).
``QPIKResult``
    ``velocity``, ``dq``, ``active`` (names such as ``"joint4:upper"``,
    ``"joint2:velocity+"``, ``"collision:a|b"``), ``solver``, QP sizes,
    ``task_error``, ``joint_names``. Shared with :mod:`labkit.controllers.mink_ik`.
``installed_solvers() -> list[str]``
    QP solvers qpsolvers can use here.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from ctypes import c_int
from dataclasses import dataclass

import daqp as _daqp
import mujoco
import numpy as np

from labkit.checks import finite_array, positive
from labkit.controllers._common import posture as posture_target
from labkit.errors import InfeasibleError, InvalidInputError, UnknownNameError
from labkit.robot import Arm, Command

__all__ = [
    "CollisionPair",
    "FrameTask",
    "QPIKResult",
    "PostureTask",
    "QPIK",
    "installed_solvers",
    "qp_ik",
]

_INF = 1e30  # DAQP treats |bound| >= 1e30 as no bound
_EPS = 1e-10  # mink's small-angle threshold (lie/_lie_ops_c.c)


# --------------------------------------------------------------------------- settings


@dataclass(frozen=True)
class FrameTask:
    """Settings of the end-effector (site) pose task.

    Parameters
    ----------
    site
        The MuJoCo site to drive.
    position_cost, orientation_cost
        Weights of the position and orientation error (scalar or 3 values);
        0 turns that part off.
    gain
        Task gain in [0, 1]: the fraction of the error to remove per step.
    lm_damping
        Levenberg-Marquardt damping scaled by the squared weighted error.
    """

    site: str = "attachment_site"
    position_cost: float | Sequence[float] = 1.0
    orientation_cost: float | Sequence[float] = 1.0
    gain: float = 1.0
    lm_damping: float = 0.0


@dataclass(frozen=True)
class PostureTask:
    """Settings of the joint-space posture (regularisation) task.

    Parameters
    ----------
    cost
        Weight per arm joint (scalar or one per joint).
    target
        Posture to pull towards, one value per arm joint; ``None`` uses the
        model's ``home`` keyframe, else its ``qpos0``.
    gain
        Task gain in [0, 1].
    """

    cost: float | Sequence[float] = 1e-2
    target: Sequence[float] | None = None
    gain: float = 1.0


@dataclass(frozen=True)
class CollisionPair:
    """A geom pair kept at least ``d_min`` apart by a linearised constraint row.

    Parameters
    ----------
    geom1, geom2
        Geom names.
    d_min
        Minimum distance to keep (m).
    detection_distance
        Rows are added only while the pair is closer than this (m); it must
        exceed ``d_min`` by more than one step's motion.
    gain
        Fraction of the gap ``d - d_min`` the pair may close per step.
    """

    geom1: str
    geom2: str
    d_min: float = 0.005
    detection_distance: float = 0.05
    gain: float = 0.85

    @property
    def name(self) -> str:
        """The name used in :attr:`QPIKResult.active`."""
        return f"collision:{self.geom1}|{self.geom2}"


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
        Decision variables (arm dofs).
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


def installed_solvers() -> list[str]:
    """Return the QP solvers qpsolvers can use on this machine, sorted."""
    import qpsolvers

    return sorted(qpsolvers.available_solvers)


def _output(kind: Command | str) -> Command:
    out = Command(kind)
    if out is Command.TORQUE:
        raise InvalidInputError(
            "QP IK outputs joint position targets or velocities, not torques; use "
            "labkit.controllers.opspace for torque-controlled arms"
        )
    return out


def _check_solver(name: str) -> str:
    solvers = installed_solvers()
    if name not in solvers:
        raise UnknownNameError(
            f"QP solver {name!r} is not installed; installed solvers: {', '.join(solvers)} "
            f"(install more with `pip install labkit[solvers]`)"
        )
    return name


def _vector(name: str, value, n: int) -> np.ndarray:
    arr = np.atleast_1d(finite_array(name, value))
    if arr.shape == (1,):
        arr = np.full(n, float(arr[0]))
    if arr.shape != (n,):
        raise InvalidInputError(f"{name} must be a scalar or have {n} values, got {arr.shape}")
    return arr


def _gain(name: str, value: float, *, allow_zero: bool = True) -> float:
    g = float(finite_array(name, value))
    if not ((0.0 <= g if allow_zero else 0.0 < g) and g <= 1.0):
        raise InvalidInputError(f"{name} must be in {'[0' if allow_zero else '(0'}, 1], got {g}")
    return g


def _finite_fast(name: str, value, n: int) -> np.ndarray:
    """``finite_array(name, value, n)`` with a cheap test first (the per-step path)."""
    try:
        arr = np.asarray(value, dtype=float)
        if arr.shape == (n,) and math.isfinite(arr.sum()):
            return arr
    except (TypeError, ValueError):
        pass
    return finite_array(name, value, n)  # words the error (or passes a sum overflow)


def _check_targets(target_pos, target_quat, dt) -> tuple[np.ndarray, np.ndarray | None, float]:
    """A step's target position, unit target quaternion (or None) and dt, validated.

    Raises
    ------
    InvalidInputError
        NaN/inf, wrong shapes, a zero quaternion or a non-positive dt.
    """
    tp = _finite_fast("target position", target_pos, 3)
    tq = None
    if target_quat is not None:
        tq = _finite_fast("target quaternion", target_quat, 4)
        nrm = math.sqrt(float(tq @ tq))
        if nrm < 1e-9:
            raise InvalidInputError("target quaternion has zero norm; pass a unit quaternion")
        tq = tq / nrm
    if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
        dt = positive("dt", dt)
    return tp, tq, float(dt)


# --------------------------------------------------------------------------- SE(3) helpers
# Scalar Python on 3-vectors: for 3 x 3 work this beats NumPy's per-call overhead.


def _se3_error_jlog(qb, pb, qt, pt) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """mink's frame-task error and log Jacobian, from site pose and target pose.

    Parameters
    ----------
    qb, pb
        Site quaternion (w, x, y, z) and position.
    qt, pt
        Unit target quaternion and target position.

    Returns
    -------
    e : (6,) array
        ``log(T_b^-1 T_t)``, the body-frame twist [v, w] from site to target.
    L : (3, 3) array
        SO(3) left-Jacobian inverse of ``e[3:]``.
    M : (3, 3) array
        Upper-right block of ``jlog(T_t^-1 T_b) = [[L, M], [0, L]]``.
    """
    b0, b1, b2, b3 = qb.tolist()  # Python floats: one call instead of four
    w, x, y, z = qt.tolist()
    x, y, z = -x, -y, -z  # conj(q_t)
    # q_tb = conj(q_t) q_b (Hamilton product).
    r0 = w * b0 - x * b1 - y * b2 - z * b3
    r1 = w * b1 + x * b0 + y * b3 - z * b2
    r2 = w * b2 - x * b3 + y * b0 + z * b1
    r3 = w * b3 + x * b2 - y * b1 + z * b0
    # p_tb = conj(q_t) (p_b - p_t) conj(q_t)^-1.
    d0, d1, d2 = (pb - pt).tolist()
    tx, ty, tz = 2.0 * (y * d2 - z * d1), 2.0 * (z * d0 - x * d2), 2.0 * (x * d1 - y * d0)
    p0 = d0 + w * tx + (y * tz - z * ty)
    p1 = d1 + w * ty + (z * tx - x * tz)
    p2 = d2 + w * tz + (x * ty - y * tx)
    # SO(3) log of q_tb (w >= 0: the short way round).
    if r0 < 0.0:
        r0, r1, r2, r3 = -r0, -r1, -r2, -r3
    nv = math.sqrt(r1 * r1 + r2 * r2 + r3 * r3)
    if nv < _EPS:
        w0 = w1 = w2 = 0.0
    else:
        k = 2.0 * math.atan2(nv, r0) / nv
        w0, w1, w2 = k * r1, k * r2, k * r3
    t2 = w0 * w0 + w1 * w1 + w2 * w2
    # V^-1 p = p - (w x p) / 2 + coeff (w (w.p) - |w|^2 p).
    if t2 < _EPS:
        coeff = 1.0 / 12.0
    else:
        half = 0.5 * math.sqrt(t2)
        coeff = (1.0 - half * math.cos(half) / math.sin(half)) / t2
    wp = w0 * p0 + w1 * p1 + w2 * p2
    c0, c1, c2 = w1 * p2 - w2 * p1, w2 * p0 - w0 * p2, w0 * p1 - w1 * p0
    v0 = p0 - 0.5 * c0 + coeff * (w0 * wp - t2 * p0)
    v1 = p1 - 0.5 * c1 + coeff * (w1 * wp - t2 * p1)
    v2 = p2 - 0.5 * c2 + coeff * (w2 * wp - t2 * p2)
    # The error is log(T_bt) = -log(T_tb) = (a, b); jlog(T_tb) = ljacinv(a, b).
    a0, a1, a2, e0, e1, e2 = -v0, -v1, -v2, -w0, -w1, -w2
    if t2 < _EPS:
        # mink returns an identity jlog below this angle, dropping the
        # translation coupling M = -[a]x / 2; mirrored so both back ends agree.
        return np.array([a0, a1, a2, e0, e1, e2]), np.eye(3), np.zeros((3, 3))
    theta = math.sqrt(t2)
    st, ct = math.sin(theta), math.cos(theta)
    beta = (1.0 - theta * st / (2.0 * (1.0 - ct))) / t2
    t4 = t2 * t2
    B = (theta - st) / (t2 * theta)
    C = (1.0 - 0.5 * t2 - ct) / t4
    D = (2.0 * theta - 3.0 * st + theta * ct) / (2.0 * t4 * theta)
    # L = I + beta (b b^T - |b|^2 I) - [b]x / 2.
    L = np.array(
        [
            [1.0 + beta * (e0 * e0 - t2), beta * e0 * e1 + 0.5 * e2, beta * e0 * e2 - 0.5 * e1],
            [beta * e1 * e0 - 0.5 * e2, 1.0 + beta * (e1 * e1 - t2), beta * e1 * e2 + 0.5 * e0],
            [beta * e2 * e0 + 0.5 * e1, beta * e2 * e1 - 0.5 * e0, 1.0 + beta * (e2 * e2 - t2)],
        ]
    )
    # Q (Sola et al. eq. 180) with the skew products written out:
    # Q = [a]x/2 + B (a b^T + b a^T - 2 ab I - ab [b]x)
    #     - C (s b^T - b s^T - 2 |b|^2 [a]x + 3 ab [b]x) - 2 D ab (b b^T - |b|^2 I),
    # with ab = a.b and s = a x b.
    ab = a0 * e0 + a1 * e1 + a2 * e2
    s0, s1, s2 = a1 * e2 - a2 * e1, a2 * e0 - a0 * e2, a0 * e1 - a1 * e0
    hA = 0.5 + 2.0 * C * t2  # coefficient of [a]x
    kB = -B * ab - 3.0 * C * ab  # coefficient of [b]x
    dI = -2.0 * B * ab + 2.0 * D * ab * t2  # coefficient of I
    d2 = -2.0 * D * ab  # coefficient of b b^T

    def p(ai, bi, si, aj, bj, sj):  # the outer-product part of Q[i, j]
        return B * (ai * bj + bi * aj) - C * (si * bj - bi * sj) + d2 * bi * bj

    Q = np.array(
        [
            [
                p(a0, e0, s0, a0, e0, s0) + dI,
                p(a0, e0, s0, a1, e1, s1) - hA * a2 - kB * e2,
                p(a0, e0, s0, a2, e2, s2) + hA * a1 + kB * e1,
            ],
            [
                p(a1, e1, s1, a0, e0, s0) + hA * a2 + kB * e2,
                p(a1, e1, s1, a1, e1, s1) + dI,
                p(a1, e1, s1, a2, e2, s2) - hA * a0 - kB * e0,
            ],
            [
                p(a2, e2, s2, a0, e0, s0) - hA * a1 - kB * e1,
                p(a2, e2, s2, a1, e1, s1) + hA * a0 + kB * e0,
                p(a2, e2, s2, a2, e2, s2) + dI,
            ],
        ]
    )
    M = -(L @ Q @ L)
    return np.array([a0, a1, a2, e0, e1, e2]), L, M


# ------------------------------------------------------------- settings of both back ends


class _QPIKSettings:
    """The settings both back ends take, validated once with labkit's errors.

    :class:`QPIK` and :class:`~labkit.controllers.mink_ik.MinkIK` derive from
    it, so the two accept the same keyword arguments, reject the same bad
    input with the same :mod:`labkit.errors` (never mink's own exceptions),
    and read joint ranges, velocity limits and posture targets the same way.
    Each back end builds its problem from the validated attributes in
    :meth:`_build`.

    Attributes
    ----------
    model, arm, frame, posture, output, solver, damping
        As passed (``frame`` defaulted, ``output`` a :class:`Command`).
    n, joint_names
        Arm size and joint names (the decision variables).
    joint_limits
        Whether joint-limit rows are added.
    joint_range
        ``(n, 2)`` ranges per arm joint, the model's with the overrides
        applied; ``(-inf, inf)`` for an unlimited joint.
    velocity_limits
        ``(n,)`` per-joint speed limits, ``inf`` where none.
    collision_pairs
        :class:`CollisionPair` entries.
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
        self.arm = arm = Arm(model, joints, site=self.frame.site)
        self.output = _output(output)
        n = arm.n
        self.n = n
        self.joint_names: tuple[str, ...] = tuple(arm.joint_names)
        self.solver = _check_solver(solver)
        self.damping = positive("damping", damping, allow_zero=True)

        # Frame task weights, as mink stores them: cost (6,), gain, LM damping.
        self._cost = np.concatenate(
            [
                _vector("position_cost", self.frame.position_cost, 3),
                _vector("orientation_cost", self.frame.orientation_cost, 3),
            ]
        )
        if np.any(self._cost < 0):
            raise InvalidInputError(f"frame task costs must be >= 0, got {self._cost}")
        self._frame_gain = _gain("frame task gain", self.frame.gain)
        self._lm = positive("lm_damping", self.frame.lm_damping, allow_zero=True)

        # Posture task: cost per arm joint, gain, target (default: home keyframe).
        self.posture = posture
        self._posture_cost = None
        self._posture_gain = 1.0
        self._posture_target = posture_target(arm, None).copy()
        if posture is not None:
            pc = _vector("posture cost", posture.cost, n)
            if np.any(pc < 0):
                raise InvalidInputError(f"posture costs must be >= 0, got {pc}")
            self._posture_cost = pc
            self._posture_gain = _gain("posture gain", posture.gain)
            if posture.target is not None:
                self._posture_target = finite_array("posture target", posture.target, n)

        # Joint ranges: the model's, tightened by overrides.
        rng = arm.joint_range.copy()
        for name, (lo, hi) in (joint_ranges or {}).items():
            lo, hi = float(lo), float(hi)
            if not lo < hi:
                raise InvalidInputError(f"range of {name!r} must have lower < upper, got {lo, hi}")
            rng[self._arm_index("joint_ranges", name)] = (lo, hi)
        self.joint_range = rng
        self.joint_limits = bool(joint_limits)
        self._limit_gain = _gain("limit_gain", limit_gain, allow_zero=False)

        # Velocity limits, inf where none.
        vmax = np.full(n, np.inf)
        if isinstance(velocity_limits, Mapping):
            for name, v in velocity_limits.items():
                vmax[self._arm_index("velocity_limits", name)] = positive(
                    f"velocity limit of {name}", v
                )
        elif velocity_limits is not None:
            vmax[:] = positive("velocity limit", velocity_limits)
        self.velocity_limits = vmax

        # Collision pairs: geom ids and bodies, checked here for both back ends.
        pairs = [p if isinstance(p, CollisionPair) else CollisionPair(*p) for p in collision_pairs]
        self.collision_pairs = tuple(pairs)
        self._pair_ids = []
        for p in pairs:
            g1 = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, p.geom1)
            g2 = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, p.geom2)
            for g, nm in ((g1, p.geom1), (g2, p.geom2)):
                if g < 0:
                    names = [model.geom(i).name for i in range(model.ngeom) if model.geom(i).name]
                    raise UnknownNameError(
                        f"no geom named {nm!r}; named geoms: {', '.join(names) or 'none'}"
                    )
            finite_array(f"{p.name} d_min", p.d_min)
            finite_array(f"{p.name} detection_distance", p.detection_distance)
            if not p.detection_distance > p.d_min:
                raise InvalidInputError(
                    f"{p.name}: detection_distance ({p.detection_distance}) must exceed d_min "
                    f"({p.d_min})"
                )
            _gain(f"{p.name} gain", p.gain, allow_zero=False)
            self._pair_ids.append((g1, g2, int(model.geom_bodyid[g1]), int(model.geom_bodyid[g2])))
        self._build()

    def _arm_index(self, what: str, name: str) -> int:
        if name not in self.joint_names:
            raise UnknownNameError(
                f"{what} names {name!r}, not an arm joint; arm joints: "
                f"{', '.join(self.joint_names)}"
            )
        return self.joint_names.index(name)

    def _build(self) -> None:
        """Build the back end's problem from the validated settings."""
        raise NotImplementedError


# --------------------------------------------------------------------------- solver


class QPIK(_QPIKSettings):
    """Labkit's own QP IK (mink's formulation, solved with qpsolvers / DAQP).

    Parameters
    ----------
    model
        The compiled model.
    joints
        Arm joint names (the decision variables); ``None`` takes every joint
        with a joint-space actuator (see :class:`labkit.robot.Arm`).
    frame
        The end-effector task.
    posture
        The posture task, or ``None`` for none.
    joint_limits
        Add joint-limit bounds (mink's ``ConfigurationLimit``).
    limit_gain
        Fraction in (0, 1] of the distance to a limit allowed per step.
    joint_ranges
        Override ranges by joint name, e.g. ``{"joint4": (-2.0, -1.0)}``, to
        tighten limits without editing the model.
    velocity_limits
        ``None`` for none, a scalar for every arm joint, or ``{joint: vmax}``.
    collision_pairs
        :class:`CollisionPair` entries (or ``(geom1, geom2)`` tuples).
    damping
        Levenberg-Marquardt damping added to the Hessian's diagonal (mink's
        default is 1e-12).
    solver
        A qpsolvers name; ``"daqp"`` (default) is called directly, without
        qpsolvers' per-call overhead.
    output
        ``"position"`` (default): ``QPIKResult.command`` is ``q + dq``, targets
        for position servos; ``"velocity"``: the joint velocity.

    Notes
    -----
    ``solve`` needs ``data`` with current kinematics (after ``mj_forward`` or
    ``mj_kinematics`` + ``mj_comPos``), as ``mj_jacSite`` does. A ``QPIK``
    reuses its own scratch arrays, so use one instance per thread.
    """

    def _build(self) -> None:
        model, arm, n = self.model, self.arm, self.n
        self._cost2 = self._cost**2
        self._cost2_pos = self._cost2 * np.array([1.0, 1.0, 1.0, 0.0, 0.0, 0.0])

        # Posture task: H += diag(cost^2), c += gain cost^2 (q - target).
        if self.posture is not None:
            self._posture_w = self._posture_cost**2
            self._posture_k = self._posture_gain * self._posture_w
            self._posture_kt = self._posture_k * self._posture_target

        # Joint limits: bounds are up0 - gl q and lo0 - gl q; unlimited joints get
        # gl = 0, +-_INF.
        rng = self.joint_range
        lim = np.isfinite(rng).all(axis=1) & self.joint_limits
        self._limited = lim
        self._gl = np.where(lim, self._limit_gain, 0.0)
        self._up0 = np.where(lim, self._limit_gain * np.where(lim, rng[:, 1], 0.0), _INF)
        self._lo0 = np.where(lim, self._limit_gain * np.where(lim, rng[:, 0], 0.0), -_INF)

        # Velocity limits: dt vmax = vfin dt + vinf, with vinf = _INF where a joint
        # has no limit.
        self._vlimited = np.isfinite(self.velocity_limits)
        self._vfin = np.where(self._vlimited, self.velocity_limits, 0.0)
        self._vinf = np.where(self._vlimited, 0.0, _INF)

        m = len(self.collision_pairs)
        self._m = m

        # Scratch arrays reused every step (owned by this object, never data's).
        dof = arm.dof_adr
        contiguous = n > 0 and np.array_equal(dof, np.arange(dof[0], dof[0] + n))
        self._dofs = slice(int(dof[0]), int(dof[0]) + n) if contiguous else dof
        self._qadr = (
            slice(int(arm.qpos_adr[0]), int(arm.qpos_adr[0]) + n)
            if np.array_equal(arm.qpos_adr, np.arange(arm.qpos_adr[0], arm.qpos_adr[0] + n))
            else arm.qpos_adr
        )
        self._sid = arm.site_id
        self._jac = np.zeros((6, model.nv))
        self._quat = np.empty(4)
        self._jlog = np.zeros((6, 6))
        self._A = np.zeros((m, n))
        self._bu = np.full(n + m, _INF)
        self._bl = np.full(n + m, -_INF)  # general rows are one-sided
        self._sense = np.zeros(n + m, dtype=c_int)
        self._fromto = np.empty(6)
        self._jac1 = np.zeros((3, model.nv))
        self._jac2 = np.zeros((3, model.nv))
        self.n_inequalities = 2 * int(lim.sum()) + 2 * int(self._vlimited.sum()) + m

    # ------------------------------------------------------------------ per step

    def _frame_terms(self, data: mujoco.MjData, tp: np.ndarray, tq: np.ndarray | None):
        """Body-frame error e (6,) and A = jlog(T_tb) J_body (6, n)."""
        sid = self._sid
        jac = self._jac
        mujoco.mj_jacSite(self.model, data, jac[:3], jac[3:], sid)
        R = data.site_xmat[sid].reshape(3, 3)
        Jw = jac[:, self._dofs].reshape(2, 3, self.n)
        Jb = np.matmul(R.T, Jw).reshape(6, self.n)  # body Jacobian: rotate both blocks

        qb = self._quat
        mujoco.mju_mat2Quat(qb, data.site_xmat[sid])
        e, L, M = _se3_error_jlog(qb, data.site_xpos[sid], qb if tq is None else tq, tp)
        jl = self._jlog
        jl[:3, :3] = L
        jl[3:, 3:] = L
        jl[:3, 3:] = M
        return e, jl @ Jb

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

        Returns
        -------
        QPIKResult

        Raises
        ------
        InvalidInputError
            A target or dt holds NaN/inf or has the wrong shape.
        InfeasibleError
            The constraints admit no displacement (e.g. the arm starts further
            outside a joint range than its velocity limit recovers in one step).
        """
        tp, tq, dt = _check_targets(target_pos, target_quat, dt)
        n = self.n

        # Objective: H = A^T C^2 A + posture + damping, c = -gain (C^2 e)^T A.
        e, A = self._frame_terms(data, tp, tq)
        w2 = self._cost2 if tq is not None else self._cost2_pos
        H = A.T @ (w2[:, None] * A)
        c = (-self._frame_gain * (w2 * e)) @ A
        mu = self.damping
        if self._lm:
            # mink: lm_damping * |weighted error|^2, weighted error = -gain C e.
            mu += self._lm * self._frame_gain**2 * float(w2 @ (e * e))
        q = data.qpos[self._qadr]
        diag = H.reshape(-1)[:: n + 1]  # a view of H's diagonal
        if self.posture is not None:
            diag += self._posture_w + mu
            # gain cost^2 (q - target), with gain cost^2 and its product precomputed
            c += self._posture_k * q - self._posture_kt
        else:
            diag += mu

        # Box: joint limits and velocity limits merged (tighter side wins).
        gq = self._gl * q
        up_j = self._up0 - gq  # gain (q_max - q), or "none"
        lo_j = self._lo0 - gq  # -gain (q - q_min), or "none"
        vdt = self._vfin * dt + self._vinf
        ub = np.minimum(up_j, vdt, out=self._bu[:n])
        lb = np.maximum(lo_j, -vdt, out=self._bl[:n])
        if (lb > ub).any():
            self._raise_box(lb > ub, q, dt)

        if self._m:
            self._collision_rows(data)
        dq, dual = self._solve_qp(H, c, ub, lb)
        velocity = dq / dt
        return QPIKResult(
            command=q + dq if self.output is Command.POSITION else velocity,
            kind=self.output,
            velocity=velocity,
            dq=dq,
            active=self._active(dq, dual, ub, lb, up_j, lo_j, vdt),
            solver=self.solver,
            n_variables=n,
            n_inequalities=self.n_inequalities,
            n_bounds=n,
            n_rows=self._m,
            task_error=e,
            joint_names=self.joint_names,
        )

    def _collision_rows(self, data: mujoco.MjData) -> None:
        """Fill A dq <= b rows: -n^T (J2 - J1) dq <= gain (d - d_min)."""
        model, A, bu, n = self.model, self._A, self._bu, self.n
        fromto, j1, j2 = self._fromto, self._jac1, self._jac2
        for k, (p, (g1, g2, b1, b2)) in enumerate(
            zip(self.collision_pairs, self._pair_ids, strict=True)
        ):
            d = mujoco.mj_geomDistance(model, data, g1, g2, p.detection_distance, fromto)
            if d >= p.detection_distance:  # far apart: row switched off
                A[k] = 0.0
                bu[n + k] = _INF
                continue
            normal = fromto[3:] - fromto[:3]
            norm = math.sqrt(float(normal @ normal))
            if norm > 0:
                normal /= norm
            mujoco.mj_jac(model, data, j2, None, fromto[3:], b2)
            mujoco.mj_jac(model, data, j1, None, fromto[:3], b1)
            row = normal @ (j2 - j1)[:, self._dofs]
            # fromto flips when the geoms penetrate; keep the row increasing d.
            A[k] = -row if d >= 0 else row
            bu[n + k] = p.gain * (d - p.d_min) if d > p.d_min else 0.0

    def _solve_qp(self, H, c, ub, lb) -> tuple[np.ndarray, np.ndarray | None]:
        n, m = self.n, self._m
        if self.solver == "daqp":
            # bu[:n], bl[:n] already hold the box (DAQP takes simple bounds first).
            x, _, flag, info = _daqp.solve(H, c, self._A, self._bu, self._bl, self._sense)
            if flag <= 0:
                self._raise_solver(f"DAQP exit flag {flag}")
            return np.asarray(x, dtype=float), np.asarray(info["lam"])
        import qpsolvers

        G = self._A.copy() if m else None
        h = self._bu[n:].copy() if m else None
        sol = qpsolvers.solve_problem(
            qpsolvers.Problem(H, c, G, h, lb=lb.copy(), ub=ub.copy()), solver=self.solver
        )
        if not sol.found or sol.x is None:
            self._raise_solver(f"{self.solver} found no solution")
        dual = None
        if sol.z_box is not None:
            z = sol.z if sol.z is not None else np.zeros(m)
            dual = np.concatenate([sol.z_box, z])
        return np.asarray(sol.x, dtype=float), dual

    def _active(self, dq, dual, ub, lb, up_j, lo_j, vdt) -> tuple[str, ...]:
        """Name the constraints that hold with equality at the solution."""
        n = self.n
        if self.solver == "daqp":
            # DAQP's working set: lam > 0 at an upper bound, < 0 at a lower one.
            idx = np.flatnonzero(dual)
            if idx.size == 0:
                return ()
            upper = (dual[idx] > 0).tolist()
        else:
            tol_u = 1e-7 * (1.0 + np.abs(self._bu))
            tol_l = 1e-7 * (1.0 + np.abs(self._bl))
            ax = np.concatenate([dq, self._A @ dq])
            at_up = (ax >= self._bu - tol_u) & (self._bu < _INF)
            at_lo = (ax <= self._bl + tol_l) & (self._bl > -_INF)
            if dual is not None:  # a nonzero multiplier also marks a bound active
                at_up |= dual > 1e-9
                at_lo |= dual < -1e-9
            idx = np.flatnonzero(at_up | at_lo)
            upper = at_up[idx].tolist()
        names = self.joint_names
        out = []
        for j, up in zip(idx.tolist(), upper, strict=True):
            if j >= n:
                out.append(self.collision_pairs[j - n].name)
            elif up:
                out.append(f"{names[j]}:upper" if up_j[j] <= vdt[j] else f"{names[j]}:velocity+")
            else:
                out.append(f"{names[j]}:lower" if lo_j[j] >= -vdt[j] else f"{names[j]}:velocity-")
        return tuple(out)

    def _raise_box(self, bad, q, dt) -> None:
        parts = []
        for j in np.flatnonzero(bad):
            lo, hi = self.joint_range[j]
            parts.append(
                f"{self.joint_names[j]} at {q[j]:.4f} (range [{lo:.4f}, {hi:.4f}], "
                f"at most {self.velocity_limits[j] * dt:.4g} per step)"
            )
        raise InfeasibleError(
            "QP IK is infeasible: joint limits and velocity limits cannot both hold for "
            + "; ".join(parts)
            + ". The arm is further outside its range than one step at the velocity limit "
            "recovers: start inside the range (e.g. the home keyframe), raise the velocity "
            "limit or dt, or widen joint_ranges."
        )

    def _raise_solver(self, why: str) -> None:
        hint = (
            "collision rows may contradict the joint limits: lower d_min, drop a pair, or "
            "move the arm away from contact"
            if self._m
            else "check that the joint ranges and velocity limits leave room to move"
        )
        raise InfeasibleError(f"QP IK found no solution ({why}); {hint}.")


def qp_ik(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    target_pos,
    target_quat=None,
    dt: float = 0.002,
    **settings,
) -> QPIKResult:
    """One-shot QP IK step; ``settings`` are :class:`QPIK`'s keyword arguments.

    Builds a :class:`QPIK` every call; in a control loop build one and call
    :meth:`QPIK.solve`.
    """
    return QPIK(model, **settings).solve(data, target_pos, target_quat, dt)
