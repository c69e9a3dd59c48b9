"""The live plots of a recorded playback: captured in Python, drawn by the page.

viser's scene recording keeps only scene messages (its serializer drops every
GUI message, and its playback client draws no GUI panel), so a static
playback shows the robot moving and no plot at all. :class:`PlotTrack`
therefore records what each :class:`~labkit.viewer.plots.LivePlot` sent the
browser at each push (x and y data, both ranges, labels, colours), stamped
with the recording's clock; :func:`inject` adds to the playback page a panel
beside the scene that draws, at each animation frame, every plot's push
that was current at the playback time, as the live panel showed it.

The playback time is read from the page's timeline (the hidden input of
viser's playback slider); a page without one plays the plots on their own
clock, looping over the recording's length like viser's player.
"""

from __future__ import annotations

import json
import threading
from collections.abc import Sequence
from typing import Any

import numpy as np

#: Width in CSS pixels of the plot panel beside the scene.
PANEL_PX = 320
#: Significant digits kept per sample (the page is a few hundred kB, not MB).
DIGITS = 5


def _rounded(a: np.ndarray) -> list[float | None]:
    """Samples as JSON numbers: ``DIGITS`` significant digits, NaN as ``null``."""
    out: list[float | None] = []
    for v in np.asarray(a, dtype=float).ravel():
        out.append(float(f"{v:.{DIGITS}g}") if np.isfinite(v) else None)
    return out


class PlotTrack:
    """What the live plots sent during one recording, frame by frame.

    Parameters
    ----------
    plots
        The viewer's live plots (their order is the panel's order).
    """

    def __init__(self, plots: Sequence[Any]) -> None:
        self.plots = list(plots)
        self._seen = [-1] * len(self.plots)
        self._lock = threading.Lock()
        self.frames: list[list[dict[str, Any]]] = [[] for _ in self.plots]

    def capture(self, t: float) -> None:
        """Record each plot's newest push (if it pushed since the last call) at time ``t``."""
        with self._lock:
            for i, plot in enumerate(self.plots):
                sent = plot.sent
                if sent is None or sent["push"] == self._seen[i]:
                    continue
                self._seen[i] = sent["push"]
                data = sent["data"]
                self.frames[i].append(
                    {
                        "t": round(float(t), 4),
                        "x": _rounded(data[0]),
                        "ys": [_rounded(y) for y in data[1:]],
                        "xr": [float(v) for v in sent["x_range"]],
                        "yr": [float(v) for v in sent["y_range"]],
                        "labels": [s["label"] for s in sent["series"][1:]],
                    }
                )

    def as_json(self, duration: float) -> str:
        """The track as the page's script reads it."""
        with self._lock:
            plots = [
                {
                    "title": str(plot.handle.title),
                    "colours": [s.get("stroke", "#000") for s in plot.handle.series[1:]],
                    "frames": frames,
                }
                for plot, frames in zip(self.plots, self.frames, strict=True)
                if frames
            ]
        return json.dumps({"duration": float(duration), "plots": plots}, separators=(",", ":"))


# The page's side: a panel beside the scene, one canvas per plot, redrawn each
# animation frame from the push current at the playback time.
_SCRIPT = """
(() => {
  const track = JSON.parse(document.getElementById('labkit-plot-track').textContent);
  const panel = document.getElementById('labkit-plots');
  const charts = track.plots.map(p => {
    const box = document.createElement('div');
    box.className = 'labkit-plot';
    const title = document.createElement('div');
    title.className = 'labkit-plot-title';
    title.textContent = p.title;
    const canvas = document.createElement('canvas');
    const legend = document.createElement('div');
    legend.className = 'labkit-plot-legend';
    box.append(title, canvas, legend);
    panel.append(box);
    return {p, canvas, legend, shown: -1};
  });
  const start = performance.now();
  function playbackTime() {
    for (const el of document.querySelectorAll('input[type=hidden]')) {
      const v = parseFloat(el.value);
      if (el.closest('#labkit-plots') === null && Number.isFinite(v)) return v;
    }
    return ((performance.now() - start) / 1000) % Math.max(track.duration, 1e-3);
  }
  function frameAt(frames, t) {
    let k = 0;
    while (k + 1 < frames.length && frames[k + 1].t <= t) k++;
    return k;
  }
  function draw(c, f) {
    const dpr = window.devicePixelRatio || 1, w = c.canvas.clientWidth, h = c.canvas.clientHeight;
    c.canvas.width = Math.round(w * dpr); c.canvas.height = Math.round(h * dpr);
    const g = c.canvas.getContext('2d');
    g.setTransform(dpr, 0, 0, dpr, 0, 0);
    g.clearRect(0, 0, w, h);
    const L = 44, R = 6, T = 6, B = 18, pw = w - L - R, ph = h - T - B;
    const [x0, x1] = f.xr, [y0, y1] = f.yr;
    const X = x => L + (x - x0) / (x1 - x0) * pw, Y = y => T + (1 - (y - y0) / (y1 - y0)) * ph;
    g.strokeStyle = '#ccc'; g.lineWidth = 1; g.strokeRect(L, T, pw, ph);
    g.fillStyle = '#555'; g.font = '10px sans-serif';
    g.textAlign = 'right';
    for (const y of [y0, (y0 + y1) / 2, y1]) g.fillText(y.toPrecision(3), L - 3, Y(y) + 3);
    [['left', x0], ['center', (x0 + x1) / 2], ['right', x1]].forEach(([a, x]) => {
      g.textAlign = a; g.fillText(x.toFixed(1), X(x), h - 5); });
    g.save(); g.beginPath(); g.rect(L, T, pw, ph); g.clip();
    f.ys.forEach((ys, i) => {
      g.strokeStyle = c.p.colours[i]; g.lineWidth = 1.5; g.beginPath();
      let pen = false;
      ys.forEach((y, k) => {
        if (y === null || f.x[k] === null) { pen = false; return; }
        if (pen) g.lineTo(X(f.x[k]), Y(y)); else g.moveTo(X(f.x[k]), Y(y));
        pen = true;
      });
      g.stroke();
    });
    g.restore();
    c.legend.replaceChildren(...f.labels.map((name, i) => {
      const s = document.createElement('span');
      s.innerHTML = '<b style="color:' + c.p.colours[i] + '">&#9644;</b> ';
      s.append(name);
      return s;
    }));
  }
  function tick() {
    const t = playbackTime();
    window.__labkitPlots = charts.map(c => {
      const k = frameAt(c.p.frames, t), f = c.p.frames[k];
      const px = Math.round(c.canvas.clientWidth * (window.devicePixelRatio || 1));
      if (k !== c.shown || c.canvas.width !== px) {
        draw(c, f); c.shown = k;
      }
      const r = c.canvas.getBoundingClientRect();
      return {title: c.p.title, t, frame: k, xr: f.xr, yr: f.yr, colours: c.p.colours,
              box: {x: r.x + 44, y: r.y + 6, width: r.width - 50, height: r.height - 24}};
    });
    requestAnimationFrame(tick);
  }
  requestAnimationFrame(tick);
})();
"""

_STYLE = f"""
#root {{ width: calc(100% - {PANEL_PX}px) !important; }}
#labkit-plots {{ position: fixed; top: 0; right: 0; bottom: 0; width: {PANEL_PX}px;
  overflow-y: auto; background: #fff; border-left: 1px solid #ddd; z-index: 10;
  font: 12px sans-serif; color: #333; box-sizing: border-box; padding: 6px; }}
.labkit-plot {{ margin-bottom: 10px; }}
.labkit-plot-title {{ font-weight: 600; margin-bottom: 2px; }}
.labkit-plot canvas {{ width: 100%; height: 150px; display: block; }}
.labkit-plot-legend span {{ margin-right: 8px; white-space: nowrap; }}
"""


def inject(page: str, track_json: str) -> str:
    """Add the plot panel to a playback page (viser's ``as_html`` output).

    Parameters
    ----------
    page
        The playback's self-contained HTML page.
    track_json
        :meth:`PlotTrack.as_json`; a track with no plot leaves ``page`` as it is.
    """
    if not json.loads(track_json)["plots"]:
        return page
    if "</body>" not in page:
        raise ValueError("the playback page has no </body>: not a viser as_html() page")
    safe = track_json.replace("</", "<\\/")  # a label cannot close the script element
    addition = (
        f"<style>{_STYLE}</style>"
        '<div id="labkit-plots"></div>'
        f'<script type="application/json" id="labkit-plot-track">{safe}</script>'
        f"<script>{_SCRIPT}</script>"
    )
    head, tail = page.rsplit("</body>", 1)
    return head + addition + "</body>" + tail
