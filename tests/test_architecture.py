"""The package's shape (docs/architecture.md): layers, no import circle, small files.

Read from the source with ``ast`` (nothing is imported), so every import
counts, including the ones inside functions.
"""

from __future__ import annotations

import ast
import sys
from collections import defaultdict
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / "labkit"

#: Top-level parts of labkit, lowest layer first. A module may import from
#: its own part and from parts in lower layers only.
LAYERS: list[set[str]] = [
    {"errors"},  # the exceptions every part raises
    {"", "fast", "checks", "observers", "network", "spatial", "i18n"},  # small shared helpers
    {"models", "robot", "params"},  # model loading, arm kinematics, parameters
    {"controllers", "mpc"},  # pure controllers and planners
    {"log"},  # episode logs, replay, metrics
    {"sim"},  # the session
    {"viewer"},  # viser bridge, overlays, GUI adapters
    {"labs", "faults"},  # what a student opens: labs, the fault-injection lab
    {"grading"},  # exercise checks (their references run labs), the grader
    {"course"},  # the course server: notebooks, JupyterLab
    {"book"},  # the static edition, built from the course's executed notebooks
    {"cli"},  # the labkit command
    {"__main__"},  # python -m labkit
]
LAYER = {part: i for i, parts in enumerate(LAYERS) for part in parts}
MAX_LINES = 500
#: Parts under a rewrite on another branch (issue 12, section 1): their
#: checks are expected to fail until it lands; strict, so a pass is noticed.
#: Parts over the 500-line cap after issue 18-20's work (grader.py: sandbox, shards and the
#: instructor's reports). Issue 21 turns the cap into guidance that warns and splits these
#: where the concepts split; strict xfail until then. (viewer: split into gizmos, overlays
#: and recording.)
PENDING: set[str] = {"grading"}


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


MODULES = {_module_name(p): p for p in sorted(PKG.rglob("*.py"))}
TREES = {name: ast.parse(path.read_text(encoding="utf-8")) for name, path in MODULES.items()}


def _part(module: str) -> str:
    """``labkit.sim.session`` -> ``sim``; ``labkit`` -> ``""``."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else ""


def _reexports(package: str) -> dict[str, str]:
    out = {}
    for node in TREES[package].body:
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("labkit"):
            for alias in node.names:
                out[alias.asname or alias.name] = node.module
    return out


def _resolve(module: str, name: str, depth: int = 0) -> str:
    """The module that defines ``name`` imported from ``module`` (through re-exports)."""
    if f"{module}.{name}" in MODULES:
        return f"{module}.{name}"
    if module in MODULES and MODULES[module].name == "__init__.py" and depth < 8:
        source = _reexports(module).get(name)
        if source is not None and source != module:
            return _resolve(source, name, depth + 1)
    return module


def _imports(module: str) -> list[tuple[str, str, int]]:
    """``(target module, imported name, line)`` for every labkit import in ``module``."""
    out = []
    for node in ast.walk(TREES[module]):
        if isinstance(node, ast.Import):
            out += [(a.name, "", node.lineno) for a in node.names if a.name.startswith("labkit")]
        elif isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("labkit"):
            for a in node.names:
                out.append((_resolve(node.module, a.name), a.name, node.lineno))
    return out


def _by_part(part: str) -> list[str]:
    return [m for m in MODULES if _part(m) == part]


def _param(part: str, pending: bool = False):
    mark = pytest.mark.xfail(strict=True, reason="over the line cap until issue 21 (see PENDING)")
    return pytest.param(part, marks=[mark] * (pending and part in PENDING), id=part or "labkit")


PARTS = sorted({_part(m) for m in MODULES})


def test_every_part_has_a_layer():
    assert set(PARTS) <= set(LAYER), f"add {sorted(set(PARTS) - set(LAYER))} to LAYERS"


@pytest.mark.parametrize("part", [_param(p) for p in PARTS])
def test_no_upward_or_sideways_import(part):
    bad = []
    for module in _by_part(part):
        for target, _, line in _imports(module):
            other = _part(target)
            if other != part and LAYER.get(other, -1) >= LAYER[part]:
                bad.append(f"{MODULES[module].relative_to(ROOT)}:{line} imports {target}")
    assert not bad, "imports that go up or sideways:\n" + "\n".join(bad)


def test_no_import_circle():
    graph: dict[str, set[str]] = defaultdict(set)
    for module in MODULES:
        graph[module] = {t for t, _, _ in _imports(module) if t in MODULES and t != module}
    # Tarjan's strongly connected components: any component of size > 1 is a circle.
    sys.setrecursionlimit(max(sys.getrecursionlimit(), 10_000))
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    circles: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                circles.append(sorted(comp))

    for v in list(graph):
        if v not in index:
            visit(v)
    assert not circles, f"import circles: {circles}"


@pytest.mark.parametrize("part", [_param(p, pending=True) for p in PARTS])
def test_no_file_over_the_line_limit(part):
    long = {
        str(MODULES[m].relative_to(ROOT)): n
        for m in _by_part(part)
        if (n := len(MODULES[m].read_text(encoding="utf-8").splitlines())) > MAX_LINES
    }
    assert not long, f"files over {MAX_LINES} lines: {long}"


@pytest.mark.parametrize("part", [_param(p) for p in PARTS])
def test_no_private_name_crosses_a_module(part):
    bad = []
    for module in _by_part(part):
        for target, name, line in _imports(module):
            private_module = any(
                p.startswith("_") and not p.startswith("__") for p in target.split(".")
            )
            private_name = name.startswith("_") and not name.startswith("__")
            if target != module and (private_module or private_name):
                where = f"{MODULES[module].relative_to(ROOT)}:{line}"
                bad.append(f"{where} imports {name or target} from {target}")
    assert not bad, "private names imported across modules:\n" + "\n".join(bad)


def test_the_checks_can_fail():
    # The import reader sees a lazy import inside a function and resolves a
    # name re-exported by a package to the module that defines it.
    targets = {t for t, _, _ in _imports("labkit.sim.session")}
    assert "labkit.models" in targets  # imported inside Session.__init__
    assert _resolve("labkit.sim", "Session") == "labkit.sim.session"
    assert _part("labkit.viewer.app") == "viewer" and LAYER["viewer"] > LAYER["sim"]
