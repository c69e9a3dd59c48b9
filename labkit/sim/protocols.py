"""What the viewer and the logger need from a session, as typed protocols.

A :class:`labkit.sim.Session` satisfies both; the viewer's log replay
source satisfies :class:`ViewedSession`. Code on the other side of these
protocols uses only what they name.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol, runtime_checkable

import mujoco

from labkit.params import ParamSet
from labkit.sim.rate import Rate
from labkit.sim.snapshot import Snapshot


@runtime_checkable
class ViewedSession(Protocol):
    """What :class:`labkit.viewer.Viewer` reads and commands.

    ``data`` may be read only inside a :meth:`subscribe` callback (it runs
    in the thread that owns the state).
    """

    model: mujoco.MjModel
    data: mujoco.MjData
    params: ParamSet

    @property
    def running(self) -> bool: ...

    @property
    def paused(self) -> bool: ...

    def start(self) -> Any: ...

    def stop(self, timeout: float = ...) -> None: ...

    def snapshot(self) -> Snapshot: ...

    def wait_snapshot(
        self, after_version: int | None = ..., timeout: float | None = ...
    ) -> Snapshot: ...

    def subscribe(self, fn: Callable[[Snapshot], None]) -> Callable[[], None]: ...

    def toggle_pause(self) -> int: ...

    def step_once(self, n: int = ...) -> int: ...

    def reset(self, keyframe: Any = ...) -> int: ...

    def push(self, body: str, *args: Any, **kwargs: Any) -> int: ...

    def set_param(self, name: str, value: Any) -> int: ...

    def set_mocap(self, body: str, pos: Any = ..., quat: Any = ...) -> int: ...


class LoggedStepper(Protocol):
    """The session's stepper parts that go into the log's metadata."""

    control_rate: Rate
    slow_rate: Rate
    split_step: bool


@runtime_checkable
class LoggedSession(Protocol):
    """What :class:`labkit.log.EpisodeLogger` reads from the session it records."""

    model: mujoco.MjModel
    data: mujoco.MjData
    params: ParamSet
    lab: str
    model_name: str
    seed: int
    stepper: LoggedStepper
