"""The static edition's kernel side: a lab's viewer recorded as a 3-D playback.

When a notebook runs for the static edition (:mod:`labkit.book`), its kernel
has ``LABKIT_BOOK_DIR`` set, and :meth:`labkit.viewer.Viewer.show` returns
:func:`playback_frame` instead of the live frame: :data:`PLAYBACK_SECONDS` of
the scene, recorded with viser's recorder, saved into that folder and shown
through a placeholder address that ``labkit book`` rewrites.
"""

from __future__ import annotations

import atexit
import os
import threading
import uuid
from pathlib import Path
from typing import Any

from labkit.i18n import t

#: The kernel variable naming the folder a lab's playback is recorded into.
BOOK_ENV = "LABKIT_BOOK_DIR"
#: Wall-clock seconds of each lab recorded for the static edition.
PLAYBACK_SECONDS = 4.0
#: Stands for the playback folder in a captured output until the book is built.
PLACEHOLDER = "labkit-playback:"
_saving = threading.Lock()


def playback_frame(viewer: Any, height: int = 520) -> Any:
    """Record ``viewer`` for the book; return the frame that shows it.

    The recording is written to ``$LABKIT_BOOK_DIR/<id>.html`` after
    :data:`PLAYBACK_SECONDS` (or when the kernel exits, if sooner).
    """
    from IPython.display import HTML

    folder = Path(os.environ[BOOK_ENV])
    folder.mkdir(parents=True, exist_ok=True)
    name = f"{uuid.uuid4().hex[:12]}.html"
    viewer.start_recording()
    done: list[bool] = []

    def save() -> None:
        with _saving:
            if done:
                return
            done.append(True)
            (folder / name).write_text(viewer.stop_recording(), encoding="utf-8")

    timer = threading.Timer(PLAYBACK_SECONDS, save)
    timer.daemon = True
    timer.start()
    atexit.register(save)
    return HTML(
        '<div class="labkit-playback">'
        f'<iframe src="{PLACEHOLDER}{name}" width="100%" height="{int(height)}" '
        'loading="lazy" style="border:1px solid #ddd" allow="fullscreen"></iframe>'
        '<div style="font-size:12px;color:#555">'
        + t(
            "recorded 3-D playback of the lab ({seconds:g} s); "
            "run the notebook for the live viewer",
            seconds=PLAYBACK_SECONDS,
        )
        + "</div></div>"
    )
