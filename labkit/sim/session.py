"""The simulation session: one owner of ``MjData``, a multi-rate loop on sim time.

A :class:`Session` puts four parts together, each in its own module:

* :class:`~labkit.sim.commands.CommandQueue` -- inputs from any thread, ids,
  ``wait_applied``;
* :class:`~labkit.sim.stepper.Stepper` -- the step order (slow callback,
  pushes, ``mj_step1``, policy, log row, ``mj_step2``);
* :class:`~labkit.sim.pacing.Pacer` -- how many steps wall time owes;
* :class:`~labkit.sim.snapshot.SnapshotPublisher` -- copies for viewers.

The session itself applies commands between steps, runs the background
loop and logs every applied command as an event. See docs/architecture.md
for the data flow and the rules (one writer of ``MjData``; sim time drives
control, wall time only paces; everything that changes physics is logged).
"""

from __future__ import annotations

import atexit
import contextlib
import threading
import weakref
from collections.abc import Callable, Iterator
from typing import Any

import mujoco
import numpy as np

from labkit.errors import InvalidInputError, LabkitError
from labkit.params import ParamSet
from labkit.sim import episode as _episode
from labkit.sim.commands import (
    Call,
    Command,
    CommandQueue,
    Pause,
    Push,
    PushJoint,
    Reset,
    Resume,
    SetMocap,
    SetParam,
    Step,
)
from labkit.sim.disturbances import body_pulse, joint_pulse
from labkit.sim.loop import SimulationLoop
from labkit.sim.pacing import Pacer
from labkit.sim.snapshot import Snapshot, SnapshotPublisher
from labkit.sim.stepper import Hook, Policy, Stepper
from labkit.sim.validate import check_speed, check_timeout, keyframe_id, mocap_target

_SESSIONS: weakref.WeakSet[Session] = weakref.WeakSet()


def stop_all() -> None:
    """Stop every running session (a notebook's "clean up" cell, and atexit)."""
    for s in list(_SESSIONS):
        with contextlib.suppress(Exception):
            s.stop()


atexit.register(stop_all)


class Session:
    """Own an ``MjModel``/``MjData`` pair and run it.

    Parameters
    ----------
    model
        An ``MjModel`` or a model name for :func:`labkit.models.load`.
    policy
        ``policy(model, data) -> ctrl`` (shape ``(nu,)``) or ``None`` (keep
        ``data.ctrl``), every control period, zero-order hold in between. A
        policy with a ``reset()`` method is reset with the session. Output of
        the wrong shape or with NaN is refused: the step is not taken.
    control_dt, slow_dt, render_dt
        Periods in seconds: control and slow in sim time, render (snapshot
        publishing) in wall time.
    slow
        ``slow(model, data)`` every ``slow_dt`` (planner, target generator;
        it may move mocap bodies).
    params
        The lab's :class:`labkit.params.ParamSet` (an empty one by default).
    quantities, control_quantities
        Hooks returning ``{name: float | array}``: every step (logged as
        ``q_<name>`` and put in snapshots) and after each policy call (logged
        as ``c_<name>``).
    speed
        Wall-time pacing factor (0.25: quarter speed).
    paced
        ``False`` runs the background loop as fast as it can (benchmarks,
        batch runs); :attr:`rtf` then reports the speed reached.
    log
        Attach an :class:`labkit.log.EpisodeLogger`.
    lab, model_name, seed
        Recorded in the log's metadata. ``seed`` also seeds :attr:`rng`.
    data
        Use this ``MjData`` instead of a fresh one (the session then owns it).
    on_reset
        ``on_reset(model, data)`` runs in the simulation thread after every
        :meth:`reset` (after ``mj_forward``, before the new state is logged).

    Attributes
    ----------
    stepper
        The :class:`~labkit.sim.stepper.Stepper`: the callbacks (``policy``,
        ``slow``, ...), the rates, the step counts and the ``logger``.
    loop
        The :class:`~labkit.sim.loop.SimulationLoop` that runs it.
    commands, pacer, publisher
        The command queue, the wall-time pacing, the snapshot publisher.

    Notes
    -----
    Commands (:meth:`pause`, :meth:`resume`, :meth:`step_once`,
    :meth:`reset`, :meth:`push`, :meth:`push_joint`, :meth:`set_param`,
    :meth:`set_mocap`, :meth:`call`) may be posted from any thread. Inputs
    are validated in the caller's thread; each returns the command's id for
    :meth:`wait_applied`. An exception in a callback raises in the caller's
    thread when the session is not started; in the background thread it
    pauses the session and sets :attr:`error`.
    """

    def __init__(
        self,
        model: mujoco.MjModel | str,
        *,
        policy: Policy | None = None,
        control_dt: float | None = None,
        slow: Hook | None = None,
        slow_dt: float | None = None,
        render_dt: float = 1.0 / 30.0,
        params: ParamSet | None = None,
        quantities: Hook | None = None,
        control_quantities: Hook | None = None,
        speed: float = 1.0,
        paced: bool = True,
        log: bool = False,
        lab: str = "",
        model_name: str | None = None,
        seed: int = 0,
        data: mujoco.MjData | None = None,
        on_reset: Hook | None = None,
    ) -> None:
        # Whether model_name names a labkit model (replay may load it by name).
        self.model_named = isinstance(model, str) or model_name is not None
        if isinstance(model, str):
            from labkit.models import load

            model_name = model_name or model
            model = load(model)
        self.model: mujoco.MjModel = model
        self.data: mujoco.MjData = data if data is not None else mujoco.MjData(model)
        # The MJCF <mujoco model="..."> name is the first entry of the names buffer.
        self.model_name = model_name or bytes(model.names).split(b"\0", 1)[0].decode()
        self.lab = lab
        self.seed = int(seed)
        self.rng = np.random.default_rng(self.seed)
        self.on_reset = on_reset
        self.params = params if params is not None else ParamSet()
        self.timestep = float(model.opt.timestep)
        self.render_dt = float(render_dt)
        self.events: list[dict[str, Any]] = []
        self.error: str | None = None

        self.stepper = Stepper(
            model,
            self.data,
            control_dt=control_dt,
            slow_dt=slow_dt,
            policy=policy,
            slow=slow,
            quantities=quantities,
            control_quantities=control_quantities,
            recorder=self,
        )
        self.commands = CommandQueue()
        self.pacer = Pacer(self.timestep, check_speed(speed), paced=paced)
        self.publisher = SnapshotPublisher()
        self.loop = SimulationLoop(self)
        self.stepper.on_warning = self.loop.on_warning

        mujoco.mj_forward(self.model, self.data)
        if log:
            from labkit.log import EpisodeLogger

            self.attach_logger(EpisodeLogger())
        _SESSIONS.add(self)
        self.loop.publish()

    # -- state ----------------------------------------------------------------
    @property
    def paused(self) -> bool:
        """True while the loop holds still (commands are still applied)."""
        return self.loop.paused

    @property
    def running(self) -> bool:
        """True while the background thread is alive."""
        t = self.loop.thread
        return t is not None and t.is_alive()

    @property
    def speed(self) -> float:
        """Wall-time pacing factor (change it with :meth:`set_speed`)."""
        return self.pacer.speed

    @property
    def paced(self) -> bool:
        """False when the background loop runs as fast as it can."""
        return self.pacer.paced

    @property
    def rtf(self) -> float:
        """Live real-time factor: sim seconds per wall second (about ``speed``)."""
        return self.pacer.rtf

    @property
    def lost_time(self) -> float:
        """Wall seconds the pacing gave up after long stalls (see :class:`Pacer`)."""
        return self.pacer.lost

    @property
    def time(self) -> float:
        """Sim time of the latest snapshot (safe from any thread)."""
        snap = self.publisher.latest()
        return snap.time if snap is not None else 0.0

    def __repr__(self) -> str:
        state = "running" if self.running else "stopped"
        if self.loop.paused:
            state += ", paused"
        return (
            f"Session({self.model_name!r}, t={self.time:.3f} s, {state}, "
            f"dt={self.timestep:g}, control every {self.stepper.control_rate.period:g} s)"
        )

    # -- lifecycle --------------------------------------------------------------
    def start(self) -> Session:
        """Run the loop in a background thread, paced to wall time. Idempotent."""
        if self.running:
            return self
        loop = self.loop
        loop.stop_flag.clear()
        loop.thread = threading.Thread(target=loop.run, name="labkit-session", daemon=True)
        loop.thread.start()
        return self

    def stop(self, timeout: float = 5.0) -> None:
        """Stop the loop and join its thread (safe to call twice)."""
        t = self.loop.thread
        if t is None:
            return
        self.loop.stop_flag.set()
        self.commands.wake.set()
        if t is not threading.current_thread():
            t.join(timeout)
            if t.is_alive():
                raise LabkitError(
                    f"the session thread did not stop within {timeout} s; a policy or "
                    f"callback is probably blocked"
                )
        self.loop.thread = None

    close = stop

    @contextlib.contextmanager
    def background(self) -> Iterator[Session]:
        """``with session.background():`` start, then stop on exit."""
        self.start()
        try:
            yield self
        finally:
            self.stop()

    def __enter__(self) -> Session:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.stop()

    # -- commands (any thread) ------------------------------------------------
    def wait_applied(self, command_id: int, timeout: float | None = None) -> bool:
        """Block until the loop has applied command ``command_id``; ``False`` on timeout.

        "Applied" means the command was taken between two steps and acted on
        (a failing command counts: its ``error`` event is in :attr:`events`),
        and a snapshot published after it, so :meth:`snapshot` shows its
        effect. A :meth:`step_once` command is applied once its steps are
        taken (or cancelled by a :meth:`resume`, or the loop stopped first).
        Returns at once for an id already applied, and for ``0``.

        Raises
        ------
        InvalidInputError
            Not an id this session handed out, or a negative / NaN timeout.
        LabkitError
            Called from the simulation thread (a policy, hook or subscriber)
            for a command not yet applied: it would wait for itself.
        """
        cid = self.commands.check_id(command_id)
        timeout = None if timeout is None else check_timeout(timeout)
        if self.commands.is_applied(cid):
            return True
        owns = getattr(self.loop.run_lock, "_is_owned", lambda: False)
        if threading.current_thread() is self.loop.thread or owns():
            raise LabkitError(
                "wait_applied was called from the simulation thread (a policy, hook or "
                "subscriber): the command is applied after it returns; do not wait there"
            )
        return self.commands.wait_applied(cid, timeout, drain=self._drain_if_idle)

    def _drain_if_idle(self) -> None:
        if not self.running:
            self._drain()

    def _drain(self) -> None:
        """Apply queued commands in the caller's thread when no loop or step is running."""
        lock = self.loop.run_lock
        if not self.running and not self.stepper.stepping and lock.acquire(blocking=False):
            try:
                self.loop.apply_commands()
                self.loop.publish()
            finally:
                lock.release()

    def post(self, cmd: Command) -> int:
        """Queue a :class:`~labkit.sim.commands.Command` (validated); return its id."""
        cid = self.commands.post(cmd)
        # No loop is stepping: the caller's thread acts as the simulation thread.
        # A command posted from a callback inside a step waits for the next one.
        self._drain()
        return cid

    def pause(self) -> int:
        """Hold the simulation still (commands are still applied)."""
        return self.post(Pause())

    def resume(self) -> int:
        """Continue after :meth:`pause`."""
        return self.post(Resume())

    def toggle_pause(self) -> int:
        """Pause when running, resume when paused."""
        return self.resume() if self.loop.paused else self.pause()

    def step_once(self, n: int = 1) -> int:
        """Advance ``n`` steps: queued while running (the loop pauses), now otherwise."""
        n = int(n)
        if n < 1:
            raise InvalidInputError(f"step_once needs n >= 1, got {n}")
        if self.running:
            return self.post(Step(steps=n))
        with self.loop.run_lock:
            self.loop.apply_commands()
            for _ in range(n):
                self.stepper.step()
            self.loop.publish()
        return 0

    def reset(self, keyframe: str | int | None = None) -> int:
        """Reset to ``qpos0`` (``mj_resetData``) or to a keyframe by name or index."""
        if keyframe is not None:
            keyframe_id(self.model, keyframe)  # validate now
        return self.post(Reset(keyframe))

    def push(
        self,
        body: str,
        force: Any = None,
        *,
        magnitude: float | None = None,
        direction: Any = None,
        torque: Any = None,
        duration: float = 0.1,
    ) -> int:
        """Push a body: a force (and torque) at its centre of mass for ``duration``.

        Give ``force`` (world frame, N) or ``magnitude`` and ``direction``.
        The pulse lasts ``max(1, round(duration / timestep))`` steps, starting
        with the first step after the command is applied (see
        :func:`labkit.sim.disturbances.body_pulse` for what is refused).
        """
        pulse, value = body_pulse(
            self.model,
            body,
            force,
            magnitude=magnitude,
            direction=direction,
            torque=torque,
            duration=duration,
        )
        return self.post(Push(body, value, pulse))

    def push_joint(self, joint: str, torque: float, duration: float = 0.1) -> int:
        """Apply a generalized force to a hinge/slide joint through ``qfrc_applied``."""
        pulse, value = joint_pulse(self.model, joint, torque, duration)
        return self.post(PushJoint(joint, value, pulse))

    def set_param(self, name: str, value: Any) -> int:
        """Change a parameter between steps (validated now; logged when applied)."""
        v = self.params.validate(name, value)
        return self.post(SetParam(name, v))

    def set_mocap(self, body: str, pos: Any = None, quat: Any = None) -> int:
        """Move a mocap body (a target); the quaternion is normalised."""
        mid, p, q, value = mocap_target(self.model, body, pos, quat)
        return self.post(SetMocap(body, value, mid, p, q))

    def call(self, fn: Callable[[mujoco.MjModel, mujoco.MjData], Any], name: str = "call") -> int:
        """Run ``fn(model, data)`` in the simulation thread between steps.

        The state after it is logged as a jump, so a control replay stays
        exact even when ``fn`` writes ``qpos``. Changes to the *model* are not
        replayable.
        """
        if not callable(fn):
            raise InvalidInputError(f"call needs a callable, got {fn!r}")
        return self.post(Call(fn, name))

    def set_speed(self, speed: float) -> None:
        """Change the pacing factor (wall time only; physics is unaffected)."""
        self.pacer.speed = check_speed(speed)
        self.pacer.reanchor()

    # -- viewer side ------------------------------------------------------------
    def snapshot(self) -> Snapshot:
        """The latest published snapshot (a consistent copy; never live data)."""
        snap = self.publisher.latest()
        assert snap is not None  # published at construction
        return snap

    def wait_snapshot(
        self, after_version: int | None = None, timeout: float | None = None
    ) -> Snapshot:
        """Block until a snapshot that shows what was asked for exists; return it.

        Parameters
        ----------
        after_version
            Wait for a snapshot newer than this version (``-1``: any).
            ``None`` (the default) waits until every command posted before
            this call is applied and shown (as :meth:`wait_applied` does for
            the last one); with none pending, a running session waits for
            its next frame, and a paused or stopped one returns the latest at
            once (nothing changed since).
        timeout
            Seconds; on timeout the latest snapshot is returned (possibly
            not the one waited for).

        Raises
        ------
        InvalidInputError
            A negative or NaN timeout.
        LabkitError
            Called from the simulation thread with commands pending.
        """
        timeout = None if timeout is None else check_timeout(timeout)
        if after_version is None:
            last = self.commands.last_id
            if not self.commands.is_applied(last):
                self.wait_applied(last, timeout)
                return self.snapshot()
            if not self.running or self.loop.paused:
                return self.snapshot()
            after_version = self.snapshot().version
        snap = self.publisher.wait(after_version, timeout)
        assert snap is not None
        return snap

    def subscribe(self, fn: Callable[[Snapshot], None]) -> Callable[[], None]:
        """Call ``fn(snapshot)`` (in the sim thread) at each publish; return unsubscribe."""
        return self.publisher.subscribe(fn)

    # -- running and logging (the loop and the episode tap do the work) ----------
    def run_for(self, seconds: float, *, progress: bool = False) -> Session:
        """Run ``round(seconds / timestep)`` steps now, unpaced and deterministic.

        Ignores :attr:`paused`; raises :class:`LabkitError` while the session is started.
        """
        self.loop.run_for(seconds, progress=progress)
        return self

    def attach_logger(self, logger: Any) -> Any:
        """Tap ``logger`` (an :class:`labkit.log.EpisodeLogger`) into the loop; return it."""
        return _episode.attach_logger(self, logger)

    def save_log(self, path: Any) -> Any:
        """Write the attached logger's episode to ``path`` (.npz); return the path."""
        return _episode.save_log(self, path)

    def episode(self, timeout: float = 10.0) -> Any:
        """The episode recorded so far, as copies (see :func:`labkit.sim.episode.episode`)."""
        return _episode.episode(self, timeout)
