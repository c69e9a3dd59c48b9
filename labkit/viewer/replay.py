"""Replay an episode log in the viewer (``labkit replay LOG``).

:class:`ReplaySource` plays a log's states on a private ``MjData`` and offers
the part of the :class:`labkit.sim.Session` interface the viewer uses
(:class:`labkit.sim.ViewedSession`: snapshots, pause / step / reset,
parameters), so the same
:class:`~labkit.viewer.Viewer`, panels and overlays show recorded episodes.
Its parameters: ``speed`` (playback factor), ``t`` (the timeline: drag it to
seek) and ``loop``.
"""

from __future__ import annotations

import contextlib
import threading
import time
from collections.abc import Callable
from typing import Any

import mujoco
import numpy as np

from labkit.fast import lab_wall_limit
from labkit.i18n import t
from labkit.i18n.fonts import tl
from labkit.params import ParamSet, bool_param, float_param
from labkit.sim.snapshot import Snapshot, SnapshotPublisher, take_snapshot


class ReplaySource:
    """A log played back in real time, looking like a session to the viewer.

    Parameters
    ----------
    log
        An :class:`labkit.log.EpisodeLog` or a path.
    allow_mismatch
        Replay on a model whose hash differs from the log's.
    fps
        Snapshots per wall second.
    """

    def __init__(self, log: Any, *, allow_mismatch: bool = False, fps: float = 60.0) -> None:
        from labkit.log.replay import StateReplay

        self.replay = StateReplay(log, allow_mismatch=allow_mismatch)
        self.log = self.replay.log
        self.model: mujoco.MjModel = self.replay.model
        self.timestep = float(self.model.opt.timestep)
        self.clock = np.asarray(self.replay.clock, dtype=float)
        t0, t1 = (float(self.clock[0]), float(self.clock[-1])) if len(self.clock) else (0, 0)
        self.t0, self.t1 = t0, max(t1, t0 + 1e-6)
        self.params = ParamSet(
            [
                float_param("speed", 1.0, 0.05, 4.0, log=True, doc="playback speed"),
                float_param("t", t0, t0, self.t1, unit="s", doc="timeline: drag to seek"),
                bool_param("loop", True, doc="start over at the end"),
            ]
        )
        self.events = list(self.log.events)
        self.error: str | None = None
        self.fps = float(fps)
        self._paused = False
        self._index = 0
        self._seek: float | None = None
        self._steps = 0
        self.publisher = SnapshotPublisher()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._last_t_param = 0.0
        self.data = self.replay.seek(0) if self.log.T else mujoco.MjData(self.model)
        self._publish()

    # -- the session interface the viewer uses ------------------------------

    @property
    def paused(self) -> bool:
        """True while playback holds still."""
        return self._paused

    @property
    def running(self) -> bool:
        """True while the playback thread is alive."""
        return self._thread is not None and self._thread.is_alive()

    @property
    def time(self) -> float:
        """Sim time of the current row."""
        return float(self.snapshot().time)

    def start(self) -> ReplaySource:
        """Start playback in a background thread (idempotent)."""
        if not self.running:
            self._stop.clear()
            self._thread = threading.Thread(target=self._loop, name="labkit-replay", daemon=True)
            self._thread.start()
        return self

    def stop(self, timeout: float = 5.0) -> None:
        """Stop playback."""
        self._stop.set()
        t = self._thread
        if t is not None and t is not threading.current_thread():
            t.join(timeout)
        self._thread = None

    def pause(self) -> int:
        """Hold the current row."""
        self._paused = True
        return 0

    def resume(self) -> int:
        """Continue playing."""
        self._paused = False
        return 0

    def toggle_pause(self) -> int:
        """Pause when playing, play when paused."""
        self._paused = not self._paused
        return 0

    def step_once(self, n: int = 1) -> int:
        """Advance ``n`` rows (pauses playback)."""
        self._paused = True
        self._steps += max(1, int(n))
        return 0

    def reset(self, keyframe: Any = None) -> int:
        """Go back to the first row."""
        self._seek = self.t0
        return 0

    def set_param(self, name: str, value: Any) -> int:
        """Change ``speed`` / ``loop``, or seek with ``t``."""
        v = self.params.validate(name, value)
        if name == "t":
            self._seek = float(v)
        self.params.set(name, v)
        return 0

    def push(self, *args: Any, **kwargs: Any) -> int:  # pragma: no cover - no physics
        """A replay has no physics to push; ignored."""
        return 0

    def set_mocap(self, body: str, pos: Any = None, quat: Any = None) -> int:
        """A replay shows the recorded targets; a drag is ignored."""
        return 0

    def snapshot(self) -> Snapshot:
        """The latest snapshot."""
        snap = self.publisher.latest()
        assert snap is not None  # published at construction
        return snap

    def wait_snapshot(
        self, after_version: int | None = None, timeout: float | None = None
    ) -> Snapshot:
        """Block until a snapshot newer than ``after_version`` exists (or timeout).

        ``None``: the next frame while playing, the latest at once while paused.
        """
        if after_version is None:
            if self._paused or not self.running:
                return self.snapshot()
            after_version = self.snapshot().version
        snap = self.publisher.wait(after_version, timeout)
        assert snap is not None
        return snap

    def subscribe(self, fn: Callable[[Snapshot], None]) -> Callable[[], None]:
        """Call ``fn(snapshot)`` in the playback thread after each publish."""
        return self.publisher.subscribe(fn)

    # -- playback -----------------------------------------------------------

    def _loop(self) -> None:
        period = 1.0 / self.fps
        last = time.perf_counter()
        t_play = float(self.clock[self._index]) if len(self.clock) else 0.0
        while not self._stop.is_set():
            now = time.perf_counter()
            dt, last = now - last, now
            n = self.log.T
            moved = False
            if n == 0:
                self._stop.wait(period)
                continue
            if self._seek is not None:
                t_play, self._seek = self._seek, None
                self._index = self.replay.index_at(t_play)
                moved = True
            elif self._steps:
                self._index = min(self._index + self._steps, n - 1)
                self._steps = 0
                t_play = float(self.clock[self._index])
                moved = True
            elif not self._paused:
                t_play += dt * float(self.params["speed"])
                if t_play > self.t1:
                    if self.params["loop"]:
                        t_play = self.t0
                    else:
                        t_play, self._paused = self.t1, True
                i = self.replay.index_at(t_play)
                moved = i != self._index
                self._index = i
            if moved:
                self.data = self.replay.seek(self._index)
                self._publish()
                if now - self._last_t_param > 0.25:  # the timeline slider follows, slowly
                    self._last_t_param = now
                    with contextlib.suppress(Exception):
                        self.params.set("t", float(np.clip(t_play, self.t0, self.t1)))
            self._stop.wait(period)

    def _publish(self) -> None:
        d, speed = self.data, float(self.params["speed"])
        self.publisher.publish(
            lambda version: take_snapshot(
                d,
                d,  # StateReplay.seek forwards the state: its kinematics are current
                version=version,
                step=self._index,
                quantities={},
                params=self.params.as_dict(),
                paused=self._paused,
                rtf=speed if not self._paused else 0.0,
                speed=speed,
                error=self.error,
                xfrc_applied=np.zeros((self.model.nbody, 6)),
            )
        )


def replay_log(
    log: Any,
    *,
    control: bool = False,
    host: str | None = None,
    port: int | None = None,
    allow_mismatch: bool = False,
    block: bool = True,
    sites: Any = None,
) -> Any:
    """Show an episode log in the browser viewer (``labkit replay LOG``).

    Parameters
    ----------
    log
        An :class:`labkit.log.EpisodeLog` or a path.
    control
        First re-simulate the log from its controls and print whether the
        replay is bit-exact (the states shown are the logged ones; they are
        the same when it is).
    host, port
        Viewer address (default 127.0.0.1 and a free port).
    allow_mismatch
        Replay on a model whose hash differs from the log's.
    block
        Serve until Ctrl-C and return an exit code (the CLI); ``False``
        returns the running :class:`~labkit.viewer.Viewer` (notebooks; call
        ``viewer.stop()`` and ``viewer.session.stop()`` when done).
    sites
        Site names to draw coordinate axes at (a tool and its target frame),
        as :class:`~labkit.viewer.Viewer`'s ``sites``; ``None``: none.
    """
    from labkit.viewer.app import Viewer

    code = 0
    if control:
        from labkit.log.replay import control_replay

        res = control_replay(log, allow_mismatch=allow_mismatch)
        print(res.message(), flush=True)
        code = 0 if res.exact else 1
    source = ReplaySource(log, allow_mismatch=allow_mismatch)
    name = source.log.meta.get("lab") or source.log.meta.get("model") or "log"
    title = tl("replay · {name}", name=name)  # the viewer's heading, in the label language
    try:
        viewer = Viewer(
            source, host=host, port=port, title=title, target=None, start=True, sites=sites
        )
    except BaseException:
        source.stop()
        raise
    source.start()
    limit = lab_wall_limit()
    if limit is not None:  # under the test harness: play a while, then rest (as labs do)
        timer = threading.Timer(limit, source.stop)
        timer.daemon = True
        timer.start()
    if not block:
        return viewer
    print(t("labkit replay: open {url} in a browser (Ctrl-C to stop)", url=viewer.url), flush=True)
    try:
        while True:
            time.sleep(0.2)
    except KeyboardInterrupt:
        pass
    finally:
        viewer.stop()
        source.stop()
    return code
