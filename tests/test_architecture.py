"""The package's shape (docs/architecture.md): layers, no import circle, small files.

Read from the source with ``ast`` (nothing is imported), so every import
counts, including the ones inside functions.
"""

from __future__ import annotations

import ast
import sys
import warnings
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
    {"labs", "faults", "acceptance"},  # what a student opens: labs, fault lab, capstone suite
    {"grading"},  # exercise checks (their references run labs), the grader
    {"course"},  # the course server: notebooks, JupyterLab
    {"book"},  # the static edition, built from the course's executed notebooks
    {"cli"},  # the labkit command
    {"__main__"},  # python -m labkit
]
LAYER = {part: i for i, parts in enumerate(LAYERS) for part in parts}
#: Size guidance (issue 21): a file over this many lines, or a function over
#: MAX_FUNCTION_LINES, is worth a look; the test warns, it never fails, so that
#: code is split where its concepts split, not where a counter says.
MAX_LINES = 500
MAX_FUNCTION_LINES = 60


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


def _param(part: str):
    return pytest.param(part, id=part or "labkit")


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


class SizeGuidance(UserWarning):
    """A file or function over the size guidance (shown in pytest's warnings summary)."""


def oversized(sources: dict[str, str]) -> list[str]:
    """Files over :data:`MAX_LINES` and functions over :data:`MAX_FUNCTION_LINES`.

    ``sources`` maps a file's name to its text; each entry says where and how long.
    """
    out = []
    for name, text in sources.items():
        if (n := len(text.splitlines())) > MAX_LINES:
            out.append(f"{name}: {n} lines")
        for node in ast.walk(ast.parse(text)):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                if (n := node.end_lineno - node.lineno + 1) > MAX_FUNCTION_LINES:
                    out.append(f"{name}:{node.lineno} {node.name}(): {n} lines")
    return out


def test_size_guidance():
    """Warns (never fails) for each file and function over the guidance."""
    sources = {
        str(path.relative_to(ROOT)): path.read_text(encoding="utf-8") for path in MODULES.values()
    }
    for line in oversized(sources):
        warnings.warn(SizeGuidance(f"over the size guidance: {line}"), stacklevel=1)


def test_the_size_guidance_sees_long_code():
    body = "\n".join(f"    x{i} = {i}" for i in range(MAX_FUNCTION_LINES))
    long_function = f"def f():\n{body}\n"
    assert oversized({"a.py": long_function}) == [f"a.py:1 f(): {MAX_FUNCTION_LINES + 1} lines"]
    assert oversized({"b.py": "x = 1\n" * (MAX_LINES + 1)}) == [f"b.py: {MAX_LINES + 1} lines"]
    assert oversized({"c.py": "def g():\n    return 1\n"}) == []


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


# ------------------------------------------------------------ laws and parameters (issue 21)

#: What only a control law computes: a lab that holds one of these writes its own law.
LAW_TOKENS = (
    "ctrl_for(",  # controller-to-actuator glue: controller_policy's job
    "qfrc_bias",
    ".bias(",
    "mass_matrix",
    "mj_fullM",
    "mj_solveM",
    "mj_jac",
    "linalg.solve",
    "linalg.pinv",
    "linalg.inv",
    "linalg.svd",
    "linalg.eig",
)
#: A lab's own parameters, which no law reads (the target wave, the Push button).
LAB_OWN = {"amp", "freq", "push_force", "push_duration"}
#: Labs whose sliders another declaration drives: the planners' ``tunables`` (mpc) and
#: the QP-IK settings (mink-ik, whose back end issue 21 item 5 replaces).
OTHER_DECLARATION = {"mpc", "mink-ik"}


def _lab_specs():
    from labkit.labs import registry

    return {name: registry.entry(name).build() for name in registry.names() if name != "mpc"}


def test_no_lab_source_holds_control_arithmetic():
    bad = [
        f"{MODULES[m].relative_to(ROOT)}:{i}: {tok}"
        for m in _by_part("labs")
        for i, line in enumerate(MODULES[m].read_text(encoding="utf-8").splitlines(), 1)
        for tok in LAW_TOKENS
        if tok in line and not line.lstrip().startswith(("#", '"'))
    ]
    assert not bad, "labs compute a law themselves; call a labkit controller:\n" + "\n".join(bad)


def _controller_of(policy):
    """The ``control`` a lab's policy runs through ``controller_policy`` (or raise)."""
    glue = getattr(policy, "controller", None)
    if glue is not None and hasattr(glue, "controller"):
        policy = glue  # a policy object that holds its controller_policy (MinkPolicy)
    assert policy.__qualname__.startswith("controller_policy."), (
        f"{policy!r} is not labkit.sim.controller_policy(...)"
    )
    return policy.controller


def test_every_lab_policy_is_a_library_controller_through_controller_policy():
    import inspect

    for name, spec in _lab_specs().items():
        control = _controller_of(spec.session.policy)
        refs = inspect.getclosurevars(control)
        called = [*refs.nonlocals.values(), *refs.globals.values()]
        laws = [f for f in called if getattr(f, "__module__", "").startswith("labkit.controllers")]
        solver = "solve_ik" in control.__code__.co_names  # MinkPolicy: mink's one QP step
        assert laws or solver, f"lab {name!r}: its controller calls no labkit.controllers law"


def test_the_mpc_lab_acts_through_the_agent():
    from labkit.labs.mpc import MPCControl

    source = MODULES["labkit.labs.mpc"].read_text(encoding="utf-8")
    assert "policy=mpc" in source and "mpc = MPCControl(" in source
    assert "agent.action" in ast.get_source_segment(
        source, next(n for n in ast.walk(TREES["labkit.labs.mpc"]) if _is_class(n, "MPCControl"))
    )
    assert callable(MPCControl)


def _is_class(node: ast.AST, name: str) -> bool:
    return isinstance(node, ast.ClassDef) and node.name == name


def test_every_slider_comes_from_its_laws_declaration():
    import dataclasses

    from labkit.controllers import DECLARED_PARAMS
    from labkit.params.declared import declarations

    classes = {cls.__name__: cls for cls in DECLARED_PARAMS}
    seen = 0
    for name, spec in _lab_specs().items():
        for p in spec.session.params:
            if not p.origin:
                assert p.name in LAB_OWN or name in OTHER_DECLARATION, (
                    f"lab {name!r}: slider {p.name!r} is declared in the lab; declare it on "
                    f"the law's *Params dataclass (labkit.params.declared) instead"
                )
                continue
            cls_name, field_name = p.origin.split(".")
            decl = declarations(classes[cls_name])[field_name]
            assert p.name == field_name, f"{name}: slider {p.name!r} renames {p.origin}"
            if decl.slider is not None:
                assert (p.low, p.high) == decl.slider, f"{name}: {p.name} range"
            assert (p.doc, p.unit, p.log, p.symbol) == (decl.doc, decl.unit, decl.log, decl.symbol)
            default = next(
                f.default for f in dataclasses.fields(classes[cls_name]) if f.name == p.name
            )
            if default is not None and not isinstance(default, tuple):
                assert p.default == default, (
                    f"{name}: {p.name} starts at {p.default}, not {default}"
                )
            seen += 1
    assert seen >= 20  # every arm lab and the quadruped's: the test is not vacuous


def test_the_mpc_labs_planner_sliders_come_from_the_planners_settings():
    from labkit import labs
    from labkit.mpc import planners

    declared: dict[str, list] = {}
    for cls in planners.PLANNERS.values():
        for t in cls.tunables:
            declared.setdefault(t.name, []).append(t)
    lab = labs.open("mpc", serve=False, task="particle")
    try:
        own = {"planner", "plan", "action"}  # the lab's switches; w_/p_: the task's terms
        for p in lab.params:
            if p.name in own or p.name.startswith(("w_", "p_")):
                continue
            matches = [t for t in declared.get(p.name, []) if p.doc.startswith(t.doc)]
            assert matches, f"mpc slider {p.name!r} is no planner's declared Setting"
            t = matches[0]
            assert p.log == t.log, p.name
            if t.choices:
                assert tuple(p.choices) == t.choices, p.name
            else:  # widened only to show a task's own value (tunable_sliders)
                assert p.low <= t.low and p.high >= t.high, p.name
    finally:
        lab.stop()


@pytest.mark.parametrize(
    ("lab", "name", "value"),
    [("diffik", "damping", 3e-3), ("opspace", "pos_stiffness", 250.0), ("joint-pd", "kp", 40.0)],
)
def test_a_slider_value_reaches_the_law_unchanged(lab, name, value):
    import inspect

    from labkit.labs import registry

    spec = registry.entry(lab).build()
    law = inspect.getclosurevars(_controller_of(spec.session.policy)).nonlocals["gains"]
    before = law.get()
    spec.session.params.set(name, value)  # what the GUI's callback posts, applied
    after = law.get()
    assert getattr(after, name) == value and type(after) is type(before)
    changed = {f for f in before.__dataclass_fields__ if getattr(before, f) != getattr(after, f)}
    assert changed == {name}, f"{lab}: the slider {name} changed {changed}"


def test_the_docs_parameter_tables_are_the_declarations():
    from labkit.labs.parameters import parameters_page

    page = (ROOT / "docs" / "parameters.md").read_text(encoding="utf-8")
    assert page == parameters_page(), (
        "docs/parameters.md is out of date: python -m labkit.labs.parameters > docs/parameters.md"
    )


# ---------------------------------------------------------------- dead code, type hints

#: Where a public function may have its users (tests are not users).
#: bench/ and the instructor's part (instructor/) are real callers too.
USERS = ("labkit", "notebooks", "exercises", "solutions", "bench", "instructor")
NOTEBOOK_USERS = {"notebooks", "exercises", "solutions"}
#: Public functions nothing in USERS calls by name, and why they stay.
CALLED_FROM_OUTSIDE = {
    # Collected by pytest by their names (the grader's and the static edition's plugins).
    "labkit/grading/pytest_plugin.py:collect": "pytest's Collector protocol",
    "labkit/grading/pytest_plugin.py:runtest": "pytest's Item protocol",
    "labkit/grading/pytest_plugin.py:reportinfo": "pytest's Item protocol",
    # Called by the hidden-test cell text that labkit.grading.nbgrader writes into notebooks.
    "labkit/grading/nbgrader.py:hidden_check": "code generated into nbgrader notebooks",
    # Public API documented in docs/ (architecture.md's session commands, decisions.md's preset).
    "labkit/sim/session.py:push_joint": "docs/architecture.md, session commands",
    "labkit/course/__init__.py:release_solutions": "docs/grading.md, the instructor's release",
    "labkit/controllers/diffik.py:mjctrl_diffik": "docs/decisions.md, mjctrl's plain diffik.py",
    # The checked, public form of the law diffik runs unchecked (labkit.controllers.dls's doc).
    "labkit/controllers/dls.py:dls_velocity": "the chapter's DLS law with its input checks",
}


def _public_functions(tree: ast.Module):
    """Module-level public functions and the public methods of public classes."""
    for node in tree.body:
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            if not node.name.startswith("_"):
                yield node, False
        elif isinstance(node, ast.ClassDef) and not node.name.startswith("_"):
            for sub in node.body:
                if isinstance(sub, ast.FunctionDef | ast.AsyncFunctionDef) and (
                    not sub.name.startswith("_") or sub.name in ("__init__", "__call__")
                ):
                    yield sub, True


def _code_of(path: Path) -> list[str]:
    if path.suffix == ".py":
        return [path.read_text(encoding="utf-8")]
    import json

    cells = json.loads(path.read_text(encoding="utf-8"))["cells"]
    return [
        "\n".join(
            line
            for line in "".join(c["source"]).splitlines()
            if not line.lstrip().startswith(("%", "!"))  # IPython magics and shell lines
        )
        for c in cells
        if c["cell_type"] == "code"
    ]


def _names_used(trees: list[ast.AST]) -> set[str]:
    """Every name read or attribute accessed (imports and ``__all__`` strings are not uses)."""
    used = set()
    for tree in trees:
        for node in ast.walk(tree):
            if isinstance(node, ast.Name):
                used.add(node.id)
            elif isinstance(node, ast.Attribute):
                used.add(node.attr)
            elif isinstance(node, ast.alias) and node.asname:  # used under another name
                used.add(node.name)
    return used


def _dead(defining: dict[str, ast.Module], users: list[ast.AST]) -> list[str]:
    used = _names_used(users)
    dead = []
    for path, tree in defining.items():
        for fn, _ in _public_functions(tree):
            decorators = [ast.unparse(d) for d in fn.decorator_list]
            registered = any(isinstance(d, ast.Call) for d in fn.decorator_list)  # @register(...)
            attribute = any(d.endswith(("property", ".setter")) for d in decorators)
            key = f"{path}:{fn.name}"
            skip = fn.name.startswith(("pytest_", "__")) or registered or attribute
            if skip or key in CALLED_FROM_OUTSIDE:
                continue
            if fn.name not in used:
                dead.append(f"{key} (line {fn.lineno})")
    return dead


def test_no_dead_public_function():
    users = []
    for top in USERS:
        for path in sorted((ROOT / top).rglob("*.ipynb" if top in NOTEBOOK_USERS else "*.py")):
            users += [ast.parse(code) for code in _code_of(path)]
    defining = {str(MODULES[m].relative_to(ROOT)): TREES[m] for m in MODULES}
    dead = _dead(defining, users)
    assert not dead, (
        "public functions no notebook, exercise, solution or labkit module calls "
        "(delete them with their tests, give them a caller, or make them private):\n"
        + "\n".join(dead)
    )
    stale = [k for k in CALLED_FROM_OUTSIDE if k.split(":")[0] not in defining]
    assert not stale, f"CALLED_FROM_OUTSIDE names files that are gone: {stale}"


def _unannotated(tree: ast.Module, path: str) -> list[str]:
    missing = []
    for fn, method in _public_functions(tree):
        a = fn.args
        params = [*a.posonlyargs, *a.args, *a.kwonlyargs, *filter(None, (a.vararg, a.kwarg))]
        static = any(isinstance(d, ast.Name) and d.id == "staticmethod" for d in fn.decorator_list)
        if method and not static and params and params[0].arg in ("self", "cls"):
            params = params[1:]
        missing += [
            f"{path}:{fn.lineno} {fn.name}({p.arg})" for p in params if p.annotation is None
        ]
    return missing


def test_every_public_parameter_has_a_type_hint():
    missing = []
    for m, tree in TREES.items():
        missing += _unannotated(tree, str(MODULES[m].relative_to(ROOT)))
    assert not missing, "public parameters without a type hint:\n" + "\n".join(missing)


def test_the_dead_code_and_hint_scans_can_fail():
    lib = ast.parse(
        "def used(x: int) -> int: ...\n"
        "def unused(x: int) -> int: ...\n"
        "def _private(x): ...\n"
        "class Arm:\n"
        "    def step(self, dq, *, dt: float = 0.0): ...\n"
    )
    user = ast.parse("from lib import used\nprint(used(1), Arm().step(0))")
    assert _dead({"lib.py": lib}, [user]) == ["lib.py:unused (line 2)"]
    assert _unannotated(lib, "lib.py") == ["lib.py:5 step(dq)"]
