"""Each corrected number in the notebooks, recomputed here so the prose cannot drift.

Every test recomputes a quantity from the model or the code, independently of
the notebook, and where the notebook states the number, reads the number from
the notebook's markdown and compares.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import mujoco
import numpy as np
import pytest

import labkit.models
from labkit import faults
from labkit.mpc import planners, tasks
from labkit.robot import Arm, joint_bias

NOTEBOOKS = Path(__file__).resolve().parents[1] / "notebooks"


def _markdown(name: str) -> str:
    nb = json.loads((NOTEBOOKS / name).read_text(encoding="utf-8"))
    return "\n".join("".join(c["source"]) for c in nb["cells"] if c["cell_type"] == "markdown")


def _at(model: mujoco.MjModel, q: np.ndarray) -> mujoco.MjData:
    d = mujoco.MjData(model)
    d.qpos[Arm(model).qpos_adr] = q
    mujoco.mj_forward(model, d)
    return d


def test_s2_02_singularity_is_not_at_joint4_zero():
    """S2.2: sigma_min(J) is smallest near joint4 = -0.47 rad, the value the prose states."""
    model = labkit.models.load("panda_position_scene")
    arm = Arm(model)
    q = np.array([0.0, 0.8, 0.0, -0.467, 0.0, 1.2, 0.785])
    elbow = np.linspace(-2.8, -0.07, 547)  # 5 mrad grid, as fine as the prose's two digits
    sig = []
    for q4 in elbow:
        q[3] = q4
        sig.append(np.linalg.svd(arm.jacobian(_at(model, q)), compute_uv=False)[-1])
    sig = np.array(sig)
    best = elbow[int(np.argmin(sig))]
    stated = float(
        re.search(
            r"`joint4` \$\\approx(-0\.\d+)\$ rad", _markdown("S2_02_mjctrl_controllers.ipynb")
        )[1]
    )
    assert best == pytest.approx(stated, abs=0.01)
    assert (
        sig[-1] > 10 * sig.min()
    )  # near joint4 = 0 (its limit -0.07) the arm is far from singular


def test_s2_02_gravcomp_after_compiling_does_nothing():
    """The gravcomp correction: set on the compiled model it is ignored; in the spec it holds."""
    late = labkit.models.load("panda")
    late.body_gravcomp[:] = 1.0
    early = labkit.models.load("panda", gravcomp=True)
    assert late.ngravcomp == 0 and early.ngravcomp > 0
    drift = {}
    for label, m in (("late", late), ("early", early)):
        d = mujoco.MjData(m)
        mujoco.mj_resetDataKeyframe(m, d, m.key("home").id)
        for _ in range(250):
            mujoco.mj_step(m, d)
        drift[label] = np.abs(d.qpos[:7] - m.key("home").qpos[:7]).max()
    assert drift["late"] > 0.1 > 0.01 > drift["early"]


def test_s2_11_nullspace_identity_holds_with_n_not_its_transpose():
    """With N = I - J^T Jbar^T: J M^-1 N = 0 and J^T Lambda J M^-1 h + N h = h; N^T fails both."""
    model = labkit.models.load("panda")
    arm = Arm(model)
    d = _at(model, np.array([0.3, 0.6, -0.2, -1.8, 0.4, 1.9, 0.5]))
    d.qvel[arm.dof_adr] = [0.3, -0.2, 0.5, 0.1, -0.4, 0.2, 0.3]
    mujoco.mj_forward(model, d)
    J, M = arm.jacobian(d), arm.mass_matrix(d)
    h = joint_bias(model, d)[arm.dof_adr]
    minv_jt = np.linalg.solve(M, J.T)
    lam = np.linalg.inv(J @ minv_jt)
    N = np.eye(arm.n) - J.T @ (minv_jt @ lam).T
    assert np.abs(J @ np.linalg.solve(M, N)).max() < 1e-9
    assert np.allclose(J.T @ lam @ J @ np.linalg.solve(M, h) + N @ h, h, atol=1e-9)
    wrong = J.T @ lam @ J @ np.linalg.solve(M, h) + N.T @ h
    assert np.abs(wrong - h).max() > 1e-3 * np.abs(h).max()
    assert np.abs(J @ np.linalg.solve(M, N.T)).max() > 1e-3


def test_capstone_lambda_depends_on_the_push_axis():
    """Capstone: Lambda's diagonal at home is ~14 / 5 / 7 kg (x / y / z); y is the push."""
    model = labkit.models.load("panda_scene")
    arm = Arm(model)
    d = _at(model, arm.keyframe_q("home"))
    J, M = arm.jacobian(d), arm.mass_matrix(d)
    lam = np.diag(np.linalg.inv(J @ np.linalg.solve(M, J.T)))[:3]
    text = _markdown("S2_14_capstone.ipynb")
    stated = re.search(
        r"about (\d+) kg along \$x\$, (\d+) kg\s+along \$y\$ and (\d+) kg along \$z\$", text
    )
    assert stated, "the capstone no longer states Lambda per axis"
    assert np.allclose(lam, [float(v) for v in stated.groups()], atol=0.6)
    assert int(np.argmin(lam)) == 1  # the push axis is the lightest
    against_push = re.search(r"only about (\d+) N/m", text)
    assert 100 * lam[1] == pytest.approx(float(against_push[1]), rel=0.05)


def test_s2_13_push_offset_is_f_over_k():
    """S2.13 states the leftover offset of a never-cleared 40 N push as 67 mm = f / K."""
    force = 40.0  # the prose's example, inside the lab's drawn range
    lo, hi = faults.RANGES["push"]
    assert lo <= force <= hi
    offset_mm = force / faults.KP * 1e3
    text = _markdown("S2_13_causal_chains.ipynb")
    assert f"{offset_mm:.0f} mm" in text
    assert f"{force:.0f} N over {faults.KP:.0f} N/m" in text
    # the nominal stiffness the prose writes out
    k = ",".join(f"{v:.0f}" for v in [faults.KP] * 3 + [faults.KR] * 3)
    assert f"\\operatorname{{diag}}({k})" in text


def test_trajectory_cost_is_the_mean_over_h_steps_not_h_plus_1_points():
    """D-mpc1: labkit's cost is the mean over the H state-control steps (MJPC: H + 1 points)."""
    task = tasks.make("particle")
    pl = planners.make("sampling", task, nthread=1, horizon=0.5)
    H = pl.steps
    d = task.make_data()
    full = mujoco.mjtState.mjSTATE_FULLPHYSICS
    x0 = np.empty(mujoco.mj_stateSize(task.model, full))
    mujoco.mj_getState(task.model, d, x0, full)
    U = np.full((1, H, task.model.nu), 0.3)
    ev = pl.evaluate(x0, U)
    per_step = ev.cost.per_step[0]
    assert per_step.shape[0] == H
    assert ev.cost.total[0] == pytest.approx(per_step.mean())
    pl.close()


def test_knots_span_the_controls_not_mjpcs_final_point():
    """D-mpc1: labkit's knots span (H - 1) dt (first to last control); MJPC's span H dt."""
    task = tasks.make("particle")
    pl = planners.make("sampling", task, nthread=1, horizon=0.5, knots=5)
    d = task.make_data()
    full = mujoco.mjtState.mjSTATE_FULLPHYSICS
    x0 = np.empty(mujoco.mj_stateSize(task.model, full))
    mujoco.mj_getState(task.model, d, x0, full)
    kt = pl.iterate(x0).policy.knot_times
    H, dt = pl.steps, pl.sim.dt
    assert kt[-1] - kt[0] == pytest.approx((H - 1) * dt)
    assert np.allclose(np.diff(kt), (H - 1) * dt / 4)
    assert kt[-1] - kt[0] != pytest.approx(H * dt)  # MJPC's span, recorded as a difference
    pl.close()


def test_ilqg_line_search_sizes_match_mjpc_without_the_zero_step():
    """MJPC: LogScale(1, 1e-3) over 9 points + 0; labkit's parallel search: 10 from 1 to 1e-3."""
    pl = planners.make("ilqg", tasks.make("particle"), nthread=1)
    steps = pl.steps_sizes()
    assert steps[0] == 1.0 and steps[-1] == pytest.approx(1e-3) and len(steps) == 10
    assert np.allclose(np.diff(np.log10(steps)), -1.0 / 3.0)
    assert pl.settings["mu_schedule"] == "mjpc"  # the default is MJPC's schedule (S2.8)
    pl.close()


def test_s2_01_the_mpc_lab_has_planner_sliders():
    """S2.1: the planner settings the prose names are parameters of the mpc lab."""
    import labkit.labs

    lab = labkit.labs.open("mpc", serve=False, task="cartpole-balance", planner="ilqg")
    try:
        names = set(lab.params.as_dict())
    finally:
        lab.stop()
    text = _markdown("S2_01_mjpc_planners.ipynb")
    for setting in (
        "n_samples",
        "exploration",
        "temperature",
        "knots",
        "spline",
        "mu_init",
        "line_search",
    ):
        assert setting in names
        assert f"`{setting}`" in text
