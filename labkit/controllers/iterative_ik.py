"""Iterative (position-level) IK: gradient descent, Gauss-Newton, Levenberg-Marquardt.

The chapter's S2.10 family. Each iteration linearises the pose error
``e(q + Δq) ≈ e(q) - J Δq`` (``e = target ⊖ current``, world-aligned ``J``)
and takes one step of

* ``"gradient"``: ``Δq = α Jᵀ e``, steepest descent on ½‖e‖² (its gradient
  is -Jᵀ e); never blows up,
  converges slowly;
* ``"gauss_newton"``: ``Δq = (Jᵀ J + μ I)⁻¹ Jᵀ e``; μ = 0 is pure
  Gauss-Newton (the minimum-norm least-squares step), quadratic near the
  solution and explosive near singularities;
* ``"lm"``: ``Δq = (Jᵀ J + λ diag(Jᵀ J))⁻¹ Jᵀ e`` with accept/reject: a step
  that lowers ‖e‖ is kept and λ ← λ/ν, one that does not is rejected and
  λ ← λν (a trust region whose size λ sets).

These are textbook variants: mjctrl has no such files (docs/architecture.md, section 7).
Every method returns the full per-iteration history (error norm, step norm,
λ, largest joint step, accepted) so a notebook can sweep the damping
(exercise 6).

The solver works on a scratch ``MjData`` it owns (a copy of the caller's
``qpos`` and mocap poses); the caller's ``data`` is never touched.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np
from numpy.typing import ArrayLike

from labkit.checks import finite_array, positive
from labkit.controllers.dls import damped_pinv
from labkit.controllers.task_space import task_error
from labkit.errors import InvalidInputError
from labkit.robot import Arm, Command

METHODS = ("gradient", "gauss_newton", "lm")


@dataclass(frozen=True)
class IKParams:
    """Parameters of :func:`solve_ik`.

    Attributes
    ----------
    max_iters
        Iteration budget (>= 1).
    tol
        Converged when ``‖e‖ < tol`` (metres and radians mixed, as in ``e``).
    step_tol
        Stop when an accepted step is shorter than this (stalled). LM also
        stops when a step is rejected at ``lm_lambda_max``.
    step_size
        α of gradient descent (> 0).
    damping
        μ of Gauss-Newton (>= 0; 0 is pure Gauss-Newton).
    lm_lambda
        Initial λ of Levenberg-Marquardt (> 0).
    lm_factor
        ν (> 1): λ is divided by ν after an accepted step, multiplied after a
        rejected one.
    lm_lambda_min, lm_lambda_max
        Bounds on the adaptive λ.
    lm_adaptive
        False keeps λ fixed and accepts every step (a fixed-damping sweep).
    lm_diag_floor
        Floor on ``diag(Jᵀ J)`` so a joint that does not move the site still
        gets some damping.
    clip_to_range
        Clip every iterate to the joint ranges (a projected method).
    dt
        Seconds one iteration stands for when the history reports joint
        velocities (``max_step / dt``), e.g. a control period.
    """

    max_iters: int = 100
    tol: float = 1e-6
    step_tol: float = 1e-12
    step_size: float = 0.5
    damping: float = 0.0
    lm_lambda: float = 1e-2
    lm_factor: float = 2.0
    lm_lambda_min: float = 1e-12
    lm_lambda_max: float = 1e12
    lm_adaptive: bool = True
    lm_diag_floor: float = 1e-9
    clip_to_range: bool = True
    dt: float = 1.0

    def __post_init__(self) -> None:
        if int(self.max_iters) != self.max_iters or self.max_iters < 1:
            raise InvalidInputError(f"max_iters must be a positive integer, got {self.max_iters}")
        positive("tol", self.tol)
        positive("step_tol", self.step_tol, allow_zero=True)
        positive("step_size", self.step_size)
        positive("damping", self.damping, allow_zero=True)
        positive("lm_lambda", self.lm_lambda)
        if positive("lm_factor", self.lm_factor) <= 1:
            raise InvalidInputError(f"lm_factor must be > 1, got {self.lm_factor}")
        positive("lm_lambda_min", self.lm_lambda_min)
        if positive("lm_lambda_max", self.lm_lambda_max) < self.lm_lambda_min:
            raise InvalidInputError("lm_lambda_max must be >= lm_lambda_min")
        positive("lm_diag_floor", self.lm_diag_floor, allow_zero=True)
        positive("dt", self.dt)


@dataclass
class IKHistory:
    """Per-iteration record of an IK solve.

    ``error_norm`` has one entry more than the others: index 0 is the initial
    error, index ``k`` the error after iteration ``k`` (unchanged when the
    step was rejected).
    """

    error_norm: list[float] = field(default_factory=list)
    step_norm: list[float] = field(default_factory=list)
    lam: list[float] = field(default_factory=list)
    max_step: list[float] = field(default_factory=list)
    accepted: list[bool] = field(default_factory=list)

    def as_arrays(self) -> dict[str, np.ndarray]:
        """The history as numpy arrays (for plots and tables)."""
        return {k: np.asarray(v) for k, v in self.__dict__.items()}

    def max_joint_velocity(self, dt: float) -> np.ndarray:
        """Largest joint speed per iteration if one iteration takes ``dt`` seconds."""
        return np.asarray(self.max_step) / positive("dt", dt)

    def record(self, step: np.ndarray, lam: float, accepted: bool, error: np.ndarray) -> None:
        """Append one iteration: the step taken, the λ used, acceptance, the error after."""
        self.step_norm.append(float(np.linalg.norm(step)))
        self.lam.append(float(lam))
        self.max_step.append(float(np.abs(step).max()))
        self.accepted.append(accepted)
        self.error_norm.append(float(np.linalg.norm(error)))

    def largest_accepted_step(self) -> float:
        """The largest joint step of an accepted iteration (rejected trials never moved)."""
        steps = [m for m, ok in zip(self.max_step, self.accepted, strict=True) if ok]
        return max(steps, default=0.0)


@dataclass(frozen=True)
class IKResult:
    """The outcome of :func:`solve_ik`.

    Attributes
    ----------
    q
        Arm joint positions found (also the ``command`` for position servos).
    qpos
        The full ``qpos`` of the scratch solve (other joints as in ``data``).
    converged
        ``‖e‖ < tol`` was reached.
    iterations
        Iterations run.
    error
        Final task error (3 or 6 entries); ``error_norm`` its norm.
    history
        :class:`IKHistory`.
    method
        ``"gradient"``, ``"gauss_newton"`` or ``"lm"``.
    evaluations
        Forward-kinematics evaluations (LM's rejected steps cost one each).
    max_joint_velocity
        Largest accepted joint step over ``params.dt`` (rejected trial steps
        never moved the arm).
    """

    q: np.ndarray
    qpos: np.ndarray
    converged: bool
    iterations: int
    error: np.ndarray
    error_norm: float
    history: IKHistory
    method: str
    evaluations: int
    max_joint_velocity: float

    @property
    def command(self) -> np.ndarray:
        """Position-servo targets (the solution)."""
        return self.q

    @property
    def kind(self) -> Command:
        """:attr:`Command.POSITION`."""
        return Command.POSITION


class _Problem:
    """Forward kinematics on a scratch MjData the solver owns."""

    def __init__(self, arm: Arm, data: mujoco.MjData, target_pos, target_quat) -> None:
        self.arm = arm
        self.scratch = mujoco.MjData(arm.model)
        self.scratch.qpos[:] = data.qpos
        self.scratch.mocap_pos[:] = data.mocap_pos
        self.scratch.mocap_quat[:] = data.mocap_quat
        self.target_pos = target_pos
        self.target_quat = target_quat
        self.evaluations = 0

    def set_q(self, q: np.ndarray) -> None:
        self.scratch.qpos[self.arm.qpos_adr] = q
        mujoco.mj_kinematics(self.arm.model, self.scratch)
        mujoco.mj_comPos(self.arm.model, self.scratch)  # cdof, for mj_jacSite
        self.evaluations += 1

    def error(self) -> np.ndarray:
        return task_error(self.arm, self.scratch, self.target_pos, self.target_quat)

    def jacobian(self, rows: int) -> np.ndarray:
        return self.arm.jacobian(self.scratch, rows=rows)

    def step(self, q: np.ndarray, dq: np.ndarray, clip: bool) -> np.ndarray:
        qpos = self.scratch.qpos.copy()  # the rest of the state, with the arm at q
        qpos[self.arm.qpos_adr] = q
        return self.arm.integrated(qpos, dq, 1.0, clip=clip)


def gauss_newton_step(jac: np.ndarray, err: np.ndarray, mu: float) -> np.ndarray:
    """``Δq = Jᵀ (J Jᵀ + μ I)⁻¹ e``, diffik's damped least squares (:func:`damped_pinv`).

    μ = 0 is the minimum-norm least-squares step ``J⁺ e``.
    """
    return damped_pinv(jac, mu) @ err


def lm_step(jac: np.ndarray, err: np.ndarray, lam: float, floor: float) -> np.ndarray:
    """``Δq = (Jᵀ J + λ diag(Jᵀ J))⁻¹ Jᵀ e``, the diagonal floored at ``floor``."""
    jtj = jac.T @ jac
    scale = np.maximum(np.diag(jtj), floor)
    return np.linalg.solve(jtj + lam * np.diag(scale), jac.T @ err)


def lm_update(p: IKParams, lam: float, err: np.ndarray, err_new: np.ndarray) -> tuple:
    """Levenberg-Marquardt's trust region: ``(accepted, next λ)``.

    A step that lowers ‖e‖ is kept and λ ← λ/ν; one that does not is
    rejected and λ ← λν (clipped to ``[lm_lambda_min, lm_lambda_max]``).
    """
    accept = bool(np.linalg.norm(err_new) < np.linalg.norm(err))
    factor = 1.0 / p.lm_factor if accept else p.lm_factor
    return accept, float(np.clip(lam * factor, p.lm_lambda_min, p.lm_lambda_max))


def ik_step(method: str, jac: np.ndarray, err: np.ndarray, lam: float, p: IKParams) -> np.ndarray:
    """One iteration's step ``Δq`` of ``method`` (module docstring)."""
    if method == "gradient":
        return p.step_size * (jac.T @ err)  # α Jᵀ e
    if method == "gauss_newton":
        return gauss_newton_step(jac, err, p.damping)
    return lm_step(jac, err, lam, p.lm_diag_floor)


def iterate(method: str, prob: _Problem, q: np.ndarray, err: np.ndarray, p: IKParams) -> tuple:
    """The iteration of :func:`solve_ik` from ``(q, e)``: returns ``(q, e, iterations, history)``.

    Stops when ``‖e‖ < tol``, after ``max_iters``, when an accepted step is
    shorter than ``step_tol`` (stalled), or when LM rejects a step at ``lm_lambda_max``.
    """
    hist = IKHistory(error_norm=[float(np.linalg.norm(err))])
    lam = p.lm_lambda if method == "lm" else (p.damping if method == "gauss_newton" else 0.0)
    it = 0
    while hist.error_norm[-1] >= p.tol and it < p.max_iters:
        it += 1
        dq = ik_step(method, prob.jacobian(len(err)), err, lam, p)
        q_new = prob.step(q, dq, p.clip_to_range)
        prob.set_q(q_new)
        err_new = prob.error()
        accept, lam_used = True, lam
        if method == "lm" and p.lm_adaptive:
            accept, lam = lm_update(p, lam, err, err_new)
        hist.record(q_new - q, lam_used, accept, err_new if accept else err)
        if accept:
            q, err = q_new, err_new
        else:
            prob.set_q(q)  # back to the last accepted iterate
        if accept and hist.step_norm[-1] < p.step_tol:
            break
        if not accept and lam_used >= p.lm_lambda_max:
            break  # rejected at the largest damping: no step can lower the error
    return q, err, it, hist


def solve_ik(
    arm: Arm,
    data: mujoco.MjData,
    target_pos: ArrayLike,
    target_quat: ArrayLike | None = None,
    method: str = "lm",
    params: IKParams | None = None,
    *,
    q0: ArrayLike | None = None,
) -> IKResult:
    """Solve for arm joint positions that put the site at a target pose.

    Parameters
    ----------
    arm, data
        The arm (its joints are the unknowns) and the source of the rest of
        the state (copied into a scratch ``MjData``; never modified).
    target_pos, target_quat
        Target position (3,) and orientation (w, x, y, z); ``None`` is position-only.
    method, params
        ``"gradient"``, ``"gauss_newton"`` or ``"lm"``, and :class:`IKParams`.
    q0
        Initial guess (arm joints); default: the arm's current ``q``.

    Raises
    ------
    InvalidInputError
        Unknown method, NaN/inf target or initial guess.
    """
    if method not in METHODS:
        raise InvalidInputError(f"unknown IK method {method!r}; use one of {', '.join(METHODS)}")
    p = params or IKParams()
    prob = _Problem(arm, data, target_pos, target_quat)
    q = arm.q(data) if q0 is None else finite_array("initial guess q0", q0, arm.n)
    if p.clip_to_range:
        q = np.clip(q, arm.joint_range[:, 0], arm.joint_range[:, 1])
    prob.set_q(q)
    err = prob.error()  # validates the target before any work
    q, err, it, hist = iterate(method, prob, q, err, p)
    return IKResult(
        q=q.copy(),
        qpos=prob.scratch.qpos.copy(),
        converged=bool(hist.error_norm[-1] < p.tol),
        iterations=it,
        error=err,
        error_norm=float(np.linalg.norm(err)),
        history=hist,
        method=method,
        evaluations=prob.evaluations,
        max_joint_velocity=hist.largest_accepted_step() / p.dt,
    )
