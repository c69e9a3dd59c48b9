"""Student notebooks from the worked solutions: ``solutions/exNN_*.ipynb`` -> ``exercises/``.

Authoring markers in a solution notebook:

* In code cells, the lines between ``# BEGIN SOLUTION`` and ``# END SOLUTION``
  become one ``raise NotImplementedError(...)`` at the marker's indentation.
* In markdown cells, text between ``<!-- BEGIN SOLUTION -->`` and
  ``<!-- END SOLUTION -->`` (worked answers) is removed.
* Cells tagged ``solution-only`` are left out.
* Self-check cells are tagged ``labkit-check``; they are copied as they are,
  with their cell id, and marked ``metadata.labkit.role = "check"``.
* Written-answer cells are markdown cells tagged ``labkit-answer:qN``; in the
  exercise they get the id ``exNN-answer-qN`` and ``metadata.labkit.answer``.

The generated notebook is run once in a kernel (fast mode) and every cell that
raises there (the stubs, and what depends on them) is tagged
``raises-exception``, so the unmodified exercise passes under nbmake.

The Chinese edition: where ``solutions/zh/exNN_*.ipynb`` (the twin of a
solution, :mod:`labkit.i18n.twins`) exists, generation also writes
``exercises/zh/exNN_*.ipynb`` from it, with the header in Chinese. Its code
cells, ids and order are the English exercise's (so are its
``raises-exception`` tags, taken from the English run: the code is the same),
so the grader's hidden checks, which find the check and answer cells by id,
grade either edition the same way.

Every generated file carries a checksum of its own content and name
(``metadata.labkit.checksum``). :func:`generate` overwrites or deletes only
files whose checksum still matches, so a student's edited copy, a renamed
attempt or a hand-edited exercise is left alone (``force=True`` overrides)::

    python -m labkit.grading generate          # rewrite exercises/ and exercises/zh/
    python -m labkit.grading generate --check  # exit 1 when either is stale
"""

from __future__ import annotations

import copy
import hashlib
import json
import re
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import nbformat

from labkit.grading.kernel import cell_error, execute
from labkit.grading.registry import (
    INSTALL_INSTRUCTOR,
    GradingError,
    exercise_id_from_path,
    get_check,
    get_exercise,
)
from labkit.i18n import t
from labkit.i18n.twins import KEY as I18N_KEY

#: The Chinese edition's folder inside ``solutions/`` and ``exercises/``.
ZH = "zh"

SOLUTION_ONLY_TAG = "solution-only"
CHECK_TAG = "labkit-check"
ANSWER_TAG = "labkit-answer:"
RAISES_TAG = "raises-exception"
HEADER_ID = "labkit-exercise-header"
COMMAND = "python -m labkit.grading generate"
ANSWER_PLACEHOLDER = "*Your answer:*"

CODE_BEGIN = re.compile(r"^(?P<indent>[ \t]*)#+\s*BEGIN SOLUTION\b.*$")
_CODE_END = re.compile(r"^[ \t]*#+\s*END SOLUTION\b.*$")
_MD_BEGIN = re.compile(r"<!--\s*BEGIN SOLUTION\s*-->")
_MD_END = re.compile(r"<!--\s*END SOLUTION\s*-->")
MD_BLOCK = re.compile(
    r"[ \t]*<!--\s*BEGIN SOLUTION\s*-->.*?<!--\s*END SOLUTION\s*-->[ \t]*\n?", re.S
)
_SELF_CHECK_CALL = re.compile(r"""\bself_check\(([^)]*)\)""")
_QUOTED = re.compile(r"""["']([^"']+)["']""")

HEADER = """\
> **Exercise notebook.** Replace every `raise NotImplementedError(...)` with your code and run
> the notebook from the top. The self-check cells (`self_check("{ex}.<part>")`) test your
> functions on public inputs and say what is wrong; the grade comes from the same checks on
> hidden inputs, judged by the grader (`labkit grade`) outside your notebook, so editing a
> check cell changes nothing. Write the answers to the questions in the *Your answer* cells.
> *(Generated from `{source}` by `{command}`; instructors regenerate it, never edit it by hand.)*
"""


def tags(cell: nbformat.NotebookNode) -> list[str]:
    """A cell's tags (a new list)."""
    return list(cell.get("metadata", {}).get("tags", []))


def set_tags(cell: nbformat.NotebookNode, new: list[str]) -> None:
    """Set a cell's tags (sorted, unique); drop the key when empty."""
    meta = cell.setdefault("metadata", {})
    if new:
        meta["tags"] = sorted(set(new))
    else:
        meta.pop("tags", None)


def role(cell: nbformat.NotebookNode) -> str | None:
    """``"check"`` or ``"answer"`` for the cells generation marked, else ``None``."""
    meta = cell.get("metadata", {}).get("labkit", {})
    if meta.get("role") in ("check", "answer"):
        return meta["role"]
    return None


def _stub_code(source: str, exercise: str, where: str) -> tuple[str, int]:
    """Replace solution blocks in code; return the new source and the number of blocks."""
    out: list[str] = []
    inside = False
    blocks = 0
    for line in source.split("\n"):
        begin = CODE_BEGIN.match(line)
        if begin:
            if inside:
                raise GradingError(f"{where}: '# BEGIN SOLUTION' inside another solution block")
            inside = True
            blocks += 1
            out.append(
                f'{begin.group("indent")}raise NotImplementedError("{exercise}: write this part")'
            )
            continue
        if _CODE_END.match(line):
            if not inside:
                raise GradingError(f"{where}: '# END SOLUTION' without '# BEGIN SOLUTION'")
            inside = False
            continue
        if not inside:
            out.append(line)
    if inside:
        raise GradingError(f"{where}: '# BEGIN SOLUTION' without '# END SOLUTION'")
    return "\n".join(out), blocks


def _strip_markdown(source: str, where: str) -> tuple[str, int]:
    """Remove solution blocks from markdown; return the new source and the number of blocks."""
    n_begin, n_end = len(_MD_BEGIN.findall(source)), len(_MD_END.findall(source))
    new, blocks = MD_BLOCK.subn("", source)
    if n_begin != n_end or blocks != n_begin:
        raise GradingError(f"{where}: unbalanced <!-- BEGIN/END SOLUTION --> markers")
    new = re.sub(r"\n{3,}", "\n\n", new).strip("\n")
    return new, blocks


def _validate_check_cell(cell: nbformat.NotebookNode, exercise: str, where: str) -> None:
    names = [n for call in _SELF_CHECK_CALL.findall(cell.source) for n in _QUOTED.findall(call)]
    if not names:
        raise GradingError(
            f"{where}: a '{CHECK_TAG}' cell should call self_check(\"{exercise}...\")"
        )
    for name in names:
        if name != exercise:
            get_check(name)  # an unknown check is the author's error: say so now


def _answer_cell(cell: nbformat.NotebookNode, exercise: str, part: str, where: str) -> None:
    ex = get_exercise(exercise)
    name = f"{exercise}.{part}"
    if name not in ex.questions:
        known = ", ".join(ex.questions) or "none"
        raise GradingError(f"{where}: {name} is not a written question of {exercise} ({known})")
    if cell.cell_type != "markdown":
        raise GradingError(f"{where}: the answer cell of {name} should be a markdown cell")
    cell["id"] = f"{exercise}-answer-{part}"
    cell.metadata["labkit"] = {"role": "answer", "answer": name}


def student_notebook(
    solution: nbformat.NotebookNode,
    exercise: str,
    source: str = "the solution",
    lang: str = "en",
) -> nbformat.NotebookNode:
    """The student version of a solution notebook (no execution, no checksum yet).

    ``lang`` is the language of the generated text (the header, an empty
    answer cell's placeholder); the solution's own text is kept as it is.

    Raises
    ------
    GradingError
        For unbalanced markers, a notebook without any solution block, a
        check cell calling no or an unknown check, an answer cell for an
        unregistered question, or a question without an answer cell.
    UnknownNameError
        For an exercise labkit has no checks for.
    """
    ex = get_exercise(exercise)
    nb = copy.deepcopy(solution)
    cells = []
    blocks = 0
    answered: set[str] = set()
    for i, cell in enumerate(nb.cells):
        where = f"{source}, cell {i}"
        if cell.get("id") == HEADER_ID:
            continue  # generating from an exercise again keeps one header
        cell_tags = [t for t in tags(cell) if t != RAISES_TAG]
        if SOLUTION_ONLY_TAG in cell_tags:
            continue
        answer = [t[len(ANSWER_TAG) :] for t in cell_tags if t.startswith(ANSWER_TAG)]
        cell.get("metadata", {}).pop("labkit", None)
        cell.get("metadata", {}).pop(I18N_KEY, None)  # a twin's translation checksums
        if cell.cell_type == "code":
            if CHECK_TAG in cell_tags:
                _validate_check_cell(cell, exercise, where)
                cell.metadata["labkit"] = {"role": "check"}
            else:
                cell.source, n = _stub_code(cell.source, exercise, where)
                blocks += n
            cell.outputs = []
            cell.execution_count = None
        elif cell.cell_type == "markdown":
            cell.source, n = _strip_markdown(cell.source, where)
            blocks += n
        if answer:
            _answer_cell(cell, exercise, answer[0], where)
            answered.add(f"{exercise}.{answer[0]}")
            cell.source = cell.source or t(ANSWER_PLACEHOLDER, lang=lang)
        set_tags(cell, cell_tags)
        cells.append(cell)
    missing = sorted(set(ex.questions) - answered)
    if missing:
        raise GradingError(
            f"{source}: no answer cell (markdown, tagged '{ANSWER_TAG}qN') for {', '.join(missing)}"
        )
    regenerating = "generated_from" in solution.metadata.get("labkit", {})
    if blocks == 0 and not regenerating:
        raise GradingError(f"{source} has no '# BEGIN SOLUTION' block: nothing for a student to do")
    header = nbformat.v4.new_markdown_cell(
        t(HEADER, lang=lang, source=source, command=COMMAND, ex=exercise)
    )
    header["id"] = HEADER_ID
    nb.cells = [header, *cells]
    if lang != "en":
        twin = nb.metadata.get(I18N_KEY, {}).get("twin_of")
        nb.metadata[I18N_KEY] = {"lang": lang, **({"twin_of": twin} if twin else {})}
    meta = nb.metadata.setdefault("labkit", {})
    meta.pop("checksum", None)
    meta.update({"exercise": exercise, "generated_from": source, "generated_by": COMMAND})
    return nb


def tag_raising_cells(
    nb: nbformat.NotebookNode, cwd: Path, timeout: float = 300.0
) -> nbformat.NotebookNode:
    """Tag ``raises-exception`` on the code cells that raise when ``nb`` runs (fast mode).

    Raises
    ------
    GradingError
        When the kernel dies or a cell times out (generation must be reproducible).
    """
    run = copy.deepcopy(nb)
    result = execute(run, cwd, timeout, fast=True)
    if result.fatal:
        raise GradingError(f"running the generated exercise failed: {result.fatal}")
    for cell, ran in zip(nb.cells, result.nb.cells, strict=True):
        if cell.cell_type != "code":
            continue
        err = cell_error(ran)
        if err and err[0] in ("CellTimeoutError", "KeyboardInterrupt"):
            raise GradingError(f"a cell of the generated exercise timed out: {cell.source[:60]!r}")
        if err:
            set_tags(cell, [*tags(cell), RAISES_TAG])
    return nb


def checksum(nb: nbformat.NotebookNode, name: str) -> str:
    """The checksum of a generated notebook called ``name`` (its own checksum left out)."""
    bare = copy.deepcopy(nb)
    bare.metadata.get("labkit", {}).pop("checksum", None)
    text = nbformat.writes(bare)
    return hashlib.sha256(f"{name}\n{text}".encode()).hexdigest()


def with_checksum(nb: nbformat.NotebookNode, name: str) -> str:
    """The text of ``nb`` to write as ``name``, with its checksum."""
    nb = copy.deepcopy(nb)
    nb.metadata.setdefault("labkit", {})["checksum"] = checksum(nb, name)
    nbformat.validate(nb)
    text = nbformat.writes(nb)
    return text if text.endswith("\n") else text + "\n"


def untouched(path: Path) -> bool:
    """True when ``path`` is a notebook generation wrote, unchanged and under its own name."""
    try:
        nb = nbformat.reads(path.read_text(encoding="utf-8"), as_version=4)
    except Exception:  # not a notebook at all: certainly not ours to touch
        return False
    recorded = nb.metadata.get("labkit", {}).get("checksum")
    return isinstance(recorded, str) and recorded == checksum(nb, path.name)


def read_notebook(path: Path) -> nbformat.NotebookNode:
    """Read a notebook, raising :class:`GradingError` for anything that is not one."""
    path = Path(path)
    if not path.is_file():
        raise GradingError(f"{path}: no such notebook")
    if path.suffix != ".ipynb":
        raise GradingError(f"{path}: not a notebook (want a .ipynb file)")
    return parse_notebook(path.read_bytes(), str(path))


def parse_notebook(data: bytes, where: str) -> nbformat.NotebookNode:
    """Parse notebook bytes; :class:`GradingError` (``corrupt``/``not a valid``) otherwise."""
    try:
        nb = nbformat.reads(data.decode("utf-8"), as_version=4)
        nbformat.validate(nb)
    except UnicodeDecodeError:
        raise GradingError(f"{where}: corrupt notebook, not UTF-8 text") from None
    except (json.JSONDecodeError, nbformat.reader.NotJSONError):
        raise GradingError(f"{where}: corrupt notebook, not valid JSON") from None
    except Exception as exc:  # nbformat's validation and reader errors
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise GradingError(
            f"{where}: corrupt notebook, not a valid Jupyter notebook ({first})"
        ) from None
    return nb


def exercise_notebook(solution_path: Path, cwd: Path, timeout: float = 300.0):
    """The generated exercise of one solution (executed once to tag its raising cells)."""
    solution_path = Path(solution_path)
    ex = exercise_id_from_path(solution_path)
    source = f"{solution_path.parent.name}/{solution_path.name}"
    nb = student_notebook(read_notebook(solution_path), ex, source)
    return tag_raising_cells(nb, cwd, timeout)


def _layout(nb: nbformat.NotebookNode) -> list[tuple]:
    """What two editions of a notebook share: each cell's type, id and tags, and its code."""
    return [
        (c.cell_type, c.get("id"), tags(c), c.source if c.cell_type != "markdown" else None)
        for c in nb.cells
    ]


def translated_exercise(
    twin_path: Path, solution: nbformat.NotebookNode, exercise_nb: nbformat.NotebookNode
) -> nbformat.NotebookNode:
    """The Chinese exercise from ``solutions/zh/X`` (no kernel: the English run's tags).

    Parameters
    ----------
    twin_path
        The Chinese solution, ``solutions/zh/exNN_*.ipynb``.
    solution
        The English solution it is the twin of.
    exercise_nb
        The English exercise generated from ``solution`` (tagged by its run).

    Raises
    ------
    GradingError
        When the twin's cells, ids, tags or code differ from the English solution
        (run ``labkit i18n sync``), or its exercise's code would differ from the
        English exercise's.
    """
    twin_path = Path(twin_path)
    english = twin_path.parent.parent / twin_path.name
    zh_solution = read_notebook(twin_path)
    if _layout(zh_solution) != _layout(solution):
        raise GradingError(
            f"{twin_path}: its cells, ids, tags or code differ from {english}; run "
            f"`python -m labkit i18n sync {english}` (the editions must share their code)"
        )
    source = f"{english.parent.name}/{ZH}/{twin_path.name}"
    nb = student_notebook(zh_solution, exercise_id_from_path(twin_path), source, lang=ZH)
    raising = {c["id"] for c in exercise_nb.cells if RAISES_TAG in tags(c)}
    for cell in nb.cells:
        if cell["id"] in raising:
            set_tags(cell, [*tags(cell), RAISES_TAG])
    if _layout(nb)[1:] != _layout(exercise_nb)[1:]:  # (the header is the one translated cell)
        raise GradingError(f"{twin_path}: its exercise differs from the English one in code")
    return nb


@dataclass
class Generated:
    """What :func:`generate` did (or, with ``check``, would do).

    Attributes
    ----------
    written, removed
        Exercises (re)written, and generated exercises removed because
        their solution is gone.
    stale
        Exercises that differ from what generation gives (with ``check``).
    left_alone
        ``(path, why)`` for files generation did not touch because it did not
        write them as they are now.
    """

    written: list[Path] = field(default_factory=list)
    removed: list[Path] = field(default_factory=list)
    stale: list[Path] = field(default_factory=list)
    #: Public results written (``labkit/grading/checks/exNN.json``).
    public: list[Path] = field(default_factory=list)
    left_alone: list[tuple[Path, str]] = field(default_factory=list)


def _store_public(master: Path, out: Generated, check: bool, timeout: float) -> None:
    """Store a split exercise's public inputs and the worked solution's results on them.

    This needs the instructor's part (the hidden drawers, the worked solution).
    """
    ex = get_exercise(exercise_id_from_path(master), hidden=False)
    if not ex.split:
        return
    try:
        from labkit_instructor.expected import write_public
    except ImportError:
        raise GradingError(
            f"{ex.id}'s public results are written by the instructor's part; " + INSTALL_INSTRUCTOR
        ) from None
    changed = write_public(ex.id, master, check=check, timeout=timeout)
    if changed is not None:
        (out.stale if check else out.public).append(changed)


def generate(
    solutions_dir: str | Path = "solutions",
    exercises_dir: str | Path = "exercises",
    *,
    check: bool = False,
    force: bool = False,
    timeout: float = 300.0,
) -> Generated:
    """Generate ``exercises_dir/exNN_*.ipynb`` from every ``solutions_dir/exNN_*.ipynb``.

    Where a solution has a Chinese twin (``solutions_dir/zh/exNN_*.ipynb``),
    ``exercises_dir/zh/exNN_*.ipynb`` is generated from it too, with the code,
    ids and ``raises-exception`` tags of the English exercise (one kernel run
    serves both editions).

    Parameters
    ----------
    solutions_dir, exercises_dir
        The master notebooks and where their student versions go.
    check
        Write nothing; report what is stale (changed, missing, or a generated
        exercise whose solution is gone), in both editions.
    force
        Overwrite exercises even when edited since generation (never deletes
        files it did not generate).
    timeout
        Per-cell seconds for the run that tags the raising cells.

    Raises
    ------
    GradingError
        When ``solutions_dir`` holds no exercise notebook, one is malformed, or a
        Chinese twin's code is out of step with its English solution.
    """
    sol, exd = Path(solutions_dir), Path(exercises_dir)
    masters = sorted(p for p in sol.glob("ex[0-9][0-9]_*.ipynb") if p.is_file())
    if not masters:
        raise GradingError(f"{sol}: no solution notebooks (exNN_*.ipynb) to generate from")
    out = Generated()
    made: dict[Path, set[str]] = {exd: set(), exd / ZH: set()}  # per folder: names generated
    for master in masters:
        _store_public(master, out, check, timeout)
        twin = sol / ZH / master.name
        targets = [(exd / master.name, None)]
        if twin.is_file():
            targets.append((exd / ZH / master.name, twin))
        todo = []
        for target, source in targets:
            made[target.parent].add(target.name)
            if not check and not force and target.is_file() and not untouched(target):
                # (what generation writes always carries a valid checksum: no need to build it)
                why = "edited since generation (its checksum differs); --force overwrites it"
                out.left_alone.append((target, why))
                continue
            todo.append((target, source))
        if not todo:
            continue
        with tempfile.TemporaryDirectory(prefix="labkit-generate-") as cwd:
            english = exercise_notebook(master, Path(cwd), timeout)
        for target, source in todo:
            nb = english
            if source is not None:
                nb = translated_exercise(source, read_notebook(master), english)
            text = with_checksum(nb, target.name)
            old = target.read_text(encoding="utf-8") if target.is_file() else None
            if old == text:
                continue
            if check:
                out.stale.append(target)
            else:
                target.parent.mkdir(parents=True, exist_ok=True)
                target.write_text(text, encoding="utf-8")
                out.written.append(target)
    for folder, names in made.items():
        for other in sorted(folder.glob("*.ipynb")) if folder.is_dir() else []:
            if other.name in names:
                continue
            if untouched(other):  # generated here under this name; its solution is gone
                if check:
                    out.stale.append(other)
                else:
                    other.unlink()
                    out.removed.append(other)
            elif not check:
                out.left_alone.append(
                    (other, "not a generated exercise (a copy, renamed or edited)")
                )
    return out
