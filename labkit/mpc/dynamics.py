"""What planners simulate: MuJoCo through ``mujoco.rollout``, or analytic dynamics.

Planners talk to a *simulator* with four operations:

* ``rollout(x0, U)``: batched open-loop rollouts, ``U`` of shape ``(B, H, nu)``,
  returning states ``(B, H + 1, nstate)`` (the first row is ``x0``) and sensor
  values ``(B, H, nsensordata)`` (``S[:, t]`` is measured at state ``t``);
* ``rollout_feedback(x0, U, X_ref, K)``: closed-loop rollouts
  ``u_t = clamp(U_t + K_t (x_t - X_ref_t))`` (iLQG's line search), returning
  the states, sensors and the controls actually applied;
* ``states(X, U, S)``: the :class:`~labkit.mpc.task.States` a task scores;
* ``derivatives(X, U)``: ``A, B`` (and sensor Jacobians ``C, D``) per step, in
  the tangent space of the state (``ndx`` = 2 nv + na for MuJoCo);
* ``difference(x, x_ref)``: the tangent-space state error iLQG's feedback uses.

:class:`MujocoSimulator` implements them with a persistent multithreaded
``mujoco.rollout.Rollout`` pool and ``mujoco.mjd_transitionFD``.
:class:`~labkit.mpc.analytic_dynamics.AnalyticSimulator` (re-exported
here) adapts any object that follows the small
:class:`~labkit.mpc.analytic_dynamics.Dynamics` protocol (``step`` and
``derivatives``), such as the chapter's analytic cart-pole of exercise 5.
:func:`start_state` is the full-physics state vector planners take.
"""

from __future__ import annotations

import os
from typing import Any

import mujoco
import numpy as np
from mujoco import rollout as mj_rollout

from labkit.errors import InvalidInputError
from labkit.mpc.analytic_dynamics import AnalyticSimulator, Dynamics, check_ctrl_range
from labkit.mpc.task import States

FULL = mujoco.mjtState.mjSTATE_FULLPHYSICS
_FULL_CTRL = FULL | mujoco.mjtState.mjSTATE_CTRL


__all__ = [
    "FULL",
    "AnalyticSimulator",
    "Dynamics",
    "MujocoSimulator",
    "check_ctrl_range",
    "default_threads",
    "start_state",
]


def start_state(task: Any, qpos: Any = None) -> np.ndarray:
    """The full-physics state vector of ``task`` at ``qpos`` (what planners take).

    Parameters
    ----------
    task
        A :class:`labkit.mpc.Task` (its ``make_data()`` gives the start state,
        mocap bodies included).
    qpos
        Joint positions ``(nq,)``; ``None`` keeps the task's own start.

    Returns
    -------
    numpy.ndarray
        ``mj_getState(..., mjSTATE_FULLPHYSICS)`` of the task's start state
        with ``qpos`` written in (its velocities are the start's: zero for
        every built-in task).
    """
    model = task.model
    d = task.make_data()
    if qpos is not None:
        q = np.asarray(qpos, dtype=float)
        if q.shape != (model.nq,) or not np.isfinite(q).all():
            raise InvalidInputError(
                f"qpos must be {model.nq} finite numbers for this task's model, got {q.shape}"
            )
        d.qpos[:] = q
    x = np.empty(mujoco.mj_stateSize(model, FULL))
    mujoco.mj_getState(model, d, x, FULL)
    return x


def default_threads() -> int:
    """Planning threads: leave one core for the simulation and the GUI."""
    return max(1, (os.cpu_count() or 1) - 1)


class MujocoSimulator:
    """Batched rollouts and derivatives of an ``MjModel``.

    Parameters
    ----------
    model
        The planning model (the planner never touches the caller's ``MjData``).
    nthread
        Threads of the persistent rollout pool (``None``: :func:`default_threads`).
    eps
        Finite-difference step of ``mjd_transitionFD`` (MJPC uses 1e-6).
    """

    def __init__(self, model: mujoco.MjModel, nthread: int | None = None, eps: float = 1e-6):
        self.model = model
        self.nthread = default_threads() if nthread is None else max(1, int(nthread))
        # nthread=0 runs on the calling thread: no pool hand-off when there is one thread.
        self._pool = mj_rollout.Rollout(nthread=self.nthread if self.nthread > 1 else 0)
        self._datas = [mujoco.MjData(model) for _ in range(self.nthread)]
        # mjd_transitionFD does not support RK4: such models are differentiated by
        # forward differences of one-step batched rollouts (same integrator, exact).
        self.rk4 = model.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4
        self._scratch = mujoco.MjData(model)
        self.eps = float(eps)
        self.nstate = mujoco.mj_stateSize(model, FULL)
        self.nq, self.nv, self.na, self.nu = model.nq, model.nv, model.na, model.nu
        self.ns = model.nsensordata
        self.ndx = 2 * model.nv + model.na
        self.nqt = model.nv  # tangent dimension of the positions
        self.dt = float(model.opt.timestep)
        self.q0 = 1
        self.v0 = 1 + self.nq
        self.a0 = self.v0 + self.nv
        limited = model.actuator_ctrllimited.astype(bool)
        if model.nu and np.all(limited):
            self.ctrl_range = check_ctrl_range(model.actuator_ctrlrange.copy())
        elif model.nu and np.any(limited):
            r = model.actuator_ctrlrange.copy()
            r[~limited] = [-np.inf, np.inf]
            self.ctrl_range = check_ctrl_range(r)
        else:
            self.ctrl_range = None
        # qpos is a plain vector when no ball/free joints exist: tangent = difference.
        self._euclidean = self.nq == self.nv
        # mjSTATE_FULLPHYSICS | mjSTATE_CTRL is [full physics, ctrl] only when the full
        # physics state is exactly time, qpos, qvel, act (no plugin or history state).
        self._ctrl_last = self.nstate == 1 + self.nq + self.nv + self.na
        self._out: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = {}

    # ---- state conversion ---------------------------------------------------------
    def state_of(self, model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
        """Copy the full physics state of ``data`` (``mj_getState``; reads only)."""
        if mujoco.mj_stateSize(model, FULL) != self.nstate or model.nu != self.nu:
            raise InvalidInputError(
                "the model passed to the agent does not match the task's planning model "
                f"(state size {mujoco.mj_stateSize(model, FULL)} vs {self.nstate}); "
                "simulate the task's model (task.model)"
            )
        x = np.empty(self.nstate)
        mujoco.mj_getState(model, data, x, FULL)
        return x

    def set_mocap(self, pos: np.ndarray, quat: np.ndarray) -> None:
        """Copy mocap poses into the rollout data (the full-physics state omits them)."""
        for d in self._datas + [self._scratch]:
            d.mocap_pos[:] = pos
            d.mocap_quat[:] = quat

    # ---- rollouts -------------------------------------------------------------------
    def rollout(self, x0: np.ndarray, U: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Roll out ``U (B, H, nu)`` from ``x0 (nstate,)``; return ``X (B, H+1, .)``, ``S``."""
        B, H = U.shape[0], U.shape[1]
        key = (B, H)
        buf = self._out.get(key)
        if buf is None:
            if len(self._out) > 8:
                self._out.clear()
            buf = self._out[key] = (
                np.empty((B, H, self.nstate)),
                np.empty((B, H, self.ns)),
                np.empty((B, self.nstate)),
                [self.model] * B,
            )
        st, sd, x0s, model_list = buf  # reused buffers: no allocation per iteration
        x0s[:] = x0
        U = np.ascontiguousarray(U, dtype=float)
        # Shapes are ours and checked above, so skip the wrapper's per-call checks.
        chunk = max(1, B // (10 * self.nthread))
        self._pool.rollout(
            model_list,
            self._datas,
            x0s,
            U,
            nstep=H,
            state=st,
            sensordata=sd,
            skip_checks=True,
            chunk_size=chunk,
        )
        X = np.empty((B, H + 1, self.nstate))
        X[:, 0] = x0
        X[:, 1:] = st
        return X, sd.copy()

    def rollout_feedback(
        self, x0: np.ndarray, U: np.ndarray, X_ref: np.ndarray, K: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Closed-loop rollouts ``u_t = clamp(U[b, t] + K_t (x_t - X_ref_t))``.

        Parameters
        ----------
        x0
            Start state ``(nstate,)``.
        U
            Feedforward controls ``(B, H, nu)``.
        X_ref
            Reference states ``(H + 1, nstate)`` (the nominal trajectory).
        K
            Feedback gains ``(H, nu, ndx)`` on the tangent-space error.

        Returns
        -------
        X, S, U_applied
            States ``(B, H + 1, nstate)``, sensors ``(B, H, ns)`` (as
            :meth:`rollout`) and the clamped controls that were applied, so
            that an open-loop :meth:`rollout` of ``U_applied`` reproduces ``X``.

        One candidate steps a single ``MjData`` in a Python loop; several step
        together through the rollout pool one time step at a time.
        """
        B, H = U.shape[0], U.shape[1]
        nx, ns, m = self.nstate, self.ns, self.model
        X = np.empty((B, H + 1, nx))
        S = np.empty((B, H, ns))
        Ua = np.empty((B, H, self.nu))
        X[:, 0] = x0
        lo = hi = None
        if self.ctrl_range is not None:
            lo, hi = self.ctrl_range[:, 0], self.ctrl_range[:, 1]
        e0, e1 = self.q0, self.q0 + self.ndx  # contiguous qpos, qvel, act
        if B == 1 and self._euclidean:
            # Lean single-candidate loop: views made once, controls written straight
            # into d.ctrl, no allocation per step.
            d = self._scratch
            mujoco.mj_setState(m, d, X[0, 0], FULL)
            step, get_state = mujoco.mj_step, mujoco.mj_getState
            ctrl, sens = d.ctrl, d.sensordata
            dx = np.empty(self.ndx)
            ref = X_ref[:H, e0:e1]
            rows = zip(X[0, :H, e0:e1], ref, K, U[0], Ua[0], S[0], X[0, 1:], strict=True)
            for xq, rq, Kt, uff, ua, srow, xnext in rows:
                np.subtract(xq, rq, out=dx)
                np.matmul(Kt, dx, out=ctrl)
                ctrl += uff
                if lo is not None:
                    np.maximum(ctrl, lo, out=ctrl)
                    np.minimum(ctrl, hi, out=ctrl)
                step(m, d)
                ua[:] = ctrl
                srow[:] = sens
                get_state(m, d, xnext, FULL)
            return X, S, Ua
        st = np.empty((B, 1, nx))
        sd = np.empty((B, 1, ns))
        models = [m] * B
        for t in range(H):
            x = X[:, t]
            if self._euclidean:
                dx = x[:, e0:e1] - X_ref[t, e0:e1]
            else:
                dx = self.difference(x, X_ref[t])
            u = Ua[:, t]
            np.matmul(dx, K[t].T, out=u)
            u += U[:, t]
            if lo is not None:
                np.minimum(np.maximum(u, lo, out=u), hi, out=u)
            self._pool.rollout(
                models,
                self._datas,
                np.ascontiguousarray(x),
                np.ascontiguousarray(u[:, None]),
                nstep=1,
                state=st,
                sensordata=sd,
                skip_checks=True,
            )
            X[:, t + 1] = st[:, 0]
            S[:, t] = sd[:, 0]
        return X, S, Ua

    def states(self, X: np.ndarray, U: np.ndarray, S: np.ndarray) -> tuple[States, States]:
        """Running states ``(B, H)`` (state t with control t) and last states ``(B,)``."""
        H = U.shape[-2]
        run = X[..., :H, :]
        last = X[..., H, :]
        ns = S.shape[-1]
        return (
            States(
                time=run[..., 0],
                qpos=run[..., self.q0 : self.v0],
                qvel=run[..., self.v0 : self.a0],
                act=run[..., self.a0 : self.a0 + self.na],
                ctrl=U,
                sensor=S,
            ),
            States(
                time=last[..., 0],
                qpos=last[..., self.q0 : self.v0],
                qvel=last[..., self.v0 : self.a0],
                act=last[..., self.a0 : self.a0 + self.na],
                ctrl=np.zeros(last.shape[:-1] + (self.nu,)),
                sensor=np.full(last.shape[:-1] + (ns,), np.nan),
            ),
        )

    # ---- derivatives ------------------------------------------------------------------
    def derivatives(
        self, X: np.ndarray, U: np.ndarray, sensors: bool = False
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None, np.ndarray | None]:
        """``A (H, ndx, ndx)``, ``B (H, ndx, nu)`` and, if asked, ``C``, ``D`` along a plan.

        One ``mj_setState`` (state and control together) and one
        ``mjd_transitionFD`` per step; the loop iterates over views, so it
        allocates nothing per step.
        """
        H = U.shape[0]
        if self.rk4:
            return self._derivatives_by_rollout(X, U, sensors)
        A = np.empty((H, self.ndx, self.ndx))
        Bm = np.empty((H, self.ndx, self.nu))
        with_s = bool(sensors and self.ns)
        C = np.empty((H, self.ns, self.ndx)) if with_s else None
        D = np.empty((H, self.ns, self.nu)) if with_s else None
        d, m, eps = self._scratch, self.model, self.eps
        set_state, fd = mujoco.mj_setState, mujoco.mjd_transitionFD
        if not self._ctrl_last:  # plugin or history state: set the control separately
            for t in range(H):
                set_state(m, d, X[t], FULL)
                d.ctrl[:] = U[t]
                fd(
                    m,
                    d,
                    eps,
                    0,
                    A[t],
                    Bm[t],
                    None if C is None else C[t],
                    None if D is None else D[t],
                )
            return A, Bm, C, D
        XU = np.empty((H, self.nstate + self.nu))
        XU[:, : self.nstate] = X[:H]
        XU[:, self.nstate :] = U
        spec = _FULL_CTRL
        if with_s:
            for xu, a, b, c, e in zip(XU, A, Bm, C, D, strict=True):
                set_state(m, d, xu, spec)
                fd(m, d, eps, 0, a, b, c, e)
        else:
            for xu, a, b in zip(XU, A, Bm, strict=True):
                set_state(m, d, xu, spec)
                fd(m, d, eps, 0, a, b, None, None)
        return A, Bm, C, D

    def _derivatives_by_rollout(self, X, U, sensors):
        """Forward differences of one-step rollouts, all steps in one batched call."""
        H, ndx, nu, eps = U.shape[0], self.ndx, self.nu, self.eps
        P = 1 + ndx + nu
        x0 = np.repeat(X[:H, None], P, axis=1)  # (H, P, nstate)
        u0 = np.repeat(U[:, None], P, axis=1)  # (H, P, nu)
        for i in range(self.nv):
            dq = np.zeros((H, self.nv))
            dq[:, i] = eps
            x0[:, 1 + i, self.q0 : self.v0] = self.perturb_qpos(X[:H, self.q0 : self.v0], dq)
        for i in range(self.nv + self.na):
            x0[:, 1 + self.nv + i, self.v0 + i] += eps
        for j in range(nu):
            u0[:, 1 + ndx + j, j] += eps
        st, sd = self._pool.rollout(
            self.model, self._datas, x0.reshape(H * P, -1), u0.reshape(H * P, 1, nu), nstep=1
        )
        nxt = st[:, 0].reshape(H, P, -1)
        dnext = self.difference(nxt[:, 1:], nxt[:, :1]) / eps  # (H, ndx + nu, ndx)
        A = np.ascontiguousarray(np.swapaxes(dnext[:, :ndx], 1, 2))
        Bm = np.ascontiguousarray(np.swapaxes(dnext[:, ndx:], 1, 2))
        C = D = None
        if sensors and self.ns:
            s = sd[:, 0].reshape(H, P, -1)
            ds = (s[:, 1:] - s[:, :1]) / eps
            C = np.ascontiguousarray(np.swapaxes(ds[:, :ndx], 1, 2))
            D = np.ascontiguousarray(np.swapaxes(ds[:, ndx:], 1, 2))
        return A, Bm, C, D

    def difference(self, x: np.ndarray, x_ref: np.ndarray) -> np.ndarray:
        """Tangent-space error ``x - x_ref`` (``(..., nstate)`` -> ``(..., ndx)``)."""
        dv = x[..., self.v0 : self.a0 + self.na] - x_ref[..., self.v0 : self.a0 + self.na]
        if self._euclidean:
            dq = x[..., self.q0 : self.v0] - x_ref[..., self.q0 : self.v0]
        else:
            xs = x.reshape(-1, self.nstate)
            rs = np.broadcast_to(x_ref, x.shape).reshape(-1, self.nstate)
            dq = np.empty((xs.shape[0], self.nv))
            for i in range(xs.shape[0]):
                mujoco.mj_differentiatePos(
                    self.model, dq[i], 1.0, rs[i, self.q0 : self.v0], xs[i, self.q0 : self.v0]
                )
            dq = dq.reshape(x.shape[:-1] + (self.nv,))
        return np.concatenate([dq, dv], axis=-1)

    def perturb_qpos(self, qpos: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """``qpos (n, nq)`` moved by tangent vectors ``dq (n, nv)``."""
        if self._euclidean:
            return qpos + dq
        out = qpos.copy()
        for i in range(qpos.shape[0]):
            mujoco.mj_integratePos(self.model, out[i], dq[i], 1.0)
        return out

    def close(self) -> None:
        """Stop the rollout pool's threads."""
        self._pool.close()
