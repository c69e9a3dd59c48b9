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

Usage::

    python bench/viewer.py [--frames 300] [--blocks 4] [--seconds 10] [--no-browser]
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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--blocks", type=int, default=4)
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--no-browser", action="store_true")
    args = ap.parse_args()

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


if __name__ == "__main__":
    main()
