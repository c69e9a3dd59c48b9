"""The static edition (labkit.book): built from executed notebooks, read in chromium.

In the README's test command (``--labkit-book=out/book``) nbmake's one run of
every course notebook is captured, and this test, ordered after the notebooks
(marker ``after_notebooks``), builds the book from those outputs: no notebook
is executed a second time. Run alone, it captures two small notebooks of its
own through the same pytest plugin. Either way, chromium opens two pages and
sees their executed outputs and a recorded 3-D playback render.
"""

from __future__ import annotations

import base64
import contextlib
import functools
import html.parser
import http.server
import re
import subprocess
import sys
import threading
from pathlib import Path
from urllib.parse import unquote, urlsplit

import pytest
from jupyterlab_driver import REPO, kernel_env, wait_for
from test_browser import _canvas_std

from labkit import book, i18n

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
    # Figures that do not depend on fast mode are kept.
    assert list((root / "_images").glob("*.png")), "no figure in the whole site"
    # Two English lessons (an exercise such as ex15 plays a lab too, but prints nothing
    # that fast mode shortens).
    lessons = [p for p in with_playback if p.relative_to(root).parts[:1] == ("notebooks",)]
    assert len(lessons) >= 2, [p.relative_to(root).as_posix() for p in with_playback]
    for path in lessons[:2]:
        page = browser.new_page(viewport={"width": 420, "height": 860})  # a phone
        try:
            page.goto(f"{url}/{path.relative_to(root).as_posix()}")
            # Executed outputs as nbmake left them; what a fast-mode capture printed
            # because of fast mode (the banner first) left out with a note.
            banner = page.locator(".cell_output").filter(has_text="FAST mode (LABKIT_FAST=1)")
            assert banner.count() == 0
            assert page.get_by_text("output of a shortened test run left out").count() >= 1
            assert (
                page.locator(".cell_output").count()
                > page.get_by_text("output of a shortened test run left out").count()
            )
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


# ------------------------------------------------------------------ links and playbacks


class _Links(html.parser.HTMLParser):
    """Every ``href`` and ``src`` of a page."""

    def __init__(self) -> None:
        super().__init__()
        self.found: list[str] = []

    def handle_starttag(self, tag, attrs):
        for key, value in attrs:
            if key in ("href", "src") and value:
                self.found.append(value)


def _dead_links(root: Path) -> list[str]:
    dead = []
    for page in sorted(root.rglob("*.html")):
        if "_playback" in page.parts or "_static" in page.parts:
            continue  # viser's own bundle and Sphinx's theme: not course pages
        parser = _Links()
        parser.feed(page.read_text(encoding="utf-8"))
        for link in parser.found:
            parts = urlsplit(link)
            if parts.scheme or link.startswith(("#", "//", "data:", "mailto:", "javascript:")):
                continue
            target = (page.parent / unquote(parts.path)).resolve()
            if parts.path and not (target.is_file() or (target / "index.html").is_file()):
                dead.append(f"{page.relative_to(root)} -> {link}")
    return dead


def test_the_site_has_no_dead_link_and_no_warning(site, captured):
    root, _ = site
    assert (captured / "warnings.txt").read_text(encoding="utf-8") == ""
    dead = _dead_links(root)
    assert not dead, f"{len(dead)} dead links, e.g. {dead[:10]}"
    # What the course map links is built: the exercises, the solutions, the Chinese edition
    # (the twin of every captured course notebook; the test's own notebooks have none).
    src = captured / "src"
    for folder in ("notebooks", "exercises", "solutions"):
        for nb in sorted((src / folder).glob("*.ipynb")) if (src / folder).is_dir() else []:
            assert (root / folder / f"{nb.stem}.html").is_file(), nb
            if (
                _is_the_repos(nb, REPO / folder / nb.name)
                and (REPO / folder / "zh" / nb.name).is_file()
            ):
                assert (root / folder / "zh" / f"{nb.stem}.html").is_file(), nb


def _is_the_repos(captured: Path, repo: Path) -> bool:
    """True when a captured notebook is the repository's (the same code cells)."""
    if not repo.is_file():
        return False

    def code(path: Path) -> list[str]:
        nb = nbformat.read(path, as_version=4)
        return [c.source for c in nb.cells if c.cell_type == "code"]

    return code(captured) == code(repo)


def test_the_dead_link_check_finds_a_dead_link(tmp_path):
    (tmp_path / "a.html").write_text('<a href="b.html">b</a><a href="c.html#x">c</a>')
    (tmp_path / "b.html").write_text("<p>b</p>")
    assert _dead_links(tmp_path) == ["a.html -> c.html#x"]


def playback_seconds(page: Path) -> float:
    """The length of a recorded playback, read as viser's player reads it."""
    import msgspec
    import zstandard

    text = page.read_text(encoding="utf-8")
    data = base64.b64decode(re.search(r'__VISER_EMBED_DATA__="([^"]*)"', text).group(1))
    size = int.from_bytes(data[:8], "little")
    inner = zstandard.ZstdDecompressor().decompressobj().decompress(data[8:])
    assert len(inner) == size
    n = int.from_bytes(inner[:8], "little")
    return float(msgspec.msgpack.decode(inner[8 : 8 + n])["durationSeconds"])


def test_every_playback_lasts_as_long_as_the_recording(captured):
    recordings = sorted((captured / "playback").glob("*.html"))
    assert recordings
    lengths = {p.name: round(playback_seconds(p), 2) for p in recordings}
    short = {name: s for name, s in lengths.items() if s < book.PLAYBACK_SECONDS}
    assert not short, f"playbacks shorter than {book.PLAYBACK_SECONDS} s: {short}"


# ------------------------------------------------------------------ pages (no build)


def _nb(*sources: str, fast: bool = True):
    v4 = nbformat.v4
    nb = v4.new_notebook(cells=[v4.new_code_cell(s) for s in sources])
    for i, cell in enumerate(nb.cells):
        cell.outputs = [v4.new_output("stream", name="stdout", text=f"out {i}")]
    nb.metadata["labkit"] = {book.CAPTURED_FAST: fast}
    return nb


def test_fast_mode_outputs_and_what_depends_on_them_are_hidden():
    nb = _nb(
        "from labkit.fast import pick\nimport numpy as np",
        "n = pick(200, 20)\nprint(n)",
        "xs = np.arange(n)",
        "print(xs.sum())",
        "print('unrelated', np.pi)",
    )
    assert book.fast_cells(nb) == [1, 2, 3]
    assert book.hide_fast_outputs(nb) == 3
    texts = [c.outputs[0]["text"] for c in nb.cells]
    assert texts[0] == "out 0" and texts[4] == "out 4"
    assert texts[1] == texts[2] == texts[3] == book.HIDDEN_NOTE
    assert book.hidden_note("zh") == i18n.catalogue("zh")[book.HIDDEN_NOTE]
    full = _nb("n = pick(200, 20)\nprint(n)", fast=False)
    assert book.hide_fast_outputs(full) == 0 and full.cells[0].outputs[0]["text"] == "out 0"


def test_a_chinese_twin_takes_the_english_outputs_cell_by_cell(tmp_path):
    v4 = nbformat.v4
    english = _nb("print(1)", "print(2)")
    english.cells.insert(0, v4.new_markdown_cell("# One"))
    caption = "recorded 3-D playback of the lab (4 s); run the notebook for the live viewer"
    english.cells[1].outputs.append(
        v4.new_output("display_data", data={"text/html": f"<div>{caption}</div>"})
    )
    (tmp_path / "book" / "notebooks").mkdir(parents=True)
    nbformat.write(english, tmp_path / "book" / "notebooks" / "S2_01_x.ipynb")
    twin = nbformat.reads(nbformat.writes(english), as_version=4)
    twin.cells[0].source = "# 一"
    for cell in twin.cells[1:]:
        cell.outputs = []
    twin.cells[2].source = "print(3)"  # out of step: keeps no output
    shipped = tmp_path / "ship" / "notebooks"
    (shipped / "zh").mkdir(parents=True)
    nbformat.write(twin, shipped / "zh" / "S2_01_x.ipynb")
    written = book.add_twins(tmp_path / "book", {"notebooks": shipped})
    assert written == [tmp_path / "book" / "notebooks" / "zh" / "S2_01_x.ipynb"]
    page = nbformat.read(written[0], as_version=4)
    assert page.cells[0].source == "# 一"
    assert page.cells[1].outputs[0]["text"] == "out 0"
    # labkit's own caption speaks Chinese; the catalogue is the reference
    chinese = i18n.t(caption.replace("(4 s)", "({seconds:g} s)"), lang="zh", seconds=4)
    assert page.cells[1].outputs[1]["data"]["text/html"] == f"<div>{chinese}</div>" != chinese
    assert page.cells[2].outputs == []
    assert page.metadata["labkit"][book.CAPTURED_FAST] is True
    # A notebook that only shares the name (no cell in common) is not the twin.
    nbformat.write(_nb("print(1)"), tmp_path / "book" / "notebooks" / "S2_01_x.ipynb")
    (tmp_path / "book" / "notebooks" / "zh" / "S2_01_x.ipynb").unlink()
    assert book.add_twins(tmp_path / "book", {"notebooks": shipped}) == []
