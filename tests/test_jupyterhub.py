"""A real JupyterHub on loopback, three students, each running S2.2 to its first lab.

The hub is the course's own ``deploy/jupyterhub/jupyterhub_config.py`` with
the pieces a test machine needs put over it: a local-process spawner
(``SimpleLocalProcessSpawner``: one process per user, homes under a temporary
folder), the dummy authenticator (any password), loopback ports and the
proxy from this repository's ``package.json``. Chromium logs each student in,
runs the notebook in their JupyterLab and checks that their viewer connects
through ``/user/<name>/proxy/<port>/``; then that another student's session,
and a browser with no login, cannot open that viewer.
"""

from __future__ import annotations

import contextlib
import re
import shutil
import sys
from pathlib import Path

import pytest
from jupyterlab_driver import (
    REPO,
    connected_viewer,
    free_port,
    kernel_env,
    run_all_cells,
    running,
    write_first_lab,
)

from labkit.viewer.headless import CHROMIUM
from labkit.viewer.headless import CHROMIUM_ARGS as ARGS

if not Path(CHROMIUM).exists():
    pytest.skip(f"chromium not found at {CHROMIUM} (apt install chromium)", allow_module_level=True)
sync_api = pytest.importorskip("playwright.sync_api", reason="Playwright for Python is missing")
pytest.importorskip("jupyterhub", reason='JupyterHub is missing (pip install -e ".[test]")')

CHP = REPO / "node_modules" / ".bin" / "configurable-http-proxy"
if not CHP.exists() and shutil.which("configurable-http-proxy") is None:
    pytest.skip("configurable-http-proxy is missing (npm ci, see .ci/run)", allow_module_level=True)

RECIPE = REPO / "deploy" / "jupyterhub" / "jupyterhub_config.py"
STUDENTS = ("ada", "grace", "alan")

# Three students with live labs are too heavy beside two busy xdist workers on 2 cores: the
# README's command runs this test in its second pytest call, alone with the book test.
pytestmark = [pytest.mark.timeout(600), pytest.mark.xdist_group("browser"), pytest.mark.hub]


def _hub_config(tmp: Path, hub_port: int) -> Path:
    chp = str(CHP if CHP.exists() else shutil.which("configurable-http-proxy"))
    env = kernel_env(LABKIT_FAST="1")
    keep = {k: env[k] for k in ("PYTHONPATH", "MENAGERIE_ROOT", "LABKIT_FAST") if k in env}
    text = f"""
import os
os.environ["LABKIT_HUB_SPAWNER"] = "local"
os.environ["LABKIT_HUB_EDITION"] = "self-study"
load_subconfig({str(RECIPE)!r})
c = get_config()
c.JupyterHub.spawner_class = "jupyterhub.spawner.SimpleLocalProcessSpawner"
c.SimpleLocalProcessSpawner.home_dir_template = {str(tmp / "home" / "{username}")!r}
c.JupyterHub.authenticator_class = "dummy"
c.JupyterHub.bind_url = "http://127.0.0.1:{hub_port}"
c.JupyterHub.hub_ip = "127.0.0.1"
c.JupyterHub.hub_port = {free_port()}
c.ConfigurableHTTPProxy.api_url = "http://127.0.0.1:{free_port()}"
c.ConfigurableHTTPProxy.command = [{chp!r}]
c.JupyterHub.db_url = "sqlite:///{tmp / "hub.sqlite"}"
c.JupyterHub.cookie_secret_file = {str(tmp / "cookie_secret")!r}
c.Spawner.cmd = [{sys.executable!r}, "-m", "jupyterhub.singleuser"]
c.Spawner.default_url = "/lab"
c.Spawner.args = c.Spawner.args + [
    "--allow-root",  # CI containers run as root
    "--LabApp.news_url=",
    "--LabApp.check_for_updates_class=jupyterlab.NeverCheckForUpdate",
]
c.Spawner.environment.update({keep!r})
"""
    path = tmp / "jupyterhub_config.py"
    path.write_text(text, encoding="utf-8")
    return path


def _log_in(browser, hub: str, name: str):
    context = browser.new_context(viewport={"width": 1200, "height": 900})
    page = context.new_page()
    page.goto(f"{hub}/hub/login")
    page.locator("#username_input").fill(name)
    page.locator("#password_input").fill("any")
    page.locator("#login_submit").click()
    # The hub spawns the server, then sends the student on to their JupyterLab.
    page.wait_for_url(re.compile(rf"/user/{name}/lab"), timeout=120_000)
    return context, page


def test_three_students_on_a_real_jupyterhub(tmp_path):
    hub_port = free_port()
    hub = f"http://127.0.0.1:{hub_port}"
    for name in STUDENTS:  # what the student opens first, beside the copied course
        write_first_lab(tmp_path / "home" / name / "first-lab.ipynb")
    config = _hub_config(tmp_path, hub_port)
    cmd = [sys.executable, "-m", "jupyterhub", "-f", str(config)]
    log = tmp_path / "hub.log"
    with (
        running(cmd, hub_port, cwd=tmp_path, env=kernel_env(), log=log),
        sync_api.sync_playwright() as p,
    ):
        browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=ARGS)
        sessions: dict[str, tuple] = {}
        viewers: dict[str, str] = {}
        try:
            for name in STUDENTS:
                context, page = _log_in(browser, hub, name)
                sessions[name] = (context, page)
                # The recipe copied the course into the student's home.
                course = tmp_path / "home" / name / "labkit-course"
                assert (course / "notebooks" / "00_index.ipynb").is_file()
                assert (course / "exercises" / "ex01_planner_comparison.ipynb").is_file()
                page.goto(f"{hub}/user/{name}/lab/tree/first-lab.ipynb")
                run_all_cells(page, timeout_s=120)
                url = connected_viewer(page, timeout_s=120)
                assert re.fullmatch(rf"{re.escape(hub)}/user/{name}/proxy/\d+/", url), url
                viewers[name] = url

            # A student's own session opens their viewer through the proxy ...
            ada_viewer = viewers["ada"]
            own = sessions["ada"][0].request.get(ada_viewer)
            assert own.ok and "viser" in own.text().lower()
            # ... another student's session is refused by ada's server ...
            other = sessions["grace"][0].request.get(ada_viewer)
            assert other.status == 403, (other.status, other.url)
            # ... and a browser with no login lands on the hub's login page.
            anonymous = browser.new_context()
            stranger = anonymous.request.get(ada_viewer)
            assert "/hub/login" in stranger.url and "viser" not in stranger.text().lower()
            anonymous.close()
        except BaseException as exc:
            print("failed:", repr(exc)[:2000])
            for name, (_, page) in sessions.items():
                with contextlib.suppress(Exception):
                    page.screenshot(path=str(tmp_path / f"{name}.png"), timeout=60_000)
            print("hub log and screenshots in", tmp_path)
            raise
        finally:
            for context, _ in sessions.values():
                context.close()
            browser.close()
