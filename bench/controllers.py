"""Per-step cost of the course's arm controllers against a 2 ms control period.

Run ``python bench/controllers.py`` (``LABKIT_FAST=1`` for a short run). On
the built-in Panda (torque motors for the torque controllers, position servos
for the IK family) it times, on the same states and targets:

* joint PD (``joint_pd``), Cartesian impedance (``cartesian_impedance``),
* operational-space control (``opspace``, bias and full form),
* differential IK (``diffik``, mjctrl's nullspace preset),
* QP IK: labkit's own (``QPIK.solve``) and mink's ``solve_ik`` as the
  chapter calls it, frame + posture task, joint and velocity limits.

A controller step is judged against a budget, not against another library's
micro-benchmark (docs/architecture.md, section 6): the table gives each step's median
time as a fraction of the 2 ms period of a 500 Hz control loop, and the
script exits non-zero when any controller takes more than 10 % of it. Calls
are interleaved round-robin over a set of states. The budget is judged on
the CPU time of the calling thread (``time.thread_time``): on a shared
machine the wall-clock time (also printed) adds whatever the other processes
take while this one waits for a core, which is not the controller's cost.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from collections.abc import Callable

import mujoco
import numpy as np

from labkit import models
from labkit.controllers import (
    QPIK,
    DiffIKParams,
    FrameTask,
    OSCParams,
    PostureTask,
    cartesian_impedance,
    diffik,
    joint_pd,
    opspace,
)
from labkit.fast import pick
from labkit.robot import Arm

SITE = "attachment_site"
PERIOD = 0.002  # s: a 500 Hz control loop
BUDGET = 0.10  # the largest fraction of the period one controller step may take
DT = 0.01  # QP IK step (s) for the velocity limits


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


def controllers() -> dict[str, tuple[list, Callable]]:
    """Each controller's step, with the states it runs on (built once, untimed)."""
    torque, servo = models.load("panda"), models.load("panda_position")
    tarm, sarm = Arm(torque, site=SITE), Arm(servo, site=SITE)
    tstates, sstates = states(torque, 16, seed=1), states(servo, 16, seed=1)
    qp = dict(
        frame=FrameTask(SITE),
        posture=PostureTask(cost=1e-2),
        velocity_limits=2.0,
    )
    own, theirs = QPIK(servo, **qp), mink_step(servo)
    full = OSCParams(form="full")
    nullspace = DiffIKParams.mjctrl_nullspace()
    return {
        "joint_pd": (tstates, lambda d, p, q, qd: joint_pd(tarm, d, qd)),
        "cartesian_impedance": (tstates, lambda d, p, q, qd: cartesian_impedance(tarm, d, p, q)),
        "opspace (bias form)": (tstates, lambda d, p, q, qd: opspace(tarm, d, p, q)),
        "opspace (full form)": (tstates, lambda d, p, q, qd: opspace(tarm, d, p, q, full)),
        "diffik (nullspace)": (sstates, lambda d, p, q, qd: diffik(sarm, d, p, q, nullspace)),
        "qp_ik (QPIK.solve)": (sstates, lambda d, p, q, qd: own.solve(d, p, q, DT)),
        "mink (solve_ik)": (sstates, lambda d, p, q, qd: theirs(d, p, q)),
    }


def mink_step(model: mujoco.MjModel):
    """mink's loop body as the chapter writes it: update, set the target, ``solve_ik``."""
    import mink

    cfg = mink.Configuration(model)
    frame = mink.FrameTask(SITE, "site", position_cost=1.0, orientation_cost=1.0)
    posture = mink.PostureTask(model, cost=1e-2)
    posture.set_target(model.key("home").qpos)
    speeds = {model.joint(j).name: 2.0 for j in range(model.njnt)}  # every Panda joint is arm
    limits = [mink.ConfigurationLimit(model), mink.VelocityLimit(model, speeds)]

    def step(d: mujoco.MjData, pos: np.ndarray, quat: np.ndarray) -> np.ndarray:
        cfg.update(d.qpos)
        frame.set_target(mink.SE3(np.concatenate([quat, pos])))
        return mink.solve_ik(cfg, [frame, posture], DT, "daqp", limits=limits)

    return step


def measure(reps: int) -> tuple[dict[str, list[float]], dict[str, list[float]]]:
    """CPU and wall seconds per step of every controller, interleaved round-robin."""
    steps = controllers()
    cpu: dict[str, list[float]] = {name: [] for name in steps}
    wall: dict[str, list[float]] = {name: [] for name in steps}
    warmup = max(10, reps // 10)
    for r in range(warmup + reps):
        for name, (sts, step) in steps.items():
            args = sts[r % len(sts)]
            c0, w0 = time.thread_time(), time.perf_counter()
            step(*args)
            c1, w1 = time.thread_time(), time.perf_counter()
            if r >= warmup:
                cpu[name].append(c1 - c0)
                wall[name].append(w1 - w0)
    return cpu, wall


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reps", type=int, default=pick(full=2000, fast=200))
    args = parser.parse_args(argv)
    cpu, wall = measure(args.reps)
    print(f"controller step time against a {PERIOD * 1e3:g} ms control period ({args.reps} reps)")
    width = max(len(k) for k in cpu)
    print(
        f"{'controller':<{width}}  {'CPU us':>7}  {'of period':>9}  {'wall us':>8}  {'wall p90':>8}"
    )
    over = []
    for name, ts in cpu.items():
        med = statistics.median(ts)
        frac = med / PERIOD
        w_med, w_p90 = statistics.median(wall[name]), float(np.percentile(wall[name], 90))
        print(
            f"{name:<{width}}  {med * 1e6:7.1f}  {frac:9.1%}  "
            f"{w_med * 1e6:8.1f}  {w_p90 * 1e6:8.1f}"
        )
        if frac > BUDGET:
            over.append(name)
    if over:
        print(f"FAIL: above {BUDGET:.0%} of the period: {', '.join(over)}")
        return 1
    print(f"ok: every controller step is within {BUDGET:.0%} of the period")
    return 0


if __name__ == "__main__":
    sys.exit(main())
