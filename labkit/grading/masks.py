"""What a graded kernel may not import: the labkit code that implements the exercise's answer.

Each exercise declares, in :data:`ANSWERS`, the labkit definitions a student
is asked to write (ex05: the Riccati backward pass, the iLQG planner and the
cart-pole's Jacobians; ex10: the rate divider and the metrics; ...). In that
exercise's graded kernels the sandbox binds, read-only, a *masked copy* over
each such module's file: the module still imports (the rest of labkit that
the exercise legitimately uses keeps working), but every masked definition
raises :class:`MaskedError` naming the mask when it is used. The kernel
cannot undo a bind (it has no capabilities and runs as its own user), and
the module's cached bytecode is covered too (an empty file over each
``__pycache__`` entry), so neither an import hook nor a sourceless load
brings the answer back.

A mask spec is ``"package.module"`` (the whole module: importing it raises)
or ``"package.module:name"`` / ``"package.module:Class.method"`` (that
definition's body raises; its signature, decorators and class stay).

The grader also reads each submission's code statically (:func:`noted_imports`)
and notes any import of a masked module or of grading internals: a note for
the instructor, never points.
"""

from __future__ import annotations

import ast
import importlib.util
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

from labkit.grading.registry import GradingError

#: labkit's damped least squares (the checked and unchecked forms) and the diffik controller.
DLS = (
    "labkit.controllers.dls:damped_pinv",
    "labkit.controllers.dls:damped_pinv_right",
    "labkit.controllers.dls:damped_pinv_left",
    "labkit.controllers.dls:_damped_pinv",
    "labkit.controllers.dls:_damped_pinv_right",
    "labkit.controllers.dls:_damped_pinv_left",
    "labkit.controllers.dls:dls_velocity",
    "labkit.controllers.dls:damped_least_squares",
    "labkit.controllers.diffik:diffik",
)

#: The labkit definitions each exercise asks the student to write, masked in its kernels.
#: An empty tuple says that labkit holds nothing the exercise's answers could call.
ANSWERS: dict[str, tuple[str, ...]] = {
    # ex01 compares labkit's own planners (legitimately); roughness and flicker are not in labkit
    "ex01": (),
    # the singular values, the damped least-squares step and the tracking loop
    "ex02": (*DLS, "labkit.controllers.diffik:DiffIKResult.sigma_min"),
    # the two IK loops: mink with limits, and plain damped least squares
    "ex03": ("labkit.controllers.qp_ik:QPIK.solve", *DLS),
    # a reading of the backward pass: the handout itself imports it to read, and its own
    # replay cell runs labkit's iLQG (whose mu rule the student writes) to compare with
    "ex04": (),
    # the Jacobians, the Riccati backward pass and the whole planner
    "ex05": (
        "labkit.mpc.analytic:CartPoleAnalytic.derivatives",
        "labkit.mpc.planners.backward_pass:backward_pass",
        "labkit.mpc.planners.ilqg:ILQG",
    ),
    # the LM loop (the sweep's probe hands the kernel labkit's LM step: that one stays)
    "ex06": (
        "labkit.controllers.iterative_ik:solve_ik",
        "labkit.controllers.iterative_ik:iterate",
        "labkit.controllers.iterative_ik:lm_update",
    ),
    # the elbow repulsion and its nullspace projection (labkit's opspace itself is the tool)
    "ex07": (
        "labkit.controllers.opspace:repulsion_torque",
        "labkit.controllers.dls:nullspace_projector",
        "labkit.controllers.dls:_nullspace_projector",
    ),
    # mink with the tightened limit, and the unconstrained loop
    "ex08": ("labkit.controllers.qp_ik:QPIK.solve", *DLS),
    # the anchored pacing rule (the simulated clock is the exercise's tool)
    "ex09": ("labkit.sim.pacing:Pacer",),
    # the rate divider and the three metrics
    "ex10": (
        "labkit.sim.rate:Rate.__init__",
        "labkit.log.metrics:rms_error",
        "labkit.log.metrics:hf_energy",
    ),
    # the two push metrics
    "ex11": (
        "labkit.log.metrics:recovery_time",
        "labkit.log.quadruped_metrics:overshoot",
    ),
    # the two replays
    "ex12": (
        "labkit.log.replay:control_replay",
        "labkit.log.replay:StateReplay",
    ),
    # nothing: the probe hands the kernel labkit's fallen and push_recovery (to judge each
    # function on its own rule), and push_recovery needs every other quadruped metric and
    # labkit.log.recovery_time (log_push_recovery, masked before, is no longer in labkit)
    "ex13": (),
    # nothing: the testbed is assembled on labkit's session, viewer and log (the shell the
    # exercise names); what is graded is the assembly, through the acceptance suite
    "ex14": (),
    # nothing: the fault lab's evidence tools are the exercise's tools; the probe refuses
    # lab.check, faults.mystery and FaultLab while the student's diagnose runs
    "ex15": (),
}

#: Grading internals a submission has no business importing (the self-check is public);
#: the instructor's part (hidden checks, references, rubrics) is never in a kernel's sight.
GRADING_INTERNALS = "labkit.grading"
PUBLIC_GRADING = frozenset({"self_check"})
INSTRUCTOR = "labkit_instructor"


class MaskedError(ImportError):
    """Raised by a masked definition (defined again inside each mask file)."""


@dataclass(frozen=True)
class Mask:
    """One module's mask: its file, and which definitions are masked (empty: all of it)."""

    module: str
    file: Path
    names: tuple[str, ...]


def answer_masks(exercise: str) -> list[Mask]:
    """The masks of ``exercise``, one per module, from :data:`ANSWERS`.

    Raises
    ------
    GradingError
        For an exercise :data:`ANSWERS` does not list, or a spec naming a
        module that cannot be found or a definition it does not have.
    """
    if exercise not in ANSWERS:
        raise GradingError(
            f"labkit.grading.masks.ANSWERS lists no masks for {exercise}: declare what it asks "
            f"the student to write (an empty tuple if labkit holds none of it)"
        )
    by_module: dict[str, list[str]] = {}
    for spec in ANSWERS[exercise]:
        module, _, name = spec.partition(":")
        by_module.setdefault(module, [])
        if name:
            by_module[module].append(name)
        elif by_module[module]:
            raise GradingError(f"{exercise}: {module} is masked whole and by name")
    masks = []
    for module, names in by_module.items():
        spec = importlib.util.find_spec(module)
        if spec is None or not spec.origin or not spec.origin.endswith(".py"):
            raise GradingError(f"{exercise}: mask {module}: no such labkit module file")
        masks.append(Mask(module, Path(spec.origin), tuple(names)))
    return masks


def _raise(what: str, exercise: str) -> list[ast.stmt]:
    text = f"{what} is masked in graded {exercise} kernels: the exercise asks you to write it"
    return ast.parse(f"raise _LabkitMaskedError({text!r})").body


_PRELUDE = "class _LabkitMaskedError(ImportError):\n    pass\n"


def mask_source(mask: Mask, exercise: str) -> str:
    """The masked copy of ``mask.file``: each masked definition's body raises.

    A whole-module mask is a module that raises on import.

    Raises
    ------
    GradingError
        When a masked name is not a function, method or class of the module.
    """
    if not mask.names:
        return _PRELUDE + "\n".join(ast.unparse(s) for s in _raise(mask.module, exercise)) + "\n"
    tree = ast.parse(mask.file.read_text(encoding="utf-8"))
    found = set()
    for name in mask.names:
        owner, _, method = name.partition(".")
        node = _definition(tree.body, owner)
        if node is not None and method:
            node = _definition(node.body, method) if isinstance(node, ast.ClassDef) else None
        if node is None:
            raise GradingError(f"{exercise}: mask {mask.module}:{name}: no such definition")
        what = f"{mask.module}.{name}"
        if isinstance(node, ast.ClassDef):
            init = ast.parse("def __init__(self, *args, **kwargs): pass").body[0]
            init.body = _raise(what, exercise)
            new = ast.parse("def __new__(cls, *args, **kwargs): pass").body[0]
            new.body = _raise(what, exercise)
            doc = ast.get_docstring(node)
            node.body = ([ast.Expr(ast.Constant(doc))] if doc else []) + [new, init]
        else:
            node.body = _raise(what, exercise)
        found.add(name)
    future = [s for s in tree.body if isinstance(s, ast.ImportFrom) and s.module == "__future__"]
    rest = [s for s in tree.body if s not in future]
    body = [*future, *ast.parse(_PRELUDE).body, *rest]
    return ast.unparse(ast.Module(body=body, type_ignores=[])) + "\n"


def _definition(body: Sequence[ast.stmt], name: str) -> ast.AST | None:
    for node in body:
        if (
            isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef)
            and node.name == name
        ):
            return node
    return None


def write_masks(exercise: str, folder: Path) -> list[tuple[Path, Path]]:
    """Write the masked copies of ``exercise``'s modules into ``folder``; the binds to make.

    Returns
    -------
    list of (source, target)
        Bind ``source`` read-only over ``target``: each masked copy over its
        module's file, and an empty file over each of its cached bytecode files.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    empty = folder / "empty"
    empty.write_bytes(b"")
    empty.chmod(0o644)
    binds: list[tuple[Path, Path]] = []
    for i, mask in enumerate(answer_masks(exercise)):
        copy = folder / f"{i}-{mask.file.name}"
        copy.write_text(mask_source(mask, exercise), encoding="utf-8")
        copy.chmod(0o644)
        binds.append((copy, mask.file.resolve()))
        cache = mask.file.parent / "__pycache__"
        if cache.is_dir():
            stem = mask.file.stem + "."
            for pyc in sorted(cache.iterdir()):
                if pyc.name.startswith(stem) and pyc.suffix == ".pyc":
                    binds.append((empty, pyc.resolve()))
    return binds


def masked_names(exercise: str) -> list[str]:
    """The dotted names an import of which reaches a mask of ``exercise``.

    A whole-module mask is its module; a name mask its module's name, unless
    it masks a method (the class itself is the exercise's tool then).
    """
    out = set()
    for spec in ANSWERS.get(exercise, ()):
        module, _, name = spec.partition(":")
        if not name:
            out.add(module)
        elif "." not in name:
            out.add(f"{module}.{name}")
    return sorted(out)


def noted_imports(sources: Iterable[str], exercise: str) -> list[str]:
    """Notes on imports of masked definitions or grading internals in a submission's code.

    Reads the code statically (``ast``; IPython magics and cells that do not
    parse are skipped): ``import``/``from`` statements (a masked name
    imported from a package that re-exports it counts), and string literals
    passed to ``importlib.import_module`` or ``__import__``.
    """
    masked = masked_names(exercise)
    names: list[str] = []
    for src in sources:
        try:
            tree = ast.parse(_without_magics(src))
        except SyntaxError:
            continue
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                names += [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                names += [f"{node.module}.{a.name}" for a in node.names]
            elif isinstance(node, ast.Call) and _is_dynamic_import(node.func):
                if node.args and isinstance(node.args[0], ast.Constant):
                    if isinstance(node.args[0].value, str):
                        names.append(node.args[0].value)
    notes: list[str] = []
    for name in dict.fromkeys(names):
        if any(_reaches(name, m) for m in masked):
            notes.append(f"imports {name}, which implements this exercise's answer (masked)")
        elif name.startswith(GRADING_INTERNALS + ".") and not _public_grading(name):
            notes.append(f"imports {name}: grading internals, not part of the exercise")
        elif name == INSTRUCTOR or name.startswith(INSTRUCTOR + "."):
            notes.append(f"imports {name}: the instructor's hidden checks")
    return notes


def _reaches(name: str, masked: str) -> bool:
    """Whether importing ``name`` gets ``masked`` (itself, inside it, or re-exported)."""
    if name == masked or name.startswith(masked + "."):
        return True
    package, _, leaf = name.rpartition(".")
    home, _, masked_leaf = masked.rpartition(".")
    return leaf == masked_leaf and bool(package) and home.startswith(package + ".")


def _public_grading(name: str) -> bool:
    rest = name[len(GRADING_INTERNALS) + 1 :]
    return rest in PUBLIC_GRADING


def _is_dynamic_import(func: ast.expr) -> bool:
    if isinstance(func, ast.Name):
        return func.id in ("__import__", "import_module")
    return isinstance(func, ast.Attribute) and func.attr == "import_module"


def _without_magics(src: str) -> str:
    """Code with IPython's ``%``/``!`` lines blanked (they are not Python)."""
    return "\n".join(
        "" if line.lstrip().startswith(("%", "!")) else line for line in src.splitlines()
    )
