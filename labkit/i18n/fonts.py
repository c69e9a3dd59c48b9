"""Chinese text in figures and in the viewer: find a CJK font, or say why not.

matplotlib draws text with the fonts of the machine the kernel runs on, and a
font without Chinese glyphs draws empty boxes ("tofu"). So before a figure or a
lab shows a Chinese label we look for a CJK font; with one, matplotlib is told
to use it; without one, labels stay in English and a one-line hint says which
package to install (``fonts-noto-cjk`` on Debian and Ubuntu).
"""

from __future__ import annotations

import functools
import sys

from labkit.i18n import language

#: Font families known to carry the Chinese glyphs, best first.
CJK_FAMILIES = (
    "Noto Sans CJK SC",
    "Noto Sans CJK JP",
    "Noto Serif CJK SC",
    "Source Han Sans SC",
    "Source Han Sans CN",
    "WenQuanYi Zen Hei",
    "WenQuanYi Micro Hei",
    "Microsoft YaHei",
    "SimHei",
    "PingFang SC",
    "Heiti SC",
)

HINT = (
    "labkit: no Chinese (CJK) font found, so figure and viewer labels stay in English; "
    "install one (Debian/Ubuntu: apt install fonts-noto-cjk) and restart the kernel. "
    "未找到中文字体：图表与界面标签暂用英文。"
)


@functools.cache
def cjk_font() -> str | None:
    """The family name of an installed CJK font that matplotlib can use, or ``None``."""
    from matplotlib import font_manager

    def known() -> str | None:
        installed = {f.name for f in font_manager.fontManager.ttflist}
        best = next((family for family in CJK_FAMILIES if family in installed), None)
        return best or next((name for name in sorted(installed) if "CJK" in name), None)

    found = known()
    if found is None:  # installed after matplotlib cached its font list
        for path in font_manager.findSystemFonts():
            if "cjk" in path.lower() or "wqy" in path.lower():
                font_manager.fontManager.addfont(path)
        found = known()
    return found


@functools.cache
def _hint_once() -> None:
    print(HINT, file=sys.stderr)


def label_language() -> str:
    """The language for labels drawn on this machine: :func:`language`, else English.

    Chinese only when a CJK font exists; otherwise ``"en"``, with :data:`HINT`
    printed once per process.
    """
    lang = language()
    if lang == "zh" and cjk_font() is None:
        _hint_once()
        return "en"
    return lang


def use_cjk_font() -> str | None:
    """Put the CJK font first in matplotlib's sans-serif list; return its name.

    Does nothing (and returns ``None``) for English or where no CJK font exists.
    """
    if label_language() != "zh":
        return None
    import matplotlib

    family = cjk_font()
    sans = [f for f in matplotlib.rcParams["font.sans-serif"] if f != family]
    matplotlib.rcParams["font.sans-serif"] = [family, *sans]
    matplotlib.rcParams["axes.unicode_minus"] = False  # CJK fonts often lack U+2212
    return family


def tl(message: str, /, **fields: object) -> str:
    """Translate a label drawn on this machine (a figure, a lab control).

    Like :func:`labkit.i18n.t` in :func:`label_language`: English where no CJK
    font could draw the Chinese.
    """
    from labkit.i18n import t

    return t(message, lang=label_language(), **fields)
