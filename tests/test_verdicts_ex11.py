"""Exercise 11's verdict matrix: push recovery metrics and the push itself, over 20 hidden draws.

``push_response`` variants are memoised per damping ratio (the lab is
deterministic, so a second call with the same zeta returns the same run);
that keeps the matrix to one lab run per variant and grid value instead of
one per draw.
"""

from __future__ import annotations

import functools
import re

import nbformat
import numpy as np
import pytest
import verdicts
from verdicts import assert_verdict, correct, mistake, notebook, redefine

EX = "ex11"


def hidden_part():
    """The instructor's part of ex11 (imported lazily: VARIANTS stay importable without it)."""
    from labkit_instructor.checks import ex11

    return ex11


@pytest.fixture(scope="module", autouse=True)
def _solution_runs_once_per_zeta():
    """The worked solution's own push_response, memoised per zeta like the variants'."""
    base = verdicts.solution(EX) and verdicts._BASE[EX]
    original = base["push_response"]
    base["push_response"] = functools.lru_cache(maxsize=None)(original)
    yield
    base["push_response"] = original


def _memoised(make):
    """``make`` whose ``push_response`` runs once per zeta across all draws (deterministic)."""
    runs: dict[float, tuple] = {}

    def memo_make(ns: dict) -> dict:
        new = make(ns)
        run = new["push_response"]

        def push_response(zeta):
            if zeta not in runs:
                runs[zeta] = run(zeta)
            return runs[zeta]

        return {**new, "push_response": push_response}

    return memo_make


def _run_edit(*edits: tuple[str, str]):
    return _memoised(lambda ns: redefine(ns, EX, "ex11-run", *edits))


def _metrics_edit(*edits: tuple[str, str]):
    return lambda ns: redefine(ns, EX, "ex11-metrics", *edits)


# ------------------------------------------------------------------ correct, written otherwise


def _last_sample_outside(ns: dict) -> dict:
    """Recovery as the time of the last sample outside the band (one sample earlier)."""
    return _metrics_edit(
        (
            "return float(time[outside[-1] + 1] - push_time)",
            "return float(time[outside[-1]] - push_time)",
        )
    )(ns)


def _backward_scan(ns: dict) -> dict:
    """A loop from the end to the last sample outside the band; a mean baseline."""
    np_ = ns["np"]

    def recovery_time(time, err, push_time):
        e = np_.abs(np_.asarray(err, float))
        pre = [x for s, x in zip(time, e, strict=True) if push_time - 0.5 <= s < push_time]
        base = sum(pre) / len(pre)
        post = [i for i, s in enumerate(time) if s >= push_time]
        peak = max(e[i] for i in post)
        limit = 0.9 * base + 0.1 * peak
        for i in reversed(post):
            if e[i] >= limit:
                return float("inf") if i == post[-1] else float(time[i + 1] - push_time)
        return 0.0

    def overshoot(time, y, push_time):
        y0 = y[(time >= push_time - 0.5) & (time < push_time)].mean()
        d = np_.where(time >= push_time, y - y0, 0.0)
        k = int(np_.argmax(np_.abs(d)))
        other = np_.clip(-d[k:] * np_.sign(d[k]), 0.0, None)
        return float(other.max() / abs(d[k]))

    return {"recovery_time": recovery_time, "overshoot": overshoot}


@_memoised
def _y_from_kinematics(ns: dict) -> dict:
    """y from the logged qpos through mj_kinematics instead of StateReplay."""
    import mujoco

    import labkit.labs

    def push_response(zeta):
        lab = labkit.labs.open("impedance-push", serve=False, log=True)
        lab.session.set_param("damping_ratio", zeta)
        lab.run(0.3)
        lab.session.push("hand", magnitude=40.0, direction=(0.0, 1.0, 0.0), duration=0.15)
        lab.run(1.2)
        log = lab.session.episode()
        lab.stop()
        m = lab.model
        d = mujoco.MjData(m)
        site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "attachment_site")
        y = []
        for q in log.qpos:
            d.qpos[:] = q
            mujoco.mj_kinematics(m, d)
            y.append(d.site_xpos[site, 1])
        y = np.array(y)
        return log.time, log.arrays["q_pos_err_mm"], y - y[0]

    return {"push_response": push_response}


#: The push written as run_for on the session, with the direction as a list.
_push_with_two_runs = _run_edit(
    (
        "lab.run(PUSH_TIME)\n",
        "lab.session.run_for(PUSH_TIME)\n",
    ),
    (
        "direction=(0, 1, 0)",
        "direction=[0.0, 1.0, 0.0]",
    ),
)


# ------------------------------------------------------------------ mistakes


def _first_entry(ns: dict) -> dict:
    """Recovery counted at the first entry into the band after the peak."""
    np_ = ns["np"]

    def recovery_time(time, err, push_time):
        e = np_.abs(err)
        base = np_.median(e[(time < push_time) & (time >= push_time - 0.5)])
        after = np_.flatnonzero(time >= push_time)
        peak = after[np_.argmax(e[after])]
        threshold = base + 0.1 * (e[peak] - base)
        inside = np_.flatnonzero(e[peak:] <= threshold)
        return float(time[peak + inside[0]] - push_time) if inside.size else float("inf")

    return {"recovery_time": recovery_time}


def _no_baseline(ns: dict) -> dict:
    """The band as 10 % of the peak error, the pre-push error ignored."""
    return _metrics_edit(
        ("threshold = base + 0.1 * (e[after].max() - base)", "threshold = 0.1 * e[after].max()")
    )(ns)


def _two_percent_band(ns: dict) -> dict:
    """The textbook 2 % settling band instead of the exercise's 10 %."""
    return _metrics_edit(("threshold = base + 0.1 *", "threshold = base + 0.02 *"))(ns)


def _from_the_peak(ns: dict) -> dict:
    """Recovery measured from the largest error instead of from the push."""
    return _metrics_edit(
        (
            "return float(time[outside[-1] + 1] - push_time)",
            "return float(time[outside[-1] + 1] - time[after[np.argmax(e[after])]])",
        )
    )(ns)


def _in_samples(ns: dict) -> dict:
    """Recovery as a number of samples."""
    return _metrics_edit(
        (
            "return float(time[outside[-1] + 1] - push_time)",
            "return float(outside[-1] + 1 - after[0])",
        )
    )(ns)


def _overshoot_not_divided(ns: dict) -> dict:
    """Overshoot as the swing in metres, not divided by the excursion."""
    return _metrics_edit(("back.max()) / abs(dev[k]))", "back.max()))"))(ns)


def _overshoot_percent(ns: dict) -> dict:
    """Overshoot in per cent."""
    return _metrics_edit(
        (
            "return float(max(0.0, back.max()) / abs(dev[k]))",
            "return float(100 * max(0.0, back.max()) / abs(dev[k]))",
        )
    )(ns)


def _overshoot_either_side(ns: dict) -> dict:
    """The largest deviation after the peak on either side (always the peak itself)."""
    return _metrics_edit(("back = -np.sign(dev[k]) * dev[k:]", "back = np.abs(dev[k:])"))(ns)


def _overshoot_from_zero(ns: dict) -> dict:
    """Overshoot measured from y = 0, as if the position were always an offset."""
    return _metrics_edit(("dev = y[time >= push_time] - y0", "dev = y[time >= push_time]"))(ns)


#: The lab's default 0.1 s push instead of the exercise's 0.15 s.
_short_push = _run_edit(("duration=PUSH_DURATION", "duration=0.1"))


#: The push along -y.
_push_minus_y = _run_edit(("direction=(0, 1, 0)", "direction=(0, -1, 0)"))


#: The damping ratio never set: every run at the lab's default.
_zeta_not_set = _run_edit(('    lab.session.set_param("damping_ratio", zeta)\n', ""))


#: The push at t = 0.5 s, as in the section's demonstration, not the exercise's 0.3 s.
_late_push = _run_edit(
    ("lab.run(PUSH_TIME)", "lab.run(0.5)"),
    ("lab.run(SECONDS - PUSH_TIME)", "lab.run(SECONDS - 0.5)"),
)


VARIANTS = [
    correct("recovery at the last sample outside", _last_sample_outside),
    correct("backward scan, mean baseline, clipped overshoot", _backward_scan),
    correct("y from mj_kinematics of the logged qpos", _y_from_kinematics),
    correct("run_for and a list direction", _push_with_two_runs),
    mistake("first entry, not for good", _first_entry, "ex11.recovery", "for good"),
    mistake("band without the baseline", _no_baseline, "ex11.recovery", "baseline"),
    mistake("2 % settling band", _two_percent_band, "ex11.recovery", "10 % of the excursion"),
    mistake("measured from the peak", _from_the_peak, "ex11.recovery", "from the push"),
    mistake("samples, not seconds", _in_samples, "ex11.recovery", "not a number of samples"),
    mistake("overshoot not divided", _overshoot_not_divided, "ex11.overshoot", "divide"),
    mistake("overshoot in per cent", _overshoot_percent, "ex11.overshoot", "percentage"),
    mistake("overshoot on either side", _overshoot_either_side, "ex11.overshoot", "other side"),
    mistake("overshoot from zero", _overshoot_from_zero, "ex11.overshoot", "pre-push value"),
    mistake("0.1 s push", _short_push, "ex11.trend", "0.15 s"),
    mistake("push along -y", _push_minus_y, "ex11.trend", "+y"),
    mistake("damping ratio not set", _zeta_not_set, "ex11.trend", "default damping"),
    mistake("push at the wrong time", _late_push, "ex11.trend", "wrong time"),
]


@pytest.mark.parametrize("variant", VARIANTS, ids=[v.name for v in VARIANTS])
def test_verdict(variant) -> None:
    assert_verdict(EX, variant)


# ------------------------------------------------------------------ the worked answer's numbers


def test_worked_answer_states_the_sweep():
    """Q1's worked answer and the rubric: every recovery time they quote is the lab's."""
    cells = nbformat.read(notebook(EX), as_version=4).cells
    text = next(c.source for c in cells if c.id == "ex11-answer-q1")
    sweep_cell = next(c.source for c in cells if c.id == "ex11-sweep")
    sweep = tuple(float(z) for z in re.search(r"pick\(\[([^\]]*)\]", sweep_cell)[1].split(","))
    ex11 = hidden_part()
    rec = {z: ex11.reference_metrics(ex11.reference_response(z))["recovery"] for z in sweep}
    quoted = {
        float(z): float(s) for z, s in re.findall(r"\$\\zeta = (\d\.\d+)\$ \((\d\.\d+) s\)", text)
    }
    assert len(quoted) >= 5, text
    for z, s in quoted.items():
        assert rec[z] == pytest.approx(s, abs=5e-4), (z, s, rec[z])
    fastest = min(rec, key=rec.get)
    first = re.search(r"fastest[^$]*\$\\zeta = (\d\.\d+)\$", text)
    assert float(first[1]) == fastest, (fastest, text)
    light = float(re.search(r"\$\\zeta \\le (\d\.\d+)\$ it does not settle", text)[1])
    heavy = float(re.search(r"at \$\\zeta = (\d\.\d+)\$ the error does not even settle", text)[1])
    never = [z for z in sweep if np.isinf(rec[z])]
    assert never == [z for z in sweep if z <= light] + [heavy], never
    rubric = ex11.EX.questions["ex11.q1"].rubric
    assert f"zeta = {fastest:g} ({rec[fastest]:.3f} s)" in rubric, rubric
    assert np.allclose(np.diff(ex11.reference_response(0.3)["time"]), ex11.DT)  # "2 ms" in the text
