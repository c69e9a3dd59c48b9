"""QP IK through mink: the same settings and result as :mod:`labkit.controllers.qp_ik`.

A thin layer over mink 1.3 (``Configuration``, ``FrameTask``, ``PostureTask``,
``ConfigurationLimit``, ``VelocityLimit``, ``CollisionAvoidanceLimit``,
``solve_ik``) so a notebook can switch between labkit's own QP and mink by
changing one class name.

API summary
-----------
``MinkIK(model, *, joints, frame, posture, joint_limits, limit_gain, joint_ranges,
velocity_limits, collision_pairs, damping, solver)``
    Same keyword arguments as :class:`~labkit.controllers.qp_ik.QPIK`.
    ``MinkIK.solve(data, target_pos, target_quat, dt) -> QPIKResult``.
``mink_ik(model, data, target_pos, target_quat, dt, **settings) -> QPIKResult``
    One-shot convenience.

Notes
-----
* mink's decision variable spans every dof of the model; dofs outside the arm
  (e.g. the Panda's fingers) are frozen here with a zero velocity limit, so
  both back ends solve over the arm joints only.
* mink keeps its own ``MjData`` (inside ``Configuration``): ``solve`` copies
  ``data.qpos`` into it and never writes the caller's ``data``.
* mink's collision rows bound the displacement by ``gain (d - d_min) / dt``;
  labkit's own QP uses ``gain (d - d_min)`` (see :mod:`~labkit.controllers.qp_ik`),
  so the two back ends differ when a collision row is active.
"""

from __future__ import annotations

import copy

import mink
import mujoco
import numpy as np

from labkit.controllers.qp_ik import QPIKResult, _check_targets, _QPIKSettings
from labkit.errors import InfeasibleError, InvalidInputError
from labkit.robot import Command

__all__ = ["MinkIK", "mink_ik"]


class MinkIK(_QPIKSettings):
    """QP IK solved by ``mink.solve_ik``; see :class:`~labkit.controllers.qp_ik.QPIK`.

    Parameters
    ----------
    model
        The compiled model.
    joints, frame, posture, joint_limits, limit_gain, joint_ranges,
    velocity_limits, collision_pairs, damping, solver, output
        As for :class:`~labkit.controllers.qp_ik.QPIK` (validated the same way,
        so bad settings raise :mod:`labkit.errors`, not mink's exceptions).
    """

    def _build(self) -> None:
        model, arm = self.model, self.arm
        names = set(self.joint_names)
        self.configuration = mink.Configuration(model)
        self._dofs = arm.dof_adr
        pos_cost, ori_cost = self._cost[:3], self._cost[3:]
        frame = dict(gain=self._frame_gain, lm_damping=self._lm)
        site = self.frame.site
        self.frame_task = mink.FrameTask(
            site, "site", position_cost=pos_cost, orientation_cost=ori_cost, **frame
        )
        # target_quat=None means position-only: the same task, orientation weight 0.
        self.position_task = mink.FrameTask(
            site, "site", position_cost=pos_cost, orientation_cost=0.0, **frame
        )
        self.tasks: list = [self.frame_task]
        # A posture task is always there: arm dofs get the posture cost (0 when
        # posture is None), the frozen dofs outside the arm a unit cost towards
        # their current value, which keeps mink's Hessian well conditioned (with
        # only the 1e-12 damping there, DAQP loses ~1e-6 of accuracy).
        cost = np.ones(model.nv)
        cost[self._dofs] = 0.0 if self._posture_cost is None else self._posture_cost
        self.posture_task = mink.PostureTask(model, cost=cost, gain=self._posture_gain)
        if self.posture is not None or arm.n < model.nv:
            self.tasks.append(self.posture_task)

        # Limits, with a row-name table for the active-constraint report.
        self.limits: list = []
        self._names: list[tuple[object, list[str | None]]] = []
        jname = [model.joint(int(model.dof_jntid[d])).name for d in range(model.nv)]
        if self.joint_limits:
            # mink reads limits from the model: hand it a copy holding the arm's
            # effective ranges (overrides included, so an override on a joint the
            # model leaves unlimited counts too) and no limits on the joints
            # outside the arm (frozen below; a finger resting outside its range
            # must not make the QP infeasible).
            lim_model = copy.copy(model)
            lim_model.jnt_limited[:] = 0
            for j, (lo, hi) in zip(arm.joint_ids, self.joint_range, strict=True):
                if np.isfinite(lo) and np.isfinite(hi):
                    lim_model.jnt_limited[j] = 1
                    lim_model.jnt_range[j] = (lo, hi)
            lim = mink.ConfigurationLimit(lim_model, gain=self._limit_gain)
            idx = lim.indices.tolist()
            if idx:
                self.limits.append(lim)
                self._names.append(
                    (lim, [f"{jname[d]}:upper" for d in idx] + [f"{jname[d]}:lower" for d in idx])
                )
        vel = {
            j: float(v)
            for j, v in zip(self.joint_names, self.velocity_limits, strict=True)
            if np.isfinite(v)
        }
        if vel:
            vlim = mink.VelocityLimit(model, vel)
            idx = vlim.indices.tolist()
            self.limits.append(vlim)
            self._names.append(
                (
                    vlim,
                    [f"{jname[d]}:velocity+" for d in idx] + [f"{jname[d]}:velocity-" for d in idx],
                )
            )
        # Freeze scalar dofs outside the arm (fingers): a zero velocity limit.
        scalar = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))
        others = [
            model.joint(j).name
            for j in range(model.njnt)
            if model.joint(j).name not in names and int(model.jnt_type[j]) in scalar
        ]
        if others:
            freeze = mink.VelocityLimit(model, {j: 0.0 for j in others})
            self.limits.append(freeze)
            self._names.append((freeze, [None] * (2 * len(others))))
        # mink keeps only geom pairs whose contype/conaffinity bits let them
        # collide; a named pair is meant to count whatever its bits (as in
        # QPIK), so hand mink a copy in which the named geoms can collide.
        col_model = copy.copy(model) if self.collision_pairs else model
        for g1, g2, _, _ in self._pair_ids:  # names validated by _QPIKSettings
            col_model.geom_contype[[g1, g2]] |= 1
            col_model.geom_conaffinity[[g1, g2]] |= 1
        for p in self.collision_pairs:
            col = mink.CollisionAvoidanceLimit(
                col_model,
                [([p.geom1], [p.geom2])],
                gain=p.gain,
                minimum_distance_from_collisions=p.d_min,
                collision_detection_distance=p.detection_distance,
            )
            if col.max_num_contacts == 0:
                raise InvalidInputError(
                    f"mink builds no collision rows for {p.name} (the geoms are on one "
                    f"body or on a parent and its child); pick geoms on other bodies or "
                    f"use labkit's QPIK"
                )
            self.limits.append(col)
            self._names.append((col, [p.name] * col.max_num_contacts))

    def solve(
        self,
        data: mujoco.MjData,
        target_pos,
        target_quat=None,
        dt: float = 0.002,
    ) -> QPIKResult:
        """One mink QP IK step; same contract as :meth:`QPIK.solve`.

        Raises
        ------
        InvalidInputError
            A target or dt holds NaN/inf or has the wrong shape.
        InfeasibleError
            mink's QP has no solution (``mink.NoSolutionFound``).
        """
        tp, tq, dt = _check_targets(target_pos, target_quat, dt)
        cfg = self.configuration
        # mink's own MjData; the caller's is only read. Mocap bodies (a moving
        # obstacle) are part of the state its collision rows see.
        cfg.data.mocap_pos[:] = data.mocap_pos
        cfg.data.mocap_quat[:] = data.mocap_quat
        cfg.update(q=data.qpos)
        frame = self.frame_task
        if tq is None:  # position-only: the current orientation, weight 0
            frame = self.position_task
            tq = cfg.get_transform_frame_to_world(self.frame.site, "site").wxyz_xyz[:4]
        frame.set_target(mink.SE3(np.concatenate([tq, tp])))
        tasks = [frame, *self.tasks[1:]]
        if len(self.tasks) > 1:
            target = data.qpos.copy()
            target[self.arm.qpos_adr] = self._posture_target
            self.posture_task.set_target(target)
        try:
            v = mink.solve_ik(cfg, tasks, dt, self.solver, damping=self.damping, limits=self.limits)
        except mink.NoSolutionFound as exc:
            raise InfeasibleError(
                f"mink found no QP IK solution ({exc}); the limits leave no admissible "
                f"step: start inside the joint ranges, raise the velocity limits or dt, "
                f"or relax the collision pairs"
            ) from exc
        dq = v * dt
        active: list[str] = []
        n_rows = 0
        for limit, names in self._names:
            con = limit.compute_qp_inequalities(cfg, dt)
            if con.inactive:
                continue
            n_rows += len(con.h)
            slack = con.h - con.G @ dq
            tight = np.isfinite(con.h) & (slack <= 1e-7 * (1.0 + np.abs(con.h)))
            active += [names[i] for i in np.flatnonzero(tight) if names[i] is not None]
        velocity, dq_arm = v[self._dofs], dq[self._dofs]
        return QPIKResult(
            command=(
                data.qpos[self.arm.qpos_adr] + dq_arm
                if self.output is Command.POSITION
                else velocity
            ),
            kind=self.output,
            velocity=velocity,
            dq=dq_arm,
            active=tuple(dict.fromkeys(active)),
            solver=self.solver,
            n_variables=self.model.nv,
            n_inequalities=n_rows,
            n_bounds=0,
            n_rows=n_rows,
            task_error=frame.compute_error(cfg),
            joint_names=self.joint_names,
        )


def mink_ik(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    target_pos,
    target_quat=None,
    dt: float = 0.002,
    **settings,
) -> QPIKResult:
    """One-shot mink QP IK step; ``settings`` are :class:`MinkIK`'s keyword arguments."""
    return MinkIK(model, **settings).solve(data, target_pos, target_quat, dt)
