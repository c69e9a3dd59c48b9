"""Live uPlot plots in the viser GUI.

A :class:`LivePlot` keeps a ring buffer of the last ``window`` samples and
pushes it to the browser at most ``hz`` times per second: plotting is for
people (a few Hz is plenty) and must not steal time from physics.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Sequence

import numpy as np
import viser

#: Colours of successive series (uPlot stroke strings).
PALETTE = (
    "#e6194b",
    "#3cb44b",
    "#4363d8",
    "#f58231",
    "#911eb4",
    "#46f0f0",
    "#f032e6",
    "#bcf60c",
    "#008080",
    "#9a6324",
)


class LivePlot:
    """A scrolling time plot of a few named series.

    Parameters
    ----------
    gui
        ``server.gui``.
    title
        Plot title.
    names
        Series labels.
    window
        Number of samples kept.
    hz
        Maximum refresh rate of the browser plot.
    height
        Height in pixels.
    """

    def __init__(
        self,
        gui: viser.GuiApi,
        title: str,
        names: Sequence[str],
        *,
        window: int = 300,
        hz: float = 5.0,
        height: int = 160,
    ) -> None:
        self.names = list(names)
        self.window = int(window)
        self.period = 1.0 / float(hz)
        self._t = np.full(self.window, np.nan)
        self._y = np.full((len(self.names), self.window), np.nan)
        self._n = 0
        self._last_push = 0.0
        self._lock = threading.Lock()  # append (render thread) vs clear (GUI reset)
        series = [{"label": "t [s]"}] + [
            {"label": n, "stroke": PALETTE[i % len(PALETTE)], "width": 1.5}
            for i, n in enumerate(self.names)
        ]
        self.handle = gui.add_uplot(
            data=self._data(),
            series=tuple(series),
            title=title,
            scales={"x": {"time": False, "auto": True}, "y": {"auto": True}},
            legend={"show": True},
            aspect=2.0,
            height=height,
        )

    def _data(self) -> tuple[np.ndarray, ...]:
        k = min(self._n, self.window)
        if k < 2:
            return (np.array([0.0, 1e-3]), *[np.zeros(2) for _ in self.names])
        idx = np.arange(self._n - k, self._n) % self.window
        return (self._t[idx].copy(), *[self._y[i, idx].copy() for i in range(len(self.names))])

    def append(self, t: float, values: Sequence[float]) -> None:
        """Add one sample (``values`` in the order of ``names``)."""
        with self._lock:
            self._append(t, values)

    def _append(self, t: float, values: Sequence[float]) -> None:
        if self._n > 0 and t < self._t[(self._n - 1) % self.window]:
            self._clear()  # time went backwards: the simulation was reset
        j = self._n % self.window
        self._t[j] = t
        v = np.asarray(values, dtype=float).ravel()
        self._y[:, j] = np.nan
        self._y[: min(v.size, len(self.names)), j] = v[: len(self.names)]
        self._n += 1

    def clear(self) -> None:
        """Forget every sample."""
        with self._lock:
            self._clear()

    def _clear(self) -> None:
        self._t[:] = np.nan
        self._y[:] = np.nan
        self._n = 0

    def flush(self, force: bool = False) -> bool:
        """Send the buffer to the browser if the refresh period passed."""
        now = time.perf_counter()
        if not force and now - self._last_push < self.period:
            return False
        self._last_push = now
        with self._lock:
            data = self._data()
        self.handle.data = data
        return True

    def remove(self) -> None:
        """Remove the plot."""
        self.handle.remove()
