"""The live plots draw their curves, in a real browser, for one lab of each family.

For each lab family (``labkit/labs/registry.py``: joint space, task space,
IK, MPC, quadruped) a lab is opened in chromium and, after a few seconds of
simulation, two screenshots are taken a couple of seconds apart. In each
screenshot, inside every plot's drawing area (uPlot's overlay rectangle,
axes and legend excluded), the pixels of each series' colour are counted:

* every series that has data in view is drawn (its colour is there);
* a plot whose data changed between the shots shows a changed curve;
* the x axis follows the simulation time: its window ends at a recent
  sample (within a few seconds of the session's time), spans the samples
  Python sent, and moves forward by about the simulation time that passed.

This is what failed in issue 20 (axes and legends only, an x window stuck
on stale bounds): the earlier browser tests never looked at a plot's pixels.
The browser's chart state is read through viser's own test hook
(``window.__viserTestpoints.uplots``), the pixels from page screenshots.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import pytest
from jupyterlab_driver import wait_for

from labkit.viewer.headless import CHROMIUM
from labkit.viewer.plots import PALETTE

if not Path(CHROMIUM).exists():
    pytest.skip(f"chromium not found at {CHROMIUM} (apt install chromium)", allow_module_level=True)
sync_api = pytest.importorskip("playwright.sync_api", reason="Playwright for Python is missing")

from labkit import labs  # noqa: E402

pytestmark = [pytest.mark.timeout(600), pytest.mark.xdist_group("browser")]

#: One lab per family of ``labkit lab --list`` (family: the module that registers it).
FAMILY_LABS = {
    "joint-space": "joint-pd",
    "task-space": "opspace",
    "ik": "diffik",
    "mpc": "mpc",
    "quadruped": "quadruped-push",
}
#: A series counts as drawn with at least this many pixels of its colour.
MIN_SERIES_PIXELS = 15
#: How far (sum of |dR|+|dG|+|dB|) an anti-aliased line pixel may be from its colour.
COLOUR_TOLERANCE = 60
#: Seconds of sim time a plot's newest sample may lag the session (5 Hz pushes,
#: a busy 2-core machine rendering WebGL in software).
MAX_LAG_S = 5.0

# Each chart's title, x scale, data extent and drawing area (CSS pixels).
_CHARTS_JS = """() => Object.values(window.__viserTestpoints?.uplots ?? {}).map(e => {
  const c = e.chart, r = c.over.getBoundingClientRect(), x = c.data[0];
  return {title: c.root.querySelector('.u-title')?.textContent ?? '',
          xmin: c.scales.x.min, xmax: c.scales.x.max, ymin: c.scales.y.min, ymax: c.scales.y.max,
          ys: c.data.slice(1).map(y => Array.from(y, v => v ?? NaN)),
          data_first: x[0], data_last: x[x.length - 1],
          box: {x: r.x, y: r.y, width: r.width, height: r.height},
          // On screen: inside the window and not covered (corners and centre).
          visible: r.y >= 0 && r.y + r.height <= innerHeight && r.width > 2
            && [[0.5, 0.5], [0.02, 0.02], [0.98, 0.02], [0.02, 0.98], [0.98, 0.98]]
              .every(([fx, fy]) => {
                const el = document.elementFromPoint(r.x + fx * r.width, r.y + fy * r.height);
                return el !== null && c.root.contains(el); })};
})"""
#: Scrolls the plot titled ``title`` into the middle of its scroll area.
_SCROLL_TO_JS = """(title) => Object.values(window.__viserTestpoints.uplots)
  .find(e => e.chart.root.querySelector('.u-title')?.textContent === title)
  .chart.root.scrollIntoView({block: 'center'})"""


def _rgb(colour: str) -> np.ndarray:
    return np.array([int(colour[i : i + 2], 16) for i in (1, 3, 5)])


def _shot(page, plots: dict, scope=None, offset=(0.0, 0.0)) -> tuple[tuple, dict]:
    """The session times around the read and, per plot title, chart state and series masks.

    ``scope`` is where the viewer runs (``page`` itself, or the frame of the
    notebook's viewer iframe, whose top-left corner is at ``offset`` in the page).
    The simulation is held still while the charts are read and photographed: on
    a busy machine a screenshot can take seconds, and a push in between would
    make the pixels show other data (another y range) than the state read.
    """
    from PIL import Image

    scope = page if scope is None else scope
    clock = next(iter(plots.values()))
    t0 = clock.session_time
    clock.lab.session.pause()
    try:
        # The last plot at the bottom of the panel: the plots come last, so all of them
        # show in one screenshot when the window is tall enough; any other is scrolled to.
        scope.evaluate(
            "() => Object.values(window.__viserTestpoints.uplots).at(-1)"
            ".chart.root.scrollIntoView({block: 'end'})"
        )

        def settled() -> dict | None:
            # Every chart shows the newest samples Python sent (paused: no newer come).
            charts = {c["title"]: c for c in scope.evaluate(_CHARTS_JS)}
            newest = {title: float(p.shown()[0][-1]) for title, p in plots.items()}
            ok = all(charts[k]["data_last"] == pytest.approx(newest[k], abs=1e-9) for k in newest)
            return charts if ok else None

        charts = wait_for(settled, 60, "the charts to show the newest samples")
        # The chart state was read between t0 and t1.
        t = (t0, clock.session_time)
        img = None
        out = {}
        for title, plot in plots.items():
            c = charts[title]
            if not c["visible"]:
                scope.evaluate(_SCROLL_TO_JS, title)
                c = {x["title"]: x for x in scope.evaluate(_CHARTS_JS)}[title]
                assert c["visible"], f"plot {title!r} cannot be brought on screen: {c}"
                img = None
            if img is None:
                png = page.screenshot(timeout=240_000)  # software WebGL, busy machine
                img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=int)
            b = c["box"]
            x0, y0 = int(round(b["x"] + offset[0])), int(round(b["y"] + offset[1]))
            x1, y1 = x0 + int(b["width"]), y0 + int(b["height"])
            assert 0 <= x0 < x1 <= img.shape[1] and 0 <= y0 < y1 <= img.shape[0], (
                f"plot {title!r} is outside the screenshot: {b}"
            )
            area = img[y0:y1, x0:x1]
            masks = {
                name: np.abs(area - _rgb(PALETTE[i % len(PALETTE)])).sum(-1) < COLOUR_TOLERANCE
                for i, name in enumerate(plot.names)
            }
            out[title] = {"chart": c, "masks": masks, "data": plot.shown(), "hidden": _covered(c)}
    finally:
        clock.lab.session.resume()
    return t, out


def _covered(chart: dict, px: float = 3.0) -> set[int]:
    """Series (0-based) that later-drawn series cover: too few of their pixels can show.

    uPlot draws the series in order, so series ``i`` is hidden in a pixel
    column where some series ``j > i`` passes within ``px`` pixels (a line's
    width plus anti-aliasing). A series counts as covered when fewer than
    twice :data:`MIN_SERIES_PIXELS` columns are left where it is finite and
    uncovered (the MPC lab's cost terms all lie on 0 once it balances, and its
    total lies on the term that dominates).
    """
    ys = np.array(chart["ys"], dtype=float)
    span = chart["ymax"] - chart["ymin"]
    rows = (ys - chart["ymin"]) / span * chart["box"]["height"]
    # Sample index to pixel column: samples are evenly spaced in time.
    cols = np.linspace(0, chart["box"]["width"] - 1, ys.shape[1]).astype(int)
    hidden = set()
    for i in range(len(rows) - 1):
        ok = np.isfinite(rows[i])
        near = (np.abs(rows[i + 1 :] - rows[i]) < px).any(axis=0)
        if len(np.unique(cols[ok & ~near])) < 2 * MIN_SERIES_PIXELS:
            hidden.add(i)
    return hidden


class _Plot:
    """What Python sent to one browser plot (names, shown title, latest data)."""

    def __init__(self, lab, key: str) -> None:
        self.lab, self.live = lab, lab.plots[key]
        self.names = [s["label"] for s in self.live.handle.series[1:]]
        self.title = self.live.handle.title

    @property
    def session_time(self) -> float:
        return float(self.lab.session.snapshot().time)

    def shown(self) -> tuple[np.ndarray, ...]:
        return tuple(np.asarray(a, dtype=float) for a in self.live.handle.data)


@pytest.mark.parametrize("family", sorted(FAMILY_LABS))
def test_every_plot_draws_its_series_and_follows_sim_time(browser, family):
    lab = labs.open(FAMILY_LABS[family], render_hz=30.0)  # half the frames: kinder to 2 cores
    page = browser.new_page(viewport={"width": 960, "height": 900})
    try:
        page.goto(lab.url)
        page.get_by_role("button", name="Pause").wait_for(timeout=90_000)
        _check_plots(lab, page, page)
    finally:
        page.close()
        lab.stop()


def test_plots_draw_in_the_notebook_frame(browser):
    """The notebook's 520 px viewer frame (what ``lab.show()`` displays), panel docked open."""
    lab = labs.open("opspace", render_hz=30.0)
    page = browser.new_page(viewport={"width": 960, "height": 700})
    try:
        page.set_content(lab.show(mode="local")._repr_html_())
        iframe = page.locator("iframe").first
        iframe.wait_for(timeout=30_000)
        frame = wait_for(lambda: iframe.element_handle().content_frame(), 30, "the frame")
        # The panel is docked open beside the scene: its Pause button means connected.
        frame.get_by_role("button", name="Pause").wait_for(timeout=90_000)
        box = iframe.bounding_box()
        _check_plots(lab, page, frame, offset=(box["x"], box["y"]))
    finally:
        page.close()
        lab.stop()


def _check_plots(lab, page, scope, offset=(0.0, 0.0)) -> None:
    """Two shots 2.5 s of sim time apart; every plot draws, redraws and follows sim time."""
    plots = {p.title: p for p in (_Plot(lab, k) for k in lab.plots)}
    assert plots, f"lab {lab.name} has no plots"
    wait_for(
        lambda: len(scope.evaluate(_CHARTS_JS)) == len(plots),
        60,
        f"the {len(plots)} plots of {lab.name} in the page",
    )
    # A few seconds of samples in every plot.
    wait_for(lambda: min(p.live._n for p in plots.values()) >= 60, 60, "samples in every plot")
    t_a, first = _shot(page, plots, scope, offset)
    push = scope.get_by_role("button", name="Push", exact=True)
    if push.count() == 1:
        push.click(timeout=90_000)  # something to change in a lab that holds still
    wait_for(lambda: lab.session.snapshot().time > t_a[1] + 2.5, 60, "2.5 s more of sim time")
    t_b, second = _shot(page, plots, scope, offset)

    for title in plots:
        a, b = first[title], second[title]
        for shot, (t_before, t) in ((a, t_a), (b, t_b)):
            c = shot["chart"]
            for i, (name, mask) in enumerate(shot["masks"].items()):
                if i in shot["hidden"]:
                    continue  # under a later series, as the data say
                assert mask.sum() >= MIN_SERIES_PIXELS, (
                    f"{lab.name}: plot {title!r} shows no {name!r} curve "
                    f"({int(mask.sum())} pixels of its colour at t = {t:.1f} s; "
                    f"x window {c['xmin']:.2f} .. {c['xmax']:.2f})"
                )
            # The window shows the samples in the chart: first to newest ...
            assert c["xmin"] == pytest.approx(c["data_first"], abs=1e-6), (title, c)
            assert c["xmax"] == pytest.approx(c["data_last"], abs=1e-6), (title, c)
            # ... and the newest sample is recent sim time.
            assert t_before - MAX_LAG_S <= c["xmax"] <= t + 0.5, (title, t_before, t, c)
            assert c["xmax"] - c["xmin"] > 1.0, (title, c)
        # The window moved with sim time (half of it at least: pushes lag on a busy machine).
        moved = b["chart"]["xmax"] - a["chart"]["xmax"]
        elapsed = t_b[0] - t_a[1]  # at least this much sim time passed between the reads
        assert moved >= elapsed - MAX_LAG_S, (title, moved, elapsed)
        assert moved > 0.5, (title, moved)
        # Data that changed give a changed curve.
        data_a, data_b = a["data"], b["data"]
        changed = any(
            not np.allclose(ya[-10:], yb[-10:], rtol=0.02, atol=0.0)
            for ya, yb in zip(data_a[1:], data_b[1:], strict=True)
        )
        if changed:
            diff = sum(int((a["masks"][n] ^ b["masks"][n]).sum()) for n in a["masks"])
            assert diff >= MIN_SERIES_PIXELS, f"{lab.name}: plot {title!r} did not redraw"


# One plot of a recorded playback, read in one go: the push it shows and its canvas pixels.
_PLAYBACK_JS = """() => (window.__labkitPlots ?? []).map((s, i) => {
  const c = document.querySelectorAll('#labkit-plots canvas')[i], r = c.getBoundingClientRect();
  const el = document.elementFromPoint(r.x + r.width / 2, r.y + r.height / 2);
  return {...s, png: c.toDataURL('image/png'), dpr: window.devicePixelRatio || 1,
          visible: el === c && r.x >= 0 && r.x + r.width <= innerWidth + 1};
})"""


def _playback_state(page) -> list[dict]:
    """Per plot of a playback page: the push shown, its area, and series masks of its canvas."""
    import base64

    from PIL import Image

    out = []
    for s in page.evaluate(_PLAYBACK_JS):
        png = base64.b64decode(s.pop("png").split(",", 1)[1])
        img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=int)
        # The drawing area only (axes and tick labels excluded), in canvas pixels.
        area = img[int(7 * s["dpr"]) : int(-19 * s["dpr"]), int(45 * s["dpr"]) : int(-7 * s["dpr"])]
        s["masks"] = [np.abs(area - _rgb(c)).sum(-1) < COLOUR_TOLERANCE for c in s["colours"]]
        out.append(s)
    return out


def test_playback_draws_the_plots(browser, tmp_path):
    """The static edition's recorded playback shows every live plot with its curves.

    viser records no GUI, so before the fix a playback showed the scene and no
    plot. The playback is recorded as ``labkit book`` records it
    (``Viewer.start_recording`` / ``stop_recording``); in chromium, at two
    playback times, each plot's canvas holds pixels of every series' colour,
    its x window is one that Python sent during the recording (inside the sim
    time recorded), and the window at the later playback time lies further on
    in sim time.
    """
    lab = labs.open("opspace", render_hz=30.0)
    try:
        wait_for(lambda: min(p._n for p in lab.plots.values()) >= 60, 60, "samples in every plot")
        t_start = lab.session.snapshot().time
        lab.viewer.start_recording()
        wait_for(lambda: lab.session.snapshot().time > t_start + 4.0, 60, "4 s of sim time")
        page_html = lab.viewer.stop_recording()
        t_end = lab.session.snapshot().time
        titles = {p.handle.title for p in lab.plots.values()}
    finally:
        lab.stop()
    path = tmp_path / "playback.html"
    path.write_text(page_html, encoding="utf-8")
    page = browser.new_page(viewport={"width": 1000, "height": 700})
    try:
        page.goto(path.as_uri())
        wait_for(lambda: page.evaluate("() => (window.__labkitPlots ?? []).length"), 60, "plots")
        shots = []
        for low, high in ((0.3, 1.6), (2.4, 3.9)):  # early and late in the 4 s playback
            for _ in range(10):  # a busy page may answer after the playback looped: retry
                wait_for(
                    lambda lo=low, hi=high: (
                        lo <= page.evaluate("() => window.__labkitPlots[0].t") <= hi
                    ),
                    60,
                    f"playback time in {low}..{high} s",
                )
                state = _playback_state(page)
                if all(low <= s["t"] <= high for s in state):
                    break
            shots.append({s["title"]: s for s in state})
    finally:
        page.close()

    for shot in shots:
        assert set(shot) == titles, (set(shot), titles)
        for title, s in shot.items():
            assert s["visible"], f"playback plot {title!r} is covered or off screen: {s['box']}"
            for i, mask in enumerate(s["masks"]):
                assert mask.sum() >= MIN_SERIES_PIXELS, (
                    f"playback plot {title!r} shows no curve of series {i} "
                    f"({int(mask.sum())} pixels of {s['colours'][i]}, playback t = {s['t']:.2f} s)"
                )
            x0, x1 = s["xr"]
            assert t_start - MAX_LAG_S <= x1 <= t_end + 0.5, (title, s["xr"], t_start, t_end)
            assert x1 - x0 > 1.0, (title, s["xr"])
    for title in titles:
        early, late = shots[0][title], shots[1][title]
        assert late["frame"] > early["frame"], (title, early["frame"], late["frame"])
        # Sim time advanced between the two playback times as it did while recording
        # (half of it at least: pushes come at 5 Hz and the playback clock is coarse).
        rate = (t_end - t_start) / 4.0
        moved, dt = late["xr"][1] - early["xr"][1], late["t"] - early["t"]
        assert moved > 0 and moved >= 0.5 * rate * dt - 0.4, (title, moved, rate, dt)
