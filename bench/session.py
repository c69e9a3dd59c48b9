"""Benchmark: the session's free-running real-time factor, with and without logging.

Prints ratios measured in one process (docs/architecture.md, section 6): the session's
unpaced steps per second times the timestep (its real-time factor, RTF) over
a bare ``mj_step`` loop running the same policy, and the RTF with the
episode logger tapped in over the RTF without it.

Run: ``python bench/session.py [--seconds S]`` (``LABKIT_FAST=1`` shortens it).
"""

from __future__ import annotations

import argparse
import time

import mujoco
import numpy as np

from labkit import models
from labkit.fast import pick
from labkit.robot import Arm
from labkit.sim import Session


def cartpole_policy(model):
    def policy(m, d):
        # Balance-ish PD on the pole angle and cart position; clipped to the range.
        return np.clip(
            [-2.0 * d.qpos[0] - 1.0 * d.qvel[0] + 20.0 * d.qpos[1] + 3.0 * d.qvel[1]], -1, 1
        )

    return policy


def arm_policy(model):
    arm = Arm(model, site=None)
    q_home = arm.keyframe_q("home") if model.nkey else arm.q_home

    def policy(m, d):
        tau = 100.0 * (q_home - arm.q(d)) - 20.0 * arm.qdot(d) + arm.bias(d)
        return arm.ctrl_for(tau, "torque", d.ctrl)

    return policy


def raw_rtf(model, policy, seconds: float) -> float:
    """RTF of a bare loop: policy + mj_step, no session."""
    d = mujoco.MjData(model)
    n = int(seconds / model.opt.timestep)
    t0 = time.perf_counter()
    for _ in range(n):
        d.ctrl[:] = policy(model, d)
        mujoco.mj_step(model, d)
    return n * model.opt.timestep / (time.perf_counter() - t0)


def session_rtf(model, policy, seconds: float, log: bool) -> float:
    s = Session(model, policy=policy, log=log)
    t0 = time.perf_counter()
    s.run_for(seconds)
    return seconds / (time.perf_counter() - t0)


def interleaved_best(model, policy, seconds: float, repeats: int) -> list[float]:
    """Best raw, session and logged RTF of ``repeats`` rounds, run in turn.

    Interleaving makes machine noise hit the three measurements alike.
    """
    runs = [
        lambda: raw_rtf(model, policy, seconds),
        lambda: session_rtf(model, policy, seconds, False),
        lambda: session_rtf(model, policy, seconds, True),
    ]
    best = [0.0] * len(runs)
    for _ in range(repeats):
        for i, run in enumerate(runs):
            best[i] = max(best[i], run())
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--seconds",
        type=float,
        default=pick(full=60.0, fast=2.0),
        help="sim seconds per measurement",
    )
    ap.add_argument("--repeats", type=int, default=pick(full=5, fast=1))
    args = ap.parse_args()
    cases = [("cartpole", cartpole_policy), ("panda (7-dof, PD)", arm_policy)]
    names = {"cartpole": "cartpole", "panda (7-dof, PD)": "panda"}
    print(
        f"{'model':<20} {'raw RTF':>9} {'session':>9} {'+log':>9} "
        f"{'session/raw':>12} {'log/nolog':>10}"
    )
    for label, make in cases:
        model = models.load(names[label])
        pol = make(model)
        secs = args.seconds
        raw, plain, logged = interleaved_best(model, pol, secs, args.repeats)
        print(
            f"{label:<20} {raw:9.1f} {plain:9.1f} {logged:9.1f} "
            f"{plain / raw:12.3f} {logged / plain:10.3f}"
        )


if __name__ == "__main__":
    main()
