"""The simulation thread's side of a session: apply commands, take steps, publish.

Only code in this module and the commands' ``apply`` (run by the thread that
holds the loop's run lock: the background loop, or the caller's thread in
:meth:`SimulationLoop.run_for`) writes ``MjData`` besides the step itself;
see docs/architecture.md.
"""

from __future__ import annotations

import math
import threading
import time
from typing import Any

import mujoco

from labkit.checks import finite_array
from labkit.errors import LabkitError
from labkit.sim.snapshot import take_snapshot


class SimulationLoop:
    """The loop of one :class:`labkit.sim.Session`: commands, steps, publishing.

    It uses the session's parts (``stepper``, ``commands``, ``pacer``,
    ``publisher``, ``params``, ``events``, ``error``) and owns the state of
    running them.

    Parameters
    ----------
    session
        The :class:`labkit.sim.Session` it runs (typed ``Any``: the session
        module imports this one).

    Attributes
    ----------
    paused
        True while the loop holds still (commands are still applied).
    pending_steps
        Steps owed to :class:`~labkit.sim.commands.Step` commands.
    run_lock
        Held by whichever thread is stepping (re-entrant).
    thread
        The background thread, or ``None``.
    """

    def __init__(self, session: Any) -> None:
        self.session = session
        self.paused = False
        self.pending_steps = 0
        self.run_lock = threading.RLock()
        self.thread: threading.Thread | None = None
        self.stop_flag = threading.Event()
        self._render_data = mujoco.MjData(session.model)
        self._last_publish_wall = -math.inf
        self._dirty = False

    # -- commands --------------------------------------------------------------
    def apply_commands(self) -> None:
        """Apply every queued command, oldest first; a failing one becomes an error event."""
        cmds = self.session.commands.take()
        if not cmds:
            return
        self._dirty = True  # viewers must see the effect even while paused
        for cmd in cmds:
            try:
                cmd.apply(self)
            except Exception as exc:  # a bad custom callable must not kill the loop
                self.session.error = f"{cmd.kind} command failed: {exc!r}"
                self.event("error", cmd.kind, repr(exc), cmd.id)

    def event(self, kind: str, name: Any = None, value: Any = None, cid: int = 0) -> None:
        """Record an event in the session's list and its log."""
        s = self.session
        ev = {
            "time": float(s.data.time),
            "step": int(s.stepper.total_steps),
            "kind": kind,
            "name": name,
            "value": value,
            "id": int(cid),
        }
        s.events.append(ev)
        if s.stepper.logger is not None:
            s.stepper.logger.event(ev)

    def jump(self) -> None:
        """The state jumped (a reset, a call): the log records it."""
        s = self.session
        if s.stepper.logger is not None:
            s.stepper.logger.jump(s)

    def on_warning(self, names: list[str]) -> None:
        """New MuJoCo warnings in a step: an event, and an error once the state is unstable."""
        self.event("warning", ",".join(names), None)
        if self.session.stepper.unstable():
            self.session.error = f"simulation became unstable ({', '.join(names)})"

    # -- the background loop ----------------------------------------------------
    def run(self) -> None:
        """The background thread's body: until :attr:`stop_flag`, steps paced to wall time."""
        s = self.session
        pacer, wake = s.pacer, s.commands.wake
        pacer.reanchor()
        while not self.stop_flag.is_set():
            with self.run_lock:
                self.apply_commands()
                if self.pending_steps > 0:
                    # Take the steps owed now; a step command applied during them
                    # adds to the (cleared) count and runs at the next turn.
                    n, self.pending_steps = self.pending_steps, 0
                    ids = s.commands.take_pending_steps()
                    self.guarded_steps(n, honour_pause=False)
                    s.commands.steps_finished(ids)
                    self.publish()
                elif not self.paused:
                    self.paced_turn()
                if self._dirty:
                    self.publish()
            if self.stop_flag.is_set():
                break
            if self.paused and self.pending_steps == 0:
                pacer.idle()
                wake.wait(s.render_dt)
                wake.clear()
            else:
                # Sleep until wall time reaches sim time (or a command arrives).
                ahead = pacer.ahead(s.data.time)
                if ahead > 0:
                    wake.wait(min(ahead, s.render_dt))
                    wake.clear()
        pacer.rtf = 0.0
        with self.run_lock:
            self.apply_commands()
            s.commands.steps_finished()  # the loop is done: nobody waits for these steps
            self.publish()

    def paced_turn(self) -> None:
        """One turn of the running loop: the steps wall time owes, then maybe publish."""
        s = self.session
        n = s.pacer.steps_due(s.data.time)
        if n > 0:
            self.guarded_steps(n)
        s.pacer.measure(s.data.time)
        if time.perf_counter() - self._last_publish_wall >= s.render_dt:
            self.publish()

    def guarded_steps(self, n: int, *, honour_pause: bool = True) -> int:
        """Step ``n`` times, applying commands between steps; pause on an error."""
        s = self.session
        done = 0
        cmds, stop, step = s.commands, self.stop_flag, s.stepper.step
        for _ in range(n):
            if done:
                if cmds:
                    self.apply_commands()
                if stop.is_set() or (honour_pause and self.paused):
                    break  # a pause posted mid-batch takes effect at once
            try:
                step()
            except Exception as exc:
                s.error = f"{type(exc).__name__}: {exc}"
                self.paused = True
                self.event("error", type(exc).__name__, str(exc))
                self.publish()
                return done
            done += 1
            if s.error is not None:
                self.paused = True
                self.publish()
                return done
        return done

    # -- headless running (caller's thread) ------------------------------------------
    def run_for(self, seconds: float, *, progress: bool = False) -> None:
        """Run ``round(seconds / timestep)`` steps now, unpaced (see :meth:`Session.run_for`)."""
        s = self.session
        n = int(round(float(finite_array("seconds", seconds)) / s.timestep))
        if s.running:
            raise LabkitError("the session runs in the background; stop() it before run_for()")
        bar = None
        if progress:
            from tqdm.auto import tqdm

            bar = tqdm(total=n, desc="simulating", unit="step")
        cmds, step, clock = s.commands, s.stepper.step, time.perf_counter
        with self.run_lock:
            self.apply_commands()
            for i in range(n):
                if cmds:  # commands posted from callbacks run between steps
                    self.apply_commands()
                step()
                # Publish at the render rate in wall time, so viewers can follow a
                # headless run without slowing it down.
                if clock() - self._last_publish_wall >= s.render_dt:
                    self.publish()
                if bar is not None and i % 100 == 99:
                    bar.update(100)
            self.publish()
        if bar is not None:
            bar.update(n - bar.n)
            bar.close()

    # -- publishing ---------------------------------------------------------------
    def publish(self) -> None:
        """Publish a snapshot of the current state; release the commands taken so far."""
        s = self.session
        m, d, r = s.model, s.data, self._render_data
        # Geometry from the current qpos on a private MjData: the live one may
        # hold kinematics of the state before mj_step2.
        r.qpos[:] = d.qpos
        r.mocap_pos[:] = d.mocap_pos
        r.mocap_quat[:] = d.mocap_quat
        mujoco.mj_kinematics(m, r)
        pacer, stepper = s.pacer, s.stepper

        def make(version: int) -> Any:
            return take_snapshot(
                d,
                r,
                version=version,
                step=stepper.step_count,
                quantities=stepper.last_quantities,
                params=s.params.as_dict(),
                paused=self.paused,
                rtf=pacer.rtf,
                speed=pacer.speed,
                error=s.error,
            )

        def released() -> None:
            self._last_publish_wall = time.perf_counter()
            self._dirty = False
            s.commands.release()

        def failed(exc: Exception) -> None:  # a broken subscriber must not stop physics
            s.error = f"snapshot subscriber failed: {exc!r}"

        s.publisher.publish(make, before_subscribers=released, on_error=failed)
