"""Stopping a kernel whose lab is open in the browser leaves the server's terminal quiet.

What a student sees in the terminal that runs ``labkit course``: JupyterLab's
log, with each kernel's stderr. A notebook opens a lab, its viewer connects
through the notebook server's proxy in chromium, then the kernel is shut
down (as the Kernel menu does, through the REST API) and the page stays
open while the viewer's page tries to reconnect: not one traceback may
appear, and the kernel must exit by itself (not be killed).
"""

from __future__ import annotations

import json
import secrets
import time
import urllib.request

import pytest
from jupyterlab_driver import (
    connected_viewer,
    free_port,
    jupyterlab_cmd,
    kernel_env,
    run_all_cells,
    running,
    wait_for,
    write_first_lab,
)

pytestmark = [pytest.mark.timeout(400), pytest.mark.xdist_group("browser")]


def _api(port: int, token: str, path: str, method: str = "GET"):
    req = urllib.request.Request(f"http://127.0.0.1:{port}/api/{path}?token={token}", method=method)
    with urllib.request.urlopen(req, timeout=60) as reply:
        body = reply.read()
    return json.loads(body) if body else None


def test_a_kernel_with_a_connected_lab_stops_without_a_traceback(browser, tmp_path):
    write_first_lab(tmp_path / "lab.ipynb")
    port, token = free_port(), secrets.token_hex(8)
    log = tmp_path / "server.log"
    with running(
        jupyterlab_cmd(tmp_path, port, token), port, cwd=tmp_path, env=kernel_env(), log=log
    ):
        page = browser.new_page(viewport={"width": 1200, "height": 900})
        try:
            page.goto(f"http://127.0.0.1:{port}/lab/tree/lab.ipynb?token={token}")
            run_all_cells(page, 120)
            connected_viewer(page, 180)
            time.sleep(3.0)  # the lab runs, frames stream to the page
            before = log.read_text(errors="replace")
            (kernel,) = _api(port, token, "kernels")
            _api(port, token, f"kernels/{kernel['id']}", "DELETE")
            wait_for(lambda: not _api(port, token, "kernels"), 30, "the kernel to stop")
            time.sleep(15.0)  # the viewer's page keeps trying to reconnect meanwhile
            after = log.read_text(errors="replace")[len(before) :]
        finally:
            page.close()
    assert "Traceback" not in before, before[-3000:]
    assert "Traceback" not in after and "Exception" not in after, after[-3000:]
    assert "Kernel shutdown" in after
    # A kernel that does not exit in time is killed, and the server says so.
    assert "restarting" not in after.lower() and "kill" not in after.lower(), after[-3000:]
