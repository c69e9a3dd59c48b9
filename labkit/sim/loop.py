"""The simulation thread's side of a session: apply commands, take steps, publish.

Only code in this module (run by the thread that holds the session's run
lock: the background loop, or the caller's thread in :meth:`run_for`)
writes ``MjData`` besides the step itself; see docs/architecture.md.
"""

from __future__ import annotations

import time
from typing import Any

import mujoco

from labkit.checks import finite_array
from labkit.errors import LabkitError
from labkit.sim.commands import Command
from labkit.sim.snapshot import take_snapshot
from labkit.sim.validate import keyframe_id


class SimulationLoop:
    """The loop methods of :class:`labkit.sim.Session` (mixed into it).

    They use the session's parts: ``stepper``, ``commands``, ``pacer``,
    ``publisher``, and its ``params``, ``events`` and ``error``.
    """

    # -- commands --------------------------------------------------------------
    def _apply_commands(self) -> None:
        cmds = self.commands.take()
        if not cmds:
            return
        self._dirty = True  # viewers must see the effect even while paused
        for cmd in cmds:
            try:
                self._apply(cmd)
            except Exception as exc:  # a bad custom callable must not kill the loop
                self.error = f"{cmd.kind} command failed: {exc!r}"
                self._event("error", cmd.kind, repr(exc), cmd.id)

    def _apply(self, cmd: Command) -> None:
        m, d, k = self.model, self.data, cmd.kind
        if k == "pause":
            self._paused = True
            self._event("pause", cid=cmd.id)
        elif k == "resume":
            self._paused = False
            self._pending_steps = 0
            self.commands.steps_finished()  # a resume cancels single steps not yet taken
            self.error = None
            self.pacer.reanchor()
            self._event("resume", cid=cmd.id)
        elif k == "step":
            self._paused = True
            self._pending_steps += cmd.steps
            self.commands.steps_started(cmd.id)
            self._event("step", value=cmd.steps, cid=cmd.id)
        elif k == "reset":
            if cmd.value is None:
                mujoco.mj_resetData(m, d)
            else:
                mujoco.mj_resetDataKeyframe(m, d, keyframe_id(m, cmd.value))
            mujoco.mj_forward(m, d)
            if self.on_reset is not None:
                self.on_reset(m, d)
            self.stepper.restart()
            self.pacer.reanchor()  # sim time jumped back
            reset_hook = getattr(self.stepper.policy, "reset", None)
            if callable(reset_hook):
                reset_hook()
            self._event("reset", value=cmd.value, cid=cmd.id)
            self._jump()
        elif k in ("push", "push_joint"):
            pulse = cmd.fn()  # type: ignore[misc]
            pulse.id = cmd.id
            self.stepper.pushes.add(pulse)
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
        elif k == "sync":  # internal: read in the sim thread (episode()); not an input
            cmd.fn()  # type: ignore[misc]
        elif k == "call":
            try:
                cmd.fn(m, d)  # type: ignore[misc]
                self._event("call", cmd.name, None, cmd.id)
            finally:
                self._jump()  # even a failed call may have written the state
        else:  # pragma: no cover - internal
            raise LabkitError(f"unknown command {k!r}")

    def _event(self, kind: str, name: Any = None, value: Any = None, cid: int = 0) -> None:
        ev = {
            "time": float(self.data.time),
            "step": int(self.stepper.total_steps),
            "kind": kind,
            "name": name,
            "value": value,
            "id": int(cid),
        }
        self.events.append(ev)
        if self.stepper.logger is not None:
            self.stepper.logger.event(ev)

    def _jump(self) -> None:
        if self.stepper.logger is not None:
            self.stepper.logger.jump(self)

    def _on_warning(self, names: list[str]) -> None:
        self._event("warning", ",".join(names), None)
        if self.stepper.unstable():
            self.error = f"simulation became unstable ({', '.join(names)})"

    # -- the background loop ----------------------------------------------------
    def _loop(self) -> None:
        pacer, wake = self.pacer, self.commands.wake
        pacer.reanchor()
        while not self._stop_flag.is_set():
            with self._run_lock:
                self._apply_commands()
                if self._pending_steps > 0:
                    # Take the steps owed now; a step command applied during them
                    # adds to the (cleared) count and runs at the next turn.
                    n, self._pending_steps = self._pending_steps, 0
                    ids = self.commands.take_pending_steps()
                    self._guarded_steps(n, honour_pause=False)
                    self.commands.steps_finished(ids)
                    self._publish()
                elif not self._paused:
                    self._paced_turn()
                if self._dirty:
                    self._publish()
            if self._stop_flag.is_set():
                break
            if self._paused and self._pending_steps == 0:
                pacer.idle()
                wake.wait(self.render_dt)
                wake.clear()
            else:
                # Sleep until wall time reaches sim time (or a command arrives).
                ahead = pacer.ahead(self.data.time)
                if ahead > 0:
                    wake.wait(min(ahead, self.render_dt))
                    wake.clear()
        pacer.rtf = 0.0
        with self._run_lock:
            self._apply_commands()
            self.commands.steps_finished()  # the loop is done: nobody waits for these steps
            self._publish()

    def _paced_turn(self) -> None:
        """One turn of the running loop: the steps wall time owes, then maybe publish."""
        n = self.pacer.steps_due(self.data.time)
        if n > 0:
            self._guarded_steps(n)
        self.pacer.measure(self.data.time)
        if time.perf_counter() - self._last_publish_wall >= self.render_dt:
            self._publish()

    def _guarded_steps(self, n: int, *, honour_pause: bool = True) -> int:
        """Step ``n`` times, applying commands between steps; pause on an error."""
        done = 0
        cmds, stop, step = self.commands, self._stop_flag, self.stepper.step
        for _ in range(n):
            if done:
                if cmds:
                    self._apply_commands()
                if stop.is_set() or (honour_pause and self._paused):
                    break  # a pause posted mid-batch takes effect at once
            try:
                step()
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

    # -- headless running (caller's thread) ------------------------------------------
    def run_for(self, seconds: float, *, progress: bool = False) -> Any:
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
        cmds, step, clock = self.commands, self.stepper.step, time.perf_counter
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

    # -- publishing ---------------------------------------------------------------
    def _publish(self) -> None:
        m, d, r = self.model, self.data, self._render_data
        # Geometry from the current qpos on a private MjData: the live one may
        # hold kinematics of the state before mj_step2.
        r.qpos[:] = d.qpos
        r.mocap_pos[:] = d.mocap_pos
        r.mocap_quat[:] = d.mocap_quat
        mujoco.mj_kinematics(m, r)
        pacer = self.pacer

        def make(version: int) -> Any:
            return take_snapshot(
                d,
                r,
                version=version,
                step=self.stepper.step_count,
                quantities=self.stepper.last_quantities,
                params=self.params.as_dict(),
                paused=self._paused,
                rtf=pacer.rtf,
                speed=pacer.speed,
                error=self.error,
            )

        def released() -> None:
            self._last_publish_wall = time.perf_counter()
            self._dirty = False
            self.commands.release()

        def failed(exc: Exception) -> None:  # a broken subscriber must not stop physics
            self.error = f"snapshot subscriber failed: {exc!r}"

        self.publisher.publish(make, before_subscribers=released, on_error=failed)

    # Set by Session.__init__.
    model: mujoco.MjModel
    data: mujoco.MjData
    stepper: Any
    commands: Any
    pacer: Any
    publisher: Any
    params: Any
    events: list[dict[str, Any]]
    error: str | None
    on_reset: Any
    render_dt: float
    _paused: bool
    _pending_steps: int
    _dirty: bool
    _last_publish_wall: float
    _render_data: mujoco.MjData
    _stop_flag: Any
    _run_lock: Any
    timestep: float
    running: bool
