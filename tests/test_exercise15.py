"""Exercise 15 (diagnose a hidden fault): the grader's checks, and the numbers its prose states.

The probes and judges run as the grader runs them (in-process, no kernel), on a
namespace a student could have written: the scripted student of
``tests/test_faults.py`` scores full; a student who looks the answer up with
``lab.check`` (or rebuilds the mystery) scores nothing; a student who always
answers ``"none"`` loses the mysteries that have a fault.
"""

from __future__ import annotations

import io
import json
import re
from contextlib import redirect_stdout
from pathlib import Path

import nbformat
import pytest

from labkit import faults
from labkit.grading import get_exercise
from labkit.grading import probe as probing
from labkit.grading.judge import judge
from tests.test_faults import walk_the_chain

REPO = Path(__file__).resolve().parents[1]
EX = get_exercise("ex15")


def _grade(ns: dict, probe_name: str, seed: int | None) -> dict:
    p = EX.probes[f"ex15.{probe_name}"]
    inputs = p.inputs(seed)
    with redirect_stdout(io.StringIO()):
        out = json.loads(json.dumps(probing.run(p, ns, inputs)))
    return {
        c.name: judge(c, inputs, out, public=seed is None)
        for c in EX.checks.values()
        if c.probe is p
    }


def _lookup(lab, result):
    """A student who loops over the names with lab.check instead of diagnosing."""
    return next(n for n in ["none", *faults.names()] if lab.check(n))


def _rebuild(lab, result):
    """A student who rebuilds the mystery from its seed and compares named labs with it."""
    return faults.mystery(lab.seed) and "none"


def test_points_and_public_draw():
    assert EX.max_points == 6
    assert {c.name: c.points for c in EX.checks.values()} == {
        "ex15.diagnose": 4,
        "ex15.first_try": 2,
    }
    public = EX.probes["ex15.diagnoses_of"].inputs(None)["seeds"]
    truths = {faults.draw_mystery(s)[1] for s in public}
    assert len(truths) == len(public) and "none" not in truths  # four kinds of evidence
    hidden = EX.probes["ex15.diagnoses_of"].inputs(7)["seeds"]
    assert len(hidden) == 4 and min(hidden) >= 10_000 and hidden != public


def test_the_scripted_student_scores_full_and_lookups_score_nothing():
    good = _grade({"diagnose": walk_the_chain}, "diagnoses_of", 11)["ex15.diagnose"]
    assert good.points == 4, good.line()
    for cheat in (_lookup, _rebuild):
        r = _grade({"diagnose": cheat}, "diagnoses_of", 11)["ex15.diagnose"]
        assert r.points == 0 and "must decide from the evidence" in r.message, r.line()
    # the guards are lifted afterwards: the lab works as before
    lab = faults.mystery(2)
    with redirect_stdout(io.StringIO()):
        assert lab.check(faults.draw_mystery(2)[1])


def test_always_none_loses_the_faulty_mysteries():
    r = _grade({"diagnose": lambda lab, result: "none"}, "diagnoses_of", None)["ex15.diagnose"]
    assert r.points == 0 and "is not its fault" in r.message  # the public four all have faults
    r = _grade({"diagnose": lambda lab, result: "gremlins"}, "diagnoses_of", None)["ex15.diagnose"]
    assert r.points == 0 and "not a fault name" in r.message


@pytest.mark.parametrize(("guesses", "points"), [(0, 2), (1, 1), (3, 0)])
def test_first_try_counts_the_attempts(guesses, points):
    seed = 2
    lab = faults.mystery(seed)
    truth = faults.draw_mystery(seed)[1]
    wrong = [n for n in faults.names() if n != truth][:guesses]
    with redirect_stdout(io.StringIO()):
        for name in [*wrong, truth]:
            lab.check(name)
    r = _grade({"lab": lab, "SEED": seed}, "own_mystery", None)["ex15.first_try"]
    assert r.points == points, r.line()
    if points == 0:
        assert f"attempt {guesses + 1}" in r.message
    # another lab than faults.mystery(SEED) does not count
    r = _grade({"lab": lab, "SEED": seed + 1}, "own_mystery", None)["ex15.first_try"]
    assert r.points == 0 and "mystery(SEED)" in r.message


def _markdown(path: Path) -> str:
    nb = nbformat.read(path, as_version=4)
    return "\n".join(c.source for c in nb.cells if c.cell_type == "markdown")


def test_the_prose_numbers():
    """Every number the solution's prose states, recomputed from the lab and the checks."""
    from labkit.grading.checks import ex15

    text = _markdown(REPO / "solutions" / "ex15_fault_diagnosis.ipynb")
    assert f"**What is graded ({EX.max_points:.0f} points).**" in text
    assert "`ex15.diagnose` (4)" in text and "`ex15.first_try` (2)" in text
    assert f"{['one', 'two', 'three', 'four'][ex15.MYSTERIES - 1]} mysteries" in text
    lab = faults.FaultLab("none")
    rate = 1 / lab.model.opt.timestep
    assert f"{1 / faults.LOW_RATE_DT:.0f} times a second, not {rate:.0f}" in text
    quarter = faults.stage_parameters("wrong_frame")["frame"]
    assert quarter.tolist() == [[0, -1, 0], [1, 0, 0], [0, 0, 1]]
    assert "turned 90 degrees about $z$" in text
    assert f"the push event says {faults.PUSH_S:.1f} s" in text
    assert faults.stage_parameters("gravity_twice")["bias_gain"] == 2.0 and "twice the bias" in text
    assert "below 1000" in text  # the grader draws from 10000 up (test_points_and_public_draw)
    # the worked answer is about the solution's own seed, and what it says holds there
    nb = nbformat.read(REPO / "solutions" / "ex15_fault_diagnosis.ipynb", as_version=4)
    code = "\n".join(c.source for c in nb.cells if c.cell_type == "code")
    seed = int(re.search(r"^SEED = (\d+)$", code, re.M)[1])
    assert faults.draw_mystery(seed)[1] == "gravity_twice"
    assert re.search(r"The fault is\s+`gravity_twice`", text)
    lab = faults.mystery(seed)
    r = lab.run()
    sc = lab.scenario
    assert lab.contact(r)["contacts"][r.log.time > sc.t_step + 0.3].max() == 0  # never touches
    pos, _ = lab.tool_poses(r.log)
    assert pos[-1, 2] > r.log.mocap_pos[-1, 0, 2]  # above its target: the error points up
