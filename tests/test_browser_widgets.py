"""Showing a lab's ipywidgets panel in JupyterLab changes no parameter and logs nothing.

ipywidgets' sliders are drawn by noUiSlider in the browser, which snapped a
value to its step grid when drawn and sent the snapped value back: in S2.6,
showing ``lab.widgets()`` moved ``pos_stiffness`` 300 -> 301.995 and
``push_force`` 40 -> 40.1 and logged three parameter changes. Headless
(no browser) nothing is drawn, so only a browser can see it.

The notebook opens three labs with log-scale sliders, linear sliders, a
checkbox and dropdowns (``impedance-push``, ``opspace``, ``mpc``), starts their
simulations (the thread that applies and logs parameter changes) and shows
each lab's panel; a kernel thread writes every parameter (``float.hex``, bit
for bit) and every logged event to a file twice a second. The test reads the
file after the panels are drawn and again after a page reload (the widgets
reconnect and are drawn again), and compares with the values before.
"""

from __future__ import annotations

import json
import shutil
import time
from pathlib import Path

import pytest
from jupyterlab_driver import (
    free_port,
    jupyterlab_cmd,
    kernel_env,
    run_all_cells,
    running,
    wait_for,
)

from labkit.viewer.headless import CHROMIUM

if not Path(CHROMIUM).exists():
    pytest.skip(f"chromium not found at {CHROMIUM} (apt install chromium)", allow_module_level=True)
sync_api = pytest.importorskip("playwright.sync_api", reason="Playwright for Python is missing")
nbformat = pytest.importorskip("nbformat")
if shutil.which("jupyter") is None:
    pytest.skip("jupyter is not installed", allow_module_level=True)

pytestmark = [pytest.mark.timeout(300), pytest.mark.xdist_group("browser")]

TOKEN = "labkit-test-token"
LABS = {"impedance-push": {}, "opspace": {}, "mpc": {"task": "cartpole-balance"}}

_SETUP = """
import json, threading, time
import labkit.labs

LABS = {labs!r}
DUMP = {dump!r}

def exact(v):  # bit for bit: floats as hex
    return float(v).hex() if isinstance(v, float) else repr(v)

opened = {{}}
for name, options in LABS.items():
    lab = labkit.labs.open(name, serve=False, speed=0.05, **options)  # slow: kind to 2 cores
    lab.session.start()  # the thread that applies (and logs) parameter changes
    opened[name] = lab

def dump():
    while True:
        state = {{
            name: {{
                "params": {{k: exact(v) for k, v in lab.params.as_dict().items()}},
                "events": [e["kind"] + " " + e["name"] for e in lab.session.events],
                "time": lab.session.time,
            }}
            for name, lab in opened.items()
        }}
        with open(DUMP + ".tmp", "w") as f:
            json.dump(state, f)
        import os; os.replace(DUMP + ".tmp", DUMP)
        time.sleep(0.5)

threading.Thread(target=dump, daemon=True).start()
"""


def _notebook(path: Path, dump: Path) -> None:
    cells = [nbformat.v4.new_code_cell(_SETUP.format(labs=LABS, dump=str(dump)))]
    for name in LABS:
        cells.append(nbformat.v4.new_code_cell(f"display(opened[{name!r}].widgets())"))
    nb = nbformat.v4.new_notebook(cells=cells)
    nb.metadata["kernelspec"] = {
        "name": "python3",
        "display_name": "Python 3 (ipykernel)",
        "language": "python",
    }
    nbformat.write(nb, path)


def _saved(root: Path) -> str:
    return (root / "widgets.ipynb").read_text()


def _state(dump: Path, after: float) -> dict:
    """The kernel's dump once the simulations have run past sim time ``after``."""

    def ready():
        if not dump.is_file():
            return None
        state = json.loads(dump.read_text())
        return state if all(s["time"] > after for s in state.values()) else None

    return wait_for(ready, 120, f"the kernel's dump past t = {after}", poll=0.5)


def test_showing_and_redrawing_widgets_changes_no_parameter(browser, tmp_path):
    dump = tmp_path / "params.json"
    _notebook(tmp_path / "widgets.ipynb", dump)
    port = free_port()
    cmd = jupyterlab_cmd(tmp_path, port, TOKEN)
    with running(cmd, port, cwd=tmp_path, env=kernel_env(), log=tmp_path / "lab.log"):
        page = browser.new_page(viewport={"width": 1200, "height": 1400})
        page.set_default_timeout(90_000)
        try:
            page.goto(f"http://127.0.0.1:{port}/lab/tree/widgets.ipynb?token={TOKEN}")
            run_all_cells(page, timeout_s=60)
            before = _state(dump, 0.0)
            # impedance-push 4 sliders, opspace 4, mpc: horizon, weights, planner settings ...
            sliders, errors = (
                page.locator(".widget-slider"),
                page.locator(".jp-RenderedText[data-mime-type='application/vnd.jupyter.error']"),
            )

            def drawn() -> bool:
                assert errors.count() == 0, errors.first.inner_text()
                return sliders.count() >= 12

            wait_for(drawn, 90, "the panels' sliders to be drawn")
            assert page.locator(".widget-dropdown").count() >= 2  # form, planner, ...
            drawn_at = max(s["time"] for s in _state(dump, 0.0).values())
            time.sleep(3.0)  # the browser's echo, if any, has reached the kernel by now
            shown = _state(dump, drawn_at)

            # Save (the outputs name the widget models), reload: the views are drawn
            # again and reconnect to the kernel's models.
            page.locator(".jp-Notebook").first.click()
            page.keyboard.press("Control+s")
            wait_for(
                lambda: "application/vnd.jupyter.widget-view+json" in _saved(tmp_path),
                30,
                "the save",
            )
            page.reload()
            page.locator(".widget-slider").nth(11).wait_for(timeout=90_000)
            time.sleep(3.0)
            redrawn = _state(dump, max(s["time"] for s in shown.values()))
        except BaseException:
            page.screenshot(path=str(tmp_path / "widgets.png"), full_page=True)
            print("screenshot:", tmp_path / "widgets.png")
            raise
        finally:
            page.close()
    for name in LABS:
        for when, state in (("shown", shown), ("redrawn", redrawn)):
            assert state[name]["params"] == before[name]["params"], (
                f"{name}: {when} widgets changed parameters: "
                + str(
                    {
                        k: (float.fromhex(v) if "0x" in v else v)
                        for k, v in state[name]["params"].items()
                        if v != before[name]["params"][k]
                    }
                )
            )
            logged = state[name]["events"][len(before[name]["events"]) :]
            assert logged == [], f"{name}: {when} widgets logged {logged}"
