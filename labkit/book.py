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
   site is ``DIR/html/index.html``. ``labkit book DIR --capture`` runs step 1
   first (``python -m pytest notebooks --labkit-book=DIR``).
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

from labkit.errors import LabkitError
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


def pages(src: Path) -> list[Path]:
    """The captured course notebooks under ``src``, in reading order (index first)."""
    found = sorted(p for p in (src / "notebooks").glob("*.ipynb") if _COURSE_ORDER.match(p.name))
    return sorted(found, key=lambda p: (not p.name.startswith("00_"), p.name))


def _link_playbacks(src: Path, book_root: Path) -> None:
    """Point each captured playback frame at the copy under ``_playback/``."""
    for path in src.rglob("*.ipynb"):
        text = path.read_text(encoding="utf-8")
        if PLACEHOLDER not in text:
            continue
        depth = len(path.relative_to(book_root).parts) - 1
        text = text.replace(PLACEHOLDER, "../" * depth + "_playback/")
        path.write_text(text, encoding="utf-8")


def write_book_config(book: Path, pages_in_order: list[Path], extra: Path) -> None:
    """Write Jupyter Book's ``_config.yml`` and ``_toc.yml`` (JSON is valid YAML)."""
    rel = [p.relative_to(book).with_suffix("").as_posix() for p in pages_in_order]
    toc = {"format": "jb-book", "root": rel[0], "chapters": [{"file": r} for r in rel[1:]]}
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

    Parameters
    ----------
    out
        The ``--labkit-book`` folder.
    capture
        Execute the course notebooks first (under pytest, saving them into
        ``out``); otherwise the captured ones are used as they are.
    quiet
        Keep Jupyter Book's log off the terminal.

    Returns
    -------
    Path
        The site's ``index.html``.

    Raises
    ------
    LabkitError
        When nothing was captured, or Jupyter Book is missing or fails.
    """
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
    extra = out / "extra"
    if extra.exists():
        shutil.rmtree(extra)
    playback = out / "playback"
    (extra / "_playback").mkdir(parents=True)
    for page in sorted(playback.glob("*.html")) if playback.is_dir() else []:
        shutil.copy2(page, extra / "_playback" / page.name)
    _link_playbacks(book, book)
    write_book_config(book, pages(book), extra)
    # Jupyter Book's command, run by this interpreter (the package has no __main__).
    cmd = [sys.executable, "-c", "from jupyter_book.cli.main import main; main()"]
    cmd += ["build", str(book), "--path-output", str(out)]
    run = subprocess.run(cmd, capture_output=quiet, text=True)
    if run.returncode != 0:
        tail = (run.stdout or "")[-3000:] + (run.stderr or "")[-3000:]
        raise LabkitError(f"jupyter-book build failed (exit {run.returncode}):\n{tail}")
    html = out / "_build" / "html"
    if (out / "html").exists():
        shutil.rmtree(out / "html")
    shutil.move(str(html), out / "html")
    return out / "html" / "index.html"


def _module(name: str) -> bool:
    import importlib.util

    return importlib.util.find_spec(name) is not None


def _capture(out: Path) -> None:
    from labkit.course import source_notebooks_dir

    notebooks = source_notebooks_dir()
    cmd = [sys.executable, "-m", "pytest", str(notebooks), f"--labkit-book={out}", "-q"]
    cmd += ["-p", "no:cacheprovider", "--nbmake", "-p", "labkit.book"]
    if subprocess.run(cmd, cwd=notebooks.parent).returncode != 0:
        raise LabkitError("some course notebooks failed; the book was not built")


def book_main(args: Any) -> int:
    """``labkit book DIR [--capture]``: build the static edition; print where it is."""
    index = build(args.dir, capture=args.capture)
    print(f"labkit book: open {index}")
    return 0
