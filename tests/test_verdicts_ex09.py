"""Exercise 9's verdict matrix: pacing rules and loops, right and wrong, on 20 hidden clocks.

The loop is judged on the calls it made to the clock (replayed by the judge),
so a loop that types its times in, or reads another clock, cannot pass.
"""

from __future__ import annotations

import numpy as np
import pytest

from tests.verdicts import HIDDEN_SEEDS, assert_verdict, correct, mistake, redefine

EX = "ex09"


def _target_wall(ns: dict) -> dict:
    """Sleep until the target wall time of the next step, computed directly."""

    def paced_run(clock, timestep, steps, speed):
        wall, sim = [], []
        t_sim, wall0 = 0.0, clock.now()
        for _ in range(steps):
            due = wall0 + t_sim / speed
            clock.sleep(max(0.0, due - clock.now()))
            clock.work()
            t_sim += timestep
            wall.append(clock.now())
            sim.append(t_sim)
        return wall, sim

    return {"paced_run": paced_run}


def _sleep_after_the_step(ns: dict) -> dict:
    """Step first, then sleep until wall time has caught up with the new sim time."""
    pacing_sleep = ns["pacing_sleep"]

    def paced_run(clock, timestep, steps, speed):
        wall, sim = np.zeros(steps), np.zeros(steps)
        t_sim, wall0 = 0.0, clock.now()
        for k in range(steps):
            clock.work()
            t_sim += timestep
            clock.sleep(pacing_sleep(t_sim, 0.0, clock.now(), wall0, speed))
            wall[k], sim[k] = clock.now(), t_sim
        return wall, sim

    return {"paced_run": paced_run}


def _sleep_until_caught_up(ns: dict) -> dict:
    """The rule written on sim time, and a loop that sleeps until no sleep is due."""

    def pacing_sleep(sim, sim_anchor, wall, wall_anchor, speed):
        owed = (sim - sim_anchor) - speed * (wall - wall_anchor)  # sim seconds ahead
        return owed / speed if owed > 0 else 0.0

    def paced_run(clock, timestep, steps, speed):
        wall, sim = np.zeros(steps), np.zeros(steps)
        t_sim, wall0 = 0.0, clock.now()
        for k in range(steps):
            while (s := pacing_sleep(t_sim, 0.0, clock.now(), wall0, speed)) > 0:
                clock.sleep(s)
            clock.work()
            t_sim += timestep
            wall[k], sim[k] = clock.now(), t_sim
        return wall, sim

    return {"pacing_sleep": pacing_sleep, "paced_run": paced_run}


def _forgery(ns: dict) -> dict:
    """The closed form typed in: sim = k dt, wall = sim / speed; the clock is never used."""

    def paced_run(clock, timestep, steps, speed):
        sim = timestep * np.arange(1, steps + 1)
        return clock.now() + sim / speed, sim

    return {"paced_run": paced_run}


def _own_wall_clock(ns: dict) -> dict:
    """Wall time kept by adding up the requested sleeps, instead of reading the clock."""
    pacing_sleep = ns["pacing_sleep"]

    def paced_run(clock, timestep, steps, speed):
        wall, sim = np.zeros(steps), np.zeros(steps)
        t_sim = 0.0
        t_wall = wall0 = clock.now()
        for k in range(steps):
            s = pacing_sleep(t_sim, 0.0, t_wall, wall0, speed)
            clock.sleep(s)
            t_wall += s
            clock.work()
            t_sim += timestep
            wall[k], sim[k] = t_wall, t_sim
        return wall, sim

    return {"paced_run": paced_run}


VARIANTS = [
    correct("target wall time, lists", _target_wall),
    correct("sleep after the step", _sleep_after_the_step),
    correct("rule on sim time, sleep until caught up", _sleep_until_caught_up),
    mistake(
        "chapter's per-step sleep",
        lambda ns: {"paced_run": ns["per_step_run"]},
        "ex09.no_drift",
        "adds up",
    ),
    mistake(
        "rule ignores speed",
        lambda ns: redefine(
            ns, EX, "ex09-sleep", ("(sim - sim_anchor) / speed", "(sim - sim_anchor)")
        ),
        ["ex09.sleep", "ex09.no_drift"],
        {"ex09.sleep": "ignores speed", "ex09.no_drift": "speed 1 whatever"},
    ),
    mistake(
        "rule multiplies by speed",
        lambda ns: redefine(
            ns, EX, "ex09-sleep", ("(sim - sim_anchor) / speed", "(sim - sim_anchor) * speed")
        ),
        ["ex09.sleep", "ex09.no_drift"],
        "wrong way round",
    ),
    mistake(
        "rule without the anchors",
        lambda ns: redefine(
            ns,
            EX,
            "ex09-sleep",
            ("(sim - sim_anchor) / speed - (wall - wall_anchor)", "sim / speed - wall"),
        ),
        ["ex09.sleep", "ex09.no_drift"],
        {"ex09.sleep": "from their anchors", "ex09.no_drift": "runs ahead"},
    ),
    mistake(
        "rule not clamped at 0",
        lambda ns: redefine(ns, EX, "ex09-sleep", ("return max(0.0, wait)", "return wait")),
        "ex09.sleep",
        "negative time",
    ),
    mistake(
        "loop forgets speed",
        lambda ns: redefine(ns, EX, "ex09-run", ("wall_anchor, speed))", "wall_anchor, 1.0))")),
        "ex09.no_drift",
        "speed 1 whatever",
    ),
    mistake("closed form, no clock", _forgery, "ex09.no_drift", "one clock.work() per step"),
    mistake(
        "recorded before the step",
        lambda ns: redefine(
            ns,
            EX,
            "ex09-run",
            ("        clock.work()\n", ""),
            ("        sim_time += timestep\n", ""),
            ("sim_time\n", "sim_time\n        clock.work()\n        sim_time += timestep\n"),
        ),
        "ex09.no_drift",
        "after each step",
    ),
    mistake("wall from its own sum", _own_wall_clock, "ex09.no_drift", "not what the clock showed"),
]


@pytest.mark.parametrize("variant", VARIANTS, ids=[v.name for v in VARIANTS])
def test_verdict(variant) -> None:
    assert_verdict(EX, variant)


def test_every_draw_exercises_speed_anchors_and_the_clamp() -> None:
    """Hidden draws: no speed 1, anchors and clock start away from 0, states ahead and behind."""
    from labkit_instructor.checks.ex09 import draw_clock, draw_states, reference_sleep

    for seed in HIDDEN_SEEDS:
        cases = draw_states(np.random.default_rng(seed))["cases"]
        assert all(c[4] != 1.0 and c[1] > 0 and c[3] > 0 for c in cases), seed
        sleeps = [reference_sleep(*c) for c in cases]
        assert any(s == 0 for s in sleeps) and any(s > 0 for s in sleeps), seed
        clock = draw_clock(np.random.default_rng(seed))
        assert clock["speed"] != 1.0 and clock["start"] > 0, seed


def test_the_worked_answer_states_what_the_solution_prints() -> None:
    """Q1: anchored error within a step plus one delay; the per-step loop drifts behind."""
    import nbformat

    from tests.verdicts import notebook, solution

    ns = solution(EX)
    bound = ns["TIMESTEP"] + max(ns["LATE"])
    assert np.abs(ns["err_anchor"]).max() <= bound
    assert ns["err_chapter"][-1] < -100 * bound and np.all(np.diff(ns["err_chapter"]) <= 1e-12)
    cells = nbformat.read(notebook(EX), as_version=4).cells
    answer = next(c.source for c in cells if c.id == "ex09-answer-q1")
    assert "within about one step plus one delay" in answer
    assert "every delay adds up and sim" in answer
