"""Checks of exercise 1: planner comparison on the cart-pole swing-up (6 points).

One probe runs the student's ``compare`` harness on three planners (iLQG,
predictive sampling and MPPI, with drawn settings, seed and start); the judges
rerun the same planners with the same settings and seed in the grader
(:func:`reference_run`, labkit's planners on ``cartpole-swingup``) and compare
the cost curves and plans. A second probe calls ``roughness`` on drawn control
sequences.

| check | points | probe | what |
|---|---|---|---|
| ``ex01.curves`` | 3 | ``compare_at`` | each cost curve = the grader's run (plan costs) |
| ``ex01.plan`` | 1 | ``compare_at`` | each final plan = the grader's |
| ``ex01.times`` | 1 | ``compare_at`` | one positive, finite planning time per iteration |
| ``ex01.roughness`` | 1 | ``roughness_at`` | RMS of the step-to-step change |

Hidden inputs: a seed, a start near hanging, the sample count and MPPI's
temperature (0.1 or 0.01); the self-checks use one fixed draw.
"""

from __future__ import annotations

import time
from functools import lru_cache

import mujoco
import numpy as np

from labkit.grading.judge import Judge
from labkit.grading.probe import Student
from labkit.grading.registry import Exercise

EX = Exercise("ex01", "Planner comparison on the cart-pole swing-up")

#: Kept small so the probe and the grader's rerun take a few seconds each.
ITERATIONS = 4
HORIZON = 1.0
TASK = "cartpole-swingup"


def start_state(angle: float) -> np.ndarray:
    """The swing-up's full physics state at rest with the pole at ``angle``."""
    from labkit.mpc import tasks

    task = tasks.make(TASK)
    d = task.make_data()
    d.qpos[1] = angle
    mujoco.mj_forward(task.model, d)
    full = mujoco.mjtState.mjSTATE_FULLPHYSICS
    x = np.empty(mujoco.mj_stateSize(task.model, full))
    mujoco.mj_getState(task.model, d, x, full)
    return x


def reference_run(name: str, settings: dict, x0: np.ndarray, seed: int) -> dict:
    """The grader's harness: plan costs before each iteration and after the last, final plan."""
    return _reference_run(
        name, tuple(sorted(settings.items())), tuple(np.asarray(x0).tolist()), seed
    )


@lru_cache(maxsize=16)  # three checks judge one probe: run each planner once
def _reference_run(name: str, settings: tuple, x0: tuple, seed: int) -> dict:
    from labkit.mpc import planners, tasks

    x0 = np.array(x0)
    planner = planners.make(name, tasks.make(TASK), seed=seed, horizon=HORIZON, **dict(settings))
    costs, times = [], []
    for _ in range(ITERATIONS):
        t = time.perf_counter()
        costs.append(planner.iterate(x0).stats.nominal_cost)
        times.append(time.perf_counter() - t)
    plan = planner.nominal(planner.policy.t0)
    costs.append(float(planner.evaluate(x0, plan[None]).cost.total[0]))
    planner.close()
    return {"costs": np.array(costs), "times": np.array(times), "plan": plan}


# ------------------------------------------------------------------ 1. the harness


def draw_configs(rng: np.random.Generator) -> dict:
    """Three planners with drawn settings, a seed and a start near hanging."""
    n = int(rng.choice([16, 24, 32]))
    return {
        "configs": {
            "iLQG": ["ilqg", {}],
            "sampling": ["sampling", {"n_samples": n}],
            "MPPI": ["mppi", {"n_samples": n, "temperature": float(rng.choice([0.1, 0.01]))}],
        },
        "x0": start_state(np.pi + rng.uniform(-0.4, 0.4)),
        "seed": int(rng.integers(0, 10_000)),
    }


@EX.probe(draw_configs, timeout=180)
def compare_at(student: Student, configs: dict, x0: list, seed: int) -> dict:
    """``compare(configs, x0, ITERATIONS, seed, HORIZON)``."""
    configs = {k: (name, dict(s)) for k, (name, s) in configs.items()}
    out = student.call("compare", configs, np.array(x0), ITERATIONS, seed, HORIZON)
    return {label: out[label] for label in configs} if isinstance(out, dict) else out


def _runs(j: Judge):
    """Each config's student result and the grader's reference, in order."""
    if not isinstance(j.output, dict):
        j.fail("compare should return a dict: label -> run_planner's dict")
    x0 = np.array(j.inputs["x0"])
    for label, (name, settings) in j.inputs["configs"].items():
        got = j.output.get(label)
        if not isinstance(got, dict) or not {"costs", "times", "plan"} <= set(got):
            j.fail(f"compare(...)[{label!r}] should be a dict with costs, times and plan")
        yield label, got, reference_run(name, settings, x0, j.inputs["seed"])


@EX.check("curves", points=3, probe=compare_at)
def curves(j: Judge) -> None:
    """Every cost curve equals the grader's run of the same planner, settings and seed."""
    for label, got, ref in _runs(j):
        c = j.array(got["costs"], f"{label} costs", (ITERATIONS + 1,))
        bad = np.flatnonzero(~np.isclose(c, ref["costs"], rtol=1e-6, atol=1e-9))
        if len(bad):
            i = int(bad[0])
            hint = (
                "costs[0] should be the initial plan's cost (stats.nominal_cost of the first "
                "iteration)"
                if i == 0
                else "record the cost of the plan the planner keeps (stats.nominal_cost of the "
                "next iteration, or the final plan evaluated from x0), not stats.cost (the best "
                "sample: for MPPI not the plan); use a fresh planner with the given seed"
            )
            j.fail(f"{label}: costs[{i}] differs from the grader's run ({hint})")


@EX.check("plan", points=1, probe=compare_at)
def plan(j: Judge) -> None:
    """Every final plan equals the grader's (same planner, settings and seed)."""
    for label, got, ref in _runs(j):
        j.close(f"{label} plan", got["plan"], ref["plan"], rtol=1e-6, atol=1e-8)


@EX.check("times", points=1, probe=compare_at)
def times(j: Judge) -> None:
    """One positive, finite planning time (seconds) per iteration."""
    for label, got, _ in _runs(j):
        t = j.array(got["times"], f"{label} times", (ITERATIONS,))
        if not np.all(t > 0) or np.any(t > 60):
            j.fail(f"{label}: every planning time should be a positive number of seconds")


# ------------------------------------------------------------------ 2. roughness


def draw_controls(rng: np.random.Generator) -> dict:
    """A smooth, a noisy, a constant and a two-control sequence."""
    t = np.linspace(0, 2, 50)
    return {
        "sequences": [
            np.sin(2 * np.pi * rng.uniform(0.3, 1.5) * t),
            rng.normal(0, rng.uniform(0.1, 2.0), 80),
            np.full(30, rng.uniform(-5, 5)),
            rng.normal(0, 1, (40, 2)).cumsum(axis=0),
        ]
    }


@EX.probe(draw_controls)
def roughness_at(student: Student, sequences: list) -> list:
    """``roughness(u)`` of each sequence."""
    f = student.function("roughness")
    return [f(np.array(u)) for u in sequences]


@EX.check("roughness", points=1, probe=roughness_at)
def roughness(j: Judge) -> None:
    """roughness(u) is the RMS of the step-to-step change (row norm for several controls)."""
    outs = j.items(j.output, len(j.inputs["sequences"]), "the roughness values")
    if abs(float(np.asarray(outs[2], float).reshape(-1)[0])) > 1e-12:
        j.fail("a constant control sequence has roughness 0: use the step-to-step change")
    for i, (u, got) in enumerate(zip(j.inputs["sequences"], outs, strict=True)):
        u = np.asarray(u, float).reshape(len(u), -1)
        want = np.sqrt(np.mean(np.sum(np.diff(u, axis=0) ** 2, axis=1)))
        j.close(f"roughness of sequence {i}", got, want, rtol=1e-9, atol=1e-12)


# ------------------------------------------------------------------ written answers

EX.written(
    "q1",
    "Why are the sampling planners' trajectories rougher than iLQG's?",
    "Full marks: (1) sampling keeps the best of N noisy perturbations, so the winner carries "
    "noise and nothing but the cost filters it (a random search); (2) iLQG's step comes from "
    "derivatives through the Riccati recursion (smooth k, K) scaled by a line search, so the plan "
    "is smooth; (3) the student's numbers: roughness and cost for the runs, 1024 samples smoother "
    "and better but slower per iteration, MPPI at 0.1 averages more samples (smoother), at 0.01 "
    "it approaches the pick-the-best of predictive sampling.",
)
