"""Keep viser's hotkeys away from the key presses a focused control uses.

viser binds its command hotkeys (labkit's space, R, P and the arrows) with
Mantine's ``useHotkeys``, which listens on the page's root element and skips
only ``<input>``, ``<textarea>`` and ``<select>``. A slider thumb is a
``<div role="slider">``: arrow right on a focused slider moved the slider
*and* single-stepped (so paused) the lab, and space on a focused button
clicked it *and* toggled pause.

The guard is one listener on ``<body>``: React's own handlers (the slider's
keys) run first, further down the tree, and the guard then stops the event
before it bubbles up to the root element, for the keys the focused control
uses only. viser's page runs no script of ours, so the listener is
installed by the ``onerror`` handler of an image that cannot load, inside a
hidden :meth:`GuiApi.add_html` element: the one place viser puts our HTML.
docs/decisions.md records the choice.
"""

from __future__ import annotations

from typing import Any

# Keys a focused control consumes, per kind of control. Letters (R, P) are
# not in any list: they still reach the hotkeys from a slider or a button.
_GUARD_JS = (
    "if(!window.labkitKeyGuard){window.labkitKeyGuard=1;"
    "var nav=['ArrowLeft','ArrowRight','ArrowUp','ArrowDown','Home','End','PageUp','PageDown'];"
    "document.body.addEventListener('keydown',function(e){"
    "var t=e.target;if(!t||!t.closest)return;"
    "if(t.closest('input,textarea,select,[contenteditable=true]')"
    "||(t.closest('[role=slider],[role=tab],[role=radio]')&&nav.indexOf(e.key)>=0)"
    "||(t.closest('button,[role=button],[role=checkbox],[role=switch],[role=tab]')"
    "&&(e.key===' '||e.key==='Enter')))e.stopPropagation();});}"
)

#: The hidden element that installs the guard when the page renders it.
GUARD_HTML = f'<img src="labkit:key-guard" alt="" style="display:none" onerror="{_GUARD_JS}">'


def add_key_guard(gui: Any) -> Any:
    """Add the guard to ``gui`` (a viser ``GuiApi``); return its handle."""
    return gui.add_html(GUARD_HTML)
