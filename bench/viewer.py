"""Viewer benchmark: per-frame sync time vs mjviser, and a lab's real-time factor.

Everything is measured in one run, on the same machine, and printed as
ratios (docs/architecture.md, section 6):

1. Per-frame scene sync time of labkit's :class:`~labkit.viewer.SceneBridge`
   and of mjviser's ``ViserMujocoScene.update_from_mjdata`` on the built-in
   Panda scene and on the Menagerie Panda (``MENAGERIE_ROOT``, default
   ``../shared/menagerie`` beside the checkout), without a client and with a connected
   headless client (a websocket that drains every message), as a fraction
   of the 1/60 s frame period and as the ratio mjviser / labkit. The two
   are measured in alternating blocks so machine noise hits both alike.
2. The real-time factor of the ``opspace`` lab with one real browser
   (headless chromium through Playwright, software WebGL on these
   machines) connected, the viewer's render time per frame as a fraction
   of its frame period, and as reference the same lab's RTF with no
   viewer at all (on a loaded 2-core machine the pacing, not the viewer,
   sets the ceiling).
3. The time from Shift+Enter on S2.2's first lab cell in JupyterLab to the
   viewer frame's first rendered frame of the whole scene (three.js's own
   frame and triangle counters, read in the frame), the median of
   ``--runs`` runs, each in a fresh kernel; as reference, in the same run,
   the same lab opened in a plain tab (address typed, lab already
   running), and the ratio notebook / plain tab. It prints the machine's
   load and the browser's WebGL renderer (SwiftShader: software WebGL).

Usage::

    python bench/viewer.py [--frames 300] [--blocks 4] [--seconds 10] [--no-browser]
                           [--runs 3] [--first-frame-only]
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from pathlib import Path

import mujoco
import numpy as np
import viser

from labkit.viewer.headless import CHROMIUM, CHROMIUM_ARGS, HeadlessClient

FRAME = 1.0 / 60.0
REPO = Path(__file__).resolve().parents[1]


def _server() -> viser.ViserServer:
    import contextlib
    import io

    with contextlib.redirect_stdout(io.StringIO()):
        return viser.ViserServer(host="127.0.0.1", port=0, verbose=False)


def _trajectory(
    model: mujoco.MjModel, n: int
) -> list[tuple[np.ndarray, np.ndarray, mujoco.MjData]]:
    """Precomputed frames (so kinematics is not part of either timing)."""
    frames = []
    q0 = model.qpos0.copy()
    for i in range(n):
        d = mujoco.MjData(model)
        d.qpos[:] = q0
        k = min(7, model.nq)
        d.qpos[:k] += 0.4 * np.sin(0.05 * i + np.arange(k))
        mujoco.mj_kinematics(model, d)
        frames.append((d.xpos.copy(), d.xquat.copy(), d))
    return frames


def bench_sync(name: str, model: mujoco.MjModel, frames: int, blocks: int) -> dict:
    """Median per-frame sync time (s) of labkit and mjviser, without and with a client."""
    import mjviser

    from labkit.viewer.scene import SceneBridge

    traj = _trajectory(model, frames)
    s_lab, s_mjv = _server(), _server()
    try:
        bridge = SceneBridge(s_lab, model)
        scene = mjviser.ViserMujocoScene(s_mjv, model, 1)
        out = {}
        for label in ("no client", "client"):
            clients = []
            if label == "client":
                clients = [HeadlessClient(s_lab.get_port()), HeadlessClient(s_mjv.get_port())]
                time.sleep(1.0)  # initial scene transfer
            t_lab, t_mjv = [], []
            for _ in range(blocks):
                for xpos, xquat, _d in traj:
                    t0 = time.perf_counter()
                    bridge.update(xpos, xquat)
                    t_lab.append(time.perf_counter() - t0)
                for _xpos, _xquat, d in traj:
                    t0 = time.perf_counter()
                    scene.update_from_mjdata(d)
                    t_mjv.append(time.perf_counter() - t0)
            for c in clients:
                c.close()
            out[label] = (statistics.median(t_lab), statistics.median(t_mjv))
        out["handles"] = (bridge.n_handles, len(scene._mesh_groups))
        return out
    finally:
        s_lab.stop()
        s_mjv.stop()


def bench_lab_rtf_headless(seconds: float) -> float:
    """Reference: RTF of the same lab's session running with no viewer at all."""
    from labkit import labs

    lab = labs.open("opspace", serve=False)
    try:
        lab.session.start()
        time.sleep(1.5)
        s0, w0 = lab.session.time, time.perf_counter()
        time.sleep(seconds)
        return (lab.session.time - s0) / (time.perf_counter() - w0)
    finally:
        lab.stop()


def bench_lab_rtf(seconds: float, render_hz: float = 60.0) -> dict:
    """RTF of the opspace lab with one headless chromium tab connected."""
    from playwright.sync_api import sync_playwright

    from labkit import labs

    lab = labs.open("opspace", render_hz=render_hz)
    try:
        with sync_playwright() as p:
            browser = p.chromium.launch(
                executable_path=CHROMIUM,
                headless=True,
                args=CHROMIUM_ARGS,
            )
            page = browser.new_page(viewport={"width": 960, "height": 640})
            page.goto(lab.url)
            page.get_by_role("button", name="Pause").wait_for(timeout=60_000)
            time.sleep(3.0)  # let the page finish loading assets
            lab.viewer.frame_times.clear()
            s0, w0, lost0 = lab.session.time, time.perf_counter(), lab.session.lost_time
            time.sleep(seconds)
            s1, w1, lost1 = lab.session.time, time.perf_counter(), lab.session.lost_time
            stats = lab.viewer.frame_stats()
            clients = len(lab.viewer.server.get_clients())
            browser.close()
        return {"rtf": (s1 - s0) / (w1 - w0), "clients": clients, "lost_s": lost1 - lost0, **stats}
    finally:
        lab.stop()


#: In the viewer's page: three.js's frame count and the triangles of its last frame.
_FRAME_JS = (
    "() => { const i = window.__viserTestpoints?.rendererInfo?.render; "
    "return i ? [i.frame, i.triangles] : null; }"
)
#: In a page: the WebGL renderer string ("SwiftShader" means software WebGL).
_RENDERER_JS = """() => { const gl = document.createElement('canvas').getContext('webgl');
  if (!gl) return 'no WebGL';
  const ext = gl.getExtension('WEBGL_debug_renderer_info');
  return ext ? gl.getParameter(ext.UNMASKED_RENDERER_WEBGL) : gl.getParameter(gl.RENDERER); }"""


def _first_frame(frame_of, t0: float, timeout_s: float, settle_s: float = 4.0) -> dict:
    """Seconds from ``t0`` to the first rendered frame, and to the first with the whole scene.

    ``frame_of()`` returns the viewer's frame (a Playwright frame or page) or
    None while there is none yet. "The whole scene": the first frame drawing
    at least 90 % of the most triangles any frame drew in the ``settle_s``
    seconds after the first (the meshes arrive over the websocket one by one).
    """
    seen: list[tuple[float, int, int]] = []
    deadline = t0 + timeout_s
    while time.perf_counter() < deadline:
        frame = frame_of()
        info = None
        if frame is not None:
            try:
                info = frame.evaluate(_FRAME_JS)
            except Exception:  # the frame is navigating; try again
                info = None
        now = time.perf_counter()
        if info is not None and info[0] > 0:
            seen.append((now - t0, int(info[0]), int(info[1])))
            if now - t0 - seen[0][0] > settle_s:
                break
        time.sleep(0.05)
    if not seen:
        raise TimeoutError(f"no rendered frame within {timeout_s:.0f} s")
    most = max(tri for _, _, tri in seen)
    whole = next(t for t, _, tri in seen if tri >= 0.9 * most)
    return {"first_s": seen[0][0], "scene_s": whole, "triangles": most}


def bench_first_frame_plain(browser, lab_name: str) -> dict:
    """Reference: a plain tab typed to a running lab's address, to its first frame."""
    from labkit import labs

    lab = labs.open(lab_name)
    try:
        page = browser.new_page(viewport={"width": 1200, "height": 900})
        try:
            t0 = time.perf_counter()
            page.goto(lab.url)
            return _first_frame(lambda: page, t0, timeout_s=300)
        finally:
            page.close()
    finally:
        lab.stop()


def bench_first_frame_notebook(browser, runs: int) -> list[dict]:
    """Shift+Enter on S2.2's first lab cell in JupyterLab to the frame's first frame."""
    import json
    import sys
    import tempfile
    import urllib.request

    import nbformat

    sys.path.insert(0, str(REPO / "tests"))
    from jupyterlab_driver import free_port, jupyterlab_cmd, kernel_env, running, write_first_lab

    token = "labkit-bench-token"
    out = []
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        nb = nbformat.read(write_first_lab(root / "first.ipynb"), as_version=4)
        code = [c for c in nb.cells if c.cell_type == "code"]
        # Two cells: everything before the lab (kernel start, imports: not timed), the lab.
        nb.cells = [
            nbformat.v4.new_code_cell("\n".join(c.source for c in code[:-1])),
            nbformat.v4.new_code_cell(code[-1].source),
        ]
        for i in range(runs):  # one notebook per run: each gets a fresh kernel
            nbformat.write(nb, root / f"run{i}.ipynb")
        port = free_port()
        base = f"http://127.0.0.1:{port}"
        cmd = jupyterlab_cmd(root, port, token)
        env = kernel_env()
        with running(cmd, port, cwd=root, env=env, log=root / "lab.log", listen_timeout=300):
            for i in range(runs):
                page = browser.new_page(viewport={"width": 1200, "height": 900})
                try:
                    # ?reset: no notebook of an earlier run restored from the saved workspace.
                    page.goto(f"{base}/lab/tree/run{i}.ipynb?reset&token={token}")
                    page.locator(".jp-Notebook:visible").first.wait_for(timeout=120_000)
                    select = page.get_by_role("button", name="Select", exact=True)
                    try:  # JupyterLab may ask which kernel to start
                        select.wait_for(timeout=8_000)
                        select.click()
                    except Exception:
                        pass
                    page.get_by_text("Python 3 (ipykernel) | Idle").wait_for(timeout=120_000)
                    # As a student does: click into the set-up cell, Shift+Enter (it runs,
                    # the lab cell becomes the active one).
                    cells = page.locator(".jp-Notebook:visible .jp-Cell")
                    cells.nth(0).locator(".cm-content").click(timeout=120_000)
                    page.keyboard.press("Shift+Enter")
                    cells.nth(0).locator(".jp-InputPrompt", has_text="[1]").wait_for(
                        state="attached", timeout=120_000
                    )
                    page.get_by_text("Python 3 (ipykernel) | Idle").wait_for(timeout=120_000)
                    active = page.evaluate(
                        "() => [...document.querySelectorAll('.jp-Notebook .jp-Cell')]"
                        ".filter(c => c.offsetParent !== null)"
                        ".findIndex(c => c.classList.contains('jp-mod-active'))"
                    )
                    if active != 1:
                        raise RuntimeError(f"the lab cell is not the active cell ({active})")
                    cells.nth(1).locator(".cm-content").click(timeout=120_000)
                    t0 = time.perf_counter()
                    page.keyboard.press("Shift+Enter")

                    def viewer_frame(page=page):
                        el = page.query_selector(".labkit-viewer iframe")
                        return el.content_frame() if el is not None else None

                    out.append(_first_frame(viewer_frame, t0, timeout_s=300))
                finally:
                    page.close()
                    # Stop this run's kernel (and its lab) before the next run.
                    req = urllib.request.Request(f"{base}/api/sessions?token={token}")
                    for sess in json.load(urllib.request.urlopen(req, timeout=30)):
                        urllib.request.urlopen(
                            urllib.request.Request(
                                f"{base}/api/sessions/{sess['id']}?token={token}",
                                method="DELETE",
                            ),
                            timeout=30,
                        )
    return out


def report_first_frame(runs: int) -> None:
    """Print the Shift+Enter-to-first-frame medians, the plain-tab reference and the load."""
    from playwright.sync_api import sync_playwright

    load0 = os.getloadavg()
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=CHROMIUM_ARGS)
        try:
            probe = browser.new_page()
            renderer = probe.evaluate(_RENDERER_JS)
            probe.close()
            nb = bench_first_frame_notebook(browser, runs)
            plain = [bench_first_frame_plain(browser, "diffik") for _ in range(runs)]
        finally:
            browser.close()
    load1 = os.getloadavg()
    cores = os.cpu_count()
    print(
        f"first frame, {runs} runs each; WebGL renderer: {renderer}; load average "
        f"{load0[0]:.1f} before, {load1[0]:.1f} after, on {cores} cores"
    )
    for label, rows in (("Shift+Enter in JupyterLab (S2.2 diffik)", nb), ("plain tab", plain)):
        first = statistics.median(r["first_s"] for r in rows)
        scene = statistics.median(r["scene_s"] for r in rows)
        each = ", ".join(f"{r['scene_s']:.1f}" for r in rows)
        print(
            f"  {label:42s} first frame {first:6.1f} s, whole scene {scene:6.1f} s "
            f"median (runs: {each} s)"
        )
    ratio = statistics.median(r["scene_s"] for r in nb) / statistics.median(
        r["scene_s"] for r in plain
    )
    print(f"  notebook / plain tab (whole scene): {ratio:.2f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--blocks", type=int, default=4)
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--no-browser", action="store_true")
    ap.add_argument("--runs", type=int, default=3, help="first-frame runs (median)")
    ap.add_argument("--first-frame-only", action="store_true")
    args = ap.parse_args()
    if args.runs < 1:
        ap.error(f"--runs must be at least 1 (got {args.runs})")
    if args.first_frame_only:
        report_first_frame(args.runs)
        return

    from labkit import models

    scenes = [("built-in panda_scene", models.load("panda_scene"))]
    root = Path(os.environ.get("MENAGERIE_ROOT", REPO.parent / "shared" / "menagerie"))
    xml = root / "franka_emika_panda" / "scene.xml"
    if xml.exists():
        scenes.append(("Menagerie franka_emika_panda", mujoco.MjModel.from_xml_path(str(xml))))
    else:
        print(f"(Menagerie Panda not found at {xml}; skipped)")

    print(f"viser {viser.__version__}, mujoco {mujoco.__version__}; frame period 1/60 s")
    print(
        f"{'scene':30s} {'client':10s} {'labkit ms':>10s} {'mjviser ms':>11s} "
        f"{'labkit/frame':>13s} {'mjviser/frame':>14s} {'speed-up':>9s}"
    )
    for name, model in scenes:
        res = bench_sync(name, model, args.frames, args.blocks)
        for label in ("no client", "client"):
            lab_t, mjv_t = res[label]
            print(
                f"{name:30s} {label:10s} {lab_t * 1e3:10.3f} {mjv_t * 1e3:11.3f} "
                f"{lab_t / FRAME:12.2%} {mjv_t / FRAME:13.2%} {mjv_t / lab_t:8.1f}x"
            )
        print(
            f"{'':30s} handles: labkit {res['handles'][0]}, mjviser mesh groups "
            f"{res['handles'][1]} (ngeom {model.ngeom})"
        )
    if not args.no_browser:
        try:
            ref = bench_lab_rtf_headless(args.seconds)
            r = bench_lab_rtf(args.seconds)
        except Exception as exc:  # no chromium / playwright: say so, keep the ratios
            print(f"lab RTF with a browser: skipped ({type(exc).__name__}: {exc})")
        else:
            print(
                f"opspace lab, {r['clients']} headless chromium tab: real-time factor "
                f"{r['rtf']:.3f} over {args.seconds:.0f} s (pacing gave up "
                f"{r['lost_s']:.2f} s after stalls); viewer render "
                f"{r['median_s'] * 1e3:.2f} ms median ({r['fraction']:.1%} of its 1/60 s "
                f"frame), p95 {r['p95_s'] * 1e3:.2f} ms, {int(r['frames'])} frames"
            )
            print(
                f"same lab without any viewer (reference): real-time factor {ref:.3f}; "
                f"with the browser / without: {r['rtf'] / ref:.3f}"
            )
        report_first_frame(args.runs)


if __name__ == "__main__":
    main()
