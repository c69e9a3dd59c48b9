"""Exercise 1, hidden part: the drawers, the judges with their references, the rubric.

The judges rerun the same planners with the same settings and seed in the
grader (:func:`reference_run`, labkit's planners on ``cartpole-swingup``) and
compare the cost curves and plans; roughness and flicker have references of
their own, and the judges name the usual mistakes.

Hidden inputs: a seed, a start near hanging, the sample count and MPPI's
temperature (0.1 or 0.01); the self-checks use the public seed's draw,
stored with the public part by ``generate``.
"""

from __future__ import annotations

from functools import lru_cache

import mujoco
import numpy as np

from labkit.grading.checks.ex01 import (
    EX,
    HORIZON,
    ITERATIONS,
    TASK,
    compare_at,
    flicker_at,
    roughness_at,
    runs,
)
from labkit.grading.judge import Judge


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
    """The grader's harness: plan costs before each iteration and after the last, final plan
    (no times: nothing grades them)."""
    return _reference_run(
        name, tuple(sorted(settings.items())), tuple(np.asarray(x0).tolist()), seed
    )


@lru_cache(maxsize=96)  # two checks judge one probe, a batch many: run each planner once
def _reference_run(name: str, settings: tuple, x0: tuple, seed: int) -> dict:
    from labkit.mpc import planners, tasks

    x0 = np.array(x0)
    planner = planners.make(name, tasks.make(TASK), seed=seed, horizon=HORIZON, **dict(settings))
    costs = [planner.iterate(x0).stats.nominal_cost for _ in range(ITERATIONS)]
    plan = planner.nominal(planner.policy.t0)
    costs.append(float(planner.evaluate(x0, plan[None]).cost.total[0]))
    planner.close()
    return {"costs": np.array(costs), "plan": plan}


# ------------------------------------------------------------------ 1. the harness


@EX.draw(compare_at)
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


def _references(j: Judge):
    """Each config's student result and the grader's reference, in order."""
    x0 = np.array(j.inputs["x0"])
    for label, got in runs(j):
        name, settings = j.inputs["configs"][label]
        yield label, got, reference_run(name, settings, x0, j.inputs["seed"])


@EX.judge("curves")
def curves(j: Judge) -> None:
    """Every cost curve equals the grader's run of the same planner, settings and seed."""
    for label, got, ref in _references(j):
        c = j.array(got["costs"], f"{label} costs", (ITERATIONS + 1,))
        bad = np.flatnonzero(~np.isclose(c, ref["costs"], rtol=1e-6, atol=1e-9))
        if len(bad):
            i = int(bad[0])
            hint = (
                "costs[0] should be the initial plan's cost (stats.nominal_cost of the first "
                "iteration) of a fresh planner made with the given seed and horizon"
                if i == 0
                else "record the cost of the plan the planner keeps (stats.nominal_cost of the "
                "next iteration, or the final plan evaluated from x0), not stats.cost (the best "
                "sample: for MPPI not the plan); use a fresh planner with the given seed"
            )
            j.fail(f"{label}: costs[{i}] differs from the grader's run ({hint})")


@EX.judge("plan")
def plan(j: Judge) -> None:
    """Every final plan equals the grader's (same planner, settings and seed)."""
    for label, got, ref in _references(j):
        j.close(f"{label} plan", got["plan"], ref["plan"], rtol=1e-6, atol=1e-8)


# ------------------------------------------------------------------ 2. roughness


@EX.draw(roughness_at)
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


@EX.judge("roughness")
def roughness(j: Judge) -> None:
    """roughness(u) is the RMS of the step-to-step change (row norm for several controls)."""
    outs = j.items(j.output, len(j.inputs["sequences"]), "the roughness values")
    if abs(float(np.asarray(outs[2], float).reshape(-1)[0])) > 1e-12:
        j.fail("a constant control sequence has roughness 0: use the step-to-step change")
    for i, (u, got) in enumerate(zip(j.inputs["sequences"], outs, strict=True)):
        u = np.asarray(u, float).reshape(len(u), -1)
        sq = np.sum(np.diff(u, axis=0) ** 2, axis=1)
        want = np.sqrt(np.mean(sq))
        g = float(j.array(got, f"roughness of sequence {i}", ()))
        if np.isclose(g, np.sqrt(np.sum(sq) / len(u)), rtol=1e-9) and not np.isclose(g, want):
            j.fail(f"roughness of sequence {i}: average over the T - 1 changes, not the T steps")
        j.close(f"roughness of sequence {i}", got, want, rtol=1e-9, atol=1e-12)


# ------------------------------------------------------------------ 3. flicker


def reference_flicker(before: np.ndarray, after: np.ndarray) -> float:
    """RMS over re-plans and window steps of the norm of the change ``after - before``."""
    before, after = (np.asarray(a, float) for a in (before, after))
    d = (after - before).reshape(len(after), after.shape[1], -1)
    return float(np.sqrt(np.mean(np.sum(d**2, axis=-1))))


@EX.draw(flicker_at)
def draw_plan_pairs(rng: np.random.Generator) -> dict:
    """Pairs of successive plans on common windows: one control, two controls, no control axis."""
    pairs = []
    for shape in ((int(rng.integers(5, 12)), int(rng.integers(6, 15)), 1), (8, 10, 2), (6, 9)):
        before = np.cumsum(rng.normal(0, 0.3, shape), axis=1)  # smooth-ish plans
        after = before + rng.normal(0, rng.uniform(0.05, 0.5), shape) * rng.uniform(
            0.5, 2.0, shape[-1]
        )
        pairs.append({"before": before, "after": after})
    return {"pairs": pairs}


@EX.judge("flicker")
def flicker(j: Judge) -> None:
    """flicker(before, after) = sqrt(mean over re-plans k and window steps w of
    |after[k, w] - before[k, w]|^2)."""
    pairs = j.inputs["pairs"]
    outs = j.items(j.output, len(pairs), "the flicker values")
    for i, (p, got) in enumerate(zip(pairs, outs, strict=True)):
        b, a = np.array(p["before"]), np.array(p["after"])
        g = float(j.array(got, f"flicker of pair {i}", ()))
        want = reference_flicker(b, a)
        if np.isclose(g, want, rtol=1e-9, atol=1e-12):
            continue
        d = (a - b).reshape(len(a), a.shape[1], -1)
        sq = np.sum(d**2, axis=-1)
        along = "it measures the change along each plan (np.diff of one plan: its roughness); "
        along += "flicker compares the new plan with the previous one, after - before"
        wrong = {
            along: reference_flicker(a[:, :-1], a[:, 1:]),
            "it compares successive new plans with each other; compare each new plan with the "
            "previous plan on the same times (after[k] - before[k])": reference_flicker(
                a[:-1], a[1:]
            ),
            "take the square root of the mean square (RMS)": float(np.mean(sq)),
            "it averages each re-plan's RMS; take one RMS over all re-plans and steps "
            "together": float(np.mean(np.sqrt(np.mean(sq, axis=1)))),
            "it is a mean absolute value; flicker is the root mean square": float(
                np.mean(np.sqrt(sq))
            ),
            "with several controls, use the Euclidean norm of each step's change (sum of squares "
            "over the controls)": float(np.sqrt(np.mean(np.sum(np.abs(d), axis=-1) ** 2))),
        }
        for why, value in wrong.items():
            if np.isclose(g, value, rtol=1e-9, atol=1e-12):
                j.fail(f"flicker of pair {i}: {why}")
        j.close(f"flicker of pair {i}", got, want, rtol=1e-9, atol=1e-12)


# ------------------------------------------------------------------ written answers

EX.rubric(
    "q1",
    "Full marks: (1) sampling redraws noise at every re-plan and keeps the best (or a weighted "
    "average) of N candidates, so the plan changes from one re-plan to the next although the "
    "state barely moves; (2) iLQG's step is a deterministic function of the state (Riccati "
    "gains, line search), so once converged the warm-started plan moves only with the state; "
    "(3) the student's closed-loop numbers (the worked run's steady state: flicker 0.0451 with "
    "32 samples, 0.0343 with 128, 0.0044 for iLQG; mean cost 0.035 and 0.012), MPPI at "
    "lambda = 0.1 flickers least of the sampling planners (0.0106) but costs most (0.065), at "
    "0.01 it moves towards pick-the-best (0.0149, 0.028); (4) one plan is a smooth spline, "
    "so its roughness (iLQG's swing-up plan is the roughest) cannot see flicker.",
)
