"""Cost of standing the quadruped, as ratios measured in one run.

Run ``python bench/quadruped.py`` (``LABKIT_FAST=1`` for a short run). On the
same standing states it times, interleaved round-robin (the machines are
shared and noisy, docs/architecture.md, section 6):

* one physics step (``mj_step``), the reference;
* one standing-control step (``stance_control``: foot Jacobians, the
  6 x 6 force solve, joint PD) with and without the base layer;

and reports medians, the ratio to ``mj_step`` and the fraction of the lab's
2 ms control period one control step takes. Last, the ``quadruped-push``
lab runs headless (logging on) and prints its real-time factor: simulated
seconds per wall second, which must stay above 1 for the lab to run live.
"""

from __future__ import annotations

import statistics
import sys
import time

import mujoco

from labkit import labs, models
from labkit.controllers.stance import Legs, StanceParams, stance_control
from labkit.fast import pick

CONTROL_DT = 0.002


def main() -> int:
    model = models.load("quadruped_scene")
    legs = Legs(model)
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    mujoco.mj_forward(model, data)
    home = legs.arm.q(data)
    full, pd_only = StanceParams(), StanceParams(base_layer=False)
    for _ in range(200):  # settle on the feet
        res = stance_control(legs, data, home, full)
        legs.arm.apply(data, res.command, res.kind)
        mujoco.mj_step(model, data)
    scratch = mujoco.MjData(model)
    calls = {
        "mj_step": lambda: mujoco.mj_step(model, scratch),
        "stance (base layer)": lambda: stance_control(legs, data, home, full),
        "stance (PD + gravity)": lambda: stance_control(legs, data, home, pd_only),
    }
    times: dict[str, list[float]] = {k: [] for k in calls}
    for _ in range(pick(full=3000, fast=300)):
        mujoco.mj_copyData(scratch, model, data)
        for name, fn in calls.items():
            t0 = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - t0)
    ref = statistics.median(times["mj_step"])
    print(f"{'call':<24}{'median [us]':>12}{'/ mj_step':>11}{'/ 2 ms':>9}")
    for name, ts in times.items():
        m = statistics.median(ts)
        print(f"{name:<24}{m * 1e6:>12.1f}{m / ref:>11.2f}{m / CONTROL_DT:>9.1%}")
    seconds = pick(full=5.0, fast=1.0)
    lab = labs.open("quadruped-push", serve=False, log=True)
    try:
        t0 = time.perf_counter()
        lab.run(seconds)
        wall = time.perf_counter() - t0
    finally:
        lab.stop()
    print(
        f"quadruped-push headless: {seconds:.1f} s simulated in {wall:.2f} s wall, "
        f"real-time factor {seconds / wall:.2f}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
