"""Cost derivatives for iLQG and the gradient planner (Gauss-Newton).

For a term ``c = w * norm(r)`` the Gauss-Newton expansion keeps the norm's
curvature and drops the residual's own: with ``J = dr/dx``,
``c_x = w J^T norm'(r)`` and ``c_xx ~ w J^T norm''(r) J``. The residual
Jacobians are found by central differences *in the residual's inputs*
(positions, velocities, activations, controls and sensor values), evaluated
for every step in one vectorised call, and chained through the sensor
Jacobians ``C = ds/dx``, ``D = ds/du`` that ``mjd_transitionFD`` returns.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from labkit.mpc import norms
from labkit.mpc.task import ResidualTerm, States, Task


@dataclass
class CostDerivatives:
    """Derivatives of the *summed* cost ``sum_t l(x_t, u_t) + l_f(x_H)``.

    Shapes: ``lx (H, ndx)``, ``lu (H, nu)``, ``lxx (H, ndx, ndx)``,
    ``lux (H, nu, ndx)``, ``luu (H, nu, nu)``, ``fx (ndx,)``, ``fxx (ndx, ndx)``.
    """

    lx: np.ndarray
    lu: np.ndarray
    lxx: np.ndarray
    lux: np.ndarray
    luu: np.ndarray
    fx: np.ndarray
    fxx: np.ndarray


def uses_sensors(task: Task, sim) -> bool:
    """Whether any term reads sensor values (probe: NaN sensors give a NaN residual)."""
    if sim.ns == 0 or not task.terms:
        return False
    s = States(
        time=np.zeros(1),
        qpos=np.zeros((1, sim.nq)),
        qvel=np.zeros((1, sim.nv)),
        act=np.zeros((1, sim.na)),
        ctrl=np.zeros((1, sim.nu)),
        sensor=np.full((1, sim.ns), np.nan),
    )
    with np.errstate(invalid="ignore"):
        return any(not np.all(np.isfinite(t.evaluate(s, task.parameters))) for t in task.terms)


def _perturbed(sim, s: States, eps: float, with_ctrl: bool, with_sensor: bool):
    """States ``(N, P)``: column 0 unperturbed, then +/- eps along every input."""
    N = s.qpos.shape[0]
    nqt, nv, na, nu = sim.nqt, s.qvel.shape[-1], s.act.shape[-1], s.ctrl.shape[-1]
    ns = s.sensor.shape[-1] if with_sensor else 0
    nin = nqt + nv + na + (nu if with_ctrl else 0) + ns
    P = 1 + 2 * nin
    qpos = np.repeat(s.qpos[:, None], P, axis=1)
    qvel = np.repeat(s.qvel[:, None], P, axis=1)
    act = np.repeat(s.act[:, None], P, axis=1)
    ctrl = np.repeat(s.ctrl[:, None], P, axis=1)
    sensor = np.repeat(s.sensor[:, None], P, axis=1)
    col = 1
    for i in range(nqt):  # positions move along the tangent space
        for sign in (1.0, -1.0):
            dq = np.zeros((N, nqt))
            dq[:, i] = sign * eps
            qpos[:, col] = sim.perturb_qpos(s.qpos, dq)
            col += 1
    for arr, n in ((qvel, nv), (act, na), (ctrl, nu if with_ctrl else 0), (sensor, ns)):
        for i in range(n):
            arr[:, col, i] += eps
            arr[:, col + 1, i] -= eps
            col += 2
    time = np.repeat(np.asarray(s.time).reshape(N)[:, None], P, axis=1)
    return States(time, qpos, qvel, act, ctrl, sensor), (nqt + nv + na, nu if with_ctrl else 0, ns)


def _jacobians(term: ResidualTerm, pert: States, params, eps: float):
    """Residual at the point ``(N, dim)`` and its input Jacobian ``(N, dim, nin)``."""
    r = term.evaluate(pert, params)  # (N, P, dim)
    plus, minus = r[:, 1::2], r[:, 2::2]
    J = np.swapaxes((plus - minus) / (2 * eps), 1, 2)
    return r[:, 0], J


def cost_derivatives(
    task: Task,
    sim,
    X: np.ndarray,
    U: np.ndarray,
    S: np.ndarray,
    C: np.ndarray | None = None,
    D: np.ndarray | None = None,
    *,
    eps: float = 1e-6,
    hessians: bool = True,
) -> CostDerivatives:
    """Gauss-Newton derivatives of the summed cost along one trajectory.

    Parameters
    ----------
    task, sim
        The task and the simulator that produced ``X, U, S``.
    X, U, S
        States ``(H+1, nstate)``, controls ``(H, nu)``, sensors ``(H, ns)``.
    C, D
        Sensor Jacobians ``(H, ns, ndx)``, ``(H, ns, nu)`` (``None``: no sensors).
    hessians
        Skip the Hessians (the gradient planner needs only first derivatives).
    """
    H = U.shape[0]
    ndx, nu = sim.ndx, sim.nu
    run, last = sim.states(X[None], U[None], S[None])
    run = States(
        *(np.asarray(a)[0] for a in (run.time, run.qpos, run.qvel, run.act, run.ctrl, run.sensor))
    )
    last = States(
        *(
            np.asarray(a)[0][None]
            for a in (last.time, last.qpos, last.qvel, last.act, last.ctrl, last.sensor)
        )
    )
    use_sensor = C is not None and S.shape[-1] > 0
    out = CostDerivatives(
        np.zeros((H, ndx)),
        np.zeros((H, nu)),
        np.zeros((H, ndx, ndx)) if hessians else None,
        np.zeros((H, nu, ndx)) if hessians else None,
        np.zeros((H, nu, nu)) if hessians else None,
        np.zeros(ndx),
        np.zeros((ndx, ndx)),
    )
    if task.terms:
        pert, (nxi, nuu, ns) = _perturbed(sim, run, eps, True, use_sensor)
        for term in task.terms:
            if term.weight == 0:
                continue
            r, J = _jacobians(term, pert, task.parameters, eps)
            Jx = J[..., :nxi]
            Ju = J[..., nxi : nxi + nuu]
            if use_sensor:
                Js = J[..., nxi + nuu :]
                Jx = Jx + Js @ C
                Ju = Ju + Js @ D
            _accumulate(term, r, Jx, Ju, out.lx, out.lu, out.lxx, out.lux, out.luu, hessians)
    if task.terminal:
        pert, _ = _perturbed(sim, last, eps, False, False)
        for term in task.terminal:
            r, J = _jacobians(term, pert, task.parameters, eps)
            fx, fxx = out.fx[None], out.fxx[None]
            _accumulate(term, r, J, None, fx, None, fxx, None, None, True)
    return out


def _accumulate(term, r, Jx, Ju, lx, lu, lxx, lux, luu, hessians):
    norm = norms.get(term.norm)
    g = term.weight * norm.grad(r, term.p)  # (N, dim)
    lx += np.einsum("nd,ndx->nx", g, Jx)
    if Ju is not None:
        lu += np.einsum("nd,ndu->nu", g, Ju)
    if not hessians:
        return
    Hn = term.weight * norm.hess(r, term.p)  # (N, dim, dim)
    HJx = Hn @ Jx
    lxx += np.swapaxes(Jx, 1, 2) @ HJx
    if Ju is not None:
        lux += np.swapaxes(Ju, 1, 2) @ HJx
        luu += np.swapaxes(Ju, 1, 2) @ (Hn @ Ju)
