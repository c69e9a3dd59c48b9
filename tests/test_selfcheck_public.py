"""The self-checks of split exercises run from the student's side alone.

Each case runs in a fresh Python in which the instructor's part cannot be
imported (``labkit_instructor`` blocked, and not on the path): the worked
solution and two or three of the verdict matrix's correct variants pass the
self-check on the public inputs; two of its mistakes fail it, on the checks
they lose and only there, with a message that names what differs. The
public inputs and the worked solution's results come from ``exNN.json``
(``python -m labkit.grading generate``), and after the run no judge,
drawer, rubric or module of the instructor's part is loaded.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]

#: exercise -> (correct variants, {mistake variant: {check it loses: what its line says}})
CASES: dict[str, tuple[tuple[str, ...], dict[str, dict[str, str]]]] = {
    "ex01": (
        ("roughness and flicker as Frobenius norms", "flicker by einsum"),
        {
            "roughness of the level, not of the change": {"ex01.roughness": "roughness of seq"},
            "flicker without the square root": {"ex01.flicker": "flicker of pair"},
            "the seed not passed to the planner": {
                "ex01.curves": "costs is off by",
                "ex01.plan": "plan is off by",
            },
        },
    ),
    "ex02": (
        (
            "sigma_min from the eigenvalues of J J^T, dls_step by inv, track as a while loop",
            "sigma_min of J^T, dls_step by the SVD gains s / (s^2 + d)",
        ),
        {
            "sigma_min returns the largest singular value": {"ex02.sigma_min": "sigma_min(J) is"},
            "dls_step squares the damping (reads it as lambda)": {
                "ex02.dls_step": "dls_step (configuration 0) at damping",
                "ex02.table": "dls_step at damping",
            },
            "track takes half steps (mjctrl's gain read as 0.5)": {
                "ex02.table": "differs from the grader's run of the same loop",
            },
        },
    ),
    "ex03": (
        (
            "quadprog; speeds with dict(zip(...)) of an array",
            "speeds by model.joint(i).name; the DLS step by np.linalg.inv",
        ),
        {
            "no ConfigurationLimit in the limits passed to solve_ik": {
                "ex03.within_limits": "constrained_ik's path (case 1) is off by"
            },
            "the speeds divided by velocity_scale": {
                "ex03.velocity": "constrained_ik(..., velocity_scale=0.5)'s path is off by"
            },
            "unconstrained_ik with gain 1 (the full step)": {
                "ex03.unconstrained": "unconstrained_ik's path (case 1) is off by"
            },
        },
    ),
    "ex04": (
        (
            "the other triangle of the symmetric Q and M",
            "mu: MJPC's clamp-first NaN (a NaN ratio shrinks)",
        ),
        {
            "k read from G's first column": {"ex04.labkit_map": "k (ndx="},
            "mu: increase tested first": {"ex04.mu_rule": "update_mu at ratio="},
            "mu: no compounding rate": {"ex04.mu_rule": "update_mu at ratio="},
        },
    ),
    "ex05": (
        (
            "one-sided differences in linearize",
            "a backtracking line search (the first step that lowers the cost)",
            # another of the notebook's conventions: within the self-check's stated 10 %
            "Schur complement with Quu + mu I, and dV2 with it (the regularised convention)",
        ),
        {
            "dV2 without the 1/2": {"ex05.gains": "dV2 (mu = 0.001)"},
            "dV1 accumulated with the wrong sign": {"ex05.gains": "dV1 (mu = 0.001)"},
        },
    ),
    "ex06": (
        (
            "Cholesky factorisation of the normal equations",
            "augmented least squares [J; sqrt(lam D)]",
        ),
        {
            "diffIK's lam I instead of Marquardt's lam diag(J^T J)": {
                "ex06.lm_step": "lm_step at lam ="
            },
            "iterations counted one too many": {"ex06.sweep": "iterations is one too many"},
            "speed in rad per iteration (forgot / DT)": {"ex06.sweep": "max_speed at lam"},
        },
    ),
    "ex08": (
        (
            "tighten by mj_name2id and np.clip; no limits= without a speed cap (mink's default)",
            "tighten through the joint's range view; quadprog; speeds by model.joint(i).name",
        ),
        {
            "the ConfigurationLimit built on the untightened model": {
                "ex08.respects_limit": "limited_ik's path (target 1) is off by"
            },
            "unconstrained_ik with gain 1 (the full step)": {
                "ex08.unconstrained_violates": "unconstrained_ik's path (target 1) is off by"
            },
            "the VelocityLimit in degrees per second (np.deg2rad of rad/s)": {
                "ex08.velocity": "limited_ik(..., max_speed=0.5)'s path (target 1) is off by"
            },
        },
    ),
    "ex09": (
        ("target wall time, lists", "rule on sim time, sleep until caught up"),
        {
            "rule not clamped at 0": {"ex09.sleep": "pacing_sleep of case"},
            "chapter's per-step sleep": {"ex09.no_drift": "sim time falls behind"},
            "loop forgets speed": {"ex09.no_drift": "the loop runs at speed 1"},
        },
    ),
    "ex10": (
        (
            "isclose divider, mj_forward + mj_step",
            "rounded ratio, countdown hold",
            "metrics with norms",
        ),
        {
            "floor-division divider": {
                "ex10.divider": "rate_divider truncates (control_dt = 0.043 s on a 0.001 s step)"
            },
            "signed peak": {"ex10.metrics": "tracking_metrics['peak'] of log"},
            "textbook mj_step loop": {"ex10.loop": "the PD ran on stale quantities"},
            "logs the previous command": {"ex10.loop": "tau is logged one step late"},
        },
    ),
    "ex11": (
        (
            "recovery at the last sample outside",
            "backward scan, mean baseline, clipped overshoot",
            "y from mj_kinematics of the logged qpos",
        ),
        {
            "first entry, not for good": {
                "ex11.recovery": "recovery_time of the log at zeta = 0.35 (got"
            },
            "overshoot in per cent": {"ex11.overshoot": "is too large: the largest swing"},
            "push along -y": {"ex11.trend": "differs from the grader's run of the exercise's push"},
            "push at the wrong time": {"ex11.trend": "the push starts at the wrong time"},
        },
    ),
    "ex12": (
        ("split step, mj_kinematics on qpos", "copies, site(name).xpos"),
        {
            "qpos logged after the step": {"ex12.control": "the replay is one step off"},
            "starts from the keyframe": {"ex12.control": "departs from the log at row 0"},
            "loads its own model": {
                "ex12.control_changed": "does not simulate on the model it is given"
            },
            "rows as views (state)": {"ex12.state": "views of data.site_xpos"},
        },
    ),
    "ex13": (
        (
            "fallen by cosine, negated height",
            "success by a loop, feet > 2",
            "recovery scanned backwards (last sample outside)",
        ),
        {
            "no body contact": {"ex13.fallen": "differs from the worked solution's at"},
            "fallen at the last sample only": {"ex13.success": "got up again"},
            "feet rule left out": {"ex13.success": "fewer than 3 feet"},
            "height-only recovery": {"ex13.recovery": "recovery_time of the log pushed at t ="},
        },
    ),
}

SCRIPT = r"""
import contextlib, importlib.util, io, json, sys
sys.modules["labkit_instructor"] = None  # the student's install: no instructor's part
sys.path.insert(0, {tests!r})
ex, names = {ex!r}, {names!r}
import matplotlib
matplotlib.use("Agg")
from labkit.grading import SelfCheckFailed, get_exercise, self_check
from labkit.grading.registry import instructor_installed, judged_by_grader_only
module = __import__(f"test_verdicts_{{ex}}")
from verdicts import solution
variants = {{v.name: v for v in module.VARIANTS}}
out = {{}}
for name in names:
    ns = solution(ex)
    if name != "worked solution":
        ns.update(variants[name].make(ns))
    try:
        with contextlib.redirect_stdout(io.StringIO()) as printed:
            self_check(ex, namespace=ns)
        out[name] = ["pass", printed.getvalue()]
    except SelfCheckFailed as exc:
        out[name] = ["fail", str(exc)]
exercise = get_exercise(ex)
out["_student_side"] = {{
    "instructor importable": instructor_installed(),
    "instructor modules": sorted(m for m in sys.modules if m.startswith("labkit_instructor")
                                 and sys.modules[m] is not None),
    "judges": sorted(c.name for c in exercise.checks.values() if c.judge is not None),
    "drawers": sorted(p.name for p in exercise.probes.values() if p.draw is not None),
    "rubrics": sorted(q.name for q in exercise.questions.values() if q.rubric),
}}
out["_grader_only"] = [c.name for c in exercise.checks.values()
                       if judged_by_grader_only(c.compare)]
print("@@" + json.dumps(out))
"""


def _run(ex: str, names: list[str]) -> dict:
    env = {**os.environ, "PYTHONPATH": str(REPO), "LABKIT_FAST": "1"}
    code = SCRIPT.format(tests=str(REPO / "tests"), ex=ex, names=names)
    done = subprocess.run(
        [sys.executable, "-c", code], cwd=REPO, env=env, capture_output=True, text=True, timeout=900
    )
    assert done.returncode == 0, done.stderr[-3000:]
    line = next(ln for ln in reversed(done.stdout.splitlines()) if ln.startswith("@@"))
    return json.loads(line[2:])


@pytest.mark.parametrize("ex", sorted(CASES))
def test_the_self_check_works_from_the_students_side_alone(ex: str) -> None:
    good, bad = CASES[ex]
    out = _run(ex, ["worked solution", *good, *bad])
    assert out.pop("_student_side") == {
        "instructor importable": False,
        "instructor modules": [],
        "judges": [],
        "drawers": [],
        "rubrics": [],
    }
    grader_only = out.pop("_grader_only")
    for name in ("worked solution", *good):
        status, text = out[name]
        assert status == "pass", f"{name}: {text}"
        assert f"PASS {ex}." in text
        if grader_only:  # said plainly: those checks are not checked here
            assert f"{', '.join(grader_only)}: judged by the grader only" in text, text
    sys.path.insert(0, str(REPO / "tests"))
    variants = {v.name: v for v in __import__(f"test_verdicts_{ex}").VARIANTS}
    for name, says in bad.items():
        status, text = out[name]
        assert status == "fail", f"{name} passed the self-check: {text}"
        assert set(says) == variants[name].lost  # the grader's verdict, the same checks
        lines = {ln.split()[1].rstrip(":"): ln for ln in text.splitlines()}
        assert set(lines) == set(says), f"{name}: {text}"
        for check, what in says.items():
            assert lines[check].startswith(f"FAIL {check}: ") and what in lines[check], text


@pytest.mark.parametrize(
    "command",
    [
        ["-m", "labkit.grading", "grade", "."],
        ["-m", "labkit.grading", "generate", "--check"],
        ["-m", "labkit", "grade", "."],
    ],
    ids=["grade", "generate", "labkit-grade"],
)
def test_instructor_commands_say_how_to_install_the_instructors_part(command: list[str]) -> None:
    """Without the instructor's part, its commands stop with exit 2 and the install line."""
    block = "import runpy, sys; sys.modules['labkit_instructor'] = None; "
    block += f"sys.argv = {[command[1], *command[2:]]!r}; "
    block += f"runpy.run_module({command[1]!r}, run_name='__main__', alter_sys=True)"
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    done = subprocess.run(
        [sys.executable, "-c", block],
        cwd=REPO,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 2, done.stdout + done.stderr
    assert "is an instructor's command" in done.stderr
    assert "python -m pip install -e ./instructor" in done.stderr
