"""The simulation session: one owner of ``MjData``, a multi-rate loop on sim time.

API summary
-----------
``Session(model, *, policy=None, control_dt=None, slow=None, slow_dt=None,
render_dt=1/30, params=None, quantities=None, control_quantities=None,
speed=1.0, paced=True, log=False, lab="", model_name=None, seed=0, data=None,
on_reset=None)``
    ``model`` is an ``MjModel`` or a model name for :func:`labkit.models.load`.
    ``policy(model, data) -> ctrl (nu,) | None`` runs every control period
    (zero-order hold in between; ``None`` keeps ``data.ctrl``; a policy with
    a ``reset()`` method is reset with the session). Output of the wrong
    shape or with NaN is refused: the step is not taken. ``slow(model,
    data)`` runs every slow period (planner, target generator; it may move
    mocap bodies). ``quantities(model, data) -> dict`` runs every step (task
    errors, cost terms: logged per step as ``q_<name>`` and put in snapshots);
    ``control_quantities`` runs after each policy call (logged as
    ``c_<name>``). ``on_reset(model, data)`` runs after every reset (e.g. to
    put a target back at the tool), before the new state is logged.
Lifecycle
    ``start()`` (background thread, paced to wall time), ``stop()`` (joins it),
    ``with session.background(): ...``; ``with Session(...) as s`` stops on exit.
    ``run_for(seconds, progress=False)`` / ``step_once(n)`` run headless and
    deterministic in the caller's thread when the session is not started.
    An exception in a callback raises there; in the background thread it
    pauses the session and sets ``error`` (also in the snapshot and the
    events). :func:`stop_all` stops every session (a notebook's clean-up).
Commands (any thread; applied by the simulation thread between steps, each
logged as an event with its sim time)
    ``pause()``, ``resume()``, ``step_once(n=1)``, ``reset(keyframe=None)``,
    ``push(body, force=None, *, magnitude=None, direction=None, torque=None,
    duration=0.1)``, ``push_joint(joint, torque, duration=0.1)``,
    ``set_param(name, value)``, ``set_mocap(body, pos=None, quat=None)``,
    ``call(fn, name="call")`` (``fn(model, data)`` in the simulation thread).
    Inputs are validated in the caller's thread: a bad name or a NaN raises
    there and nothing is posted. Each returns the command's id (the ``id`` of
    its event; ids increase in the order the loop applies the commands).
    ``wait_applied(id, timeout=None) -> bool`` blocks until the loop has
    applied that command and published a snapshot after it (a ``step_once``
    command: until its steps are taken); it returns at once for an id already
    applied. ``reset()`` goes to ``qpos0`` (``mj_resetData``) or the named
    keyframe.
Pacing
    ``speed`` (slow motion < 1), ``set_speed(f)``, ``paced=False`` (free-running
    background loop), ``rtf`` (live real-time factor: sim seconds per wall
    second), ``paused``. The loop runs a few ms ahead of wall time and sleeps;
    after a stall it makes up to ``CATCH_UP_S`` of lost time at no more than
    ``CATCH_UP_RATE`` times real time (a longer stall is given up and added
    to ``lost_time``).
Viewer side (never touch live ``MjData`` from another thread)
    ``snapshot()`` (latest :class:`Snapshot`), ``wait_snapshot(after_version,
    timeout)``, ``subscribe(fn) -> unsubscribe`` (``fn(snapshot)`` runs in the
    simulation thread: keep it short).
Logging
    ``log=True`` (or ``attach_logger(EpisodeLogger(...))``) taps an
    :class:`labkit.log.EpisodeLogger`; ``episode(timeout=10) -> EpisodeLog``
    is the episode so far (copies; taken by the simulation thread between
    steps while the session runs); ``save_log(path)`` writes it.
    ``events`` lists every applied command. State
    ``step_count`` (steps since the last reset), ``total_steps``, ``time``
    (of the latest snapshot), ``params``, ``rng`` (seeded with ``seed``).

Step order (what the log and a control replay rely on)::

    apply queued commands (between steps)
    slow(model, data)                       if a slow period starts
    clear xfrc_applied / qfrc_applied, add active pushes
    mj_step1                                kinematics at the current state
    ctrl = policy(model, data)              if a control period starts
    quantities(model, data); log the row    state before the step + inputs
    mj_step2                                integrate

For the RK4 integrator ``mj_step1/2`` do not apply, so the session calls
``mj_step`` and the policy sees the derived quantities of the previous step.

Rates: a period that is an integer multiple of the timestep becomes a step
divider (``step % k == 0``); any other period uses an accumulator on sim
time (a call at the first step that starts at or after each multiple of the
period), so the average rate is exact with no drift.
"""

from __future__ import annotations

import atexit
import contextlib
import itertools
import math
import threading
import time
import weakref
from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

import mujoco
import numpy as np

from labkit.checks import finite_array
from labkit.errors import InvalidInputError, LabkitError, UnknownNameError
from labkit.params import ParamSet

Policy = Callable[[mujoco.MjModel, mujoco.MjData], Any]
Hook = Callable[[mujoco.MjModel, mujoco.MjData], Any]

_SESSIONS: weakref.WeakSet[Session] = weakref.WeakSet()


def stop_all() -> None:
    """Stop every running session (a notebook's "clean up" cell, and atexit)."""
    for s in list(_SESSIONS):
        with contextlib.suppress(Exception):
            s.stop()


atexit.register(stop_all)


# Pacing of the background loop (see Session._paced_turn); wall seconds.
PACE_LEAD_S = 0.004  # run this far ahead of wall time, then sleep
PACE_BATCH_S = 0.05  # most sim time stepped in one turn (at speed 1)
CATCH_UP_S = 0.5  # a larger debt to wall time is given up, not made up
CATCH_UP_RATE = 2.0  # while behind, run at most this many times real time


class Rate:
    """When a periodic task runs, counted on simulation steps.

    Parameters
    ----------
    period
        Task period in seconds of sim time; ``None`` or ``<= timestep`` means
        every step.
    timestep
        Physics step.

    Attributes
    ----------
    divider
        Steps per call when the period is an integer multiple of the
        timestep, else ``None`` (accumulator mode).
    """

    def __init__(self, period: float | None, timestep: float) -> None:
        self.timestep = float(timestep)
        if period is None or period <= self.timestep * (1 + 1e-9):
            self.period = self.timestep
            self.divider: int | None = 1
        else:
            self.period = float(period)
            ratio = self.period / self.timestep
            k = round(ratio)
            self.divider = k if abs(ratio - k) < 1e-9 * max(1.0, ratio) else None
        self._next_k = 0

    def reset(self) -> None:
        """Restart the schedule (after a reset of the simulation)."""
        self._next_k = 0

    def due(self, step: int) -> bool:
        """True when the task runs at ``step`` (steps since the last reset).

        Call it once per step, in order.
        """
        if self.divider is not None:
            return step % self.divider == 0
        # Accumulator: fire at the first step starting at or after k * period.
        t = step * self.timestep
        if t + 1e-9 * self.timestep >= self._next_k * self.period:
            while self._next_k * self.period <= t + 1e-9 * self.timestep:
                self._next_k += 1
            return True
        return False


@dataclass
class Snapshot:
    """A copy of what a viewer or plot needs, taken by the simulation thread.

    Geometry (``xpos`` ... ``site_xmat``) is recomputed with ``mj_kinematics``
    on a private ``MjData`` so it matches ``qpos`` exactly.
    """

    version: int
    time: float
    step: int
    qpos: np.ndarray
    qvel: np.ndarray
    ctrl: np.ndarray
    xpos: np.ndarray
    xquat: np.ndarray
    geom_xpos: np.ndarray
    geom_xmat: np.ndarray
    site_xpos: np.ndarray
    site_xmat: np.ndarray
    mocap_pos: np.ndarray
    mocap_quat: np.ndarray
    xfrc_applied: np.ndarray
    ncon: int
    contact_pos: np.ndarray  # (ncon, 3)
    contact_normal: np.ndarray  # (ncon, 3), first axis of the contact frame
    contact_dist: np.ndarray  # (ncon,), negative = penetration
    quantities: dict[str, Any]
    params: dict[str, Any]
    paused: bool
    rtf: float
    speed: float
    wall_time: float
    error: str | None = None


def contact_arrays(data: mujoco.MjData) -> tuple[int, np.ndarray, np.ndarray, np.ndarray]:
    """Copies of the active contacts: count, positions, normals, distances.

    Returns
    -------
    ncon, pos (ncon, 3), normal (ncon, 3), dist (ncon,)
        The normal is the first axis of each contact frame; a negative
        distance is a penetration.
    """
    ncon = int(data.ncon)
    if not ncon:
        return 0, np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0)
    con = data.contact
    return ncon, np.array(con.pos[:ncon]), np.array(con.frame[:ncon, :3]), np.array(con.dist[:ncon])


@dataclass
class _Command:
    id: int
    kind: str
    name: str | None = None
    value: Any = None
    fn: Callable | None = None
    steps: int = 1


@dataclass
class _Pulse:
    """An applied-force pulse active for ``steps_left`` more steps."""

    kind: str  # "body" (xfrc_applied) or "joint" (qfrc_applied)
    index: int  # body id or dof address
    wrench: np.ndarray
    steps_left: int
    id: int = 0


@dataclass
class _Timing:
    wall0: float = 0.0
    sim0: float = 0.0
    last: float = 0.0  # wall time of the previous loop turn
    lost: float = 0.0  # wall seconds of debt given up (stalls over CATCH_UP_S)
    window: deque = field(default_factory=deque)  # (wall, sim) over the last second


class Session:
    """Own an ``MjModel``/``MjData`` pair and run it (see the module docstring).

    Parameters
    ----------
    model
        An ``MjModel`` or a model name for :func:`labkit.models.load`.
    policy
        ``policy(model, data) -> ctrl`` (shape ``(nu,)``) or ``None``.
    control_dt, slow_dt, render_dt
        Periods in seconds: control and slow in sim time, render (snapshot
        publishing) in wall time.
    slow
        ``slow(model, data)`` every ``slow_dt``.
    params
        The lab's :class:`labkit.params.ParamSet` (an empty one by default).
    quantities, control_quantities
        Hooks returning ``{name: float | array}``.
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
        :meth:`reset` (after ``mj_forward``, before the new state is logged),
        e.g. to put a target back at the tool. Not called at construction.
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
        self.policy = policy
        self.slow = slow
        self.quantities = quantities
        self.control_quantities = control_quantities
        self.on_reset = on_reset
        self.params = params if params is not None else ParamSet()
        dt = float(model.opt.timestep)
        self.timestep = dt
        self.control_rate = Rate(control_dt, dt)
        self.slow_rate = Rate(slow_dt, dt)
        self.render_dt = float(render_dt)
        self.speed = self._check_speed(speed)
        self.paced = bool(paced)
        # RK4 cannot be split into mj_step1/mj_step2 (mj_step2 would use Euler).
        self.split_step = int(model.opt.integrator) != int(mujoco.mjtIntegrator.mjINT_RK4)

        self.step_count = 0  # steps since the last reset
        self.total_steps = 0  # steps since construction
        self.events: list[dict[str, Any]] = []
        self.error: str | None = None
        self.logger = None
        self.last_quantities: dict[str, Any] = {}

        self._ids = itertools.count(1)
        self._last_id = 0  # the latest id handed out (under _cmd_lock)
        # wait_applied: ids up to _applied_upto are applied and published, except
        # step commands whose steps are still to come (_steps_waiting). Both change
        # only in _publish, under _applied_cond. Sim-thread bookkeeping in between:
        self._applied_cond = threading.Condition()
        self._applied_upto = 0
        self._steps_waiting: set[int] = set()
        self._taken_upto = 0  # highest id taken off the queue
        self._new_steps: list[int] = []  # step commands taken since the last publish
        self._step_ids: list[int] = []  # step commands whose steps are pending
        self._done_steps: list[int] = []  # finished (or cancelled) since the last publish
        self._cmd_lock = threading.Lock()
        self._cmds: deque[_Command] = deque()
        self._wake = threading.Event()
        self._run_lock = threading.RLock()  # held by whoever is stepping
        self._pulses: list[_Pulse] = []
        self._paused = False
        self._pending_steps = 0
        self._thread: threading.Thread | None = None
        self._stop_flag = threading.Event()
        self._timing = _Timing()
        self._rtf = 0.0
        self._snap_cond = threading.Condition()
        self._snapshot: Snapshot | None = None
        self._snap_version = 0
        self._subscribers: list[Callable[[Snapshot], None]] = []
        self._render_data = mujoco.MjData(model)
        self._last_publish_wall = -math.inf
        self._dirty = False
        self._stepping = False
        self._ctrl_shape = (model.nu,)
        self._rebase_warnings()

        mujoco.mj_forward(self.model, self.data)
        if log:
            from labkit.log import EpisodeLogger

            self.attach_logger(EpisodeLogger())
        _SESSIONS.add(self)
        self._publish()

    # ------------------------------------------------------------------
    # properties
    @property
    def paused(self) -> bool:
        """True while the loop holds still (commands are still applied)."""
        return self._paused

    @property
    def running(self) -> bool:
        """True while the background thread is alive."""
        return self._thread is not None and self._thread.is_alive()

    @property
    def rtf(self) -> float:
        """Live real-time factor: sim seconds per wall second (about ``speed``)."""
        return self._rtf

    @property
    def lost_time(self) -> float:
        """Wall seconds the pacing gave up after stalls longer than ``CATCH_UP_S``."""
        return self._timing.lost

    @property
    def time(self) -> float:
        """Sim time of the latest snapshot (safe from any thread)."""
        snap = self._snapshot
        return snap.time if snap is not None else 0.0

    def __repr__(self) -> str:
        state = "running" if self.running else "stopped"
        if self._paused:
            state += ", paused"
        return (
            f"Session({self.model_name!r}, t={self.time:.3f} s, {state}, "
            f"dt={self.timestep:g}, control every {self.control_rate.period:g} s)"
        )

    # ------------------------------------------------------------------
    # lifecycle
    def start(self) -> Session:
        """Run the loop in a background thread, paced to wall time. Idempotent."""
        if self.running:
            return self
        self._stop_flag.clear()
        self._thread = threading.Thread(target=self._loop, name="labkit-session", daemon=True)
        self._thread.start()
        return self

    def stop(self, timeout: float = 5.0) -> None:
        """Stop the loop and join its thread (safe to call twice)."""
        t = self._thread
        if t is None:
            return
        self._stop_flag.set()
        self._wake.set()
        if t is not threading.current_thread():
            t.join(timeout)
            if t.is_alive():
                raise LabkitError(
                    f"the session thread did not stop within {timeout} s; a policy or "
                    f"callback is probably blocked"
                )
        self._thread = None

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

    # ------------------------------------------------------------------
    # logging
    def attach_logger(self, logger: Any) -> Any:
        """Tap ``logger`` (an :class:`labkit.log.EpisodeLogger`) into the loop.

        It starts recording from the current state.
        """
        with self._run_lock:
            self.logger = logger
            logger.begin(self)
        return logger

    def save_log(self, path: Any) -> Any:
        """Write the attached logger's episode to ``path`` (.npz); return the path."""
        if self.logger is None:
            raise LabkitError("this session has no logger; create it with log=True")
        from labkit.log.format import save_log

        # A consistent copy taken between steps; compressed outside the loop.
        return save_log(self.episode(), path)

    def episode(self, timeout: float = 10.0) -> Any:
        """The episode recorded so far, as a :class:`labkit.log.EpisodeLog` of copies.

        Safe while the session runs: the copy is then taken by the simulation
        thread between two steps (through the command buffer, without an
        event), so no array is read while ``MjData`` changes. Not running, it
        is taken in the caller's thread under the loop's lock.

        Parameters
        ----------
        timeout
            Wall seconds to wait for a running loop to take the copy.

        Returns
        -------
        labkit.log.EpisodeLog
            Arrays, events and metadata; nothing aliases the session's memory.

        Raises
        ------
        LabkitError
            The session records no episode (create it with ``log=True``, or
            :meth:`attach_logger`), or a running loop did not take the copy
            within ``timeout`` (a blocked policy or callback).
        """
        logger = self.logger
        if logger is None:
            raise LabkitError(
                "this session records no episode; create it with log=True "
                "(labkit.labs.open(name, log=True)) or call attach_logger(EpisodeLogger()) first"
            )
        timeout = self._check_timeout(timeout)
        if self.running and threading.current_thread() is not self._thread:
            box: dict[str, Any] = {}

            def take() -> None:
                try:
                    box["log"] = logger.to_log(self)
                except BaseException as exc:  # re-raised in the caller's thread
                    box["error"] = exc

            cid = self._post(_Command(0, "_sync", fn=take))
            if not self.wait_applied(cid, timeout=timeout):
                raise LabkitError(
                    f"the simulation thread did not copy the episode within {timeout} s; "
                    f"a policy or callback is probably blocked (or pass a larger timeout)"
                )
            if "error" in box:
                raise box["error"]
            if "log" in box:
                return box["log"]
        with self._run_lock:  # not running (or in the sim thread): no step under way
            return logger.to_log(self)

    def wait_applied(self, command_id: int, timeout: float | None = None) -> bool:
        """Block until the loop has applied command ``command_id``; ``False`` on timeout.

        ``command_id`` is what a command method returned (:meth:`push`,
        :meth:`set_param`, :meth:`set_mocap`, :meth:`reset`, :meth:`pause`,
        :meth:`resume`, :meth:`step_once`, :meth:`call`). "Applied" means the
        command was taken between two steps and acted on (a failing command
        counts: its ``error`` event is in :attr:`events`), and a snapshot
        published after it: :meth:`snapshot` then shows its effect. A
        :meth:`step_once` command is applied once its steps are taken (or
        cancelled by a :meth:`resume`, or the loop stopped first). Returns at
        once for an id already applied, and for ``0`` (what ``step_once``
        returns when it stepped at once).

        Parameters
        ----------
        command_id
            The id (``> 0``), or ``0``.
        timeout
            Wall seconds to wait; ``None`` waits as long as it takes.

        Returns
        -------
        bool
            ``True`` when applied, ``False`` when ``timeout`` passed first.

        Raises
        ------
        InvalidInputError
            Not an id this session handed out, or a negative / NaN timeout.
        LabkitError
            Called from the simulation thread (a policy, hook or subscriber)
            for a command not yet applied: it would wait for itself.
        """
        if isinstance(command_id, bool) or not isinstance(command_id, int | np.integer):
            raise InvalidInputError(
                f"wait_applied takes the int id a command returned, got {command_id!r}"
            )
        cid = int(command_id)
        if cid < 0 or cid > self._last_id:
            raise InvalidInputError(
                f"no command with id {cid} was posted to this session "
                f"(ids run from 1 to {self._last_id}; 0 means applied at once)"
            )
        timeout = None if timeout is None else self._check_timeout(timeout)
        cond = self._applied_cond

        def done() -> bool:
            return cid <= self._applied_upto and cid not in self._steps_waiting

        with cond:
            if cid == 0 or done():
                return True
        owns = getattr(self._run_lock, "_is_owned", lambda: False)
        if threading.current_thread() is self._thread or owns():
            raise LabkitError(
                "wait_applied was called from the simulation thread (a policy, hook or "
                "subscriber): the command is applied after it returns; do not wait there"
            )
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            if not self.running and self._cmds:
                self._drain()  # nobody else applies commands: act as the sim thread
            with cond:
                if done():
                    return True
                left = 0.05 if deadline is None else deadline - time.monotonic()
                if left <= 0:
                    return False
                # Short waits: re-check whether the loop stopped with the command queued.
                cond.wait(min(left, 0.05))

    def _drain(self) -> None:
        """Apply queued commands in the caller's thread when no loop or step is running."""
        if not self.running and not self._stepping and self._run_lock.acquire(blocking=False):
            try:
                self._apply_commands()
                self._publish()
            finally:
                self._run_lock.release()

    # ------------------------------------------------------------------
    # commands (any thread)
    def _post(self, cmd: _Command) -> int:
        # The id is drawn under the lock that orders the queue, so ids increase
        # in the order the loop applies the commands (wait_applied relies on it).
        with self._cmd_lock:
            cmd.id = next(self._ids)
            self._last_id = cmd.id
            self._cmds.append(cmd)
        self._wake.set()
        # Apply at once only when no step is under way: a command posted from a
        # callback inside a step (the lock is reentrant) waits for the next one.
        # No loop is stepping: the caller's thread acts as the sim thread.
        self._drain()
        return cmd.id

    def pause(self) -> int:
        """Hold the simulation still (commands are still applied)."""
        return self._post(_Command(0, "pause"))

    def resume(self) -> int:
        """Continue after :meth:`pause`."""
        return self._post(_Command(0, "resume"))

    def toggle_pause(self) -> int:
        """Pause when running, resume when paused."""
        return self.resume() if self._paused else self.pause()

    def step_once(self, n: int = 1) -> int:
        """Advance ``n`` steps: queued while running (the loop pauses), now otherwise."""
        n = int(n)
        if n < 1:
            raise InvalidInputError(f"step_once needs n >= 1, got {n}")
        if self.running:
            return self._post(_Command(0, "step", value=n, steps=n))
        with self._run_lock:
            self._apply_commands()
            for _ in range(n):
                self._step()
            self._publish()
        return 0

    def reset(self, keyframe: str | int | None = None) -> int:
        """Reset the simulation (to a keyframe by name or index)."""
        if keyframe is not None:
            self._keyframe_id(keyframe)  # validate now
        return self._post(_Command(0, "reset", value=keyframe))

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
        with the first step after the command is applied; ``xfrc_applied`` is
        cleared every step, so nothing lingers.

        Raises
        ------
        UnknownNameError
            No body of that name (the message lists the bodies).
        InvalidInputError
            NaN, infinite or ambiguous force, non-positive duration.
        """
        from labkit.robot import body_id

        bid = body_id(self.model, body)
        if bid == 0:
            raise InvalidInputError("cannot push the world body; name a moving body")
        if force is not None and magnitude is not None:
            raise InvalidInputError("give either force or magnitude+direction, not both")
        if force is None:
            if magnitude is None:
                raise InvalidInputError("push needs force=(fx, fy, fz) or magnitude+direction")
            d = finite_array("push direction", direction if direction is not None else (1, 0, 0), 3)
            norm = float(np.linalg.norm(d))
            if norm < 1e-12:
                raise InvalidInputError("push direction has zero length")
            f = float(finite_array("push magnitude", magnitude)) * d / norm
        else:
            f = finite_array("push force", force, 3)
        t = np.zeros(3) if torque is None else finite_array("push torque", torque, 3)
        steps = self._duration_steps(duration)
        wrench = np.concatenate([f, t])
        return self._post(
            _Command(
                0,
                "push",
                name=body,
                value={"force": f.tolist(), "torque": t.tolist(), "duration": float(duration)},
                fn=lambda: _Pulse("body", bid, wrench, steps),
            )
        )

    def push_joint(self, joint: str, torque: float, duration: float = 0.1) -> int:
        """Apply a generalized force to a hinge/slide joint through ``qfrc_applied``."""
        from labkit.robot import joint_id

        j = joint_id(self.model, joint)
        if int(self.model.jnt_type[j]) not in (
            int(mujoco.mjtJoint.mjJNT_HINGE),
            int(mujoco.mjtJoint.mjJNT_SLIDE),
        ):
            raise InvalidInputError(f"joint {joint!r} is not a hinge or slide joint")
        tau = float(finite_array("joint torque", torque))
        dof = int(self.model.jnt_dofadr[j])
        steps = self._duration_steps(duration)
        return self._post(
            _Command(
                0,
                "push_joint",
                name=joint,
                value={"torque": tau, "duration": float(duration)},
                fn=lambda: _Pulse("joint", dof, np.array([tau]), steps),
            )
        )

    def set_param(self, name: str, value: Any) -> int:
        """Change a parameter between steps (validated now; logged when applied)."""
        v = self.params.validate(name, value)
        return self._post(_Command(0, "param", name=name, value=v))

    def set_mocap(self, body: str, pos: Any = None, quat: Any = None) -> int:
        """Move a mocap body (a target); the quaternion is normalised."""
        from labkit.robot import mocap_id

        mid = mocap_id(self.model, body)
        p = None if pos is None else finite_array("mocap position", pos, 3)
        q = None
        if quat is not None:
            q = finite_array("mocap quaternion", quat, 4)
            n = float(np.linalg.norm(q))
            if n < 1e-9:
                raise InvalidInputError("mocap quaternion has zero norm; pass a unit quaternion")
            q = q / n
        value = {
            "pos": None if p is None else p.tolist(),
            "quat": None if q is None else q.tolist(),
        }
        return self._post(_Command(0, "mocap", name=body, value=value, fn=lambda: (mid, p, q)))

    def call(self, fn: Callable[[mujoco.MjModel, mujoco.MjData], Any], name: str = "call") -> int:
        """Run ``fn(model, data)`` in the simulation thread between steps.

        The state after it is logged as a jump, so a control replay stays
        exact even when ``fn`` writes ``qpos``. Changes to the *model* are not
        replayable.
        """
        if not callable(fn):
            raise InvalidInputError(f"call needs a callable, got {fn!r}")
        return self._post(_Command(0, "call", name=name, fn=fn))

    def set_speed(self, speed: float) -> None:
        """Change the pacing factor (wall time only; physics is unaffected)."""
        self.speed = self._check_speed(speed)
        self._timing.wall0 = 0.0  # re-anchor pacing at the next loop turn

    # ------------------------------------------------------------------
    # viewer side
    def snapshot(self) -> Snapshot:
        """The latest published snapshot (a consistent copy; never live data)."""
        with self._snap_cond:
            assert self._snapshot is not None
            return self._snapshot

    def wait_snapshot(self, after_version: int = -1, timeout: float | None = None) -> Snapshot:
        """Block until a snapshot newer than ``after_version`` exists; return it.

        Returns the latest snapshot (possibly not newer) on timeout.
        """
        with self._snap_cond:
            self._snap_cond.wait_for(
                lambda: self._snapshot is not None and self._snapshot.version > after_version,
                timeout,
            )
            assert self._snapshot is not None
            return self._snapshot

    def subscribe(self, fn: Callable[[Snapshot], None]) -> Callable[[], None]:
        """Call ``fn(snapshot)`` (in the sim thread) at each publish; return unsubscribe."""
        with self._snap_cond:
            self._subscribers.append(fn)

        def unsubscribe() -> None:
            with self._snap_cond:
                if fn in self._subscribers:
                    self._subscribers.remove(fn)

        return unsubscribe

    # ------------------------------------------------------------------
    # headless running (caller's thread)
    def run_for(self, seconds: float, *, progress: bool = False) -> Session:
        """Run ``round(seconds / timestep)`` steps now, unpaced and deterministic.

        Ignores :attr:`paused`. Only while the session is not started.

        Raises
        ------
        LabkitError
            When the background thread is running.
        """
        n = int(round(float(finite_array("seconds", seconds)) / self.timestep))
        if self.running:
            raise LabkitError("the session runs in the background; stop() it before run_for()")
        bar = None
        if progress:
            from tqdm.auto import tqdm

            bar = tqdm(total=n, desc="simulating", unit="step")
        cmds, step, clock = self._cmds, self._step, time.perf_counter
        with self._run_lock:
            self._apply_commands()
            for i in range(n):
                if cmds:  # commands posted from callbacks run between steps
                    self._apply_commands()
                step()
                # Publish at the render rate in wall time, so viewers can follow a
                # headless run without slowing it down.
                if clock() - self._last_publish_wall >= self.render_dt:
                    self._publish()
                if bar is not None and i % 100 == 99:
                    bar.update(100)
            self._publish()
        if bar is not None:
            bar.update(n - bar.n)
            bar.close()
        return self

    # ------------------------------------------------------------------
    # internals (simulation thread)
    def _check_speed(self, speed: float) -> float:
        s = float(finite_array("speed", speed))
        if not 0 < s <= 1000:
            raise InvalidInputError(f"speed must be in (0, 1000], got {s}")
        return s

    def _check_timeout(self, timeout: float) -> float:
        t = float(finite_array("timeout", timeout))
        if t < 0:
            raise InvalidInputError(f"timeout must be >= 0 s, got {t}")
        return t

    def _duration_steps(self, duration: float) -> int:
        d = float(finite_array("duration", duration))
        if d <= 0:
            raise InvalidInputError(f"push duration must be > 0 s, got {d}")
        return max(1, int(round(d / self.timestep)))

    def _keyframe_id(self, keyframe: str | int) -> int:
        if isinstance(keyframe, int | np.integer):
            if not 0 <= int(keyframe) < self.model.nkey:
                raise UnknownNameError(
                    f"keyframe index {keyframe} out of range; the model has {self.model.nkey}"
                )
            return int(keyframe)
        if not isinstance(keyframe, str):
            raise InvalidInputError(
                f"reset takes a keyframe name or index, got {type(keyframe).__name__} {keyframe!r}"
            )
        k = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_KEY, keyframe)
        if k < 0:
            names = [self.model.key(i).name for i in range(self.model.nkey)]
            raise UnknownNameError(
                f"no keyframe named {keyframe!r}; the model has: {', '.join(names) or 'none'}"
            )
        return k

    def _rebase_warnings(self) -> None:
        # The vectorised counters (the per-item list costs ~200 us); a live view.
        self._warn_view = self.data.warning.number
        self._warn_bytes = self._warn_view.tobytes()

    def _event(self, kind: str, name: Any = None, value: Any = None, cid: int = 0) -> None:
        ev = {
            "time": float(self.data.time),
            "step": int(self.total_steps),
            "kind": kind,
            "name": name,
            "value": value,
            "id": int(cid),
        }
        self.events.append(ev)
        if self.logger is not None:
            self.logger.event(ev)

    def _jump(self) -> None:
        if self.logger is not None:
            self.logger.jump(self)

    def _apply_commands(self) -> None:
        if not self._cmds:  # cheap check without the lock (deque len is atomic)
            return
        with self._cmd_lock:
            cmds = list(self._cmds)
            self._cmds.clear()
        self._dirty = True  # viewers must see the effect even while paused
        for cmd in cmds:
            try:
                self._apply(cmd)
            except Exception as exc:  # a bad custom callable must not kill the loop
                self.error = f"{cmd.kind} command failed: {exc!r}"
                self._event("error", cmd.kind, repr(exc), cmd.id)
        if cmds:
            self._taken_upto = max(self._taken_upto, cmds[-1].id)

    def _finish_steps(self) -> None:
        """The pending single steps are done or cancelled (released at the next publish)."""
        if self._step_ids:
            self._done_steps.extend(self._step_ids)
            self._step_ids = []

    def _apply(self, cmd: _Command) -> None:
        m, d = self.model, self.data
        k = cmd.kind
        if k == "pause":
            self._paused = True
            self._event("pause", cid=cmd.id)
        elif k == "resume":
            self._paused = False
            self._pending_steps = 0
            self._finish_steps()  # a resume cancels single steps not yet taken
            self.error = None
            self._timing.wall0 = 0.0
            self._event("resume", cid=cmd.id)
        elif k == "step":
            self._paused = True
            self._pending_steps += cmd.steps
            self._new_steps.append(cmd.id)
            self._step_ids.append(cmd.id)
            self._event("step", value=cmd.steps, cid=cmd.id)
        elif k == "reset":
            if cmd.value is None:
                mujoco.mj_resetData(m, d)
            else:
                mujoco.mj_resetDataKeyframe(m, d, self._keyframe_id(cmd.value))
            mujoco.mj_forward(m, d)
            if self.on_reset is not None:
                self.on_reset(m, d)
            self.step_count = 0
            for r in (self.control_rate, self.slow_rate):
                r.reset()
            self._pulses.clear()
            self._timing.wall0 = 0.0  # re-anchor pacing: sim time jumped back
            reset_hook = getattr(self.policy, "reset", None)
            if callable(reset_hook):
                reset_hook()
            self._rebase_warnings()
            self._event("reset", value=cmd.value, cid=cmd.id)
            self._jump()
        elif k in ("push", "push_joint"):
            pulse = cmd.fn()  # type: ignore[misc]
            pulse.id = cmd.id
            self._pulses.append(pulse)
            self._event(k, cmd.name, cmd.value, cmd.id)
        elif k == "param":
            self.params.set(cmd.name, cmd.value)  # type: ignore[arg-type]
            self._event("param", cmd.name, cmd.value, cmd.id)
        elif k == "mocap":
            mid, p, q = cmd.fn()  # type: ignore[misc]
            if p is not None:
                d.mocap_pos[mid] = p
            if q is not None:
                d.mocap_quat[mid] = q
            self._event("mocap", cmd.name, cmd.value, cmd.id)
        elif k == "_sync":  # internal: read in the sim thread (episode()); not an input
            cmd.fn()  # type: ignore[misc]
        elif k == "call":
            try:
                cmd.fn(m, d)  # type: ignore[misc]
                self._event("call", cmd.name, None, cmd.id)
            finally:
                self._jump()  # even a failed call may have written the state
        else:  # pragma: no cover - internal
            raise LabkitError(f"unknown command {k!r}")

    def _control(self) -> None:
        m, d = self.model, self.data
        out = self.policy(m, d)  # type: ignore[misc]
        if out is not None:
            u = np.asarray(out, dtype=float)
            if u.shape != self._ctrl_shape:
                raise InvalidInputError(
                    f"policy returned shape {u.shape}; it must return ctrl of shape ({m.nu},)"
                )
            # A sum is finite only when every entry is (one C reduction, no wrapper);
            # recheck element-wise so a finite overflow is not misreported.
            if not math.isfinite(u.sum()) and not np.isfinite(u).all():
                raise InvalidInputError(
                    f"policy returned NaN or infinite ctrl {u}; the step was not taken"
                )
            d.ctrl[:] = u
        if self.control_quantities is not None and self.logger is not None:
            self.logger.record_control(self, self.control_quantities(m, d) or {})

    def _step(self) -> None:
        """One physics step with everything scheduled on it (see the step order)."""
        m, d = self.model, self.data
        self._stepping = True
        try:
            step = self.step_count
            rate, slow_rate = self.control_rate, self.slow_rate
            # A failed step is retried as if it never started: both schedules
            # are rolled back (accumulator mode; divider mode needs nothing).
            k_before, slow_k_before = rate._next_k, slow_rate._next_k
            if self.slow is not None and slow_rate.due(step):
                try:
                    self.slow(m, d)
                except Exception:
                    slow_rate._next_k = slow_k_before
                    raise
            # Applied forces are cleared every step, then the active pushes added.
            xfrc, qfrc = d.xfrc_applied, d.qfrc_applied
            xfrc.fill(0.0)
            qfrc.fill(0.0)
            pulses = self._pulses
            for p in pulses:
                if p.kind == "body":
                    xfrc[p.index] += p.wrench
                else:
                    qfrc[p.index] += p.wrench[0]
            control_due = self.policy is not None and rate.due(step)
            if self.split_step:
                mujoco.mj_step1(m, d)
            if control_due:
                try:
                    self._control()
                except Exception:
                    rate._next_k = k_before
                    slow_rate._next_k = slow_k_before
                    raise
            q = None
            if self.quantities is not None:
                q = self.last_quantities = self.quantities(m, d) or {}
            if self.logger is not None:
                self.logger.record(self, q)
            if self.split_step:
                mujoco.mj_step2(m, d)
            else:
                mujoco.mj_step(m, d)
            # The step is committed: only now does a push lose a step.
            if pulses:
                for p in pulses:
                    p.steps_left -= 1
                self._pulses = [p for p in pulses if p.steps_left > 0]
            self.step_count = step + 1
            self.total_steps += 1
            # Warning counters only grow between resets: compare raw bytes (cheap).
            if self._warn_view.tobytes() != self._warn_bytes:
                self._on_warning()
        finally:
            self._stepping = False

    def _on_warning(self) -> None:
        d = self.data
        w = self._warn_view.copy()
        old = np.frombuffer(self._warn_bytes, dtype=w.dtype)
        names = [mujoco.mjtWarning(i).name for i in np.flatnonzero(w != old)]
        self._warn_bytes = w.tobytes()
        self._event("warning", ",".join(names), None)
        if not np.isfinite(d.qpos).all() or not np.isfinite(d.qvel).all():
            self.error = f"simulation became unstable ({', '.join(names)})"

    def _loop(self) -> None:
        tm = self._timing
        tm.wall0 = 0.0
        while not self._stop_flag.is_set():
            with self._run_lock:
                self._apply_commands()
                if self._pending_steps > 0:
                    # Take the steps owed now; a step command applied during them
                    # adds to the (cleared) count and runs at the next turn.
                    n, self._pending_steps = self._pending_steps, 0
                    ids, self._step_ids = self._step_ids, []
                    self._guarded_steps(n, honour_pause=False)
                    self._done_steps.extend(ids)
                    self._publish()
                elif not self._paused:
                    self._paced_turn()
                if self._dirty:
                    self._publish()
            if self._stop_flag.is_set():
                break
            if self._paused and self._pending_steps == 0:
                self._rtf = 0.0
                tm.wall0 = 0.0
                self._wake.wait(self.render_dt)
                self._wake.clear()
            elif self.paced:
                # Sleep until wall time reaches sim time (or a command arrives).
                ahead = (self.data.time - tm.sim0) / self.speed - (time.perf_counter() - tm.wall0)
                if ahead > 0:
                    self._wake.wait(min(ahead, self.render_dt))
                    self._wake.clear()
        self._rtf = 0.0
        with self._run_lock:
            self._apply_commands()
            self._finish_steps()  # the loop is done: nobody waits for these steps
            self._publish()

    def _paced_turn(self) -> None:
        """One turn of the running loop: the steps wall time owes, then maybe publish.

        Pacing only decides how many steps to take; the steps themselves are
        the same whatever the wall clock does (rule 3). The loop runs up to
        :data:`PACE_LEAD_S` ahead of wall time and then sleeps, so it wakes
        a few hundred times a second rather than once per step. After a
        stall (another thread held the GIL, the OS descheduled the process)
        it makes the lost time up at no more than :data:`CATCH_UP_RATE`
        times real time, a batch of at most :data:`PACE_BATCH_S` per turn;
        only a debt over :data:`CATCH_UP_S` is given up, so a slow policy
        lowers the RTF instead of freezing the GUI.
        """
        tm, speed, dt = self._timing, self.speed, self.timestep
        now = time.perf_counter()
        if tm.wall0 == 0.0:
            tm.wall0, tm.sim0, tm.last = now, self.data.time, now
            tm.window.clear()
        if not self.paced:
            n = 64  # free-running: batches between command checks
        else:
            owed = (now - tm.wall0) * speed - (self.data.time - tm.sim0)  # sim seconds
            if owed > CATCH_UP_S * speed:
                tm.wall0, tm.sim0 = now, self.data.time  # give up on lost time
                tm.lost += owed / speed
                owed = 0.0
            want = owed + PACE_LEAD_S * speed
            n = int(want / dt) + (1 if want > 0 else 0)
            cap = max(1, int(PACE_BATCH_S * speed / dt))
            if owed > dt:  # behind: catch up, but not in a burst
                cap = min(cap, int((now - tm.last) * speed * CATCH_UP_RATE / dt) + 1)
            n = min(n, cap)
        tm.last = now
        if n > 0:
            self._guarded_steps(n)
        now = time.perf_counter()
        self._update_rtf(now)
        if now - self._last_publish_wall >= self.render_dt:
            self._publish()

    def _update_rtf(self, now: float) -> None:
        win = self._timing.window
        win.append((now, self.data.time))
        while len(win) > 2 and now - win[0][0] > 1.0:
            win.popleft()
        (w0, s0), (w1, s1) = win[0], win[-1]
        if w1 - w0 > 0.2 and s1 >= s0:  # s1 < s0 right after a reset
            self._rtf = (s1 - s0) / (w1 - w0)

    def _guarded_steps(self, n: int, *, honour_pause: bool = True) -> int:
        """Step ``n`` times, applying commands between steps; pause on an error."""
        done = 0
        cmds, stop = self._cmds, self._stop_flag
        for _ in range(n):
            if done:
                if cmds:
                    self._apply_commands()
                if stop.is_set() or (honour_pause and self._paused):
                    break  # a pause posted mid-batch takes effect at once
            try:
                self._step()
            except Exception as exc:
                self.error = f"{type(exc).__name__}: {exc}"
                self._paused = True
                self._event("error", type(exc).__name__, str(exc))
                self._publish()
                return done
            done += 1
            if self.error is not None:
                self._paused = True
                self._publish()
                return done
        return done

    def _publish(self) -> None:
        m, d, r = self.model, self.data, self._render_data
        r.qpos[:] = d.qpos
        r.mocap_pos[:] = d.mocap_pos
        r.mocap_quat[:] = d.mocap_quat
        mujoco.mj_kinematics(m, r)
        ncon, cpos, cnorm, cdist = contact_arrays(d)
        q = {
            k: (np.array(v, copy=True) if isinstance(v, np.ndarray) else v)
            for k, v in self.last_quantities.items()
        }
        with self._snap_cond:
            self._snap_version += 1
            snap = Snapshot(
                version=self._snap_version,
                time=float(d.time),
                step=int(self.step_count),
                qpos=d.qpos.copy(),
                qvel=d.qvel.copy(),
                ctrl=d.ctrl.copy(),
                xpos=r.xpos.copy(),
                xquat=r.xquat.copy(),
                geom_xpos=r.geom_xpos.copy(),
                geom_xmat=r.geom_xmat.copy(),
                site_xpos=r.site_xpos.copy(),
                site_xmat=r.site_xmat.copy(),
                mocap_pos=d.mocap_pos.copy(),
                mocap_quat=d.mocap_quat.copy(),
                xfrc_applied=d.xfrc_applied.copy(),
                ncon=ncon,
                contact_pos=cpos,
                contact_normal=cnorm,
                contact_dist=cdist,
                quantities=q,
                params=self.params.as_dict(),
                paused=self._paused,
                rtf=self._rtf,
                speed=self.speed,
                wall_time=time.time(),
                error=self.error,
            )
            self._snapshot = snap
            subs = list(self._subscribers)
            self._snap_cond.notify_all()
        self._last_publish_wall = time.perf_counter()
        self._dirty = False
        if self._taken_upto > self._applied_upto or self._new_steps or self._done_steps:
            with self._applied_cond:
                self._steps_waiting.update(self._new_steps)
                self._steps_waiting.difference_update(self._done_steps)
                self._applied_upto = max(self._applied_upto, self._taken_upto)
                self._applied_cond.notify_all()
            self._new_steps.clear()
            self._done_steps.clear()
        for fn in subs:
            try:
                fn(snap)
            except Exception as exc:  # a broken subscriber must not stop physics
                self.error = f"snapshot subscriber failed: {exc!r}"
