"""Per-step cost of the course's arm controllers, as ratios measured in one run.

Run ``python bench/controllers.py`` (``LABKIT_FAST=1`` for a short run,
``--menagerie`` to add the Menagerie Panda). For the Panda it times, on the
same states and targets:

* a raw NumPy damped-least-squares step (the reference floor),
* differential IK (``labkit.controllers.diffik``),
* operational-space control (``labkit.controllers.opspace``, torque Panda),
* labkit's own QP IK (``QPIK.solve``) and mink's ``solve_ik`` with the same
  tasks and limits (frame + posture task, joint limits, velocity limits),
* labkit's mink back end (``MinkIK.solve``: mink plus copying the state in).

The machines are shared and noisy (DESIGN.md section 6), so the calls are
interleaved round-robin over a set of states, each timed with
``time.perf_counter``, and the table reports medians and ratios from this run
only. The headline is ``own QP / mink``.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from collections.abc import Callable

import mink
import mujoco
import numpy as np

from labkit import models
from labkit.controllers.diffik import DiffIKParams, diffik
from labkit.controllers.mink_ik import MinkIK
from labkit.controllers.opspace import opspace
from labkit.controllers.qp_ik import QPIK, FrameTask, PostureTask
from labkit.errors import ModelError
from labkit.fast import pick
from labkit.robot import Arm

# The course's checkout keeps Menagerie robots beside the repository (as tests do).
_SHARED = os.path.join(
    os.path.dirname(os.path.abspath(__file__)), "..", "..", "shared", "menagerie"
)
if "MENAGERIE_ROOT" not in os.environ and os.path.isdir(_SHARED):
    os.environ["MENAGERIE_ROOT"] = os.path.normpath(_SHARED)

SITE = "attachment_site"
DT = 0.002
VMAX = 2.0


def _states(
    model: mujoco.MjModel, n: int, seed: int
) -> list[tuple[mujoco.MjData, np.ndarray, np.ndarray]]:
    """``n`` (data, target_pos, target_quat) triples near the home pose, kinematics done."""
    rng = np.random.default_rng(seed)
    home = model.key_qpos[0] if model.nkey else model.qpos0
    sid = model.site(SITE).id
    lo, hi = model.jnt_range[:, 0], model.jnt_range[:, 1]
    out = []
    for _ in range(n):
        d = mujoco.MjData(model)
        pad = 0.05 * (hi - lo)
        d.qpos[:] = np.clip(home + rng.normal(0.0, 0.3, model.nq), lo + pad, hi - pad)
        mujoco.mj_forward(model, d)
        pos = d.site_xpos[sid] + rng.normal(0.0, 0.05, 3)
        quat = np.empty(4)
        mujoco.mju_mat2Quat(quat, d.site_xmat[sid])
        quat = quat + rng.normal(0.0, 0.05, 4)
        out.append((d, pos, quat / np.linalg.norm(quat)))
    return out


def _numpy_dls(model: mujoco.MjModel, arm: Arm) -> Callable:
    """The floor: ``dq = J^T (J J^T + 1e-4 I)^-1 e`` with world-frame errors."""
    sid, dofs = arm.site_id, arm.dof_adr
    jac = np.zeros((6, model.nv))
    cur, conj, diff, err = np.empty(4), np.empty(4), np.empty(4), np.empty(6)
    reg = 1e-4 * np.eye(6)

    def step(d: mujoco.MjData, pos: np.ndarray, quat: np.ndarray) -> np.ndarray:
        mujoco.mj_jacSite(model, d, jac[:3], jac[3:], sid)
        J = jac[:, dofs]
        mujoco.mju_mat2Quat(cur, d.site_xmat[sid])
        mujoco.mju_negQuat(conj, cur)
        mujoco.mju_mulQuat(diff, quat, conj)
        err[:3] = pos - d.site_xpos[sid]
        mujoco.mju_quat2Vel(err[3:], diff, 1.0)
        return J.T @ np.linalg.solve(J @ J.T + reg, err)

    return step


def _mink_raw(model: mujoco.MjModel, joints: list[str]) -> tuple[Callable, Callable]:
    """mink as the chapter uses it: Configuration, tasks, limits, ``solve_ik``."""
    cfg = mink.Configuration(model)
    frame = mink.FrameTask(SITE, "site", position_cost=1.0, orientation_cost=1.0)
    posture = mink.PostureTask(model, cost=1e-2)
    limits = [
        mink.ConfigurationLimit(model),
        mink.VelocityLimit(model, {j: VMAX for j in joints}),
    ]
    tasks = [frame, posture]
    posture.set_target(model.key_qpos[0] if model.nkey else model.qpos0)

    def prepare(d: mujoco.MjData, pos: np.ndarray, quat: np.ndarray) -> None:
        cfg.update(d.qpos)  # outside the timed call: kinematics, like mj_forward for ours
        frame.set_target(mink.SE3(np.concatenate([quat, pos])))

    def solve() -> np.ndarray:
        return mink.solve_ik(cfg, tasks, DT, "daqp", limits=limits)

    return prepare, solve


def bench(name: str, reps: int, n_states: int) -> dict[str, float]:
    """Time every controller on ``name`` (and its torque twin for OSC); print a table."""
    model = models.load(name)
    arm = Arm(model, site=SITE)
    joints = list(arm.joint_names)
    states = _states(model, n_states, seed=1)

    # Everything set up once, outside the timed calls.
    dls = _numpy_dls(model, arm)
    dparams = DiffIKParams()
    posture = PostureTask(cost=1e-2, target=arm.keyframe_q("home") if model.nkey else None)
    qp_settings = dict(
        joints=joints,
        frame=FrameTask(SITE, position_cost=1.0, orientation_cost=1.0),
        posture=posture,
        velocity_limits=VMAX,
    )
    own = QPIK(model, **qp_settings)
    helper = MinkIK(model, **qp_settings)
    mink_prepare, mink_solve = _mink_raw(model, joints)

    osc = None
    if name == "panda_position":  # OSC needs torque motors: the built-in torque Panda
        tmodel = models.load("panda")
        tarm = Arm(tmodel, site=SITE)
        tstates = _states(tmodel, n_states, seed=1)
        osc = (tarm, tstates)

    # Same answer check before timing (own QP vs mink on every state).
    worst = 0.0
    for d, pos, quat in states:
        mink_prepare(d, pos, quat)
        v = mink_solve()[arm.dof_adr]
        worst = max(worst, float(np.abs(own.solve(d, pos, quat, DT).velocity - v).max()))

    methods: dict[str, Callable[[int], None]] = {}

    def numpy_dls(i: int) -> None:
        dls(*states[i])

    def diff_ik(i: int) -> None:
        d, pos, quat = states[i]
        diffik(arm, d, pos, quat, dparams)

    def own_qp(i: int) -> None:
        d, pos, quat = states[i]
        own.solve(d, pos, quat, DT)

    def mink_ik(i: int) -> None:
        mink_solve()

    def mink_helper(i: int) -> None:
        d, pos, quat = states[i]
        helper.solve(d, pos, quat, DT)

    methods["numpy DLS step"] = numpy_dls
    methods["diffik (labkit)"] = diff_ik
    if osc is not None:
        tarm, tstates = osc

        def osc_step(i: int) -> None:
            d, pos, quat = tstates[i]
            opspace(tarm, d, pos, quat)

        methods["opspace OSC (labkit, torque Panda)"] = osc_step
    methods["QP IK, own (QPIK.solve)"] = own_qp
    methods["QP IK, mink solve_ik"] = mink_ik
    methods["QP IK, MinkIK.solve (helper)"] = mink_helper

    times: dict[str, list[float]] = {k: [] for k in methods}
    clock = time.perf_counter
    warmup = max(20, reps // 10)
    for r in range(warmup + reps):
        i = r % n_states
        mink_prepare(*states[i])  # mink's state for this sample, untimed
        for key, fn in methods.items():
            t0 = clock()
            fn(i)
            t1 = clock()
            if r >= warmup:
                times[key].append(t1 - t0)

    med = {k: statistics.median(v) * 1e6 for k, v in times.items()}
    ref_np = med["numpy DLS step"]
    ref_mink = med["QP IK, mink solve_ik"]
    print(f"\n{name}: {arm.n} arm joints, {n_states} states, {reps} interleaved reps each")
    print(
        f"QP: {own.n} variables, {own.n_inequalities} inequalities in mink's form "
        f"(solved as {own.n} box bounds + {own._m} rows); own vs mink max |dv| = {worst:.1e}"
    )
    w = max(len(k) for k in med)
    print(f"{'method':<{w}}  {'median us':>10}  {'p90 us':>8}  {'/ numpy':>8}  {'/ mink':>7}")
    for k, v in med.items():
        p90 = float(np.percentile(times[k], 90)) * 1e6
        print(f"{k:<{w}}  {v:10.1f}  {p90:8.1f}  {v / ref_np:8.2f}  {v / ref_mink:7.2f}")
    ratio = med["QP IK, own (QPIK.solve)"] / ref_mink
    print(f"=> own QP / mink solve_ik = {ratio:.2f} (aim <= 1.0)")
    return {"own_over_mink": ratio, **med}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reps", type=int, default=pick(full=3000, fast=200))
    parser.add_argument("--states", type=int, default=pick(full=50, fast=10))
    parser.add_argument(
        "--menagerie", action="store_true", help="also the Menagerie Panda (needs MENAGERIE_ROOT)"
    )
    args = parser.parse_args(argv)
    bench("panda_position", args.reps, args.states)
    if args.menagerie:
        try:
            bench("menagerie:franka_emika_panda", args.reps, args.states)
        except ModelError as exc:
            print(f"\nMenagerie Panda skipped: {exc}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
