"""Declarative parameters, validation, observers and the two GUI binders."""

from __future__ import annotations

import math
import re
import socket

import pytest

from labkit.errors import InvalidInputError, UnknownNameError
from labkit.params import (
    Param,
    ParamSet,
    bool_param,
    choice_param,
    float_param,
    int_param,
)
from labkit.sim import Session
from labkit.viewer.param_controls import bind_viser, log_slider_key
from labkit.viewer.widgets import param_panel as ipywidgets_panel


def _params() -> ParamSet:
    return ParamSet(
        [
            float_param("kp", 50.0, 1.0, 1000.0, log=True, unit="N m/rad", doc="stiffness"),
            float_param("zeta", 1.0, 0.0, 2.0, doc="damping ratio"),
            int_param("horizon", 20, 5, 100),
            bool_param("gravity_comp", True),
            choice_param("planner", "sampling", ["sampling", "mppi", "cem"]),
        ]
    )


def test_kinds_defaults_and_reading():
    ps = _params()
    assert [p.kind for p in ps] == ["float", "float", "int", "bool", "choice"]
    assert ps["kp"] == 50.0 and ps.horizon == 20 and ps.planner == "sampling"
    assert ps.spec("kp").label == "kp [N m/rad]"
    assert ps.as_dict() == {
        "kp": 50.0,
        "zeta": 1.0,
        "horizon": 20,
        "gravity_comp": True,
        "planner": "sampling",
    }


def test_validation_names_the_range_and_keeps_the_value():
    ps = _params()
    with pytest.raises(InvalidInputError, match=r"\[1, 1000\] N m/rad"):
        ps.set("kp", 2000.0)
    with pytest.raises(InvalidInputError, match="finite"):
        ps.set("zeta", float("nan"))
    with pytest.raises(InvalidInputError, match="integer"):
        ps.set("horizon", 7.5)
    with pytest.raises(InvalidInputError, match="one of"):
        ps.set("planner", "ilqr")
    with pytest.raises(InvalidInputError):
        ps.set("gravity_comp", "yes")
    with pytest.raises(UnknownNameError, match="kp, zeta"):
        ps.set("kd", 1.0)
    assert ps.as_dict()["kp"] == 50.0
    assert ps.set("horizon", 30.0) == 30 and isinstance(ps.horizon, int)
    with pytest.raises(InvalidInputError, match="log-scale"):
        Param("x", 1.0, 0.0, 10.0, log=True)
    with pytest.raises(InvalidInputError, match="out of range"):
        Param("x", 20.0, 0.0, 10.0)
    with pytest.raises(InvalidInputError, match="twice"):
        ParamSet([float_param("a", 1.0), float_param("a", 2.0)])


def test_observers_and_update_are_all_or_nothing():
    ps = _params()
    seen = []
    unsub = ps.observe(lambda n, v: seen.append((n, v)))
    ps.set("zeta", 0.7)
    ps.set("zeta", 0.7)  # no change, no notification
    with pytest.raises(InvalidInputError):
        ps.update({"zeta": 0.5, "kp": -1.0})
    assert ps.zeta == 0.7
    ps.update({"zeta": 0.5, "horizon": 10})
    unsub()
    ps.set("zeta", 0.1)
    assert seen == [("zeta", 0.7), ("zeta", 0.5), ("horizon", 10)]
    ps.reset()
    assert ps.zeta == 1.0


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def viser_server():
    viser = pytest.importorskip("viser")
    server = viser.ViserServer(host="127.0.0.1", port=_free_port(), verbose=False)
    yield server
    server.stop()


def test_bind_viser_both_directions_through_the_session(viser_server):
    ps = _params()
    s = Session("cartpole", params=ps, log=True)
    handles = bind_viser(ps, viser_server.gui, s.set_param, folder="gains")
    kp = handles["kp"]
    # A log-scale parameter reads in its unit (not the exponent), with a log
    # slider below it marked at each decade in that unit.
    assert kp.value == pytest.approx(50.0) and kp.label == "kp [N m/rad]"
    slider = handles[log_slider_key("kp")]
    assert slider.value == pytest.approx(math.log10(50.0))
    marks = slider._impl.props._marks  # viser keeps the marks it sends as a private prop
    assert [(m.value, m.label) for m in marks] == [(0, "1"), (1, "10"), (2, "100"), (3, "1000")]
    slider.value = 2.0  # a GUI edit: goes through the session's command buffer
    assert ps.kp == pytest.approx(100.0) and kp.value == pytest.approx(100.0)
    kp.value = 300.0  # typed in the unit
    assert ps.kp == 300.0 and slider.value == pytest.approx(math.log10(300.0))
    kp.value = 5000.0  # out of range: refused, the box snaps back, the hint says why
    assert ps.kp == 300.0 and kp.value == 300.0 and "out of range" in kp.hint
    s.set_param("kp", 100.0)
    ev = [e for e in s.events if e["kind"] == "param"]
    assert [e["value"] for e in ev] == pytest.approx([100.0, 300.0, 100.0])
    # A change from code shows up in the GUI, without echoing back as a new event.
    s.set_param("horizon", 40)
    assert handles["horizon"].value == 40
    ps.set("planner", "mppi")
    assert handles["planner"].value == "mppi"
    handles["gravity_comp"].value = False
    assert ps.gravity_comp is False
    assert [e["name"] for e in s.events if e["kind"] == "param"] == [
        "kp",
        "kp",
        "kp",
        "horizon",
        "gravity_comp",
    ]
    handles["_unbind"]()
    ps.set("zeta", 0.3)
    assert handles["zeta"].value == 1.0


def test_bind_viser_number_boxes_and_non_string_choices(viser_server):
    ps = ParamSet([float_param("offset", 0.0), choice_param("n_knots", 4, [2, 4, 8])])
    h = bind_viser(ps, viser_server.gui)
    assert h["n_knots"].value == "4"
    h["n_knots"].value = "8"
    assert ps.n_knots == 8
    h["offset"].value = 2.5
    assert ps.offset == 2.5
    ps.set("n_knots", 2)
    assert h["n_knots"].value == "2"


def test_ipywidgets_panel_both_directions():
    pytest.importorskip("ipywidgets")
    ps = _params()
    s = Session("cartpole", params=ps)
    box = ipywidgets_panel(ps, s.set_param)
    c = box.controls
    assert type(c["kp"]).__name__ == "FloatLogSlider"
    c["zeta"].value = 1.5
    assert ps.zeta == 1.5 and s.events[-1]["name"] == "zeta"
    ps.set("horizon", 33)
    assert c["horizon"].value == 33
    c["planner"].value = "cem"
    assert ps.planner == "cem"
    n = len(s.events)
    ps.set("kp", 200.0)  # from code: the widget follows, no new session event
    assert c["kp"].value == pytest.approx(200.0) and len(s.events) == n
    box.unbind()


def test_binders_without_a_session_write_directly():
    pytest.importorskip("ipywidgets")
    ps = _params()
    box = ipywidgets_panel(ps)
    box.controls["zeta"].value = 0.25
    assert ps.zeta == 0.25


# ------------------------------------------------------------ declared dataclass fields


def _toy():
    from dataclasses import dataclass

    from labkit.params.declared import check_declared, declared

    @dataclass(frozen=True)
    class Toy:
        gain: float = declared(2.0, strict=True, slider=(0.5, 8.0), log=True, unit="1/s", doc="g")
        per_joint: tuple | None = declared(None, optional=True, slider=(0.0, 5.0), doc="k")
        on: bool = declared(True, doc="switch")
        form: str = declared("a", choices=("a", "b"), doc="menu")
        hidden: float = declared(1.0, doc="no slider")

        def __post_init__(self) -> None:
            check_declared(self)

    return Toy


def test_a_declared_field_is_checked_against_its_bounds_and_coerced():
    Toy = _toy()
    assert Toy(gain=3).gain == 3.0 and isinstance(Toy(gain=3).gain, float)
    assert Toy(per_joint=[1, 2]).per_joint == (1.0, 2.0)  # one per joint, entry by entry
    assert Toy(gain=100.0).gain == 100.0  # the law accepts more than the slider offers
    for bad, words in [
        ({"gain": 0.0}, "(0, inf]"),  # strict: 0 itself is refused
        ({"gain": float("nan")}, "gain"),
        ({"per_joint": [1.0, -1.0]}, "per_joint"),
        ({"on": "yes"}, "True or False"),
        ({"form": "c"}, "one of 'a', 'b'"),
        ({"gain": None}, "gain"),
    ]:
        with pytest.raises(InvalidInputError, match=re.escape(words)):
            Toy(**bad)


def test_sliders_come_from_the_declaration_with_the_presets_values():
    from labkit.params.declared import markdown_table, sliders

    Toy = _toy()
    gain, form, on = sliders(Toy(gain=4.0), ["gain", "form", "on"])
    assert (gain.name, gain.default, gain.low, gain.high, gain.log) == ("gain", 4.0, 0.5, 8.0, True)
    assert (gain.unit, gain.doc, gain.origin) == ("1/s", "g", "Toy.gain")
    assert form.kind == "choice" and form.choices == ("a", "b") and on.kind == "bool"
    with pytest.raises(InvalidInputError, match="declares no slider"):
        sliders(Toy(), ["hidden"])
    with pytest.raises(InvalidInputError, match="not one value"):
        sliders(Toy(), ["per_joint"])  # None (off) cannot start a slider
    assert sliders(Toy(per_joint=2.0), ["per_joint"])[0].default == 2.0
    table = markdown_table(Toy)
    assert "| `gain` |  | `2.0` | (0, inf] | 0.5 .. 8 log | 1/s | g |" in table
    assert table.count("\n") == 6  # header, rule, five fields
