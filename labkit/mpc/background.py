"""Planning on a background thread while the simulation runs (as MJPC does).

The simulation thread and the planner thread share only two hand-offs,
each a whole object swapped under one condition variable:

* the *latest state*: :meth:`BackgroundPlanner.post` (the session's slow
  callback) copies the state with ``mj_getState`` and the mocap poses;
* the *newest finished policy*: the planner thread copies the agent's
  policy (every array) after each iteration and publishes the copy with the
  sim time of the state it was planned from.

The planner loop takes the latest posted state at the start of every
iteration, so when planning is slower than the plan period it plans back to
back from the newest state (skipping the ones in between), and when it is
faster it plans once per posted state. The simulation thread acts on the
newest finished policy (its time-indexed controls and iLQG's feedback
``K (x - x_nom)`` at ``data.time``) and never waits for a plan, unless the
plan is *late*: the newest policy was planned from a state more than
:attr:`BackgroundPlanner.max_lag` seconds of sim time before ``data.time``
(or there is none yet). Then it waits for the next finished policy. At
speed 1 that bound is only reached when the planner falls behind by several
plan periods; in a free-running session it is what keeps the planner in the
loop at all.

Plans then depend on thread timing, so this mode is not deterministic; the
episode log records the applied controls, so a control replay of such a log
is still exact. Synchronous planning (:meth:`Agent.plan` in the slow
callback) stays the deterministic mode (docs/decisions.md).
"""

from __future__ import annotations

import dataclasses
import threading
import time
from typing import Any

import mujoco
import numpy as np

from labkit.checks import positive
from labkit.errors import LabkitError
from labkit.mpc.trajectory import Policy

#: Default :attr:`BackgroundPlanner.max_lag` in plan periods.
LATE_PLAN_PERIODS = 5
#: Wall seconds a late-plan wait may last before the planner counts as stuck.
STUCK_S = 30.0


def snapshot_policy(policy: Policy) -> Policy:
    """A copy of ``policy`` that shares no array with the planner."""
    return dataclasses.replace(
        policy,
        **{
            f.name: np.array(getattr(policy, f.name), copy=True)
            for f in dataclasses.fields(policy)
            if isinstance(getattr(policy, f.name), np.ndarray)
        },
    )


@dataclasses.dataclass(frozen=True)
class Published:
    """A finished plan as the simulation thread sees it.

    Attributes
    ----------
    policy
        The copied policy (no array shared with the planner).
    planned_at
        Sim time of the state it was planned from.
    sim
        The planner's simulator (for the feedback's state difference).
    stats
        The iteration's statistics.
    """

    policy: Policy
    planned_at: float
    sim: Any
    stats: Any


class BackgroundPlanner:
    """Run an :class:`~labkit.mpc.agent.Agent`'s planner on its own thread.

    Parameters
    ----------
    agent
        The agent (its settings may change between iterations; changes wait
        for the iteration in flight, as they take the agent's lock).
    max_lag
        Sim seconds a policy may lag ``data.time`` before the simulation
        waits for a newer one (default :data:`LATE_PLAN_PERIODS` plan periods).

    Attributes
    ----------
    late_waits
        How many times the simulation waited for a late plan.
    wait_wall
        Wall seconds it spent waiting.
    plans
        Policies published since the start.
    lag
        ``data.time - planned_at`` of the policy of the latest action.
    error
        The planner thread's exception message, if it died.
    """

    def __init__(self, agent: Any, max_lag: float | None = None) -> None:
        self.agent = agent
        self._max_lag = None if max_lag is None else positive("max_lag", max_lag)
        self._cond = threading.Condition()
        self._state: tuple[np.ndarray, np.ndarray, np.ndarray, int] | None = None
        self._posted = 0  # sequence number of the latest posted state
        self._taken = 0  # sequence number of the state the planner last took
        self._generation = 0  # bumped by reset(): plans in flight are dropped
        self._published: Published | None = None
        self._thread: threading.Thread | None = None
        self._stop = False
        self.late_waits = 0
        self.wait_wall = 0.0
        self.plans = 0
        self.lag = 0.0
        self.error: str | None = None

    @property
    def max_lag(self) -> float:
        """Sim seconds a policy may lag before the simulation waits (see the module notes)."""
        if self._max_lag is None:
            return LATE_PLAN_PERIODS * self.agent.plan_period
        return self._max_lag

    # ---- lifecycle ------------------------------------------------------------
    @property
    def running(self) -> bool:
        """True while the planner thread is alive."""
        return self._thread is not None and self._thread.is_alive()

    def start(self) -> BackgroundPlanner:
        """Start the planner thread (idempotent)."""
        if self.running:
            return self
        self._stop = False
        self.error = None
        self._thread = threading.Thread(target=self._loop, name="labkit-planner", daemon=True)
        self._thread.start()
        return self

    def stop(self, timeout: float = 10.0) -> None:
        """Stop the planner thread after its iteration in flight; join it."""
        t = self._thread
        if t is None:
            return
        with self._cond:
            self._stop = True
            self._cond.notify_all()
        t.join(timeout)
        if t.is_alive():
            raise LabkitError(f"the planner thread did not stop within {timeout} s")
        self._thread = None

    def reset(self) -> None:
        """Forget the posted state and the published policy (after a session reset)."""
        with self._cond:
            self._generation += 1
            self._state = None
            self._published = None
            self._cond.notify_all()

    # ---- the simulation thread ----------------------------------------------------
    def post(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        """Hand the planner the current state (copied; ``data`` is only read)."""
        x = self.agent.planner.sim.state_of(model, data)
        with self._cond:
            self._posted += 1
            self._state = (x, data.mocap_pos.copy(), data.mocap_quat.copy(), self._generation)
            self._cond.notify_all()

    @property
    def published(self) -> Published | None:
        """The newest finished plan (one attribute read: swapped whole)."""
        return self._published

    def action(self, model: mujoco.MjModel, data: mujoco.MjData, wait: bool = True) -> np.ndarray:
        """Control of the newest finished policy at ``data.time``.

        With ``wait`` (planning on), a plan later than :attr:`max_lag` (or
        none yet) is waited for; without it the last policy is held.

        Raises
        ------
        LabkitError
            If the planner thread died or is not running while a plan is due.
        """
        pub = self._published
        if wait and (pub is None or data.time - pub.planned_at > self.max_lag + 1e-9):
            pub = self._wait_for(float(data.time))
        if pub is None:  # no plan at all (planning off): zero control, clipped
            u = np.zeros(model.nu)
            r = self.agent.planner.ctrl_range
            return u if r is None else np.clip(u, r[:, 0], r[:, 1])
        self.lag = float(data.time) - pub.planned_at
        policy = pub.policy
        dx = None
        if policy.K is not None and policy.states is not None:
            x = pub.sim.state_of(model, data)
            dx = pub.sim.difference(x, policy.states[policy.index(data.time)])
        return policy.action(float(data.time), dx)

    def _wait_for(self, now: float) -> Published:
        t0 = time.perf_counter()
        self.late_waits += 1
        with self._cond:
            while True:
                pub = self._published
                if pub is not None and now - pub.planned_at <= self.max_lag + 1e-9:
                    break
                if self.error is not None:
                    raise LabkitError(f"the planner thread failed: {self.error}")
                if not self.running or time.perf_counter() - t0 > STUCK_S:
                    raise LabkitError(
                        "a plan is late and the planner thread is not running; "
                        "start() the BackgroundPlanner (or plan synchronously)"
                    )
                self._cond.wait(0.05)
        self.wait_wall += time.perf_counter() - t0
        return pub

    # ---- the planner thread ---------------------------------------------------------
    def _loop(self) -> None:
        agent = self.agent
        model = agent.model
        d = mujoco.MjData(model)
        full = mujoco.mjtState.mjSTATE_FULLPHYSICS
        try:
            while True:
                with self._cond:
                    while not self._stop and (self._state is None or self._taken == self._posted):
                        self._cond.wait()
                    if self._stop:
                        return
                    x, mpos, mquat, gen = self._state  # type: ignore[misc]
                    self._taken = self._posted
                mujoco.mj_setState(model, d, x, full)
                d.mocap_pos[:], d.mocap_quat[:] = mpos, mquat
                mujoco.mj_forward(model, d)
                with agent._lock:  # settings, planner switches and resets wait for this
                    stats = agent.plan(model, d)
                    pub = Published(
                        snapshot_policy(agent.policy), float(d.time), agent.planner.sim, stats
                    )
                with self._cond:
                    if gen == self._generation:
                        self._published = pub
                        self.plans += 1
                    self._cond.notify_all()
        except Exception as exc:  # reported to the simulation thread at its next wait
            with self._cond:
                self.error = f"{type(exc).__name__}: {exc}"
                self._cond.notify_all()
