"""The verdict matrix: grade variants of a worked solution in-process over many hidden draws.

A *variant* is the worked solution's namespace with some names replaced: a
correct answer written another way (it must score full on every draw) or a
plausible mistake (it must lose exactly the checks that name it, with the
message that names it, on every draw, and keep every other check's points).
Probes and judges run as the grader runs them (docs/grading.md 2.4), without
a kernel, on :data:`HIDDEN_SEEDS` (never the public draw).

A probe whose student functions cannot reach a replaced name (statically: the
names its code and theirs mention, followed through the namespace) gives the
worked solution's output for that draw, so its result is reused, not re-run.
"""

from __future__ import annotations

import contextlib
import io
import json
import types
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import nbformat

from labkit.grading import get_exercise
from labkit.grading import probe as probing
from labkit.grading.generate import CHECK_TAG, tags
from labkit.grading.grader import probes_of
from labkit.grading.judge import CheckResult, judge
from labkit.grading.registry import Probe

REPO = Path(__file__).resolve().parents[1]
#: Twenty hidden draws (the public seed is not among them).
HIDDEN_SEEDS: tuple[int, ...] = tuple(range(101, 121))


def notebook(ex: str, folder: str = "solutions") -> Path:
    """``solutions/exNN_*.ipynb`` (or another folder's)."""
    (path,) = sorted((REPO / folder).glob(f"{ex}_*.ipynb"))
    return path


def run_cells(path: Path, skip: Callable[[Any], bool] | None = None) -> dict:
    """Execute a notebook's code cells in-process, skipping check cells and plots."""
    ns: dict = {}
    with contextlib.redirect_stdout(io.StringIO()):
        for cell in nbformat.read(path, as_version=4).cells:
            if cell.cell_type != "code" or CHECK_TAG in tags(cell) or "plt." in cell.source:
                continue
            if skip is not None and skip(cell):
                continue
            exec(compile(cell.source, str(path), "exec"), ns)
    return ns


_BASE: dict[str, dict] = {}


def solution(ex: str) -> dict:
    """A fresh copy of the worked solution's namespace (its cells run once per process).

    The notebook's functions are rebound to the copy, so that a replaced
    function reaches the functions that call it.
    """
    if ex not in _BASE:
        _BASE[ex] = run_cells(notebook(ex))
    return rebind(_BASE[ex])


def rebind(base: dict) -> dict:
    """A copy of ``base`` whose functions look their globals up in the copy."""
    ns = dict(base)
    for key, value in base.items():
        if isinstance(value, types.FunctionType) and value.__globals__ is base:
            ns[key] = types.FunctionType(
                value.__code__, ns, value.__name__, value.__defaults__, value.__closure__
            )
            ns[key].__kwdefaults__ = value.__kwdefaults__
    return ns


def redefine(ns: dict, ex: str, cell_id: str, *edits: tuple[str, str]) -> dict:
    """What the solution's cell ``cell_id`` defines with each ``(old, new)`` edit made.

    Returns only the names whose value changed (to ``ns.update`` a variant).
    """
    cells = nbformat.read(notebook(ex), as_version=4).cells
    source = next(c.source for c in cells if c.id == cell_id)
    for old, new in edits:
        assert old in source, f"{old!r} is not in cell {cell_id}"
        source = source.replace(old, new, 1)
    mine = dict(ns)
    with contextlib.redirect_stdout(io.StringIO()):
        exec(compile(source, cell_id, "exec"), mine)
    return {k: v for k, v in mine.items() if k not in ns or v is not ns[k]}


def _names(code: types.CodeType) -> set[str]:
    """Every global name and string constant a code object (and its nested code) mentions.

    String constants inside tuples and frozensets count too
    (``for f in ("split_q", "riccati")`` names both).
    """
    out = set(code.co_names)
    todo = list(code.co_consts)
    while todo:
        const = todo.pop()
        if isinstance(const, str):
            out.add(const)
        elif isinstance(const, tuple | frozenset):
            todo.extend(const)
        elif isinstance(const, types.CodeType):
            out |= _names(const)
    return out


def reachable(probe: Probe, ns: dict) -> set[str]:
    """Namespace names a probe can reach: from its code, through the student's functions."""
    todo, seen = list(_names(probe.func.__code__)), set()
    while todo:
        name = todo.pop()
        if name in seen or name not in ns:
            continue
        seen.add(name)
        value = ns[name]
        code = getattr(value, "__code__", None)
        if code is None and isinstance(value, type):  # a class: its methods
            for member in vars(value).values():
                fn = getattr(member, "__func__", member)
                if hasattr(fn, "__code__"):
                    todo.extend(_names(fn.__code__))
        elif code is not None:
            todo.extend(_names(code))
    return seen


@dataclass(frozen=True)
class Variant:
    """One row of an exercise's verdict matrix.

    Attributes
    ----------
    name
        What the variant is, in a few words (the test id).
    make
        ``make(ns) -> dict`` of names to replace in the solution's namespace.
    lost
        The checks it must lose on every draw (empty: a correct variant).
    messages
        ``{check: text}``: the text each lost check's message must hold (what
        names the mistake).
    """

    name: str
    make: Callable[[dict], dict]
    lost: frozenset[str] = field(default_factory=frozenset)
    messages: dict[str, str] = field(default_factory=dict)

    @property
    def correct(self) -> bool:
        return not self.lost


def correct(name: str, make: Callable[[dict], dict]) -> Variant:
    """A correct answer written another way: full points on every draw."""
    return Variant(name, make)


def mistake(
    name: str,
    make: Callable[[dict], dict],
    lost: str | Iterable[str],
    message: str | dict[str, str],
) -> Variant:
    """A plausible mistake: loses ``lost`` (and nothing else) on every draw.

    ``message`` is the text every lost check's message must hold, or
    ``{check: text}`` where the lost checks say different things.
    """
    lost = frozenset([lost] if isinstance(lost, str) else lost)
    messages = message if isinstance(message, dict) else dict.fromkeys(lost, message)
    assert set(messages) == lost, f"{name}: messages for {sorted(messages)}, lost {sorted(lost)}"
    return Variant(name, make, lost, messages)


_SOLUTION_PROBED: dict[tuple[str, int | None], Any] = {}


def grade_variant(ex: str, variant: Variant, seed: int | None) -> dict[str, CheckResult]:
    """Probe the variant's namespace and judge it as the grader does, for one draw."""
    base = solution(ex)
    ns = solution(ex)
    ns.update(variant.make(ns))
    changed = {k for k in ns if k not in base or ns[k] is not base[k]}
    # Functions rebound to ns differ by identity from base's: compare what they run instead.
    changed = {
        k
        for k in changed
        if not (
            isinstance(ns[k], types.FunctionType)
            and k in base
            and isinstance(base[k], types.FunctionType)
            and ns[k].__code__ is base[k].__code__
        )
    }
    exercise = get_exercise(ex)
    out: dict[str, CheckResult] = {}
    for p in probes_of(exercise):
        inputs = p.inputs(seed)
        key = (p.name, seed)
        if changed & reachable(p, ns):
            probed = json.loads(json.dumps(probing.run(p, ns, inputs)))
        else:
            if key not in _SOLUTION_PROBED:
                _SOLUTION_PROBED[key] = json.loads(json.dumps(probing.run(p, solution(ex), inputs)))
            probed = _SOLUTION_PROBED[key]
        for c in exercise.checks.values():
            if c.probe is p:
                out[c.name] = judge(c, inputs, probed, public=seed is None)
    return out


def assert_verdict(ex: str, variant: Variant, seeds: Iterable[int | None] = HIDDEN_SEEDS) -> None:
    """The variant's verdict holds on every draw (see :class:`Variant`)."""
    checks = set(get_exercise(ex).checks)
    unknown = variant.lost - checks
    assert not unknown, f"{variant.name}: no such checks {sorted(unknown)}"
    wrong: list[str] = []
    for seed in seeds:
        for name, r in grade_variant(ex, variant, seed).items():
            if name in variant.lost:
                if r.points != 0:
                    wrong.append(f"seed {seed}: kept {r.line()}")
                elif variant.messages[name] not in r.message:
                    want = variant.messages[name]
                    wrong.append(f"seed {seed}: {name} said {r.message!r}, not {want!r}")
            elif r.points != r.max_points:
                wrong.append(f"seed {seed}: lost {r.line()}")
    assert not wrong, f"{variant.name}:\n" + "\n".join(wrong)


def edit(ex: str, cell_id: str, *edits: tuple[str, str]) -> Callable[[dict], dict]:
    """A variant's ``make``: the solution's cell ``cell_id`` re-run with text edits."""
    return lambda ns: redefine(ns, ex, cell_id, *edits)


def chain(*makers: Callable[[dict], dict]) -> Callable[[dict], dict]:
    """One ``make`` from several: each sees the names the ones before it replaced."""

    def make(ns: dict) -> dict:
        out: dict = {}
        for m in makers:
            out.update(m({**ns, **out}))
        return out

    return make


def assert_covers(ex: str, variants: list[Variant], correct: int = 3, mistakes: int = 5) -> None:
    """The matrix has enough rows of each kind, and some mistake loses every check."""
    assert sum(v.correct for v in variants) >= correct
    assert sum(not v.correct for v in variants) >= mistakes
    assert set().union(*(v.lost for v in variants)) == set(get_exercise(ex).checks)
