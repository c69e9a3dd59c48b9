"""Drive JupyterLab in chromium as a student does: open a notebook, run it, find the viewer.

Shared by the browser tests that run a course notebook inside JupyterLab
(a plain server, one behind a base URL, and JupyterHub's single-user servers).
"""

from __future__ import annotations

import contextlib
import os
import re
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from urllib.parse import urljoin

REPO = Path(__file__).resolve().parents[1]
S2_2 = REPO / "notebooks" / "S2_02_mjctrl_controllers.ipynb"


def wait_for(cond, timeout: float, what: str, poll: float = 0.1):
    """Poll ``cond()`` until it is truthy; return its value or fail naming ``what``."""
    deadline = time.time() + timeout
    while time.time() < deadline:
        value = cond()
        if value:
            return value
        time.sleep(poll)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


def free_port() -> int:
    """A TCP port free on 127.0.0.1 right now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def listening(port: int) -> bool:
    """True when something accepts connections on 127.0.0.1:``port``."""
    with socket.socket() as s:
        return s.connect_ex(("127.0.0.1", port)) == 0


def write_first_lab(dest: Path, source: Path = S2_2) -> Path:
    """Write ``source`` cut after its first live-lab cell (what a student runs first)."""
    import nbformat

    nb = nbformat.read(source, as_version=4)
    first_lab = next(
        i for i, c in enumerate(nb.cells) if c.cell_type == "code" and "labs.open(" in c.source
    )
    nb.cells = nb.cells[: first_lab + 1]
    nb.metadata["kernelspec"] = {
        "name": "python3",
        "display_name": "Python 3 (ipykernel)",
        "language": "python",
    }
    dest.parent.mkdir(parents=True, exist_ok=True)
    nbformat.write(nb, dest)
    return dest


def kernel_env(**extra: str) -> dict[str, str]:
    """This process's environment for a kernel that imports this checkout's labkit."""
    env = dict(os.environ)
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    unset = (
        "JUPYTERHUB_SERVICE_PREFIX",
        "LABKIT_EMBED",
        "LABKIT_PROXY_PREFIX",
        "LABKIT_BOOK_DIR",
        "LABKIT_LAB_SECONDS",  # a browser test drives its lab for as long as it needs
    )
    for key in unset:
        env.pop(key, None)
    env.update(extra)
    return env


@contextlib.contextmanager
def running(
    cmd: list[str],
    port: int,
    *,
    cwd: Path,
    env: dict[str, str],
    log: Path,
    listen_timeout: float = 60,
) -> Iterator:
    """Run ``cmd`` until the block ends; wait until it listens on ``port``."""
    with open(log, "wb") as out:
        proc = subprocess.Popen(cmd, cwd=cwd, env=env, stdout=out, stderr=subprocess.STDOUT)
        try:
            wait_for(
                lambda: listening(port) or proc.poll() is not None,
                listen_timeout,
                f"{cmd[2]} to listen",
            )
            if proc.poll() is not None:
                raise AssertionError(f"{' '.join(cmd[:3])} exited: {log.read_text()[-2000:]}")
            yield proc
        finally:
            proc.terminate()
            try:
                proc.wait(15)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(5)


def jupyterlab_cmd(root: Path, port: int, token: str, *extra: str) -> list[str]:
    """The command line of a quiet JupyterLab on 127.0.0.1:``port``."""
    return [
        sys.executable,
        "-m",
        "jupyter",
        "lab",
        "--no-browser",
        f"--port={port}",
        "--ServerApp.ip=127.0.0.1",
        f"--IdentityProvider.token={token}",
        "--allow-root",  # CI containers run as root
        "--ServerApp.port_retries=0",
        f"--ServerApp.root_dir={root}",
        "--LabApp.news_url=",
        "--LabApp.check_for_updates_class=jupyterlab.NeverCheckForUpdate",
        *extra,
    ]


def run_all_cells(page, timeout_s: float = 60) -> None:
    """With a notebook open in ``page``: take the proposed kernel, wait idle, Run All."""
    from playwright.sync_api import TimeoutError as PlaywrightTimeout

    page.locator(".jp-Notebook").first.wait_for(timeout=timeout_s * 1000)
    select = page.get_by_role("button", name="Select", exact=True)
    try:  # JupyterLab may ask which kernel to start
        select.wait_for(timeout=8_000)
        select.click()
    except PlaywrightTimeout:
        pass
    page.get_by_text("Python 3 (ipykernel) | Idle").wait_for(timeout=timeout_s * 1000)
    page.get_by_role("menuitem", name="Run", exact=True).click()
    page.get_by_text("Run All Cells", exact=True).click()


def connected_viewer(page, timeout_s: float = 60) -> str:
    """Wait for the notebook's viewer iframe to connect; return the URL it uses.

    Also checks that the link under the frame names that same URL.
    """
    output = page.locator(".labkit-viewer").first
    output.wait_for(timeout=timeout_s * 1000)
    src = wait_for(
        lambda: output.locator("iframe").get_attribute("src"), timeout_s, "the viewer frame's URL"
    )
    link = output.locator("a")
    assert link.get_attribute("href") == src and link.inner_text().strip() == src
    frame = page.frame_locator(".labkit-viewer iframe").first
    # The panel (docked beside the scene, open) gets its buttons from the server
    # over the websocket: a Pause button means connected. Attached, not visible:
    # a busy software renderer may lay the panel out late.
    pause = frame.locator("button").filter(has_text=re.compile(r"^\s*(Pause|Resume|暂停|继续)\s*$"))
    pause.first.wait_for(state="attached", timeout=timeout_s * 1000)
    return urljoin(page.url, src)
