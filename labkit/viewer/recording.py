"""One recording of a viewer for a static playback: the scene and the live plots.

viser's scene serializer records the scene messages the viewer sends;
:class:`~labkit.viewer.playback_plots.PlotTrack` records the live plots
beside it (viser records no GUI), on the same clock. The viewer calls
:meth:`Recording.frame` after each rendered frame and :meth:`Recording.finish`
once, for the self-contained page.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import viser

from labkit.viewer.playback_plots import PlotTrack, inject


class Recording:
    """Record ``server``'s scene and ``plots`` from now on.

    Parameters
    ----------
    server
        The viewer's viser server (one recording at a time: an earlier one is dropped).
    plots
        The viewer's :class:`~labkit.viewer.plots.LivePlot` list.
    """

    def __init__(self, server: viser.ViserServer, plots: Sequence[Any]) -> None:
        server._websock_server._record_handles.clear()  # one recording at a time
        self._scene = server.get_scene_serializer()
        self._plots = PlotTrack(plots)
        self._start = self._last = time.perf_counter()
        self._plots.capture(0.0)

    def frame(self) -> None:
        """A frame was rendered: advance the recording clock to now, take the plots' pushes."""
        now = time.perf_counter()
        self._plots.capture(now - self._start)
        self._scene.insert_sleep(max(0.0, now - self._last))
        self._last = now

    def finish(self) -> str:
        """Stop; the playback as one HTML page, as long as the recording lasted."""
        now = time.perf_counter()
        self._scene.insert_sleep(max(0.0, now - self._last))
        return inject(self._scene.as_html(), self._plots.as_json(now - self._start))
