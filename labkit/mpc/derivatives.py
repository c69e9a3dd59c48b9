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

from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from labkit.mpc import norms
from labkit.mpc.task import ResidualTerm, States, Task

if TYPE_CHECKING:
    from labkit.mpc.analytic_dynamics import AnalyticSimulator
    from labkit.mpc.dynamics import MujocoSimulator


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


def uses_sensors(task: Task, sim: MujocoSimulator | AnalyticSimulator) -> bool:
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


#: The residual inputs, in the column order of the Jacobians.
GROUPS = ("qpos", "qvel", "act", "ctrl", "sensor")


def _sizes(sim, s: States) -> dict[str, int]:
    """Tangent size of each input group (positions move in the tangent space)."""
    return {
        "qpos": sim.nqt,
        "qvel": s.qvel.shape[-1],
        "act": s.act.shape[-1],
        "ctrl": s.ctrl.shape[-1],
        "sensor": s.sensor.shape[-1],
    }


def dependencies(
    term: ResidualTerm,
    sim: MujocoSimulator | AnalyticSimulator,
    s: States,
    params: Mapping[str, np.ndarray],
) -> tuple[bool, ...]:
    """Which input groups (:data:`GROUPS`) a term's residual reads.

    Probed at up to three states of ``s`` (a 1-D batch): a group counts as
    read if putting NaN into it yields a NaN residual *or* moving it by a
    random amount changes the residual (the second catches residuals that
    hide NaN, e.g. behind comparisons). Cached on ``sim`` per residual
    function, so the probe runs once per term.
    """
    cache = sim.__dict__.setdefault("_residual_deps", {})
    hit = cache.get(id(term))
    if hit is not None and hit[0] is term.residual:
        return hit[1]
    N = s.qpos.shape[0]
    idx = np.unique(np.array([0, N // 2, N - 1]))
    base = States(*(np.asarray(a)[idx].copy() for a in _fields(s)))
    r0 = term.evaluate(base, params)
    rng = np.random.default_rng(0)
    used = []
    for g in GROUPS:
        arr = getattr(base, g)
        if arr.shape[-1] == 0:
            used.append(False)
            continue
        fields = {f: getattr(base, f) for f in ("time", *GROUPS)}
        fields[g] = np.full_like(arr, np.nan)
        with np.errstate(invalid="ignore"):
            r_nan = term.evaluate(States(**fields), params)
        if g == "qpos":
            moved = sim.perturb_qpos(arr, 0.1 * rng.standard_normal((len(idx), sim.nqt)))
        else:
            moved = arr + 0.1 * rng.standard_normal(arr.shape)
        fields[g] = moved
        r_mv = term.evaluate(States(**fields), params)
        used.append(bool(np.isnan(r_nan).any() or not np.array_equal(r_mv, r0)))
    cache[id(term)] = (term.residual, tuple(used))
    return cache[id(term)][1]


def _fields(s: States):
    return (s.time, s.qpos, s.qvel, s.act, s.ctrl, s.sensor)


def _perturbed(sim, s: States, eps: float, used: tuple[bool, ...]):
    """States ``(N, P)``: column 0 unperturbed, then +/- eps along every used input."""
    N = s.qpos.shape[0]
    sizes = _sizes(sim, s)
    nin = sum(sizes[g] for g, u in zip(GROUPS, used, strict=True) if u)
    P = 1 + 2 * nin
    arrays = {g: np.repeat(getattr(s, g)[:, None], P, axis=1) for g in GROUPS}
    col = 1
    for g, u in zip(GROUPS, used, strict=True):
        if not u:
            continue
        for i in range(sizes[g]):
            if g == "qpos":  # positions move along the tangent space
                for sign in (1.0, -1.0):
                    dq = np.zeros((N, sim.nqt))
                    dq[:, i] = sign * eps
                    arrays[g][:, col] = sim.perturb_qpos(s.qpos, dq)
                    col += 1
            else:
                arrays[g][:, col, i] += eps
                arrays[g][:, col + 1, i] -= eps
                col += 2
    time = np.repeat(np.asarray(s.time).reshape(N)[:, None], P, axis=1)
    return States(time, **arrays)


def _jacobians(term: ResidualTerm, pert: States, params, eps: float):
    """Residual at the point ``(N, dim)`` and its input Jacobian ``(N, dim, nin)``."""
    r = term.evaluate(pert, params)  # (N, P, dim)
    plus, minus = r[:, 1::2], r[:, 2::2]
    J = np.swapaxes((plus - minus) / (2 * eps), 1, 2)
    return r[:, 0], J


def _split(J, sizes, used, ndx, nu, N, dim):
    """Scatter the used columns of ``J`` into ``Jx (N, dim, ndx)``, ``Ju``, ``Js`` (or None)."""
    parts, col = {}, 0
    for g, u in zip(GROUPS, used, strict=True):
        if u:
            parts[g] = J[..., col : col + sizes[g]]
            col += sizes[g]
    xs = [g for g in ("qpos", "qvel", "act") if sizes[g]]
    if all(g in parts for g in xs):
        Jx = np.concatenate([parts[g] for g in xs], axis=-1) if len(xs) > 1 else parts[xs[0]]
    else:
        Jx = np.zeros((N, dim, ndx))
        start = 0
        for g in ("qpos", "qvel", "act"):
            if g in parts:
                Jx[..., start : start + sizes[g]] = parts[g]
            start += sizes[g]
    Ju = parts.get("ctrl", np.zeros((N, dim, nu)))
    return Jx, Ju, parts.get("sensor")


def cost_derivatives(
    task: Task,
    sim: MujocoSimulator | AnalyticSimulator,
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

    Each term is differentiated only in the input groups it reads
    (:func:`dependencies`), so e.g. a sensor-only term costs a few columns,
    not one per state, control and sensor entry.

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
    run = States(*(np.asarray(a)[0] for a in _fields(run)))
    last = States(*(np.asarray(a)[0][None] for a in _fields(last)))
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
    sizes = _sizes(sim, run)
    perts: dict[tuple[bool, ...], States] = {}
    for term in task.terms:
        if term.weight == 0:
            continue
        used = list(dependencies(term, sim, run, task.parameters))
        used[4] = used[4] and use_sensor
        used = tuple(used)
        if used not in perts:
            perts[used] = _perturbed(sim, run, eps, used)
        r, J = _jacobians(term, perts[used], task.parameters, eps)
        Jx, Ju, Js = _split(J, sizes, used, ndx, nu, H, term.dim)
        if Js is not None:
            Jx = Jx + Js @ C
            Ju = Ju + Js @ D
        _accumulate(term, r, Jx, Ju, out.lx, out.lu, out.lxx, out.lux, out.luu, hessians)
    if task.terminal:
        used = (True, True, True, False, False)
        pert = _perturbed(sim, last, eps, used)
        lsizes = _sizes(sim, last)
        for term in task.terminal:
            r, J = _jacobians(term, pert, task.parameters, eps)
            Jx, _, _ = _split(J, lsizes, used, ndx, nu, 1, term.dim)
            fx, fxx = out.fx[None], out.fxx[None]
            _accumulate(term, r, Jx, None, fx, None, fxx, None, None, True)
    return out


def _accumulate(term, r, Jx, Ju, lx, lu, lxx, lux, luu, hessians):
    norm = norms.get(term.norm)
    g = term.weight * norm.grad(r, term.p)  # (N, dim)
    lx += np.einsum("nd,ndx->nx", g, Jx)
    if Ju is not None:
        lu += np.einsum("nd,ndu->nu", g, Ju)
    if not hessians:
        return
    if term.norm == "quadratic":  # norm Hessian w I: skip building and applying it
        HJx = term.weight * Jx
        HJu = None if Ju is None else term.weight * Ju
    else:
        Hn = term.weight * norm.hess(r, term.p)  # (N, dim, dim)
        HJx = Hn @ Jx
        HJu = None if Ju is None else Hn @ Ju
    lxx += np.swapaxes(Jx, 1, 2) @ HJx
    if Ju is not None:
        JuT = np.swapaxes(Ju, 1, 2)
        lux += JuT @ HJx
        luu += JuT @ HJu
