"""The notebook's viewer frame picks its URL in the browser (labkit.viewer.embed, mode "auto").

S2.2 runs to its first lab in a real JupyterLab, with no JupyterHub variable
and no ``LABKIT_EMBED``, in the two situations the page must tell apart:

* JupyterLab behind ``--ServerApp.base_url=/some/prefix/`` (a remote
  workstation, a tunnel, a cloud notebook): the frame must use
  ``/some/prefix/proxy/<port>/``, which the page computes from where it is
  served;
* JupyterLab without ``jupyter-server-proxy``: the proxy answers 404 and
  the frame falls back to the direct ``http://127.0.0.1:<port>/``.

In both, the link under the frame names the URL the frame uses. The JupyterHub
case is tests/test_jupyterhub.py; LABKIT_EMBED=local is tests/test_browser.py.
"""

from __future__ import annotations

import contextlib
import re
import shutil
from pathlib import Path

import pytest
from jupyterlab_driver import (
    connected_viewer,
    free_port,
    jupyterlab_cmd,
    kernel_env,
    run_all_cells,
    running,
    write_first_lab,
)

from labkit.viewer.headless import CHROMIUM

if not Path(CHROMIUM).exists():
    pytest.skip(f"chromium not found at {CHROMIUM} (apt install chromium)", allow_module_level=True)
sync_api = pytest.importorskip("playwright.sync_api", reason="Playwright for Python is missing")
if shutil.which("jupyter") is None:
    pytest.skip("jupyter is not installed", allow_module_level=True)

pytestmark = [pytest.mark.timeout(300), pytest.mark.xdist_group("browser")]

TOKEN = "labkit-test-token"


@pytest.mark.parametrize(
    ("case", "base_url", "expected"),
    [
        ("behind a base URL", "/some/prefix/", r"{server}/some/prefix/proxy/\d+/"),
        ("without the proxy", "/", r"http://127\.0\.0\.1:\d+/"),
    ],
)
def test_viewer_frame_finds_the_viewer(browser, tmp_path, case, base_url, expected):
    write_first_lab(tmp_path / "lab.ipynb")
    port = free_port()
    server = f"http://127.0.0.1:{port}"
    extra = [f"--ServerApp.base_url={base_url}"]
    if case == "without the proxy":
        config = tmp_path / "no_proxy_config.py"
        config.write_text('c.ServerApp.jpserver_extensions = {"jupyter_server_proxy": False}\n')
        extra.append(f"--config={config}")
    cmd = jupyterlab_cmd(tmp_path, port, TOKEN, *extra)
    with running(cmd, port, cwd=tmp_path, env=kernel_env(), log=tmp_path / "lab.log"):
        page = browser.new_page(viewport={"width": 1200, "height": 900})
        try:
            page.goto(f"{server}{base_url}lab/tree/lab.ipynb?token={TOKEN}")
            run_all_cells(page, timeout_s=120)
            used = connected_viewer(page, timeout_s=120)
            assert re.fullmatch(expected.format(server=re.escape(server)), used), (case, used)
        except BaseException:
            with contextlib.suppress(Exception):
                page.screenshot(path=str(tmp_path / "jupyterlab.png"), timeout=20_000)
            print("screenshot:", tmp_path / "jupyterlab.png")
            raise
        finally:
            page.close()
