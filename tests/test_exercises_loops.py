"""Exercises 9-13 (the chapter-end exercises): solutions score full, exercises zero, mistakes lose.

Each solution's cells run once in-process (module fixture, fast mode); the
probes and judges are then called as the grader calls them (docs/grading.md
2.4). One real-kernel grade covers the zero score of every generated exercise.
"""

from __future__ import annotations

import contextlib
import io
import json
from collections.abc import Callable
from pathlib import Path

import nbformat
import pytest

from labkit.grading import get_exercise
from labkit.grading import probe as probing
from labkit.grading.generate import CHECK_TAG, tags
from labkit.grading.grader import Options, grade, probes_of
from labkit.grading.judge import CheckResult, judge

REPO = Path(__file__).resolve().parents[1]
NOTEBOOKS = {
    "ex09": "ex09_loop_modes.ipynb",
    "ex10": "ex10_control_rates.ipynb",
    "ex11": "ex11_push_recovery.ipynb",
    "ex12": "ex12_replay.ipynb",
    "ex13": "ex13_quadruped_push.ipynb",
}
SEEDS = (None, 3, 11)  # public inputs and two hidden draws


def _namespace(path: Path) -> dict:
    """Execute a notebook's code cells in-process (no kernel), skipping self-checks and plots."""
    ns: dict = {}
    with contextlib.redirect_stdout(io.StringIO()):
        for cell in nbformat.read(path, as_version=4).cells:
            if cell.cell_type != "code" or CHECK_TAG in tags(cell) or "plt." in cell.source:
                continue
            exec(compile(cell.source, str(path), "exec"), ns)
    return ns


_CACHE: dict[str, dict] = {}


def solution(ex: str) -> dict:
    """The solution's namespace (run once per test session)."""
    if ex not in _CACHE:
        _CACHE[ex] = _namespace(REPO / "solutions" / NOTEBOOKS[ex])
    return _CACHE[ex]


def grade_in_process(ex: str, ns: dict, seed: int | None) -> dict[str, CheckResult]:
    """Probe ``ns`` and judge it as the grader does (hidden inputs for ``seed``)."""
    exercise = get_exercise(ex)
    out = {}
    for p in probes_of(exercise):
        inputs = p.inputs(seed)
        probed = json.loads(json.dumps(probing.run(p, ns, inputs)))
        for c in exercise.checks.values():
            if c.probe is p:
                out[c.name] = judge(c, inputs, probed, public=seed is None)
    return out


def _full(results: dict[str, CheckResult]) -> None:
    lost = [r.line() for r in results.values() if r.points != r.max_points]
    assert not lost, lost


@pytest.mark.parametrize("ex", sorted(NOTEBOOKS))
@pytest.mark.parametrize("seed", SEEDS)
def test_solution_scores_full(ex: str, seed: int | None) -> None:
    _full(grade_in_process(ex, solution(ex), seed))


# ------------------------------------------------------------------ plausible mistakes
# (ex09, ex10 and ex12: their verdict matrices, tests/test_verdicts_exNN.py)


def _redefined(ns: dict, ex: str, cell_id: str, *edits: tuple[str, str]) -> dict:
    """The functions a solution cell defines with each ``(old, new)`` edit made to its source."""
    cells = nbformat.read(REPO / "solutions" / NOTEBOOKS[ex], as_version=4).cells
    source = next(c.source for c in cells if c.id == cell_id)
    for old, new in edits:
        assert old in source, old
        source = source.replace(old, new, 1)
    mine = dict(ns)
    exec(compile(source, cell_id, "exec"), mine)
    return {k: v for k, v in mine.items() if callable(v) and v is not ns.get(k)}


def _ex11_first_entry(ns: dict) -> dict:
    """Recovery counted at the first entry into the threshold, not for good."""
    np_ = ns["np"]

    def recovery_time(time, err, push_time):
        e = np_.abs(err)
        before = (time < push_time) & (time >= push_time - 0.5)
        base = np_.median(e[before])
        after = np_.flatnonzero(time >= push_time)
        peak = after[np_.argmax(e[after])]
        threshold = base + 0.1 * (e[peak] - base)
        inside = np_.flatnonzero(e[peak:] <= threshold)
        return float(time[peak + inside[0]] - push_time) if inside.size else float("inf")

    return {"recovery_time": recovery_time}


def _ex11_short_push(ns: dict) -> dict:
    """The lab's default 0.1 s push instead of the exercise's 0.15 s."""
    return _redefined(ns, "ex11", "ex11-run", ("duration=PUSH_DURATION", "duration=0.1"))


def _ex13_no_body_contact(ns: dict) -> dict:
    """A fall judged by height and tilt only: the trunk on its side with knees on the floor."""
    return _redefined(ns, "ex13", "ex13-success", (" | (body_contact > 0)", ""))


MISTAKES: list[tuple[str, Callable[[dict], dict], str | tuple[str, ...], str]] = [
    ("ex11", _ex11_first_entry, "ex11.recovery", "for good"),
    ("ex11", _ex11_short_push, "ex11.trend", "0.15 s"),
    ("ex13", _ex13_no_body_contact, "ex13.fallen", "body contact"),
]


@pytest.mark.parametrize(
    ("ex", "mistake", "check", "message"),
    MISTAKES,
    ids=[m[1].__name__.lstrip("_") for m in MISTAKES],
)
def test_a_plausible_mistake_loses_its_check_only(
    ex: str, mistake: Callable[[dict], dict], check: str | tuple[str, ...], message: str
) -> None:
    lost = (check,) if isinstance(check, str) else check
    ns = {**solution(ex)}
    ns.update(mistake(ns))
    for seed in (None, 5):
        results = grade_in_process(ex, ns, seed)
        for name in lost:
            assert results[name].points == 0, results[name].line()
        assert message in results[lost[0]].message, results[lost[0]].line()
        _full({k: r for k, r in results.items() if k not in lost})


# ------------------------------------------------------------------ the handed-out notebooks


def test_every_exercise_scores_zero(tmp_path: Path) -> None:
    subs = tmp_path / "subs"
    for name in NOTEBOOKS.values():
        nb = nbformat.read(REPO / "exercises" / name, as_version=4)
        (subs / "student").mkdir(parents=True, exist_ok=True)
        nbformat.write(nb, subs / "student" / name)
    grades = grade(subs, options=Options(seed=7, time_limit=300), workers=2, progress=False)
    assert len(grades) == len(NOTEBOOKS)
    for g in grades:
        ex = g.name.split("/")[-1][:4]
        assert g.status == "graded" and g.points == 0, [r.line() for r in g.results]
        assert g.max_points == get_exercise(ex).max_points
        assert all("not implemented" in r.message for r in g.results), [r.line() for r in g.results]
