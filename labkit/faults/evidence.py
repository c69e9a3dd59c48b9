"""The evidence a student walks the chain with, each computed from the episode's log.

A mixin of :class:`labkit.faults.FaultLab`: it needs ``model``, ``arm``,
``scenario`` and the target's mocap id ``_mid`` and the plate's geom id
``_plate`` of the lab it is mixed into.
"""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np

from labkit.faults.catalogue import PUSH_S, SITE, TARGET, Result
from labkit.robot import orientation_error, site_pose


class Evidence:
    """Tools that answer S2.13's questions about one episode (see each method)."""

    def tool_poses(self, log: Any) -> tuple[np.ndarray, np.ndarray]:
        """The tool's true world position ``(T, 3)`` and quaternion ``(T, 4)`` per log row.

        Recomputed from the logged ``qpos`` (forward kinematics), independent
        of anything the controller computed.
        """
        model, d = self.model, mujoco.MjData(self.model)
        sid = model.site(SITE).id
        pos = np.empty((log.T, 3))
        quat = np.empty((log.T, 4))
        for i in range(log.T):
            d.qpos[:] = log.qpos[i]
            mujoco.mj_kinematics(model, d)
            pos[i], quat[i] = site_pose(model, d, sid)
        return pos, quat

    def control_rows(self, result: Result) -> np.ndarray:
        """The log row of each control step: ``trace[k]`` belongs to ``log[control_rows()[k]]``."""
        rows = np.searchsorted(result.log.time, result.trace["time"] - 1e-9)
        return np.clip(rows, 0, result.log.T - 1)

    def trace_lag(self, result: Result, max_lag: int = 40) -> int | None:
        """How many rows behind the true tool position the controller's own one is.

        0: the controller saw the current state; ``k``: the state ``k`` steps
        old; ``None``: no lag up to ``max_lag`` fits (the trace is not a record
        of the states at all).
        """
        true, _ = self.tool_poses(result.log)
        rows = self.control_rows(result)
        seen = result.trace["tool_pos"]
        for lag in range(max_lag + 1):
            ok = rows >= lag
            if ok.sum() < 2:
                break
            if np.allclose(seen[ok], true[rows[ok] - lag], atol=1e-9):
                return lag
        return None

    def jacobian_check(self, result: Result) -> np.ndarray:
        """Per control step, how far the controller's ``J qdot`` is from the tool's motion.

        The tool's linear velocity comes from a central finite difference of
        the tool positions recomputed from the logged ``qpos``; the
        controller's from its traced Jacobian times the logged ``qvel``.
        Returns ``|J qdot - dp/dt| / |dp/dt|`` at the steps where the tool
        moves faster than 5 cm/s (an empty array if it never does).
        """
        log = result.log
        pos, _ = self.tool_poses(log)
        dt = self.model.opt.timestep
        vel = np.gradient(pos, dt, axis=0)
        rows = self.control_rows(result)
        inner = (rows > 0) & (rows < log.T - 1)
        rows = rows[inner]
        jac = result.trace["jac"][inner][:, :3]
        qd = log.qvel[rows][:, self.arm.dof_adr]
        # The logged qvel of row r is the velocity over step r; average rows r-1, r like
        # the central difference does.
        qd = 0.5 * (qd + log.qvel[rows - 1][:, self.arm.dof_adr])
        pred = np.einsum("tij,tj->ti", jac, qd)
        v = vel[rows]
        fast = np.linalg.norm(v, axis=1) > 0.05
        return np.linalg.norm(pred - v, axis=1)[fast] / np.linalg.norm(v, axis=1)[fast]

    def torque_split(self, result: Result, window: float = 0.2) -> dict[str, np.ndarray]:
        """The controller's torque split into feedback and feedforward, against ``h(q, qdot)``.

        Averages over the ``window`` seconds before the push of ``tau`` (the
        controller's whole command), ``feedforward`` (its compensation term, from
        its trace) and ``bias`` (``h`` recomputed from the logged state with
        ``Arm.bias``). A correct controller's feedforward equals ``bias``.
        """
        log, sc = result.log, self.scenario
        d = mujoco.MjData(self.model)
        rows = self.control_rows(result)
        tt = result.trace["time"]
        sel = (tt > sc.t_push - window) & (tt < sc.t_push)
        h = []
        for r in rows[sel]:
            d.qpos[:], d.qvel[:] = log.qpos[r], log.qvel[r]
            mujoco.mj_forward(self.model, d)
            h.append(self.arm.bias(d))
        tr = result.trace
        return {
            "tau": tr["tau"][sel].mean(axis=0),
            "feedforward": tr["tau_ff"][sel].mean(axis=0),
            "bias": np.mean(h, axis=0),
        }

    def contact(self, result: Result) -> dict[str, np.ndarray]:
        """The plate contact per log row, recomputed from the logged state and inputs.

        Returns ``time``, ``contacts`` (how many with the plate), ``force``
        (their summed normal force, N) and ``depth`` (the deepest
        penetration, m), from ``mj_forward`` at each row's ``qpos``, ``qvel``,
        ``ctrl`` and applied forces.
        """
        lg, model = result.log, self.model
        d = mujoco.MjData(model)
        n = np.zeros(lg.T)
        force = np.zeros(lg.T)
        depth = np.zeros(lg.T)
        f6 = np.zeros(6)
        xfrc, qfrc = lg.xfrc_applied, lg.qfrc_applied
        for r in range(lg.T):
            d.qpos[:], d.qvel[:], d.ctrl[:] = lg.qpos[r], lg.qvel[r], lg.ctrl[r]
            d.xfrc_applied[:], d.qfrc_applied[:] = xfrc[r], qfrc[r]
            d.mocap_pos[:], d.mocap_quat[:] = lg.mocap_pos[r], lg.mocap_quat[r]
            mujoco.mj_forward(model, d)
            for i in range(d.ncon):
                c = d.contact[i]
                if self._plate in (c.geom1, c.geom2):
                    n[r] += 1
                    mujoco.mj_contactForce(model, d, i, f6)
                    force[r] += f6[0]
                    depth[r] = max(depth[r], -c.dist)
        return {"time": lg.time, "contacts": n, "force": force, "depth": depth}

    def push_windows(self, result: Result) -> dict[str, Any]:
        """The pushes the log's events announce, and the force ``xfrc_applied`` held outside them.

        Returns ``events`` (``(start, duration, |force|)`` per push event) and
        ``outside`` (the largest force on the hand, N, at rows outside every
        announced window).
        """
        lg = result.log
        dt = self.model.opt.timestep
        hand = self.model.body("hand").id
        force = np.linalg.norm(lg.xfrc_applied[:, hand, :3], axis=1)
        inside = np.zeros(lg.T, bool)
        events = []
        for ev in lg.events:
            if ev["kind"] != "push":
                continue
            val = ev.get("value") or {}
            dur = float(val.get("duration", PUSH_S)) if isinstance(val, dict) else PUSH_S
            t0 = float(ev["time"])
            mag = float(np.linalg.norm(val.get("force", [0, 0, 0]))) if isinstance(val, dict) else 0
            events.append((t0, dur, mag))
            inside |= (lg.time >= t0 - 1e-9) & (lg.time < t0 + dur - 0.5 * dt)
        out = force[~inside]
        return {"events": events, "outside": float(out.max()) if out.size else 0.0}

    def replay_departure(self, result: Result) -> Any:
        """Re-simulate the log from its inputs (``labkit.log.control_replay``).

        Returns the :class:`labkit.log.replay.ReplayResult`: ``exact``, and
        where it first departs (``first_step``, ``first_time``).
        """
        from labkit.log.replay import control_replay

        return control_replay(result.log, self.model)

    def control_updates(self, result: Result) -> float:
        """How many times a second ``ctrl`` changed (the controller's real rate, at most)."""
        lg = result.log
        return float(np.diff(lg.ctrl, axis=0).any(axis=1).sum() / lg.time[-1])

    def metrics(self, log: Any) -> dict[str, float]:
        """The numbers the notebook reads: errors, saturation, speed, leftover force, contact."""
        model, sc = self.model, self.scenario
        t = log.time
        pos, quat = self.tool_poses(log)
        err = np.linalg.norm(log.mocap_pos[:, self._mid] - pos, axis=1)
        goal_quat = log.mocap_quat[:, self._mid]
        ang = np.array(
            [np.linalg.norm(orientation_error(q, g)) for q, g in zip(quat, goal_quat, strict=True)]
        )
        lo, hi = model.actuator_ctrlrange[:, 0], model.actuator_ctrlrange[:, 1]
        sat = (log.ctrl <= lo + 1e-9) | (log.ctrl >= hi - 1e-9)
        end = t >= t[-1] - 0.3
        before_push = (t > sc.t_push - 0.3) & (t < sc.t_push)
        after_push = t > sc.t_push + PUSH_S + 0.5
        hand = model.body("hand").id
        xfrc = np.linalg.norm(log.xfrc_applied[:, hand, :3], axis=1)
        return {
            "error_before_push": float(err[before_push].mean()),
            "final_error": float(err[end].mean()),
            "peak_error": float(err.max()),
            "final_angle_error": float(ang[end].mean()),
            "saturation": float(sat.mean()),
            "speed_end": float(np.abs(log.qvel[end]).mean()),
            "force_after_push": float(xfrc[after_push].max()) if after_push.any() else 0.0,
        }

    def plot(self, result: Result, title: str = "") -> Any:
        """Four panels of evidence, one per question the chains ask; returns the figure.

        Errors (true, from the log, and the controller's own), controls as a
        fraction of their range, the force on the hand with the announced
        push windows and the plate's contact force, and the tool position the
        controller recorded against the true one.
        """
        import matplotlib.pyplot as plt

        from labkit.i18n.fonts import tl, use_cjk_font

        use_cjk_font()  # Chinese labels need a font with the glyphs (else tl() keeps English)
        log, trace = result.log, result.trace
        t_ = log.time
        pos, _ = self.tool_poses(log)
        fig, ax = plt.subplots(2, 2, figsize=(12, 6), sharex=True)
        ax[0, 0].plot(
            t_, 1e3 * np.linalg.norm(log.mocap_pos[:, self._mid] - pos, axis=1), label=tl("true")
        )
        if len(trace["time"]):
            own = 1e3 * np.linalg.norm(trace["error"][:, :3], axis=1)
            ax[0, 0].plot(trace["time"], own, "--", label=tl("controller's own"))
        ax[0, 0].set(ylabel=tl("position error [mm]"), title=tl("chain 1: target -> error"))
        ax[0, 0].legend(fontsize=8)
        lo, hi = self.model.actuator_ctrlrange.T
        ax[0, 1].plot(t_, (log.ctrl - lo) / (hi - lo) * 2 - 1, lw=0.8)
        ax[0, 1].set(
            ylabel=tl("ctrl / range (+-1: saturated)"), title=tl("chain 1-2: what reached ctrl")
        )
        force = np.linalg.norm(log.xfrc_applied[:, self.model.body("hand").id, :3], axis=1)
        ax[1, 0].plot(t_, force, label=tl("|xfrc_applied| on hand [N]"))
        ax[1, 0].plot(
            t_, self.contact(result)["force"], lw=0.8, label=tl("plate contact force [N]")
        )
        for t0, dur, _ in self.push_windows(result)["events"]:
            ax[1, 0].axvspan(t0, t0 + dur, color="0.9")
        ax[1, 0].set(xlabel=tl("time [s]"), ylabel=tl("force [N]"), title=tl("chain 3"))
        ax[1, 0].legend(fontsize=8)
        ax[1, 1].plot(t_, pos, lw=2, alpha=0.4)
        if len(trace["time"]):
            ax[1, 1].plot(trace["time"], trace["tool_pos"], "k:", lw=1)
        ax[1, 1].set(
            xlabel=tl("time [s]"),
            ylabel=tl("tool x, y, z [m]"),
            title=tl("chain 4: true (thick) vs recorded (dotted)"),
        )
        if title:
            fig.suptitle(title)
        fig.tight_layout()
        return fig

    def watch(self, result: Result, **kwargs: Any) -> Any:
        """Play the episode in the 3-D viewer with the tool and target frames drawn.

        A state replay of ``result.log`` (:func:`labkit.viewer.replay_log`,
        timeline slider included) with coordinate axes at the tool site and at
        the target; returns the running viewer (``viewer.show()`` embeds it).
        """
        from labkit.viewer import replay_log

        return replay_log(result.log, sites=[SITE, TARGET], block=False, **kwargs)
