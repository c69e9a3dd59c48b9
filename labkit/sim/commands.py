"""The command queue: inputs from any thread, applied by the simulation thread.

GUI callbacks, notebook cells and policies post commands; the loop takes
them between two steps (rule 2 of docs/architecture.md). Each command gets
an id, drawn under the lock that orders the queue, so ids increase in the
order the loop applies them. :meth:`CommandQueue.wait_applied` blocks until
a command was applied *and* a snapshot published after it.

Each command is a small dataclass (:class:`Pause`, :class:`Step`,
:class:`Push`, ...) holding its validated data; the loop calls its
:meth:`Command.apply` between steps.
"""

from __future__ import annotations

import itertools
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, ClassVar

import mujoco

from labkit.errors import InvalidInputError
from labkit.sim.loop import SimulationLoop
from labkit.sim.validate import keyframe_id


@dataclass
class Command:
    """One posted input, applied by the simulation thread between two steps.

    Each kind is a small dataclass that carries its own data and says what
    it does in :meth:`apply`; ``kind`` names it in the session's events.
    """

    kind: ClassVar[str] = "command"
    id: int = field(default=0, kw_only=True)

    def apply(self, loop: SimulationLoop) -> None:
        """Act on the session ``loop`` runs (the simulation thread, between steps)."""
        raise NotImplementedError


@dataclass
class Pause(Command):
    """Hold the simulation still (commands are still applied)."""

    kind: ClassVar[str] = "pause"

    def apply(self, loop: SimulationLoop) -> None:
        loop.paused = True
        loop.event("pause", cid=self.id)


@dataclass
class Resume(Command):
    """Continue; cancels single steps not yet taken and clears the error."""

    kind: ClassVar[str] = "resume"

    def apply(self, loop: SimulationLoop) -> None:
        loop.paused = False
        loop.pending_steps = 0
        loop.session.commands.steps_finished()
        loop.session.error = None
        loop.session.pacer.reanchor()
        loop.event("resume", cid=self.id)


@dataclass
class Step(Command):
    """Pause, then take ``steps`` steps (applied once they are taken)."""

    kind: ClassVar[str] = "step"
    steps: int = 1

    def apply(self, loop: SimulationLoop) -> None:
        loop.paused = True
        loop.pending_steps += self.steps
        loop.session.commands.steps_started(self.id)
        loop.event("step", value=self.steps, cid=self.id)


@dataclass
class Reset(Command):
    """Reset to ``qpos0`` or to a keyframe (validated when posted)."""

    kind: ClassVar[str] = "reset"
    keyframe: str | int | None = None

    def apply(self, loop: SimulationLoop) -> None:
        s = loop.session
        m, d = s.model, s.data
        if self.keyframe is None:
            mujoco.mj_resetData(m, d)
        else:
            mujoco.mj_resetDataKeyframe(m, d, keyframe_id(m, self.keyframe))
        mujoco.mj_forward(m, d)
        if s.on_reset is not None:
            s.on_reset(m, d)
        s.stepper.restart()
        s.pacer.reanchor()  # sim time jumped back
        reset_hook = getattr(s.stepper.policy, "reset", None)
        if callable(reset_hook):
            reset_hook()
        loop.event("reset", value=self.keyframe, cid=self.id)
        loop.jump()


@dataclass
class Push(Command):
    """Start a force pulse on a body (``pulse``, built and validated when posted)."""

    kind: ClassVar[str] = "push"
    target: str
    value: Any
    pulse: Any

    def apply(self, loop: SimulationLoop) -> None:
        self.pulse.id = self.id
        loop.session.stepper.pushes.add(self.pulse)
        loop.event(self.kind, self.target, self.value, self.id)


@dataclass
class PushJoint(Push):
    """Start a generalized-force pulse on a joint."""

    kind: ClassVar[str] = "push_joint"


@dataclass
class SetParam(Command):
    """Change a parameter (validated when posted)."""

    kind: ClassVar[str] = "param"
    name: str
    value: Any

    def apply(self, loop: SimulationLoop) -> None:
        loop.session.params.set(self.name, self.value)
        loop.event("param", self.name, self.value, self.id)


@dataclass
class SetMocap(Command):
    """Move mocap body ``mocap_id`` (either part may be ``None``: left as is)."""

    kind: ClassVar[str] = "mocap"
    body: str
    value: Any
    mocap_id: int
    pos: Any = None
    quat: Any = None

    def apply(self, loop: SimulationLoop) -> None:
        d = loop.session.data
        if self.pos is not None:
            d.mocap_pos[self.mocap_id] = self.pos
        if self.quat is not None:
            d.mocap_quat[self.mocap_id] = self.quat
        loop.event("mocap", self.body, self.value, self.id)


@dataclass
class Call(Command):
    """Run ``fn(model, data)``; the state after it is logged as a jump."""

    kind: ClassVar[str] = "call"
    fn: Callable[[mujoco.MjModel, mujoco.MjData], Any]
    name: str = "call"

    def apply(self, loop: SimulationLoop) -> None:
        s = loop.session
        try:
            self.fn(s.model, s.data)
            loop.event("call", self.name, None, self.id)
        finally:
            loop.jump()  # even a failed call may have written the state


@dataclass
class Sync(Command):
    """Internal: run ``fn()`` in the simulation thread (no event; not an input)."""

    kind: ClassVar[str] = "sync"
    fn: Callable[[], Any]

    def apply(self, loop: SimulationLoop) -> None:
        self.fn()


class CommandQueue:
    """Posted commands and the bookkeeping behind ``wait_applied``.

    The simulation thread calls :meth:`take` between steps, reports the step
    commands it started (:meth:`steps_started`) and finished
    (:meth:`steps_finished`), and calls :meth:`release` right after each
    publish: only then are the commands taken so far "applied".
    """

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._queue: deque[Command] = deque()
        self._ids = itertools.count(1)
        self.last_id = 0  # the latest id handed out
        self.wake = threading.Event()  # set on every post (the loop sleeps on it)
        # Ids up to _applied_upto are applied and published, except step
        # commands whose steps are still to come (_steps_waiting). Both change
        # only in release(), under _applied. Simulation-thread bookkeeping:
        self._applied = threading.Condition()
        self._applied_upto = 0
        self._steps_waiting: set[int] = set()
        self._taken_upto = 0
        self._new_steps: list[int] = []  # step commands taken since the last release
        self._pending_steps: list[int] = []  # step commands whose steps are still to take
        self._done_steps: list[int] = []  # finished or cancelled since the last release

    def __len__(self) -> int:
        return len(self._queue)  # atomic: a cheap check without the lock

    def post(self, cmd: Command) -> int:
        """Queue ``cmd``, give it the next id and return the id."""
        with self._lock:
            cmd.id = next(self._ids)
            self.last_id = cmd.id
            self._queue.append(cmd)
        self.wake.set()
        return cmd.id

    def take(self) -> list[Command]:
        """Every queued command, oldest first (the simulation thread, between steps)."""
        if not self._queue:
            return []
        with self._lock:
            cmds = list(self._queue)
            self._queue.clear()
        self._taken_upto = max(self._taken_upto, cmds[-1].id)
        return cmds

    def steps_started(self, cid: int) -> None:
        """A step command was applied; it is not applied until its steps are taken."""
        self._new_steps.append(cid)
        self._pending_steps.append(cid)

    def take_pending_steps(self) -> list[int]:
        """The step commands whose steps the loop takes now (pass to :meth:`steps_finished`)."""
        ids, self._pending_steps = self._pending_steps, []
        return ids

    def steps_finished(self, ids: list[int] | None = None) -> None:
        """Step commands done or cancelled (default: every pending one)."""
        self._done_steps.extend(self.take_pending_steps() if ids is None else ids)

    def release(self) -> None:
        """A snapshot was just published: wake whoever waits for what was taken."""
        if self._taken_upto > self._applied_upto or self._new_steps or self._done_steps:
            with self._applied:
                self._steps_waiting.update(self._new_steps)
                self._steps_waiting.difference_update(self._done_steps)
                self._applied_upto = max(self._applied_upto, self._taken_upto)
                self._applied.notify_all()
            self._new_steps.clear()
            self._done_steps.clear()

    def check_id(self, command_id: Any) -> int:
        """``command_id`` as an int this queue handed out (or 0); raise otherwise."""
        if isinstance(command_id, bool) or not hasattr(command_id, "__index__"):
            raise InvalidInputError(
                f"wait_applied takes the int id a command returned, got {command_id!r}"
            )
        cid = int(command_id)
        if cid < 0 or cid > self.last_id:
            raise InvalidInputError(
                f"no command with id {cid} was posted to this session "
                f"(ids run from 1 to {self.last_id}; 0 means applied at once)"
            )
        return cid

    def is_applied(self, cid: int) -> bool:
        """True once command ``cid`` was applied and published (``0``: always)."""
        with self._applied:
            return cid == 0 or (cid <= self._applied_upto and cid not in self._steps_waiting)

    def wait_applied(
        self, cid: int, timeout: float | None, *, drain: Callable[[], None] | None = None
    ) -> bool:
        """Block until :meth:`is_applied`; ``False`` when ``timeout`` passes first.

        ``drain`` is called before each short wait: when no loop runs, it
        applies the queue in the waiting thread.
        """
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            if drain is not None and self._queue:
                drain()
            with self._applied:
                if cid <= self._applied_upto and cid not in self._steps_waiting:
                    return True
                left = 0.05 if deadline is None else deadline - time.monotonic()
                if left <= 0:
                    return False
                # Short waits: re-check whether the loop stopped with the command queued.
                self._applied.wait(min(left, 0.05))
