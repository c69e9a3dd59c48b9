"""QP IK through mink: the same settings and result as :mod:`labkit.controllers.qp_ik`.

A thin translator onto mink (``Configuration``, ``FrameTask``,
``PostureTask``, ``ConfigurationLimit``, ``VelocityLimit``,
``CollisionAvoidanceLimit``, ``DofFreezingTask``, ``solve_ik``) so a notebook
can switch between labkit's own QP and mink by changing one class name.

Notes
-----
* mink's decision variable spans every dof of the model. Every dof outside
  the arm (fingers, a free-floating object, a ball joint) is frozen by a
  ``DofFreezingTask`` passed as an equality constraint (held exactly), and the
  same task as a unit-cost task keeps mink's Hessian well conditioned there.
  Both back ends therefore solve over the arm joints only and agree.
* mink keeps its own ``MjData`` (inside ``Configuration``): ``solve`` copies
  ``data.qpos`` and the mocap poses into it and never writes the caller's ``data``.
* mink's collision rows bound the displacement by ``gain (d - d_min) / dt``;
  labkit's own QP uses ``gain (d - d_min)`` (see :mod:`~labkit.controllers.qp_limits`),
  so the two back ends differ when a collision row is active.
"""

from __future__ import annotations

import copy

import mink
import mujoco
import numpy as np

from labkit.controllers.qp_settings import QPIKResult, QPIKSettings, check_targets
from labkit.controllers.qp_solver import active_rows
from labkit.errors import InfeasibleError, InvalidInputError
from labkit.robot import Command

__all__ = ["MinkIK", "mink_ik"]


class MinkIK(QPIKSettings):
    """QP IK solved by ``mink.solve_ik``; see :class:`~labkit.controllers.qp_ik.QPIK`.

    Takes the keyword arguments of
    :class:`~labkit.controllers.qp_settings.QPIKSettings`, validated the same
    way (bad settings raise :mod:`labkit.errors`, not mink's exceptions).

    Attributes
    ----------
    configuration, tasks, limits, constraints
        The mink objects handed to ``mink.solve_ik`` (``tasks[0]`` is the
        frame task; collision limits come last, in the order given).
    """

    def __init__(self, model: mujoco.MjModel, **settings) -> None:
        super().__init__(model, **settings)
        self.configuration = mink.Configuration(model)
        costs = dict(gain=self.frame.gain, lm_damping=self.frame.lm_damping)
        pos_cost, ori_cost = np.split(self.frame.cost(orientation=True), 2)
        site = self.frame.site
        self.frame_task = mink.FrameTask(
            site, "site", position_cost=pos_cost, orientation_cost=ori_cost, **costs
        )
        # target_quat=None means position-only: the same task, orientation weight 0.
        self.position_task = mink.FrameTask(
            site, "site", position_cost=pos_cost, orientation_cost=0.0, **costs
        )
        self.tasks: list = [self.frame_task]
        self.posture_task = None
        if self.posture is not None:
            cost = np.zeros(model.nv)
            cost[self.arm.dof_adr] = self.posture.cost
            self.posture_task = mink.PostureTask(model, cost=cost, gain=self.posture.gain)
            self.tasks.append(self.posture_task)
        self.constraints: list = []
        others = sorted(set(range(model.nv)) - set(self.arm.dof_adr.tolist()))
        if others:
            freeze = mink.DofFreezingTask(model, dof_indices=others)
            self.tasks.append(freeze)  # unit cost: conditions H on the frozen dofs
            self.constraints.append(freeze)  # equality: holds them exactly
        self.limits, self._row_names = self._mink_limits()

    def _mink_limits(self) -> tuple[list, list[list[str]]]:
        """mink limit objects and the name of each of their rows."""
        model, arm = self.model, self.arm
        limits, names = [], []
        jname = [model.joint(int(model.dof_jntid[d])).name for d in range(model.nv)]
        if self.joint_limits:
            # mink reads limits from the model: hand it a copy holding the arm's
            # effective ranges (overrides included) and none outside the arm
            # (frozen anyway; a finger resting outside its range must not make
            # the QP infeasible).
            lim_model = copy.copy(model)
            lim_model.jnt_limited[:] = 0
            for j, (lo, hi) in zip(arm.joint_ids, self.joint_range, strict=True):
                if np.isfinite(lo) and np.isfinite(hi):
                    lim_model.jnt_limited[j] = 1
                    lim_model.jnt_range[j] = (lo, hi)
            lim = mink.ConfigurationLimit(lim_model, gain=self.limit_gain)
            idx = lim.indices.tolist()
            if idx:
                limits.append(lim)
                names.append(
                    [f"{jname[d]}:upper" for d in idx] + [f"{jname[d]}:lower" for d in idx]
                )
        vel = {
            j: float(v)
            for j, v in zip(self.joint_names, self.velocity_limits, strict=True)
            if np.isfinite(v)
        }
        if vel:
            vlim = mink.VelocityLimit(model, vel)
            idx = vlim.indices.tolist()
            limits.append(vlim)
            names.append(
                [f"{jname[d]}:velocity+" for d in idx] + [f"{jname[d]}:velocity-" for d in idx]
            )
        # mink keeps only geom pairs whose contype/conaffinity bits let them
        # collide; a named pair counts whatever its bits (as in QPIK).
        col_model = copy.copy(model) if self.collision_pairs else model
        for p in self.collision_pairs:
            g1, g2 = p.geom_ids(model)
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
            limits.append(col)
            names.append([p.name] * col.max_num_contacts)
        return limits, names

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
        tp, tq, dt = check_targets(target_pos, target_quat, dt)
        cfg = self.configuration
        frame = self._load(data, tp, tq)
        tasks = [frame, *self.tasks[1:]]
        try:
            v = mink.solve_ik(
                cfg,
                tasks,
                dt,
                self.solver,
                damping=self.damping,
                limits=self.limits,
                constraints=self.constraints,
            )
        except mink.NoSolutionFound as exc:
            raise InfeasibleError(
                f"mink found no QP IK solution ({exc}); the limits leave no admissible "
                f"step: start inside the joint ranges, raise the velocity limits or dt, "
                f"or relax the collision pairs"
            ) from exc
        dq = v * dt
        active, n_rows = self._active(cfg, dt, dq)
        dofs = self.arm.dof_adr
        q = data.qpos[self.arm.qpos_adr]
        return QPIKResult(
            command=q + dq[dofs] if self.output is Command.POSITION else v[dofs],
            kind=self.output,
            velocity=v[dofs],
            dq=dq[dofs],
            active=active,
            solver=self.solver,
            n_variables=self.model.nv,
            n_inequalities=n_rows,
            n_bounds=0,
            n_rows=n_rows,
            task_error=frame.compute_error(cfg),
            joint_names=self.joint_names,
        )

    def _load(self, data: mujoco.MjData, tp: np.ndarray, tq: np.ndarray | None):
        """Copy the caller's state into mink's own ``MjData``, set the targets; the frame task."""
        cfg = self.configuration
        # Mocap bodies (a moving obstacle) are part of the state collision rows see.
        cfg.data.mocap_pos[:] = data.mocap_pos
        cfg.data.mocap_quat[:] = data.mocap_quat
        cfg.update(q=data.qpos)
        frame = self.frame_task if tq is not None else self.position_task
        if tq is None:  # position-only: the current orientation, weight 0
            tq = cfg.get_transform_frame_to_world(self.frame.site, "site").wxyz_xyz[:4]
        frame.set_target(mink.SE3(np.concatenate([tq, tp])))
        if self.posture_task is not None:
            target = data.qpos.copy()
            target[self.arm.qpos_adr] = self.posture_target
            self.posture_task.set_target(target)
        return frame

    def _active(self, cfg, dt: float, dq: np.ndarray) -> tuple[tuple[str, ...], int]:
        """Names of the limit rows that hold with equality, and the rows handed to mink."""
        active: list[str] = []
        n_rows = 0
        for limit, names in zip(self.limits, self._row_names, strict=True):
            con = limit.compute_qp_inequalities(cfg, dt)
            if con.inactive:
                continue
            n_rows += len(con.h)
            active += [names[i] for i in active_rows(con.G, con.h, dq)]
        return tuple(dict.fromkeys(active)), n_rows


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
