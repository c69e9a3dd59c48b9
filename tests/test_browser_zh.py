"""The Chinese edition in a real browser: its glyphs render, not as empty boxes ("tofu").

Two pages, in Debian's chromium driven by Playwright:

* JupyterLab on a temporary copy of the Chinese index, ``notebooks/zh/00_index.ipynb``
  (a stand-in twin made with ``labkit i18n`` when this checkout has no
  ``notebooks/zh/`` yet; the test then says so with a warning): its rendered
  markdown heading must show Chinese glyphs;
* ``python -m labkit lab joint-pd --lang zh``: the GUI's buttons and
  parameter labels must be Chinese, and render as glyphs.

How "no tofu" is decided (:func:`assert_renders_cjk`): the Chinese characters
of the element are drawn three times in the same page, at the element's own
font size and weight, black on white, and each drawing is screenshotted:

1. *as shown*: in the element's own computed font-family, so the browser picks
   the glyphs exactly as it does for the element (its font fallback included);
2. *reference*: in "Noto Sans CJK SC", the CJK font CI installs;
3. *tofu*: the same number of private-use characters (U+E000...), which no
   installed font draws, so the browser draws its missing-glyph boxes.

The element's text renders as glyphs when drawing 1 is close to drawing 2 and
far from drawing 3. Where no CJK font exists, drawings 1 and 3 are the same
boxes and the check fails. Pixels rather than ``document.fonts``: Chrome's
``document.fonts.check`` answers true for any local font name, installed or not.
"""

from __future__ import annotations

import io
import re
import shutil
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
from jupyterlab_driver import (
    REPO,
    free_port,
    jupyterlab_cmd,
    kernel_env,
    running,
)

from labkit.viewer.headless import CHROMIUM

if not Path(CHROMIUM).exists():
    pytest.skip(f"chromium not found at {CHROMIUM} (apt install chromium)", allow_module_level=True)
sync_api = pytest.importorskip("playwright.sync_api", reason="Playwright for Python is missing")
if shutil.which("jupyter") is None:
    pytest.skip("jupyter is not installed", allow_module_level=True)

# One chromium at a time (xdist group): two at once on 2 cores starve the renderers.
pytestmark = [pytest.mark.timeout(180), pytest.mark.xdist_group("browser")]

TOKEN = "labkit-test-token"
ZH_INDEX = REPO / "notebooks" / "zh" / "00_index.ipynb"
CJK = re.compile(r"[\u4e00-\u9fff]")

#: Draws the element's Chinese characters three ways (see the module text) in
#: row ``row`` of a white overlay; returns the characters and the three boxes.
_DRAW_JS = r"""(el, row) => {
  const cs = getComputedStyle(el);
  const han = (el.innerText.match(/[\u4e00-\u9fff]/g) || []).join("");
  const tofu = Array.from(han, (_, i) => String.fromCodePoint(0xE000 + i)).join("");
  const ways = [[cs.fontFamily, han], ['"Noto Sans CJK SC"', han], [cs.fontFamily, tofu]];
  const boxes = ways.map(([family, text], i) => {
    const s = document.createElement("span");
    s.className = "labkit-glyphs";
    s.textContent = text;
    Object.assign(s.style, {
      position: "fixed", left: (10 + 200 * i) + "px", top: (10 + 80 * row) + "px",
      zIndex: "2147483647", fontFamily: family, fontSize: cs.fontSize,
      fontWeight: cs.fontWeight, fontStyle: "normal", letterSpacing: "normal",
      lineHeight: "1.4", color: "#000", background: "#fff", padding: "4px",
      whiteSpace: "pre",
    });
    document.body.appendChild(s);
    const r = s.getBoundingClientRect();
    return [r.left, r.top, r.right, r.bottom];
  });
  return [han, boxes];
}"""


def _ink_of(image) -> np.ndarray:
    """Darkness in [0, 1] of a PIL image (black text on white)."""
    return 1.0 - np.asarray(image.convert("L"), dtype=float) / 255.0


def _crop(ink: np.ndarray) -> np.ndarray:
    """The drawing cut to its ink: fonts place the baseline differently in a line box."""
    rows, cols = np.nonzero(ink > 0.2)
    return ink[rows.min() : rows.max() + 1, cols.min() : cols.max() + 1]


def _distance(a: np.ndarray, b: np.ndarray, shift: int = 2) -> float:
    """Mean absolute difference of two drawings cut to their ink, best over small shifts."""
    a, b = _crop(a), _crop(b)
    h, w = max(a.shape[0], b.shape[0]) + 2 * shift, max(a.shape[1], b.shape[1]) + 2 * shift
    pa = np.zeros((h, w))
    pa[shift : shift + a.shape[0], shift : shift + a.shape[1]] = a
    best = np.inf
    for dy in range(2 * shift + 1):
        for dx in range(2 * shift + 1):
            pb = np.zeros((h, w))
            pb[dy : dy + b.shape[0], dx : dx + b.shape[1]] = b[: h - dy, : w - dx]
            best = min(best, float(np.abs(pa - pb).mean()))
    return best


def assert_renders_cjk(page, *elements) -> list[str]:
    """Check that each element's Chinese characters render as glyphs; return them.

    All drawings go into one overlay and one screenshot: a software-rendered
    3-D page on a busy 2-core machine takes seconds per screenshot.
    """
    from PIL import Image

    page.add_style_tag(content="canvas { visibility: hidden !important; }")  # a white backdrop
    drawn = [el.evaluate(_DRAW_JS, row, timeout=90_000) for row, el in enumerate(elements)]
    try:
        shot = Image.open(io.BytesIO(page.screenshot(timeout=90_000)))
    finally:
        page.evaluate("() => document.querySelectorAll('.labkit-glyphs').forEach(s => s.remove())")
    found = []
    for han, boxes in drawn:
        assert han, "no Chinese characters in the element"
        scale = shot.width / page.viewport_size["width"]
        shown, ref, tofu = (
            _ink_of(shot.crop(tuple(round(v * scale) for v in box))) for box in boxes
        )
        assert shown.sum() > 0 and tofu.sum() > 0, "nothing drawn"
        to_ref, to_tofu = _distance(shown, ref), _distance(shown, tofu)
        ref_to_tofu = _distance(ref, tofu)
        assert ref_to_tofu > 0.01, (
            f"the reference CJK font draws boxes too ({ref_to_tofu:.4f}): no CJK font"
        )
        assert to_ref < 0.5 * to_tofu, (
            f"{han!r} looks like tofu: distance to the CJK rendering {to_ref:.4f}, "
            f"to the missing-glyph boxes {to_tofu:.4f}"
        )
        found.append(han)
    return found


def _chinese_index(tmp_path: Path) -> Path:
    """A temporary copy of the Chinese index (in a folder named zh, as in the course)."""
    dest = tmp_path / "notebooks" / "zh" / "00_index.ipynb"
    dest.parent.mkdir(parents=True)
    if ZH_INDEX.is_file():
        shutil.copy2(ZH_INDEX, dest)
        return dest
    import nbformat

    from labkit.i18n import twins

    warnings.warn(
        f"{ZH_INDEX.relative_to(REPO)} is not in this checkout: the browser test opens a "
        "stand-in twin of the English index (one heading translated) instead",
        stacklevel=2,
    )
    english = shutil.copy2(REPO / "notebooks" / "00_index.ipynb", tmp_path / "notebooks")
    twins.sync(Path(english))
    first = next(c for c in nbformat.read(dest, as_version=4).cells if c.cell_type == "markdown")
    twins.import_text(
        dest, f"<!-- labkit-i18n cell={first.id} new -->\n# S02 MuJoCo 交互式控制：课程目录\n"
    )
    return dest


def test_a_chinese_notebook_renders_chinese_glyphs(browser, tmp_path):
    index = _chinese_index(tmp_path)
    port = free_port()
    root = index.parents[1]
    cmd = jupyterlab_cmd(root, port, TOKEN)
    with running(cmd, port, cwd=root, env=kernel_env(), log=tmp_path / "lab.log"):
        page = browser.new_page(viewport={"width": 1200, "height": 900})
        try:
            page.goto(f"http://127.0.0.1:{port}/lab/tree/zh/00_index.ipynb?token={TOKEN}")
            heading = page.locator(".jp-RenderedMarkdown :is(h1, h2)").filter(
                has_text=re.compile(r"[\u4e00-\u9fff]")
            )
            heading.first.wait_for(timeout=90_000)
            assert CJK.search(heading.first.inner_text())
            assert_renders_cjk(page, heading.first)
        finally:
            page.close()


def test_a_lab_opened_with_lang_zh_shows_chinese_labels_as_glyphs(browser, tmp_path):
    port = free_port()
    cmd = [sys.executable, "-m", "labkit", "lab", "joint-pd", "--lang", "zh", "--port", str(port)]
    with running(cmd, port, cwd=REPO, env=kernel_env(), log=tmp_path / "lab.log"):
        # A small page: the panel is docked open beside the scene.
        page = browser.new_page(viewport={"width": 760, "height": 640})
        page.set_default_timeout(90_000)
        try:
            page.goto(f"http://127.0.0.1:{port}/")
            pause = page.get_by_role("button", name="暂停", exact=True)
            pause.wait_for(timeout=60_000)
            for name in ("单步", "重置", "推动"):
                assert page.get_by_role("button", name=name, exact=True).count() == 1, name
            assert page.get_by_role("button", name="Pause", exact=True).count() == 0
            assert page.get_by_text("刚度 Kp [N·m/rad]").count() >= 1  # a parameter label
            assert page.get_by_text("关节误差 [rad]").count() >= 1  # a live plot's title
            label = page.get_by_text("目标波频率 [Hz]").first
            assert assert_renders_cjk(page, pause, label) == ["暂停", "目标波频率"]
        finally:
            page.close()
