"""The static edition (labkit.book): built from executed notebooks, read in chromium.

In the README's test command (``--labkit-book=out/book``) nbmake's one run of
every course notebook is captured, and this test, ordered after the notebooks
(marker ``after_notebooks``), builds the book from those outputs: no notebook
is executed a second time. Run alone, it captures two small notebooks of its
own through the same pytest plugin. Either way, chromium opens two pages and
sees their executed outputs and a recorded 3-D playback render.
"""

from __future__ import annotations

import contextlib
import functools
import http.server
import subprocess
import sys
import threading
from pathlib import Path

import pytest
from jupyterlab_driver import REPO, kernel_env, wait_for
from test_browser import _canvas_std

from labkit import book

pytest.importorskip("jupyter_book", reason='Jupyter Book is missing (pip install -e ".[test]")')
nbformat = pytest.importorskip("nbformat")

pytestmark = [pytest.mark.after_notebooks, pytest.mark.timeout(420)]


def _own_notebooks(folder: Path) -> None:
    """Two short sections with a figure and a live lab each, and an index."""
    v4 = nbformat.v4
    setup = "from labkit.course import setup; setup()"
    index = v4.new_notebook(
        cells=[v4.new_markdown_cell("# Index\n\nTwo sections."), v4.new_code_cell(setup)]
    )
    nbformat.write(index, folder / "00_index.ipynb")
    for name, lab in (("S2_98_first", "joint-pd"), ("S2_99_second", "diffik")):
        nb = v4.new_notebook(
            cells=[
                v4.new_code_cell(setup),
                v4.new_markdown_cell(f"# Section {name}\n\nA figure, then the {lab} lab."),
                v4.new_code_cell(
                    "import matplotlib.pyplot as plt\nplt.plot([0, 1, 4, 9])\nplt.title('squares')"
                    "\nplt.show()"
                ),
                v4.new_code_cell(
                    f"from labkit import labs\nlab = labs.open({lab!r})\ndisplay(lab.show())"
                ),
                v4.new_code_cell("import time\ntime.sleep(1.0)\nlab.stop()\nprint('lab stopped')"),
            ]
        )
        nb.metadata["kernelspec"] = {"name": "python3", "language": "python", "display_name": "py"}
        nbformat.write(nb, folder / f"{name}.ipynb")


def _captured_by_this_run(config) -> Path | None:
    out = config.getoption("labkit_book")
    if not out:
        return None
    out = Path(out).resolve()
    captured = book.pages(out / "src") if (out / "src").is_dir() else []
    playbacks = list((out / "playback").glob("*.html")) if (out / "playback").is_dir() else []
    return out if len(captured) >= 3 and len(playbacks) >= 2 else None


@pytest.fixture(scope="module")
def captured(request, tmp_path_factory) -> Path:
    out = _captured_by_this_run(request.config)
    if out is not None:
        return out
    tmp = tmp_path_factory.mktemp("book")
    (tmp / "notebooks").mkdir()
    _own_notebooks(tmp / "notebooks")
    out = tmp / "out"
    cmd = [sys.executable, "-m", "pytest", "notebooks", "-q", "-p", "no:cacheprovider"]
    cmd += ["--nbmake", "-p", "labkit.book", f"--labkit-book={out}", "--rootdir", str(tmp)]
    run = subprocess.run(cmd, cwd=tmp, env=kernel_env(LABKIT_FAST="1"), capture_output=True)
    assert run.returncode == 0, run.stdout.decode()[-3000:]
    return out


@pytest.fixture(scope="module")
def site(captured):
    index = book.build(captured, quiet=True)
    root = index.parent
    handler = functools.partial(http.server.SimpleHTTPRequestHandler, directory=str(root))
    handler.log_message = lambda *a, **k: None  # type: ignore[method-assign]
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    yield root, f"http://127.0.0.1:{server.server_address[1]}"
    server.shutdown()


def test_book_pages_show_outputs_and_play_their_labs(site, browser):  # noqa: F811
    root, url = site
    assert (root / "index.html").is_file()
    with_playback = sorted(
        p for p in root.rglob("*.html") if "labkit-playback" in p.read_text(encoding="utf-8")
    )
    assert len(with_playback) >= 2, [p.name for p in root.rglob("*.html")]
    for path in with_playback:  # every frame points at a recording that was written
        text = path.read_text(encoding="utf-8")
        assert book.PLACEHOLDER not in text
    for path in with_playback[:2]:
        page = browser.new_page(viewport={"width": 420, "height": 860})  # a phone
        try:
            page.goto(f"{url}/{path.relative_to(root).as_posix()}")
            # Executed outputs and figures, as nbmake left them.
            assert page.get_by_text("FAST mode").count() >= 1
            assert page.locator("img").count() >= 1
            holder = page.locator(".labkit-playback iframe").first
            holder.scroll_into_view_if_needed()
            frame = page.frame_locator(".labkit-playback iframe").first
            frame.locator("canvas[data-engine]").first.wait_for(timeout=180_000)
            wait_for(
                lambda f=frame, p=page: _canvas_std(f, p) > 10.0,
                120,
                "a playback that renders",
                0.5,
            )
        except BaseException:
            with contextlib.suppress(Exception):
                page.screenshot(path=str(root.parent / f"{path.stem}.png"), timeout=20_000)
            print("screenshot:", root.parent / f"{path.stem}.png")
            raise
        finally:
            page.close()


def test_build_without_a_capture_says_what_to_run(tmp_path):
    with pytest.raises(book.LabkitError, match="--labkit-book"):
        book.build(tmp_path)
    assert not (tmp_path / "html").exists()


def test_repo_notebooks_are_the_book_pages():
    # The page order: the index first, then the sections S2.1 ... in order.
    names = [p.name for p in book.pages(REPO)]
    assert names[0] == "00_index.ipynb" and names[1].startswith("S2_01")
    assert names == [names[0], *sorted(names[1:])]
