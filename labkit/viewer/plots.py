"""Live uPlot plots in the viser GUI.

A :class:`LivePlot` keeps a ring buffer of the last ``window`` samples and
pushes it to the browser at most ``hz`` times per second: plotting is for
people (a few Hz is plenty) and must not steal time from physics.

uPlot labels its ticks with at most three decimals, so a tiny signal reads
"0 0 0" and a narrow one "2.303 2.303". :func:`readable_axis` picks what the
browser is sent instead: small signals are shown in a power-of-1000 unit
(the legend says "x1e-6") and the y range is never narrower than three
decimals can label.

The x axis is sent too, as a fixed range: the window of the samples shown,
ending at the newest sample's time. viser's plot component has its own
logic to keep the x window "relative" across data pushes, and that logic
breaks when the plot's options change while data streams in (every change
of the y range does): the window freezes on stale bounds and no curve is
drawn (``docs/decisions.md``, D-view5). A fixed x range turns that logic
off; each push then sends both ranges, so the window always follows the
simulation time.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Sequence

import numpy as np
import viser

from labkit.i18n.fonts import tl

#: uPlot's default tick labels show at most this many decimals.
TICK_DECIMALS = 3
#: The narrowest y range (in shown units) whose ticks those decimals tell apart.
MIN_SPAN = 5 * 10.0**-TICK_DECIMALS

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


def readable_axis(values: np.ndarray) -> tuple[float, tuple[float, float]]:
    """The display factor and y range that keep a plot's tick labels readable.

    Parameters
    ----------
    values
        The samples in view (any shape; NaNs ignored).

    Returns
    -------
    factor
        A power of 1000 (1 for values of 0.01 and more) to multiply the
        samples by before showing them.
    range
        ``(low, high)`` in shown units: the data's extent padded by 5 %,
        widened about its centre to at least :data:`MIN_SPAN`.
    """
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    if v.size == 0 or not np.any(v):
        return 1.0, (-1.0, 1.0)
    peak = float(np.max(np.abs(v)))
    factor = 1.0
    if peak < 1e-2:
        factor = 1000.0 ** int(np.ceil(-np.log10(peak) / 3.0))
    low, high = float(np.min(v)) * factor, float(np.max(v)) * factor
    pad = 0.05 * (high - low)
    low, high = low - pad, high + pad
    if high - low < MIN_SPAN:
        mid = 0.5 * (low + high)
        low, high = mid - MIN_SPAN / 2, mid + MIN_SPAN / 2
    return factor, (low, high)


def _x_window(t: np.ndarray) -> tuple[float, float]:
    """The x range that shows samples at times ``t``: first to newest sample.

    A single instant (or no finite time) gets a 1 s window ending there, so
    the range is never empty.
    """
    t = np.asarray(t, dtype=float)
    t = t[np.isfinite(t)]
    if t.size == 0:
        return 0.0, 1.0
    low, high = float(t.min()), float(t.max())
    if high <= low:
        low = high - 1.0
    return low, high


def _unit_suffix(factor: float) -> str:
    return "" if factor == 1.0 else f" [x1e{-round(np.log10(factor))}]"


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
        self._time_label = tl("t [s]")  # label language when the plot is built
        self.window = int(window)
        self.period = 1.0 / float(hz)
        self._t = np.full(self.window, np.nan)
        self._y = np.full((len(self.names), self.window), np.nan)
        self._n = 0
        self._last_push = 0.0
        self._lock = threading.Lock()  # append (render thread) vs clear (GUI reset)
        data, self.factor, self.y_range = self._shown(self._data())
        self.x_range = _x_window(data[0])
        self.sent: dict | None = None
        self._pushes = 0
        self.handle = gui.add_uplot(
            data=data,
            series=self._series(),
            title=title,
            scales=self._scales(),
            legend={"show": True},
            aspect=2.0,
            height=height,
        )
        self._remember(data)

    def _series(self) -> tuple[dict, ...]:
        suffix = _unit_suffix(self.factor)
        return ({"label": self._time_label},) + tuple(
            {"label": n + suffix, "stroke": PALETTE[i % len(PALETTE)], "width": 1.5}
            for i, n in enumerate(self.names)
        )

    def _scales(self) -> dict:
        # Both ranges fixed, recomputed at each push. y: uPlot's own would be too
        # narrow to label. x: viser's automatic x window goes stale (module doc).
        return {
            "x": {"time": False, "range": self.x_range},
            "y": {"auto": False, "range": self.y_range},
        }

    @staticmethod
    def _shown(data: tuple[np.ndarray, ...]) -> tuple[tuple, float, tuple[float, float]]:
        ys = data[1:]
        factor, y_range = readable_axis(np.concatenate(ys) if ys else np.zeros(0))
        return (data[0], *[y * factor for y in ys]), factor, y_range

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
        data, factor, y_range = self._shown(data)
        if factor != self.factor:
            self.factor = factor
            self.handle.series = self._series()
        x_range = _x_window(data[0])
        if (x_range, y_range) != (self.x_range, self.y_range):
            self.x_range, self.y_range = x_range, y_range
            self.handle.scales = self._scales()
        self.handle.data = data
        self._remember(data)
        return True

    def _remember(self, data: tuple) -> None:
        # What the browser now shows, for a recorded playback (labkit.viewer.playback_plots).
        self._pushes += 1
        self.sent = {
            "push": self._pushes,
            "data": data,
            "x_range": self.x_range,
            "y_range": self.y_range,
            "series": self.handle.series,
        }

    def remove(self) -> None:
        """Remove the plot."""
        self.handle.remove()
