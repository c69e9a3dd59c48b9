"""The static edition: the course as a website, with outputs, figures and 3-D playbacks.

For a reader without a kernel (a phone, a library computer): every section
with its executed outputs and figures, and each live lab replaced by a
recorded 3-D playback (viser's scene recording, played in the page). The
site is built by Jupyter Book (Sphinx, MyST) from notebooks that were already
executed, so building it never runs a notebook again.

Two steps:

1. **Capture.** Run the notebooks under pytest with ``--labkit-book=DIR``
   (this module is a pytest plugin, loaded by the project's ``addopts``).
   Each notebook nbmake executes is saved, outputs and all, to
   ``DIR/src/<its path>``, and its kernel (only nbmake's) gets
   ``LABKIT_BOOK_DIR``: a lab's
   ``show()`` then records :data:`PLAYBACK_SECONDS` of the 3-D view into
   ``DIR/playback/`` and shows a frame pointing at it. The README's test
   command does this, so CI's one nbmake run also feeds the book.
2. **Build.** ``labkit book DIR`` writes the book's table of contents and
   configuration and runs ``jupyter-book build`` with execution off; the
   site is ``DIR/html/index.html`` (the one path printed; Jupyter Book's own
   log is ``DIR/build.log``, its warnings ``DIR/warnings.txt``).
   ``labkit book DIR --capture`` runs step 1 first, in full mode, on the
   course, the exercises and the solutions.

The book has every part the course map links: the sections, the exercises
(executed as handed out, so their checks fail), the worked solutions and the
Chinese edition. The Chinese twins are never executed (their code is the
English code): each page takes the English outputs cell by cell. A capture in
fast mode (the test run) prints shortened results; their outputs, and those
of the cells that use them, are replaced by a note (:func:`fast_cells`).
Each playback lasts :data:`PLAYBACK_SECONDS`, even when the notebook stops
its lab sooner (the viewer completes the recording first).
"""

from __future__ import annotations

import copy
import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

from labkit.errors import LabkitError
from labkit.i18n import t
from labkit.viewer.playback import BOOK_ENV, PLACEHOLDER, PLAYBACK_SECONDS  # noqa: F401

#: Book title.
TITLE = "S02 MuJoCo interactive control"

# --------------------------------------------------------------- pytest plugin


def pytest_addoption(parser: Any) -> None:
    """``--labkit-book=DIR``: keep nbmake's executed notebooks for the static edition."""
    parser.getgroup("labkit").addoption(
        "--labkit-book",
        default=None,
        metavar="DIR",
        help="save each executed notebook and its labs' 3-D playbacks under DIR "
        "for `labkit book DIR`",
    )


def pytest_configure(config: Any) -> None:
    """Point the kernels at the playback folder and wrap nbmake's run to save its notebooks."""
    config.addinivalue_line(
        "markers", "after_notebooks: run after every notebook (uses their executed outputs)"
    )
    out = config.getoption("labkit_book", default=None)
    if not out:
        return
    root = Path(out).resolve()
    try:
        from nbmake import nb_run
    except ImportError as exc:
        raise LabkitError("--labkit-book needs nbmake (pip install -e '.[test]')") from exc
    execute = nb_run.NotebookRun.execute
    if getattr(execute, "_labkit_book", False):
        return
    rootdir = Path(str(config.rootpath))

    def execute_and_keep(self: Any) -> Any:
        # Only nbmake's kernels record for the book: other tests' servers and
        # kernels (started outside this call) show live viewers as usual.
        saved = os.environ.get(BOOK_ENV)
        os.environ[BOOK_ENV] = str(root / "playback")
        try:
            result = execute(self)
        finally:
            if saved is None:
                os.environ.pop(BOOK_ENV, None)
            else:
                os.environ[BOOK_ENV] = saved
        path = Path(self.filename).resolve()
        try:
            rel = path.relative_to(rootdir)
        except ValueError:
            rel = Path(path.name)
        from labkit.fast import fast_mode

        # The book hides what a fast-mode run printed (see hide_fast_outputs).
        result.nb.metadata.setdefault("labkit", {})[CAPTURED_FAST] = fast_mode()
        save_executed(result.nb, root / "src" / rel)
        return result

    execute_and_keep._labkit_book = True  # type: ignore[attr-defined]
    nb_run.NotebookRun.execute = execute_and_keep


def pytest_collection_modifyitems(config: Any, items: list) -> None:
    """Run the tests marked ``after_notebooks`` last, once the notebooks have run."""
    items.sort(key=lambda item: item.get_closest_marker("after_notebooks") is not None)


def save_executed(nb: Any, dest: Path) -> None:
    """Write an executed notebook (``nbformat`` node) for the book."""
    import nbformat

    dest.parent.mkdir(parents=True, exist_ok=True)
    nbformat.write(nb, dest)


# --------------------------------------------------------------- the build

_COURSE_ORDER = re.compile(r"^(00_|S\d+_)")
_EXERCISE = re.compile(r"^ex\d\d_")
#: The folders of the book, in reading order: (folder, file pattern, part caption).
PARTS: tuple[tuple[str, re.Pattern[str], str], ...] = (
    ("notebooks", _COURSE_ORDER, "Course"),
    ("exercises", _EXERCISE, "Exercises"),
    ("solutions", _EXERCISE, "Worked solutions"),
    ("notebooks/zh", _COURSE_ORDER, "课程（中文版）"),
    ("exercises/zh", _EXERCISE, "练习"),
    ("solutions/zh", _EXERCISE, "参考解答"),
)
#: ``metadata.labkit`` key the capture sets: was the notebook run in fast mode?
CAPTURED_FAST = "captured_fast"
#: What stands in for an output the book leaves out (English; see :func:`hidden_note`).
HIDDEN_NOTE = (
    "(output of a shortened test run left out; run the notebook, or build the book "
    "with `labkit book DIR --capture`, for the full-length result)"
)


def hidden_note(lang: str) -> str:
    """:data:`HIDDEN_NOTE` in language ``lang``."""
    return t(
        "(output of a shortened test run left out; run the notebook, or build the book "
        "with `labkit book DIR --capture`, for the full-length result)",
        lang=lang,
    )


def _playback_caption(lang: str) -> str:
    return t(
        "recorded 3-D playback of the lab ({seconds:g} s); run the notebook for the live viewer",
        lang=lang,
        seconds=PLAYBACK_SECONDS,
    )


_FAST_BANNER = "FAST mode (LABKIT_FAST=1)"


def pages(src: Path) -> list[Path]:
    """The captured course notebooks under ``src``, in reading order (index first)."""
    found = sorted(p for p in (src / "notebooks").glob("*.ipynb") if _COURSE_ORDER.match(p.name))
    return sorted(found, key=lambda p: (not p.name.startswith("00_"), p.name))


def book_parts(book: Path) -> list[tuple[str, list[Path]]]:
    """The parts of the book (:data:`PARTS`) and their pages in order; empty parts left out."""
    parts = []
    for folder, pattern, caption in PARTS:
        found = sorted(p for p in (book / folder).glob("*.ipynb") if pattern.match(p.name))
        found.sort(key=lambda p: (not p.name.startswith("00_"), p.name))
        if found:
            parts.append((caption, found))
    return parts


def add_twins(book: Path, shipped: dict[str, Path]) -> list[Path]:
    """Write each captured notebook's Chinese twin into ``book``, with the English outputs.

    The twins are never executed: their code is the English code
    (``labkit i18n check``), so each code cell takes the outputs of the
    English cell with the same id and the same code; a cell whose code
    differs keeps none.

    Parameters
    ----------
    book
        The book's source folder (``notebooks/``, ``exercises/``, ``solutions/``).
    shipped
        Where the course folders ship (:func:`labkit.course.shipped_course`).

    Returns
    -------
    list of Path
        The twins written.
    """
    import nbformat

    written = []
    for name, folder in shipped.items():
        for english_path in sorted((book / name).glob("*.ipynb")):
            twin_path = folder / "zh" / english_path.name
            if not twin_path.is_file():
                continue
            english = nbformat.read(english_path, as_version=4)
            twin = nbformat.read(twin_path, as_version=4)
            by_id = {c.get("id"): c for c in english.cells if c.cell_type == "code"}
            if not set(by_id) & {c.get("id") for c in twin.cells if c.cell_type == "code"}:
                continue  # another notebook of the same name, not this one's twin
            for cell in twin.cells:
                source = by_id.get(cell.get("id"))
                if cell.cell_type == "code" and source is not None:
                    if source.source == cell.source:
                        cell.outputs = [_in_chinese(o) for o in source.outputs]
                        cell.execution_count = source.execution_count
            for key in ("kernelspec", "language_info"):  # the code's lexer (IPython's `!`)
                if key in english.metadata:
                    twin.metadata[key] = english.metadata[key]
            twin.metadata.setdefault("labkit", {})[CAPTURED_FAST] = english.metadata.get(
                "labkit", {}
            ).get(CAPTURED_FAST, _printed_fast_banner(english))
            dest = book / name / "zh" / english_path.name
            save_executed(twin, dest)
            written.append(dest)
    return written


def _in_chinese(output: Any) -> Any:
    """An English output for a Chinese page: labkit's playback caption translated."""
    html = output.get("data", {}).get("text/html")
    english = _playback_caption("en")
    if isinstance(html, str) and english in html:
        output = copy.deepcopy(output)
        output["data"]["text/html"] = html.replace(english, _playback_caption("zh"))
    return output


def _printed_fast_banner(nb: Any) -> bool:
    return any(
        _FAST_BANNER in str(out.get("text", ""))
        for cell in nb.cells
        if cell.cell_type == "code"
        for out in cell.get("outputs", [])
    )


def _names(source: str) -> tuple[set[str], set[str]]:
    """The names a cell assigns (or defines) and the names it reads."""
    import ast

    try:
        tree = ast.parse(source)
    except SyntaxError:  # IPython magics
        return set(), set()
    stored, loaded = set(), set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Name):
            (loaded if isinstance(node.ctx, ast.Load) else stored).add(node.id)
        elif isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
            stored.add(node.name)
    return stored, loaded


_FAST_CALL = re.compile(r"\b(pick|fast_mode)\(")


def fast_cells(nb: Any) -> list[int]:
    """Indices of the code cells whose output depends on fast mode.

    A cell that calls :func:`labkit.fast.pick` or :func:`labkit.fast.fast_mode`,
    prints the fast-mode banner, or reads a name such a cell assigned (and so
    on down the notebook).
    """
    tainted: set[str] = set()
    found = []
    for i, cell in enumerate(nb.cells):
        if cell.cell_type != "code":
            continue
        stored, loaded = _names(cell.source)
        banner = any(_FAST_BANNER in str(o.get("text", "")) for o in cell.get("outputs", []))
        if _FAST_CALL.search(cell.source) or banner or loaded & tainted:
            found.append(i)
            tainted |= stored
    return found


def hide_fast_outputs(nb: Any, lang: str = "en") -> int:
    """Replace the outputs of a fast-mode capture's :func:`fast_cells` by :func:`hidden_note`.

    A notebook captured in full mode is left as it is. Returns the number of
    cells whose outputs were replaced.
    """
    import nbformat

    if not nb.metadata.get("labkit", {}).get(CAPTURED_FAST, _printed_fast_banner(nb)):
        return 0
    hidden = 0
    for i in fast_cells(nb):
        cell = nb.cells[i]
        if cell.get("outputs"):
            note = hidden_note(lang)
            cell.outputs = [nbformat.v4.new_output("stream", name="stdout", text=note)]
            hidden += 1
    return hidden


def _prepare(book: Path) -> None:
    """Hide fast-mode outputs in every page of ``book`` (rewritten in place)."""
    import nbformat

    for path in sorted(book.rglob("*.ipynb")):
        nb = nbformat.read(path, as_version=4)
        if hide_fast_outputs(nb, "zh" if "zh" in path.relative_to(book).parts else "en"):
            nbformat.write(nb, path)


def _link_playbacks(src: Path, book_root: Path) -> None:
    """Point each captured playback frame at the copy under ``_playback/``."""
    for path in src.rglob("*.ipynb"):
        text = path.read_text(encoding="utf-8")
        if PLACEHOLDER not in text:
            continue
        depth = len(path.relative_to(book_root).parts) - 1
        text = text.replace(PLACEHOLDER, "../" * depth + "_playback/")
        path.write_text(text, encoding="utf-8")


def write_book_config(book: Path, parts: list[tuple[str, list[Path]]], extra: Path) -> None:
    """Write Jupyter Book's ``_config.yml`` and ``_toc.yml`` (JSON is valid YAML).

    ``parts`` are :func:`book_parts`: the first page of the first part is the
    book's root (the course map).
    """

    def rel(p: Path) -> str:
        return p.relative_to(book).with_suffix("").as_posix()

    (caption, first), *rest = parts
    toc_parts = [(caption, first[1:]), *rest]
    toc_parts = [
        {"caption": c, "chapters": [{"file": rel(p)} for p in ps]} for c, ps in toc_parts if ps
    ]
    toc = {"format": "jb-book", "root": rel(first[0]), "parts": toc_parts}
    config = {
        "title": TITLE,
        "author": "labkit",
        "only_build_toc_files": True,
        "execute": {"execute_notebooks": "off"},  # outputs come from the capture
        "sphinx": {"config": {"html_extra_path": [str(extra)], "html_show_copyright": False}},
    }
    (book / "_toc.yml").write_text(json.dumps(toc, indent=1), encoding="utf-8")
    (book / "_config.yml").write_text(json.dumps(config, indent=1), encoding="utf-8")


def build(out: str | os.PathLike[str], *, capture: bool = False, quiet: bool = False) -> Path:
    """Build the static edition from the notebooks captured under ``out``.

    The book has the course, the exercises and the worked solutions, in
    English and Chinese (:func:`add_twins`), each live lab as its recorded
    playback; outputs of a fast-mode capture that depend on fast mode are
    left out (:func:`hide_fast_outputs`). Jupyter Book's log goes to
    ``out/build.log`` and its warnings, one a line, to ``out/warnings.txt``.

    Parameters
    ----------
    out
        The ``--labkit-book`` folder.
    capture
        Execute the course notebooks first, in full mode (under pytest,
        saving them into ``out``); otherwise the captured ones are used.
    quiet
        Print nothing (otherwise: the number of warnings, if any).

    Returns
    -------
    Path
        The site's ``index.html``.

    Raises
    ------
    LabkitError
        When nothing was captured, or Jupyter Book is missing or fails.
    """
    from labkit.course import shipped_course

    out = Path(out).resolve()
    if capture:
        _capture(out)
    src = out / "src"
    found = pages(src) if src.is_dir() else []
    if not found:
        raise LabkitError(
            f"no executed course notebooks under {src}; run `python -m pytest notebooks "
            f"--labkit-book={out}` first, or `labkit book {out} --capture`"
        )
    if not _module("jupyter_book"):
        raise LabkitError("Jupyter Book is missing: pip install -e '.[book]'")
    book = out / "book"
    if book.exists():
        shutil.rmtree(book)
    shutil.copytree(src, book)  # the captured notebooks stay as nbmake left them
    add_twins(book, shipped_course())
    _prepare(book)
    extra = out / "extra"
    if extra.exists():
        shutil.rmtree(extra)
    playback = out / "playback"
    (extra / "_playback").mkdir(parents=True)
    for page in sorted(playback.glob("*.html")) if playback.is_dir() else []:
        shutil.copy2(page, extra / "_playback" / page.name)
    _link_playbacks(book, book)
    write_book_config(book, book_parts(book), extra)
    # Jupyter Book's command, run by this interpreter (the package has no __main__).
    cmd = [sys.executable, "-c", "from jupyter_book.cli.main import main; main()"]
    cmd += ["build", str(book), "--path-output", str(out), "--all"]
    # Its own log (and the path it prints, which is not where the site ends up) goes
    # to build.log: labkit prints the one path.
    run = subprocess.run(cmd, capture_output=True, text=True)
    log = (run.stdout or "") + (run.stderr or "")
    (out / "build.log").write_text(log, encoding="utf-8")
    warnings = [line for line in log.splitlines() if "WARNING" in line or "ERROR:" in line]
    (out / "warnings.txt").write_text("".join(w + "\n" for w in warnings), encoding="utf-8")
    if run.returncode != 0:
        raise LabkitError(f"jupyter-book build failed (exit {run.returncode}):\n{log[-5000:]}")
    html = out / "_build" / "html"
    if (out / "html").exists():
        shutil.rmtree(out / "html")
    shutil.move(str(html), out / "html")
    if warnings and not quiet:
        print(f"labkit book: {len(warnings)} warning(s), listed in {out / 'warnings.txt'}")
    return out / "html" / "index.html"


def _module(name: str) -> bool:
    import importlib.util

    return importlib.util.find_spec(name) is not None


def _capture(out: Path) -> None:
    from labkit.course import shipped_course

    shipped = shipped_course()
    root = shipped["notebooks"].parent
    folders = [str(folder) for folder in shipped.values() if folder.is_dir()]
    cmd = [sys.executable, "-m", "pytest", *folders, f"--labkit-book={out}", "-q"]
    cmd += ["-p", "no:cacheprovider", "--nbmake", "-p", "labkit.book"]
    env = dict(os.environ, LABKIT_FAST="0")  # the full-length runs: nothing to hide
    if subprocess.run(cmd, cwd=root, env=env).returncode != 0:
        raise LabkitError("some course notebooks failed; the book was not built")


def book_main(args: Any) -> int:
    """``labkit book DIR [--capture]``: build the static edition; print where it is."""
    index = build(args.dir, capture=args.capture)
    print(f"labkit book: open {index}")
    return 0
