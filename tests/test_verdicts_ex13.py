"""Exercise 13's verdict matrix: the quadruped's fall, success and recovery, 20 hidden draws."""

from __future__ import annotations

import math
import re
import types

import nbformat
import numpy as np
import pytest
from verdicts import assert_verdict, correct, mistake, notebook, redefine

EX = "ex13"


def hidden_part():
    """The instructor's part of ex13 (imported lazily: VARIANTS stay importable without it)."""
    from labkit_instructor.checks import ex13

    return ex13


#: The kinds of push of the hidden draws (``ex13.KINDS``, asserted below).
KIND_NAMES = (
    "falls",
    "falls and gets up",
    "fewer than three feet",
    "recovers, height last",
    "recovers, tilt last",
    "three feet",
)


def _in(ns: dict, new: dict) -> dict:
    """``new``'s functions looking their globals up in ``ns``, as a notebook's functions do.

    (``redefine`` runs the cell in a copy; in the notebook, ``push_success`` finds
    ``fallen`` in the one namespace the grader's probe sees.)
    """
    return {
        k: types.FunctionType(v.__code__, ns, v.__name__, v.__defaults__, v.__closure__)
        if isinstance(v, types.FunctionType)
        else v
        for k, v in new.items()
    }


def _edit(cell: str, *edits: tuple[str, str]):
    return lambda ns: _in(ns, redefine(ns, EX, cell, *edits))


# ------------------------------------------------------------------ correct, written otherwise


def _fallen_by_cosine(ns: dict) -> dict:
    """The tilt rule on its cosine, the height rule negated, the contact as a bool array."""
    np_ = ns["np"]

    def fallen(height, tilt, body_contact):
        return ~(height >= 0.15) | (np_.cos(tilt) < np_.cos(np_.pi / 4)) | body_contact.astype(bool)

    return {"fallen": fallen}


def _success_by_loop(ns: dict) -> dict:
    """A loop over the samples from the push index on; the feet as ``> 2``."""
    np_ = ns["np"]

    def push_success(time, height, tilt, body_contact, feet_contact, push_time):
        flags = ns["fallen"](height, tilt, body_contact)
        for i in range(int(np_.searchsorted(time, push_time)), len(time)):
            if flags[i]:
                return False
        return bool(feet_contact[-1] > 2)

    return {"push_success": push_success}


def _recovery_backward(ns: dict) -> dict:
    """Scan back from the end to the last sample outside the bands (one sample earlier)."""
    np_ = ns["np"]

    def recovery_time(time, height, tilt, body_contact, feet_contact, push_time):
        if not ns["push_success"](time, height, tilt, body_contact, feet_contact, push_time):
            return float("inf")
        pre = (time >= push_time - 0.5) & (time < push_time)
        dh = np_.abs(height - np_.median(height[pre])) / 0.005
        da = np_.abs(tilt - np_.median(tilt[pre])) / np_.deg2rad(1.0)
        err = np_.maximum(dh, da)
        first = int(np_.argmax(time >= push_time))
        for i in range(len(time) - 1, first - 1, -1):
            if err[i] > 1.0:
                return float("inf") if i == len(time) - 1 else float(time[i] - push_time)
        return 0.0

    return {"recovery_time": recovery_time}


def _strict_after(ns: dict) -> dict:
    """The window after the push as ``time > push_time`` (the push's own sample left out)."""
    return _edit(
        "ex13-recovery",
        ("after = np.flatnonzero(time >= push_time)", "after = np.flatnonzero(time > push_time)"),
    )(ns)


# ------------------------------------------------------------------ mistakes

_no_body_contact = _edit("ex13-success", (" | (body_contact > 0)", ""))
_tilt_in_degrees = _edit("ex13-success", ("(tilt > np.radians(45.0))", "(tilt > 45.0)"))
_and_not_or = _edit(
    "ex13-success",
    (
        "(height < 0.15) | (tilt > np.radians(45.0))",
        "((height < 0.15) & (tilt > np.radians(45.0)))",
    ),
)
_last_sample_only = _edit(
    "ex13-success",
    (
        "ok = not fallen(height, tilt, body_contact)[after].any() and feet_contact[-1] >= 3",
        "ok = not fallen(height, tilt, body_contact)[-1] and feet_contact[-1] >= 3",
    ),
)
_no_feet_rule = _edit("ex13-success", (" and feet_contact[-1] >= 3", ""))
_four_feet = _edit("ex13-success", ("feet_contact[-1] >= 3", "feet_contact[-1] >= 4"))
_feet_throughout = _edit(
    "ex13-success", ("feet_contact[-1] >= 3", "feet_contact[after].min() >= 3")
)
_height_only = _edit("ex13-recovery", (" | (np.abs(tilt - a0) > np.radians(1.0))", ""))
_tilt_only = _edit("ex13-recovery", ("(np.abs(height - h0) > 0.005) | ", ""))
_tilt_band_in_degrees = _edit(
    "ex13-recovery", ("(np.abs(tilt - a0) > np.radians(1.0))", "(np.abs(tilt - a0) > 1.0)")
)


def _first_entry(ns: dict) -> dict:
    """Recovery at the first sample back inside both bands after leaving them."""
    np_ = ns["np"]

    def recovery_time(time, height, tilt, body_contact, feet_contact, push_time):
        if not ns["push_success"](time, height, tilt, body_contact, feet_contact, push_time):
            return float("inf")
        before = (time < push_time) & (time >= push_time - 0.5)
        h0, a0 = np_.median(height[before]), np_.median(tilt[before])
        away = (np_.abs(height - h0) > 0.005) | (np_.abs(tilt - a0) > np_.radians(1.0))
        after = np_.flatnonzero(time >= push_time)
        out = after[away[after]]
        if out.size == 0:
            return 0.0
        back = after[(after > out[0]) & ~away[after]]
        return float(time[back[0]] - push_time) if back.size else float("inf")

    return {"recovery_time": recovery_time}


VARIANTS = [
    correct("fallen by cosine, negated height", _fallen_by_cosine),
    correct("success by a loop, feet > 2", _success_by_loop),
    correct("recovery scanned backwards (last sample outside)", _recovery_backward),
    correct("after the push strictly", _strict_after),
    mistake("no body contact", _no_body_contact, "ex13.fallen", "body contact"),
    mistake("tilt compared in degrees", _tilt_in_degrees, "ex13.fallen", "in radians"),
    mistake("height and tilt both needed", _and_not_or, "ex13.fallen", "height below 0.15 m"),
    mistake("fallen at the last sample only", _last_sample_only, "ex13.success", "got up again"),
    mistake("feet rule left out", _no_feet_rule, "ex13.success", "fewer than 3 feet"),
    mistake("four feet required", _four_feet, "ex13.success", "at least 3"),
    mistake("three feet throughout", _feet_throughout, "ex13.success", "last sample's feet"),
    mistake("height-only recovery", _height_only, "ex13.recovery", "tilt must be back"),
    mistake("tilt-only recovery", _tilt_only, "ex13.recovery", "height must be back"),
    mistake("tilt band of 1 rad", _tilt_band_in_degrees, "ex13.recovery", "radians(1)"),
    mistake("first entry, not for good", _first_entry, "ex13.recovery", "for good"),
]


@pytest.mark.parametrize("variant", VARIANTS, ids=[v.name for v in VARIANTS])
def test_verdict(variant) -> None:
    assert_verdict(EX, variant)


# ------------------------------------------------------------------ the draws and the text


def _kind(lg: dict) -> set[str]:
    """The kinds (ex13.KINDS) one log is of, decided from the log with labkit's metrics."""
    from labkit.log import recovery_time

    ex13 = hidden_part()
    t, pt = np.asarray(lg["time"]), lg["push_time"]
    after = t >= pt
    ref = ex13.reference(lg)
    down = ex13.reference_fallen(lg["height"], lg["tilt"], lg["body_contact"])
    feet = np.asarray(lg["feet_contact"])
    pre = (t < pt) & (t >= pt - 0.5)
    h, a = np.asarray(lg["height"]), np.asarray(lg["tilt"])
    h_rec = recovery_time(t, np.abs(h - np.median(h[pre])) / 0.005, pt, 1.0)
    a_rec = recovery_time(t, np.abs(a - np.median(a[pre])) / math.radians(1.0), pt, 1.0)
    out = set()
    if ref.success and np.isfinite(ref.recovery_time):
        if a_rec > h_rec + 2 * ex13.DT:
            out.add("recovers, tilt last")
        if h_rec > a_rec + 2 * ex13.DT:
            out.add("recovers, height last")
    if ref.success and feet[-1] == 3:
        out.add("three feet")
    if not down[after].any() and feet[-1] < 3:
        out.add("fewer than three feet")
    if down[after].any() and not down[-1] and feet[-1] >= 3:
        out.add("falls and gets up")
    if down[-1]:
        out.add("falls")
    # first entry differs from "for good" where it recovers: the ringing shows
    return out


@pytest.mark.parametrize("kind", KIND_NAMES)
def test_every_push_of_a_kind_is_of_that_kind(kind: str) -> None:
    """Each draw takes one push per kind, so every rule decides a log on every draw."""
    ex13 = hidden_part()
    assert sorted(ex13.KINDS) == list(KIND_NAMES)
    for force, push_time in ex13.KINDS[kind]:
        assert kind in _kind(ex13.record_push(force, push_time)), (kind, force, push_time)


def test_drawn_samples_fire_each_rule_alone():
    ex13 = hidden_part()
    s = ex13.draw_samples(np.random.default_rng(101))
    h, a, b = s["height"] < 0.15, s["tilt"] > math.radians(45), s["body_contact"] > 0
    assert (h & ~a & ~b).sum() >= 20 and (a & ~h & ~b).sum() >= 20 and (b & ~h & ~a).sum() >= 20
    assert (~h & ~a & ~b).sum() >= 40


def test_worked_design_states_the_table():
    """Q1's worked answer: the pushes it names recover, stand on too few feet or fall, as stated."""
    ex13 = hidden_part()
    cells = nbformat.read(notebook(EX), as_version=4).cells
    text = next(c.source for c in cells if c.id == "ex13-answer-q1")
    rec = re.search(r"(\d+) N recovers in (\d\.\d+) s", text)
    r = ex13.reference(ex13.record_push(float(rec[1]), 0.3))
    assert r.success and r.recovery_time == pytest.approx(float(rec[2]), abs=5e-4)
    feet = re.search(r"(\d+) N and (\d+) N stay up but end with fewer than 3 feet", text)
    for force in (float(feet[1]), float(feet[2])):
        lg = ex13.record_push(force, 0.3)
        assert not ex13.reference(lg).success and "fewer than three feet" in _kind(lg), force
    fell = float(re.search(r"from (\d+) N on it falls", text)[1])
    setup = next(c.source for c in cells if c.id == "ex13-setup")
    forces = [float(f) for f in re.search(r"pick\(\[([^\]]*)\]", setup)[1].split(",")]
    for force in forces:
        lg = ex13.record_push(force, 0.3)
        down = ex13.reference_fallen(lg["height"], lg["tilt"], lg["body_contact"])
        assert bool(down[np.asarray(lg["time"]) >= 0.3].any()) == (force >= fell), force


def test_capstone_demonstration_states_its_printout():
    """S2.14's first look at the quadruped: the rise and tilt in its prose are what it prints."""
    import contextlib
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    import labkit.labs

    cells = nbformat.read(notebook("S2_14", "notebooks"), as_version=4).cells
    prose = next(c.source for c in cells if c.id == "df51555c")
    demo = next(c.source for c in cells if c.id == "6465824d")
    stated = re.search(
        r"At 100 N the trunk rises by up to (\d+) mm, tilts (\d+\.\d)° at most", prose
    )
    assert stated, prose
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(demo, "6465824d", "exec"), {"np": np, "plt": plt, "labkit": labkit})
    plt.close("all")
    lines = {x.split(":")[0]: x for x in out.getvalue().splitlines() if " N:" in x}
    assert f"{stated[1]} mm higher" in lines["100 N"], lines
    assert f"peak tilt {stated[2]} deg" in lines["100 N"], lines
    assert "body contact: False" in lines["100 N"] and "body contact: True" in lines["400 N"]
