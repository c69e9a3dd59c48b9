"""iLQG's backward pass: the reference in the chapter's variables, the augmented form, and
an independent reference (the batch least-squares optimum of a linear-quadratic problem)."""

from __future__ import annotations

import numpy as np
import pytest

from labkit.mpc import planners, tasks
from labkit.mpc.derivatives import CostDerivatives
from labkit.mpc.planners.backward_pass import (
    FORMS,
    BackwardPassFailure,
    backward_pass,
    riccati,
    riccati_step,
)


def random_lq_problem(nu: int, H: int = 25, ndx: int = 4, seed: int = 3):
    """Random time-varying LQ data with positive definite cost Hessians."""
    rng = np.random.default_rng(seed)
    A = np.eye(ndx) + 0.05 * rng.standard_normal((H, ndx, ndx))
    B = 0.1 * rng.standard_normal((H, ndx, nu))

    def pd(n):
        R = rng.standard_normal((H, n, n))
        return R @ np.swapaxes(R, 1, 2) / n + 0.1 * np.eye(n)

    Wf = rng.standard_normal((ndx, ndx))
    d = CostDerivatives(
        lx=rng.standard_normal((H, ndx)),
        lu=rng.standard_normal((H, nu)),
        lxx=pd(ndx),
        lux=0.05 * rng.standard_normal((H, nu, ndx)),
        luu=pd(nu),
        fx=rng.standard_normal(ndx),
        fxx=Wf @ Wf.T + 0.1 * np.eye(ndx),
    )
    return A, B, d


def _batch_optimum(A, B, d):
    """The LQ problem solved in one piece: stack ``u``, write ``x = G u``, minimise the quadratic.

    Independent of any recursion: ``J(u) = ½ uᵀ Hm u + gᵀ u`` (``x_0 = 0``), so
    ``u* = -Hm⁻¹ g`` and the optimal change of the cost is ``-½ gᵀ Hm⁻¹ g``.
    """
    H, ndx, nu = B.shape
    G = np.zeros(((H + 1) * ndx, H * nu))  # x_t = sum_s Phi(t, s+1) B_s u_s
    for s in range(H):
        x = np.zeros((ndx, nu))
        for t in range(s, H):
            x = (A[t] @ x) + (B[t] if t == s else 0.0)
            G[(t + 1) * ndx : (t + 2) * ndx, s * nu : (s + 1) * nu] = x
    Q = np.zeros(((H + 1) * ndx,) * 2)
    R = np.zeros((H * nu,) * 2)
    N = np.zeros((H * nu, (H + 1) * ndx))
    for t in range(H):
        Q[t * ndx : (t + 1) * ndx, t * ndx : (t + 1) * ndx] = d.lxx[t]
        R[t * nu : (t + 1) * nu, t * nu : (t + 1) * nu] = d.luu[t]
        N[t * nu : (t + 1) * nu, t * ndx : (t + 1) * ndx] = d.lux[t]
    Q[H * ndx :, H * ndx :] = d.fxx
    q = np.concatenate([d.lx.ravel(), d.fx])
    Hm = G.T @ Q @ G + R + N @ G + G.T @ N.T
    g = G.T @ q + d.lu.ravel()
    u = -np.linalg.solve(Hm, g)
    return u.reshape(H, nu), -0.5 * g @ np.linalg.solve(Hm, g)


@pytest.mark.parametrize("form", sorted(FORMS))
@pytest.mark.parametrize("nu", [1, 3])
def test_backward_pass_solves_the_lq_problem(form, nu):
    """mu = 0 on an LQ problem: k, K rolled out from x = 0 give the batch optimum, dV its value."""
    A, B, d = random_lq_problem(nu)
    H = len(B)
    k, K, dV1, dV2 = FORMS[form](A, B, d, 0.0, np.zeros((H, nu)), None)
    x, u = np.zeros(A.shape[1]), np.empty((H, nu))
    for t in range(H):
        u[t] = k[t] + K[t] @ x
        x = A[t] @ x + B[t] @ u[t]
    u_star, dJ = _batch_optimum(A, B, d)
    np.testing.assert_allclose(u, u_star, rtol=1e-8, atol=1e-10)
    assert dV1 + dV2 == pytest.approx(dJ, rel=1e-8)


@pytest.mark.parametrize("nu", [1, 3])
@pytest.mark.parametrize("mu", [0.0, 0.3, 10.0])
@pytest.mark.parametrize("bounded", [False, True])
def test_the_augmented_form_equals_the_reference(nu, mu, bounded):
    """The one switch (ILQG.backward_form) changes no number: both forms, with and without
    clamped controls."""
    A, B, d = random_lq_problem(nu, seed=5)
    H = len(B)
    U = np.random.default_rng(1).uniform(-0.5, 0.5, (H, nu))
    box = np.tile([-0.6, 0.6], (nu, 1)) if bounded else None
    ref = riccati(A, B, d, mu, U, box)
    aug = backward_pass(A, B, d, mu, U, box)
    for r, a in zip(ref, aug, strict=True):
        np.testing.assert_allclose(a, r, rtol=1e-9, atol=1e-11)
    if bounded:  # the box acted: some controls sit on a bound, with no feedback there
        k, K = ref[0], ref[1]
        on_bound = np.isclose(np.abs(U + k), 0.6, rtol=0, atol=1e-12)
        assert on_bound.any()
        np.testing.assert_array_equal(K[on_bound], 0.0)


def test_riccati_step_uses_the_unregularised_quu_in_the_value():
    """MJPC's convention: the gains invert Quu + mu I, V and dV use Quu itself."""
    A, B, d = random_lq_problem(2, H=1)
    Vx, Vxx, mu = d.fx, d.fxx, 0.7
    s = riccati_step(Vx, Vxx, A[0], B[0], d.lx[0], d.lu[0], d.lxx[0], d.lux[0], d.luu[0], mu, 0)
    np.testing.assert_allclose(s.Quu, d.luu[0] + B[0].T @ Vxx @ B[0])
    reg = s.Quu + mu * np.eye(2)
    np.testing.assert_allclose(s.k, -np.linalg.solve(reg, s.Qu))
    np.testing.assert_allclose(s.K, -np.linalg.solve(reg, s.Qux))
    # The value of the true model Q under the policy du = K dx + k, by its definition.
    want_vxx = s.Qxx + s.K.T @ s.Quu @ s.K + s.K.T @ s.Qux + s.Qux.T @ s.K
    np.testing.assert_allclose(s.Vxx, want_vxx)
    assert s.dV[1] == pytest.approx(0.5 * s.k @ s.Quu @ s.k)
    schur = s.Qxx + s.K.T @ s.Qux  # what Quu + mu I in the value would give
    assert not np.allclose(s.Vxx, schur)  # the two conventions differ at mu > 0


def test_a_non_positive_definite_model_fails_in_both_forms():
    A, B, d = random_lq_problem(2, H=5)
    for form in FORMS.values():
        with pytest.raises(BackwardPassFailure):
            form(A, B, d, -1e6, np.zeros((5, 2)), None)


def test_ilqg_runs_the_same_with_either_form():
    """The planner through either form: the same first plan to rounding, the same run after.

    Later iterations differ by more than rounding only because the finite-difference
    derivatives (step 1e-6) amplify a 1e-15 difference in the nominal: the steps taken
    and the costs still agree.
    """
    task = tasks.make("cartpole-swingup")
    runs = []
    for form in ("augmented", "riccati"):
        pl = planners.make("ilqg", task, nthread=1, seed=0, horizon=0.3)
        pl.backward_form = form
        x0 = pl.sim.state_of(task.model, task.make_data())
        its = [pl.iterate(x0) for _ in range(3)]
        runs.append(its)
        assert set(its[0].stats.times) >= {"rollout", "derivatives", "backward", "cost", "total"}
        pl.close()
    (a0, a1, a2), (r0, r1, r2) = runs
    np.testing.assert_allclose(a0.policy.ctrl, r0.policy.ctrl, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(a0.policy.K, r0.policy.K, rtol=1e-9, atol=1e-12)
    for a, r in ((a1, r1), (a2, r2)):
        assert a.stats.extra["step"] == r.stats.extra["step"]
        assert a.stats.cost == pytest.approx(r.stats.cost, rel=1e-6)
