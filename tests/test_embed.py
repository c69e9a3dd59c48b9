"""How a notebook shows a viewer (labkit.viewer.embed) and what its cells print.

The page script's choice between the proxy and the direct address runs in
chromium in tests/test_browser_embed.py and tests/test_jupyterhub.py; here:
the modes, the frame's HTML, readable plot ticks and quiet cells.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from labkit.errors import InvalidInputError
from labkit.viewer import embed
from labkit.viewer.plots import LivePlot, readable_axis


@pytest.fixture
def plain_env(monkeypatch):
    for key in ("JUPYTERHUB_SERVICE_PREFIX", "LABKIT_EMBED", "LABKIT_PROXY_PREFIX"):
        monkeypatch.delenv(key, raising=False)
    monkeypatch.delenv("LABKIT_BOOK_DIR", raising=False)
    return monkeypatch


def test_default_mode_lets_the_page_choose(plain_env):
    assert embed.embed_mode() == "auto"
    frame = embed.live_frame("127.0.0.1", 8123)
    assert frame.src == "http://127.0.0.1:8123/"  # the fallback
    html = frame._repr_html_()
    assert "<script>" in html and '"port": 8123' in html and "proxy/" in html
    # The frame waits for the script; the link shows the fallback until then.
    assert 'iframe src=""' in html and 'href="http://127.0.0.1:8123/"' in html


def test_forced_local_is_the_direct_address_only(plain_env):
    plain_env.setenv("LABKIT_EMBED", "local")
    html = embed.live_frame("0.0.0.0", 8123)._repr_html_()
    assert "<script>" not in html
    assert 'iframe src="http://localhost:8123/"' in html
    assert 'href="http://localhost:8123/"' in html  # the link is the frame's URL


def test_jupyterhub_prefix_gives_the_proxy_path(plain_env):
    plain_env.setenv("JUPYTERHUB_SERVICE_PREFIX", "/user/ada")
    assert embed.embed_mode() == "proxy"
    html = embed.live_frame("127.0.0.1", 8123)._repr_html_()
    assert "<script>" not in html and 'href="/user/ada/proxy/8123/"' in html
    # Forced proxy without a prefix: the page computes its base URL.
    plain_env.delenv("JUPYTERHUB_SERVICE_PREFIX")
    plain_env.setenv("LABKIT_EMBED", "proxy")
    html = embed.live_frame("127.0.0.1", 8123)._repr_html_()
    assert '"proxyOnly": true' in html


def test_unknown_mode_is_a_clear_error(plain_env):
    plain_env.setenv("LABKIT_EMBED", "tunnel")
    with pytest.raises(InvalidInputError, match="LABKIT_EMBED"):
        embed.embed_mode()
    with pytest.raises(InvalidInputError, match="mode"):
        embed.LiveFrame(8123, "http://127.0.0.1:8123/", mode="static")


# ---------------------------------------------------------------- plot ticks


def uplot_tick_labels(low: float, high: float, height_px: float = 160.0) -> list[str]:
    """The y tick labels uPlot draws for a fixed range (its default axis).

    uPlot takes the smallest 1-2-5 step whose ticks are >= 30 px apart and
    formats each tick with ``Intl.NumberFormat`` (at most 3 decimals).
    """
    steps = sorted(m * 10.0**e for e in range(-16, 17) for m in (1, 2, 5))
    step = next(s for s in steps if s * height_px / (high - low) >= 30.0)
    first = math.ceil(low / step - 1e-9) * step
    ticks = np.arange(first, high + 1e-9 * step, step)
    return [f"{round(t, 3) + 0.0:,.3f}".rstrip("0").rstrip(".") for t in ticks]


def _readable(labels: list[str]) -> bool:
    return len(labels) >= 2 and len(set(labels)) == len(labels)


@pytest.mark.parametrize(
    "signal",
    [
        lambda t: 1e-5 * np.sin(t),  # a tiny tracking error: "0 0 0"
        lambda t: 2.302585 + 1e-5 * np.sin(t),  # a narrow band: "2.303 2.303"
        lambda t: 0.0 * t,  # all zero
        lambda t: 40.0 * np.sin(t),  # an ordinary signal stays as it is
        lambda t: -3e-3 + 1e-7 * t,
    ],
)
def test_live_plot_ticks_are_readable(signal):
    import viser

    t = np.linspace(0.0, 6.0, 200)
    y = signal(t)
    server = viser.ViserServer(port=0, verbose=False)
    try:
        plot = LivePlot(server.gui, "error", ["e"], window=300)
        for ti, yi in zip(t, y, strict=True):
            plot.append(ti, [yi])
        plot.flush(force=True)
        low, high = plot.handle.scales["y"]["range"]
        shown = plot.handle.data[1]
        assert _readable(uplot_tick_labels(low, high))
        # The data fit the range, in the unit the legend names.
        assert low <= shown.min() and shown.max() <= high
        np.testing.assert_allclose(shown, y * plot.factor)
        label = plot.handle.series[1]["label"]
        if plot.factor != 1.0:
            assert label == f"e [x1e{-round(math.log10(plot.factor))}]"
            assert 1.0 <= np.abs(shown).max() < 1000.0
        else:
            assert label == "e"
    finally:
        server.stop()


def test_live_plot_sends_the_latest_window_as_a_fixed_x_range():
    """The x range is the window's first to newest sample, pushed with the data.

    viser's automatic x window goes stale when options change while data
    stream in (docs/decisions.md, D-view5); the browser test
    (tests/test_browser_plots.py) checks the pixels, this the messages.
    """
    import viser

    server = viser.ViserServer(port=0, verbose=False)
    try:
        plot = LivePlot(server.gui, "error", ["e"], window=50)
        for i in range(120):  # 120 samples 10 ms apart: the last 50 are kept
            plot.append(0.01 * i, [math.sin(i)])
        plot.flush(force=True)
        np.testing.assert_allclose(plot.handle.data[0], 0.01 * np.arange(70, 120))
        x = plot.handle.scales["x"]
        assert "auto" not in x and x["range"] == pytest.approx((0.70, 1.19))
        # The simulation was reset: time went back, the window starts again at 0.
        for i in range(3):
            plot.append(0.01 * i, [1.0])
        plot.flush(force=True)
        assert plot.handle.scales["x"]["range"] == pytest.approx((0.0, 0.02))
    finally:
        server.stop()


def test_the_tick_model_sees_the_old_problem():
    # uPlot's own range hugs the data: the labels the issue reported.
    assert uplot_tick_labels(-1e-5, 1e-5)[:3] == ["0", "0", "0"]
    assert not _readable(uplot_tick_labels(2.30258, 2.30260))
    factor, (low, high) = readable_axis(np.array([2.30258, 2.30260]))
    assert factor == 1.0 and _readable(uplot_tick_labels(low, high))


# ---------------------------------------------------------------- quiet cells


def _run(cells: list[str]):
    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")
    nb = nbformat.v4.new_notebook(cells=[nbformat.v4.new_code_cell(c) for c in cells])
    nb.metadata["kernelspec"] = {"name": "python3", "language": "python", "display_name": "py"}
    nbclient.NotebookClient(nb, timeout=120).execute()
    return [cell.outputs for cell in nb.cells]


def _text(outputs) -> str:
    parts = []
    for out in outputs:
        parts.append(out.get("text", ""))
        for value in out.get("data", {}).values():
            parts.append(str(value))
    return "\n".join(parts)


def test_setup_cell_and_viser_messages_stay_out_of_the_notebook():
    setup, quiet, loud = _run(
        [
            "from labkit.course import setup; setup()",
            "import viser\nfrom labkit.viewer.embed import quiet\n"
            "with quiet():\n    s = viser.ViserServer(port=0, verbose=False)\n    s.stop()",
            "s = viser.ViserServer(port=0, verbose=False)\ns.stop()",
        ]
    )
    # setup() prints its banner and returns info the cell does not echo.
    assert [o["output_type"] for o in setup] == ["stream"]
    assert "FAST mode" in setup[0]["text"]
    assert quiet == []
    # Without quiet(), viser's banner and "Server stopped" reach the cell output.
    assert "Websocket" in _text(loud) and "Server stopped" in _text(loud)


def test_a_viewer_cell_prints_only_the_lesson():
    (cell,) = _run(
        [
            "from labkit import labs\nlab = labs.open('joint-pd')\n"
            "display(lab.show())\nlab.stop()\nprint('done')",
        ]
    )
    text = _text(cell)
    assert "done" in text and "labkit-viewer" in text
    assert "viser" not in text.replace("labkit-viewer", "") and "Server stopped" not in text
