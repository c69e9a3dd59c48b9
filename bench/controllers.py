"""Per-step cost of the course's arm controllers: ratio to the inline law, and the 2 ms budget.

Run ``python bench/controllers.py`` (``LABKIT_FAST=1`` for a short run). On
the built-in Panda (torque motors for the torque controllers, position
servos for the IK family) it times, on the same states and targets and in
one run, each library controller and the same law written inline the way
mjctrl writes it (plain MuJoCo and NumPy, constants hoisted out of the loop,
no validation, no result object):

======================  ==========================================  =====================
row                     labkit                                      inline reference
======================  ==========================================  =====================
joint PD                ``joint_pd``                                ``Kp e - Kd q̇ + h``
cartesian impedance     ``cartesian_impedance``                     ``Jᵀ(K e - D J q̇) + h``
opspace                 ``opspace`` (bias form)                     mjctrl ``opspace.py``
diffik                  ``diffik`` (plain DLS)                      mjctrl ``diffik.py``
nullspace diffik        ``diffik`` (``mjctrl_nullspace``)           mjctrl ``diffik_nullspace.py``
QP-IK step              ``QPIK.solve`` (frame + posture + limits)   ``mink.solve_ik`` (daqp)
======================  ==========================================  =====================

Two judgements (docs/architecture.md, section 6):

* **ratio**: labkit's median over the inline law's median, measured
  interleaved in the same process (a shared machine's noise hits both);
  the issue asks opspace and diffik to stay within 1.5 of the inline law.
* **budget**: each step's median as a fraction of the 2 ms period of a
  500 Hz control loop; the script exits non-zero when any controller takes
  more than 10 % of it.

Times are the CPU time of the calling thread (``time.thread_time``): on a
shared machine the wall-clock time adds whatever the other processes take
while this one waits for a core, which is not the controller's cost.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from collections.abc import Callable

import mink
import mujoco
import numpy as np

from labkit import models
from labkit.controllers import (
    QPIK,
    DiffIKParams,
    FrameTask,
    PostureTask,
    cartesian_impedance,
    diffik,
    joint_pd,
    opspace,
)
from labkit.controllers.joint_space import torque_limits
from labkit.fast import pick
from labkit.robot import Arm

SITE = "attachment_site"
PERIOD = 0.002  # s: a 500 Hz control loop
BUDGET = 0.10  # the largest fraction of the period one controller step may take
RATIO = 1.5  # opspace and diffik: at most this many times the inline law
DT = 0.01  # QP IK step (s) for the velocity limits
VMAX = 2.0  # rad/s, QP IK velocity limit

Step = Callable[[mujoco.MjData, np.ndarray, np.ndarray, np.ndarray], object]


def states(model: mujoco.MjModel, n: int, seed: int) -> list[tuple]:
    """``n`` (data, target_pos, target_quat, q_des) near the home pose, after ``mj_forward``."""
    rng = np.random.default_rng(seed)
    arm = Arm(model, site=SITE)
    home = model.key_qpos[0]
    out = []
    for _ in range(n):
        d = mujoco.MjData(model)
        d.qpos[:] = home
        d.qpos[arm.qpos_adr] += rng.normal(0.0, 0.2, arm.n)
        d.qvel[arm.dof_adr] = rng.normal(0.0, 0.3, arm.n)
        mujoco.mj_forward(model, d)
        pos = d.site_xpos[arm.site_id] + rng.normal(0.0, 0.05, 3)
        quat = np.empty(4)
        mujoco.mju_mat2Quat(quat, d.site_xmat[arm.site_id])
        quat = quat + rng.normal(0.0, 0.05, 4)
        out.append((d, pos, quat / np.linalg.norm(quat), arm.q(d) + rng.normal(0.0, 0.05, arm.n)))
    return out


# ---------------------------------------------------------------- the inline laws


def _pose_twist(model, data, sid, pos, quat, scratch):
    """mjctrl's error: ``[target - x, quat2vel(target * conj(x))]``."""
    site_quat, site_quat_conj, error_quat, twist = scratch
    twist[:3] = pos - data.site_xpos[sid]
    mujoco.mju_mat2Quat(site_quat, data.site_xmat[sid])
    mujoco.mju_negQuat(site_quat_conj, site_quat)
    mujoco.mju_mulQuat(error_quat, quat, site_quat_conj)
    mujoco.mju_quat2Vel(twist[3:], error_quat, 1.0)
    return twist


def inline_laws(torque: mujoco.MjModel, servo: mujoco.MjModel) -> dict[str, Step]:
    """The reference steps, written as mjctrl's scripts write them (nq == nv == 7 here)."""
    tarm, sarm = Arm(torque, site=SITE), Arm(servo, site=SITE)
    tsid, ssid = tarm.site_id, sarm.site_id
    nv = torque.nv
    lo, hi = torque_limits(tarm)
    scratch = (np.zeros(4), np.zeros(4), np.zeros(4), np.zeros(6))
    jac, M_inv, M = np.zeros((6, nv)), np.zeros((nv, nv)), np.zeros((nv, nv))
    eye_nv, diag = np.eye(nv), 1e-4 * np.eye(6)
    q0_t, q0_s = torque.key_qpos[0].copy(), servo.key_qpos[0].copy()
    # opspace.py constants (labkit's defaults are mjctrl's).
    Kp = np.array([100.0] * 3 + [50.0] * 3)
    Kd = 2.0 * np.sqrt(Kp)
    Kp_null = np.array([75.0, 75.0, 50.0, 50.0, 40.0, 25.0, 25.0])
    Kd_null = 2.0 * np.sqrt(Kp_null)
    Kn = np.array([10.0, 10.0, 10.0, 10.0, 5.0, 5.0, 5.0])
    K_imp = np.array([300.0] * 3 + [30.0] * 3)

    def bias(d):  # h, as labkit's joint_bias: qfrc_bias - gravcomp - springs
        return d.qfrc_bias - d.qfrc_gravcomp - d.qfrc_spring

    def pd(d, p, q, qd):
        mujoco.mj_fullM(torque, d, M)  # mujoco >= 4
        kd = 2.0 * np.sqrt(100.0 * np.diag(M))
        tau = 100.0 * (qd - d.qpos) - kd * d.qvel + bias(d)
        return np.clip(tau, lo, hi)

    def impedance(d, p, q, qd):
        twist = _pose_twist(torque, d, tsid, p, q, scratch)
        mujoco.mj_jacSite(torque, d, jac[:3], jac[3:], tsid)
        mujoco.mj_solveM(torque, d, M_inv, eye_nv)
        Mx = np.linalg.inv(jac @ M_inv @ jac.T)
        D = 2.0 * np.sqrt(K_imp * np.diag(Mx))
        tau = jac.T @ (K_imp * twist - D * (jac @ d.qvel)) + bias(d)
        return np.clip(tau, lo, hi)

    def osc(d, p, q, qd):  # mjctrl opspace.py, integration_dt = 1
        mujoco.mj_jacSite(torque, d, jac[:3], jac[3:], tsid)
        mujoco.mj_solveM(torque, d, M_inv, eye_nv)
        Mx_inv = jac @ M_inv @ jac.T
        if abs(np.linalg.det(Mx_inv)) >= 1e-2:
            Mx = np.linalg.inv(Mx_inv)
        else:
            Mx = np.linalg.pinv(Mx_inv, rcond=1e-2)
        twist = 0.95 * _pose_twist(torque, d, tsid, p, q, scratch)
        tau = jac.T @ Mx @ (Kp * twist - Kd * (jac @ d.qvel))
        Jbar = M_inv @ jac.T @ Mx
        ddq = Kp_null * (q0_t - d.qpos) - Kd_null * d.qvel
        tau += (eye_nv - jac.T @ Jbar.T) @ ddq
        tau += bias(d)
        return np.clip(tau, lo, hi)

    def dls(d, p, q, qd):  # mjctrl diffik.py
        error = _pose_twist(servo, d, ssid, p, q, scratch)
        mujoco.mj_jacSite(servo, d, jac[:3], jac[3:], ssid)
        dq = jac.T @ np.linalg.solve(jac @ jac.T + diag, error)
        qpos = d.qpos.copy()
        mujoco.mj_integratePos(servo, qpos, dq, 1.0)
        return np.clip(qpos, *servo.jnt_range.T)

    def dls_null(d, p, q, qd):  # mjctrl diffik_nullspace.py
        twist = _pose_twist(servo, d, ssid, p, q, scratch)
        twist *= 0.95 / 0.1
        mujoco.mj_jacSite(servo, d, jac[:3], jac[3:], ssid)
        dq = jac.T @ np.linalg.solve(jac @ jac.T + diag, twist)
        dq += (eye_nv - np.linalg.pinv(jac) @ jac) @ (Kn * (q0_s - d.qpos))
        dq_abs_max = np.abs(dq).max()
        if dq_abs_max > 0.785:
            dq *= 0.785 / dq_abs_max
        qpos = d.qpos.copy()
        mujoco.mj_integratePos(servo, qpos, dq, 0.1)
        return np.clip(qpos, *servo.jnt_range.T)

    return {
        "joint PD": pd,
        "cartesian impedance": impedance,
        "opspace": osc,
        "diffik": dls,
        "nullspace diffik": dls_null,
        "QP-IK step": mink_step(servo),
    }


def mink_step(model: mujoco.MjModel) -> Step:
    """One ``mink.solve_ik`` step: frame + posture task, joint and velocity limits."""
    conf = mink.Configuration(model)
    frame = mink.FrameTask(SITE, "site", position_cost=1.0, orientation_cost=1.0)
    post = mink.PostureTask(model, cost=1e-2)
    post.set_target(model.key_qpos[0])
    names = [model.joint(i).name for i in range(model.njnt)]
    limits = [mink.ConfigurationLimit(model), mink.VelocityLimit(model, dict.fromkeys(names, VMAX))]
    tasks = [frame, post]

    def step(d, p, q, qd):
        conf.update(d.qpos)
        frame.set_target(mink.SE3.from_rotation_and_translation(mink.SO3(q), p))
        return mink.solve_ik(conf, tasks, DT, "daqp", limits=limits)

    return step


# ---------------------------------------------------------------- labkit


def labkit_steps(torque: mujoco.MjModel, servo: mujoco.MjModel) -> dict[str, Step]:
    """The library's controllers on the same rows."""
    tarm, sarm = Arm(torque, site=SITE), Arm(servo, site=SITE)
    plain = DiffIKParams.mjctrl_diffik()
    nullspace = DiffIKParams.mjctrl_nullspace()
    qp = QPIK(servo, frame=FrameTask(SITE), posture=PostureTask(cost=1e-2), velocity_limits=VMAX)
    return {
        "joint PD": lambda d, p, q, qd: joint_pd(tarm, d, qd),
        "cartesian impedance": lambda d, p, q, qd: cartesian_impedance(tarm, d, p, q),
        "opspace": lambda d, p, q, qd: opspace(tarm, d, p, q),
        "diffik": lambda d, p, q, qd: diffik(sarm, d, p, q, plain),
        "nullspace diffik": lambda d, p, q, qd: diffik(sarm, d, p, q, nullspace),
        "QP-IK step": lambda d, p, q, qd: qp.solve(d, p, q, DT),
    }


def measure(reps: int) -> dict[str, dict[str, list[float]]]:
    """CPU seconds per step of every labkit and inline step, interleaved round-robin."""
    torque, servo = models.load("panda"), models.load("panda_position")
    ours, ref = labkit_steps(torque, servo), inline_laws(torque, servo)
    sts = {"torque": states(torque, 16, seed=1), "servo": states(servo, 16, seed=1)}
    servo_rows = {"diffik", "nullspace diffik", "QP-IK step"}
    times: dict[str, dict[str, list[float]]] = {"labkit": {}, "inline": {}}
    warmup = max(10, reps // 10)
    for r in range(warmup + reps):
        for name in ours:
            args = sts["servo" if name in servo_rows else "torque"][r % 16]
            for who, step in (("labkit", ours[name]), ("inline", ref[name])):
                c0 = time.thread_time()
                step(*args)
                c1 = time.thread_time()
                if r >= warmup:
                    times[who].setdefault(name, []).append(c1 - c0)
    return times


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reps", type=int, default=pick(full=2000, fast=200))
    args = parser.parse_args(argv)
    times = measure(args.reps)
    print(
        f"controller step: CPU time, ratio to the inline law, share of a "
        f"{PERIOD * 1e3:g} ms period ({args.reps} reps, interleaved)"
    )
    width = max(len(k) for k in times["labkit"])
    head = f"{'labkit us':>9}  {'inline us':>9}  {'ratio':>5}  {'of period':>9}"
    print(f"{'controller':<{width}}  {head}")
    over, slow = [], []
    for name, ts in times["labkit"].items():
        ours, ref = statistics.median(ts), statistics.median(times["inline"][name])
        ratio, frac = ours / ref, ours / PERIOD
        print(f"{name:<{width}}  {ours * 1e6:9.1f}  {ref * 1e6:9.1f}  {ratio:5.2f}  {frac:9.1%}")
        if frac > BUDGET:
            over.append(name)
        if name in ("opspace", "diffik") and ratio > RATIO:
            slow.append(name)
    if slow:
        print(f"note: more than {RATIO} times the inline law: {', '.join(slow)}")
    if over:
        print(f"FAIL: above {BUDGET:.0%} of the period: {', '.join(over)}")
        return 1
    print(f"ok: every controller step is within {BUDGET:.0%} of the period")
    return 0


if __name__ == "__main__":
    sys.exit(main())
