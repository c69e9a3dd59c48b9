"""The static edition's kernel side: a lab's viewer recorded as a 3-D playback.

When a notebook runs for the static edition (:mod:`labkit.book`), its kernel
has ``LABKIT_BOOK_DIR`` set, and :meth:`labkit.viewer.Viewer.show` returns
:func:`playback_frame` instead of the live frame: :data:`PLAYBACK_SECONDS` of
the scene, recorded with viser's recorder, saved into that folder and shown
through a placeholder address that ``labkit book`` rewrites. The live plots
ride along (viser records no GUI): :mod:`labkit.viewer.playback_plots`.

A notebook often stops its lab a moment after showing it (nbmake runs the
next cells at once); stopping the viewer first completes the recording
(:func:`finish` waits out the rest of the :data:`PLAYBACK_SECONDS`), so every
playback lasts as long as a student's first look at the lab.
"""

from __future__ import annotations

import atexit
import os
import threading
import time
import uuid
import weakref
from collections.abc import Callable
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
#: Each recording viewer's "wait for the rest, then save".
_FINISH: weakref.WeakKeyDictionary[Any, Callable[[], None]] = weakref.WeakKeyDictionary()


def finish(viewer: Any) -> None:
    """Complete ``viewer``'s book recording, if one is running: wait out its length, save it.

    Called when the viewer stops (and at kernel exit), so a lab stopped a
    moment after it was shown still plays for :data:`PLAYBACK_SECONDS`.
    """
    done = _FINISH.pop(viewer, None)
    if done is not None:
        done()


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
    started = time.monotonic()
    done: list[bool] = []

    def save() -> None:
        with _saving:
            if done:
                return
            done.append(True)
            (folder / name).write_text(viewer.stop_recording(), encoding="utf-8")

    def wait_and_save() -> None:
        left = PLAYBACK_SECONDS - (time.monotonic() - started)
        if left > 0 and not done:
            time.sleep(left)
        save()

    timer = threading.Timer(PLAYBACK_SECONDS, save)
    timer.daemon = True
    timer.start()
    _FINISH[viewer] = wait_and_save
    atexit.register(finish, viewer)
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
