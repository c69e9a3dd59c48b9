"""The step order: one physics step with everything scheduled on it.

What the log and a control replay rely on (docs/architecture.md, "The
session's step order")::

    (the session applies queued commands between steps)
    slow(model, data)                       if a slow period starts
    clear xfrc_applied / qfrc_applied, add active pushes
    mj_step1                                kinematics at the current state
    ctrl = policy(model, data)              if a control period starts
    quantities(model, data); log the row    state before the step + inputs
    mj_step2                                integrate

For the RK4 integrator ``mj_step1/2`` do not apply (``mj_step2`` would
integrate with Euler), so the stepper calls ``mj_step`` and the policy sees
the derived quantities of the previous step.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import mujoco
import numpy as np

from labkit.errors import InvalidInputError
from labkit.sim.disturbances import Pushes
from labkit.sim.rate import Rate

Policy = Callable[[mujoco.MjModel, mujoco.MjData], Any]
Hook = Callable[[mujoco.MjModel, mujoco.MjData], Any]


class Stepper:
    """Take steps in the documented order, and count them.

    Parameters
    ----------
    model, data
        The simulation (``data`` is written only here and by commands).
    control_dt, slow_dt
        Control and slow periods in sim seconds (see :class:`Rate`).
    policy, slow, quantities, control_quantities
        The callbacks (any may be ``None``; they may be replaced between steps).
    recorder
        What the logger is handed for each row (the owning session).

    Attributes
    ----------
    step_count, total_steps
        Steps since the last :meth:`restart`, and since construction.
    last_quantities
        What ``quantities`` returned at the latest step.
    stepping
        True while a step is under way.
    logger
        An :class:`labkit.log.EpisodeLogger` tapped into each step, or ``None``.
    on_warning
        ``on_warning(names)`` when MuJoCo raised new warnings during a step.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        data: mujoco.MjData,
        *,
        control_dt: float | None = None,
        slow_dt: float | None = None,
        policy: Policy | None = None,
        slow: Hook | None = None,
        quantities: Hook | None = None,
        control_quantities: Hook | None = None,
        recorder: Any = None,
    ) -> None:
        self.model, self.data = model, data
        dt = float(model.opt.timestep)
        self.control_rate = Rate(control_dt, dt)
        self.slow_rate = Rate(slow_dt, dt)
        self.policy = policy
        self.slow = slow
        self.quantities = quantities
        self.control_quantities = control_quantities
        self.recorder = recorder
        self.logger: Any = None
        self.pushes = Pushes()
        # RK4 cannot be split into mj_step1/mj_step2 (mj_step2 would use Euler).
        self.split_step = int(model.opt.integrator) != int(mujoco.mjtIntegrator.mjINT_RK4)
        self.step_count = 0
        self.total_steps = 0
        self.last_quantities: dict[str, Any] = {}
        self.stepping = False
        self.on_warning: Callable[[list[str]], None] | None = None
        self._ctrl_shape = (model.nu,)
        self.rebase_warnings()

    def restart(self) -> None:
        """The state was reset: count from zero, restart the schedules, drop the pushes."""
        self.step_count = 0
        self.control_rate.reset()
        self.slow_rate.reset()
        self.pushes.clear()
        self.rebase_warnings()

    def rebase_warnings(self) -> None:
        """Take the current warning counters as the baseline (after a reset)."""
        # The vectorised counters (the per-item list costs ~200 us); a live view.
        self._warn_view = self.data.warning.number
        self._warn_bytes = self._warn_view.tobytes()

    def step(self) -> None:
        """One physics step. A step that raises is not taken and can be retried."""
        m, d = self.model, self.data
        self.stepping = True
        try:
            step = self.step_count
            rate, slow_rate = self.control_rate, self.slow_rate
            # A failed step is retried as if it never started: both schedules
            # are rolled back (accumulator mode; divider mode needs nothing).
            k_before, slow_k_before = rate.checkpoint(), slow_rate.checkpoint()
            if self.slow is not None and slow_rate.due(step):
                try:
                    self.slow(m, d)
                except Exception:
                    slow_rate.restore(slow_k_before)
                    raise
            self.pushes.apply(d)
            control_due = self.policy is not None and rate.due(step)
            if self.split_step:
                mujoco.mj_step1(m, d)
            if control_due:
                try:
                    self._control()
                except Exception:
                    rate.restore(k_before)
                    slow_rate.restore(slow_k_before)
                    raise
            q = None
            if self.quantities is not None:
                q = self.last_quantities = self.quantities(m, d) or {}
            if self.logger is not None:
                self.logger.record(self.recorder, q)
            if self.split_step:
                mujoco.mj_step2(m, d)
            else:
                mujoco.mj_step(m, d)
            # The step is committed: only now does a push lose a step.
            self.pushes.advance()
            self.step_count = step + 1
            self.total_steps += 1
            # Warning counters only grow between resets: compare raw bytes (cheap).
            if self._warn_view.tobytes() != self._warn_bytes:
                self._new_warnings()
        finally:
            self.stepping = False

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
            self.logger.record_control(self.recorder, self.control_quantities(m, d) or {})

    def _new_warnings(self) -> None:
        w = self._warn_view.copy()
        old = np.frombuffer(self._warn_bytes, dtype=w.dtype)
        names = [mujoco.mjtWarning(i).name for i in np.flatnonzero(w != old)]
        self._warn_bytes = w.tobytes()
        if self.on_warning is not None:
            self.on_warning(names)

    def unstable(self) -> bool:
        """True when the state holds NaN or infinite values."""
        d = self.data
        return not np.isfinite(d.qpos).all() or not np.isfinite(d.qvel).all()
