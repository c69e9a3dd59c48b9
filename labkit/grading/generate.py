"""Student notebooks from the worked solutions: ``solutions/exNN_*.ipynb`` -> ``exercises/``.

Rules (nbgrader / otter-grader style):

* In code cells, the lines between ``# BEGIN SOLUTION`` and ``# END SOLUTION``
  become one ``raise NotImplementedError(...)`` at the marker's indentation.
* In markdown cells, text between ``<!-- BEGIN SOLUTION -->`` and
  ``<!-- END SOLUTION -->`` (worked answers) is removed.
* Cells tagged ``solution-only`` are left out.
* Check cells (tagged ``labkit-check``, or calling ``labkit.grading``) are
  kept as they are and tagged ``labkit-check``; the grader ignores them and
  re-applies the checks from labkit.
* The generated notebook is run once in a kernel (fast mode) and every cell
  that raises there (the stubs, and what depends on them) is tagged
  ``raises-exception``, so the unmodified exercise passes under nbmake while
  its other cells are still tested.
* Outputs are stripped; a header cell says how to work the exercise.

Exercises are generated, never edited by hand::

    python -m labkit.grading generate          # rewrite exercises/
    python -m labkit.grading generate --check  # exit 1 when exercises/ is stale
"""

from __future__ import annotations

import copy
import json
import re
from pathlib import Path

import nbformat

from labkit.grading.kernel import cell_error, execute
from labkit.grading.registry import GradingError, exercise_id_from_path, get_check

SOLUTION_ONLY_TAG = "solution-only"
CHECK_TAG = "labkit-check"
RAISES_TAG = "raises-exception"
HEADER_ID = "labkit-exercise-header"
COMMAND = "python -m labkit.grading generate"

_CODE_BEGIN = re.compile(r"^(?P<indent>[ \t]*)#+\s*BEGIN SOLUTION\b.*$")
_CODE_END = re.compile(r"^[ \t]*#+\s*END SOLUTION\b.*$")
_MD_BEGIN = re.compile(r"<!--\s*BEGIN SOLUTION\s*-->")
_MD_END = re.compile(r"<!--\s*END SOLUTION\s*-->")
_MD_BLOCK = re.compile(
    r"[ \t]*<!--\s*BEGIN SOLUTION\s*-->.*?<!--\s*END SOLUTION\s*-->[ \t]*\n?", re.S
)
_CHECK_CALL = re.compile(r"""\bcheck\(\s*["']([^"']+)["']""")

HEADER = """\
> **Exercise notebook.** Replace every `raise NotImplementedError(...)` with your code and run
> the notebook from the top. Each check cell (`check("{ex}.<part>", ...)`) prints your points or
> says what is wrong; the grader (`labkit grade`) re-runs the same checks from labkit on your
> executed notebook, so editing a check cell changes nothing. *(Generated from `{source}` by
> `{command}`; instructors regenerate it, never edit it by hand.)*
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


def is_check_cell(cell: nbformat.NotebookNode) -> bool:
    """A code cell that calls the hidden checks (tagged, or importing ``labkit.grading``)."""
    return cell.cell_type == "code" and (CHECK_TAG in tags(cell) or "labkit.grading" in cell.source)


def _stub_code(source: str, exercise: str, where: str) -> tuple[str, int]:
    """Replace solution blocks in code; return the new source and the number of blocks."""
    out: list[str] = []
    inside = False
    blocks = 0
    for line in source.split("\n"):
        begin = _CODE_BEGIN.match(line)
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
    new, blocks = _MD_BLOCK.subn("", source)
    if n_begin != n_end or blocks != n_begin:
        raise GradingError(f"{where}: unbalanced <!-- BEGIN/END SOLUTION --> markers")
    new = re.sub(r"\n{3,}", "\n\n", new).strip("\n")
    return new, blocks


def student_notebook(
    solution: nbformat.NotebookNode, exercise: str, source: str = "the solution"
) -> nbformat.NotebookNode:
    """The student version of a solution notebook (no execution, no ``raises-exception`` tags).

    Parameters
    ----------
    solution
        The master notebook with solution markers.
    exercise
        Its exercise id, ``exNN``.
    source
        How to name the master in the header and in errors.

    Raises
    ------
    GradingError
        For unbalanced markers, a notebook without any solution block, or a
        check cell naming an unknown check.
    """
    nb = copy.deepcopy(solution)
    cells = []
    blocks = 0
    for i, cell in enumerate(nb.cells):
        where = f"{source}, cell {i}"
        if cell.get("id") == HEADER_ID:
            continue  # generating from an exercise again keeps one header
        cell_tags = [t for t in tags(cell) if t != RAISES_TAG or cell.cell_type != "code"]
        if SOLUTION_ONLY_TAG in cell_tags:
            continue
        if cell.cell_type == "code":
            for name in _CHECK_CALL.findall(cell.source):
                get_check(name)  # an unknown check is the author's error: say so now
            if is_check_cell(cell):
                cell_tags.append(CHECK_TAG)
            else:
                cell.source, n = _stub_code(cell.source, exercise, where)
                blocks += n
            cell.outputs = []
            cell.execution_count = None
        elif cell.cell_type == "markdown":
            cell.source, n = _strip_markdown(cell.source, where)
            blocks += n
        set_tags(cell, cell_tags)
        cells.append(cell)
    regenerating = "generated_from" in solution.metadata.get("labkit", {})
    if blocks == 0 and not regenerating:
        raise GradingError(f"{source} has no '# BEGIN SOLUTION' block: nothing for a student to do")
    header = nbformat.v4.new_markdown_cell(
        HEADER.format(source=source, command=COMMAND, ex=exercise)
    )
    header["id"] = HEADER_ID
    nb.cells = [header, *cells]
    meta = nb.metadata.setdefault("labkit", {})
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
    for cell in run.cells:
        if cell.cell_type == "code":
            set_tags(cell, [t for t in tags(cell) if t != RAISES_TAG])
    run, fatal = execute(run, cwd, timeout, fast=True)
    if fatal:
        raise GradingError(f"running the generated exercise failed: {fatal}")
    for cell, ran in zip(nb.cells, run.cells, strict=True):
        if cell.cell_type != "code":
            continue
        err = cell_error(ran)
        if err and err[0] in ("CellTimeoutError", "KeyboardInterrupt"):
            raise GradingError(f"a cell of the generated exercise timed out: {cell.source[:60]!r}")
        if err:
            set_tags(cell, [*tags(cell), RAISES_TAG])
    return nb


def _text(nb: nbformat.NotebookNode) -> str:
    nbformat.validate(nb)
    text = nbformat.writes(nb)
    return text if text.endswith("\n") else text + "\n"


def read_notebook(path: Path) -> nbformat.NotebookNode:
    """Read a notebook, raising :class:`GradingError` for anything that is not one."""
    path = Path(path)
    if not path.is_file():
        raise GradingError(f"{path}: no such notebook")
    if path.suffix != ".ipynb":
        raise GradingError(f"{path}: not a notebook (want a .ipynb file)")
    try:
        nb = nbformat.read(path, as_version=4)
        nbformat.validate(nb)
    except (json.JSONDecodeError, nbformat.reader.NotJSONError):
        raise GradingError(f"{path}: corrupt notebook, not valid JSON") from None
    except UnicodeDecodeError:
        raise GradingError(f"{path}: corrupt notebook, not UTF-8 text") from None
    except Exception as exc:  # nbformat's validation and reader errors
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise GradingError(f"{path}: not a valid Jupyter notebook ({first})") from None
    return nb


def exercise_text(solution_path: Path, exercise_dir: Path, timeout: float = 300.0) -> str:
    """The generated exercise notebook of one solution, as the text to write."""
    solution_path = Path(solution_path)
    ex = exercise_id_from_path(solution_path)
    source = f"{solution_path.parent.name}/{solution_path.name}"
    nb = student_notebook(read_notebook(solution_path), ex, source)
    exercise_dir.mkdir(parents=True, exist_ok=True)
    return _text(tag_raising_cells(nb, exercise_dir.resolve(), timeout))


def generate(
    solutions_dir: str | Path = "solutions",
    exercises_dir: str | Path = "exercises",
    *,
    check: bool = False,
    timeout: float = 300.0,
) -> list[Path]:
    """Generate ``exercises_dir/exNN_*.ipynb`` from every ``solutions_dir/exNN_*.ipynb``.

    Parameters
    ----------
    solutions_dir, exercises_dir
        The master notebooks and where their student versions go.
    check
        Write nothing; return what is out of date (changed, missing, or a
        generated exercise whose solution is gone).
    timeout
        Per-cell seconds for the run that tags the raising cells.

    Returns
    -------
    list of Path
        The exercise notebooks written, removed or (``check=True``) out of date.

    Raises
    ------
    GradingError
        When ``solutions_dir`` holds no exercise notebook or one is malformed.
    """
    sol, exd = Path(solutions_dir), Path(exercises_dir)
    masters = sorted(p for p in sol.glob("ex[0-9][0-9]_*.ipynb") if p.is_file())
    if not masters:
        raise GradingError(f"{sol}: no solution notebooks (exNN_*.ipynb) to generate from")
    changed: list[Path] = []
    for master in masters:
        target = exd / master.name
        text = exercise_text(master, exd, timeout)
        old = target.read_text(encoding="utf-8") if target.is_file() else None
        if old != text:
            changed.append(target)
            if not check:
                target.write_text(text, encoding="utf-8")
    names = {m.name for m in masters}
    for stale in sorted(exd.glob("*.ipynb")) if exd.is_dir() else []:
        if stale.name in names:
            continue
        try:
            generated = "labkit" in json.loads(stale.read_text(encoding="utf-8"))["metadata"]
        except (ValueError, KeyError, TypeError):
            generated = False
        if generated:
            changed.append(stale)
            if not check:
                stale.unlink()
    return changed
