"""QP IK limits in mink's shape: each limit returns its own rows ``G dq <= h``.

* :class:`ConfigurationLimit`: ``-gain (q - q_min) <= dq <= gain (q_max - q)``
  for every arm joint with a finite range (mink's ``ConfigurationLimit``);
* :class:`VelocityLimit`: ``-dt v_max <= dq <= dt v_max`` (mink's ``VelocityLimit``);
* :class:`CollisionPair`: ``-nᵀ (J_2 - J_1) dq <= gain (d - d_min)`` from
  ``mujoco.mj_geomDistance``, only while the pair is closer than its
  detection distance.

Every row carries a name (``"joint4:upper"``, ``"joint2:velocity+"``,
``"collision:a|b"``) so a result can say which constraint binds. A new limit
is one new class with an ``inequalities(step)`` method and a ``rows`` count.

One deliberate difference from mink: mink's ``CollisionAvoidanceLimit`` bounds
the displacement by ``gain (d - d_min) / dt``, which mixes a velocity into a
displacement bound and lets geoms approach ``1/dt`` times faster than the gain
suggests. Here the bound is ``gain (d - d_min)``, consistent with ``dq``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import mujoco
import numpy as np
from numpy.typing import ArrayLike

from labkit.checks import finite_array
from labkit.controllers.qp_tasks import IKStep, unit_gain
from labkit.errors import InvalidInputError, UnknownNameError


class Inequalities(NamedTuple):
    """Rows ``G dq <= h`` and one name per row."""

    G: np.ndarray
    h: np.ndarray
    names: tuple[str, ...]


def box_rows(index: np.ndarray, n: int) -> np.ndarray:
    """``G = [E; -E]`` of a two-sided bound on ``dq[index]`` (``E``: rows of ``I``)."""
    eye = np.eye(n)[index]
    return np.vstack([eye, -eye])


class ConfigurationLimit:
    """Joint ranges: a joint may close at most ``gain`` of its distance to a limit per step.

    Parameters
    ----------
    joint_names
        All arm joints (the decision variables), in order.
    lower, upper
        Range per arm joint; joints with an infinite side get no rows.
    gain
        Fraction in (0, 1] of the distance to a limit allowed per step.

    Attributes
    ----------
    index, G, names, rows
        The limited joints, the constant rows ``[E; -E]``, their names, their number.
    """

    def __init__(
        self, joint_names: Sequence[str], lower: ArrayLike, upper: ArrayLike, gain: float = 0.95
    ) -> None:
        self.joint_names = tuple(joint_names)
        self.lower, self.upper, self.gain = np.asarray(lower), np.asarray(upper), gain
        self.index = np.flatnonzero(np.isfinite(self.lower) & np.isfinite(self.upper))
        self.G = box_rows(self.index, len(self.joint_names))
        self.names = tuple(f"{self.joint_names[k]}:upper" for k in self.index) + tuple(
            f"{self.joint_names[k]}:lower" for k in self.index
        )
        self.rows = len(self.names)

    def inequalities(self, step: IKStep) -> Inequalities:
        """``dq <= gain (q_max - q)`` and ``-dq <= gain (q - q_min)``."""
        i, q = self.index, step.q
        h = np.concatenate([self.gain * (self.upper[i] - q[i]), self.gain * (q[i] - self.lower[i])])
        return Inequalities(self.G, h, self.names)


class VelocityLimit:
    """Joint speeds: ``|dq_i| <= dt v_max,i`` for every joint with a finite limit.

    Parameters
    ----------
    joint_names
        All arm joints, in order.
    vmax
        Speed limit per arm joint (rad/s or m/s), ``inf`` where none.

    Attributes
    ----------
    index, G, names, rows
        The limited joints, the constant rows ``[E; -E]``, their names, their number.
    """

    def __init__(self, joint_names: Sequence[str], vmax: ArrayLike) -> None:
        self.joint_names = tuple(joint_names)
        self.vmax = np.asarray(vmax)
        self.index = np.flatnonzero(np.isfinite(self.vmax))
        self.G = box_rows(self.index, len(self.joint_names))
        self.names = tuple(f"{self.joint_names[k]}:velocity+" for k in self.index) + tuple(
            f"{self.joint_names[k]}:velocity-" for k in self.index
        )
        self.rows = len(self.names)

    def inequalities(self, step: IKStep) -> Inequalities:
        """``dq <= dt v_max`` and ``-dq <= dt v_max``."""
        bound = step.dt * self.vmax[self.index]
        return Inequalities(self.G, np.concatenate([bound, bound]), self.names)


@dataclass(frozen=True)
class CollisionPair:
    """A geom pair kept at least ``d_min`` apart by a linearised constraint row.

    Parameters
    ----------
    geom1, geom2
        Geom names.
    d_min
        Minimum distance to keep (m).
    detection_distance
        The row exists only while the pair is closer than this (m); it must
        exceed ``d_min`` by more than one step's motion.
    gain
        Fraction of the gap ``d - d_min`` the pair may close per step.
    """

    geom1: str
    geom2: str
    d_min: float = 0.005
    detection_distance: float = 0.05
    gain: float = 0.85

    @property
    def name(self) -> str:
        """The name used in :attr:`QPIKResult.active`."""
        return f"collision:{self.geom1}|{self.geom2}"

    @property
    def rows(self) -> int:
        """Rows in mink's stacked form: one (present while the pair is near)."""
        return 1

    def geom_ids(self, model: mujoco.MjModel) -> tuple[int, int]:
        """The two geom ids; raises :class:`UnknownNameError` for a missing name."""
        ids = []
        for name in (self.geom1, self.geom2):
            g = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, name)
            if g < 0:
                names = [model.geom(i).name for i in range(model.ngeom) if model.geom(i).name]
                raise UnknownNameError(
                    f"no geom named {name!r}; named geoms: {', '.join(names) or 'none'}"
                )
            ids.append(g)
        return ids[0], ids[1]

    def check(self, model: mujoco.MjModel) -> None:
        """Raise a labkit error for unknown geoms or inconsistent distances."""
        self.geom_ids(model)
        finite_array(f"{self.name} d_min", self.d_min)
        finite_array(f"{self.name} detection_distance", self.detection_distance)
        if not self.detection_distance > self.d_min:
            raise InvalidInputError(
                f"{self.name}: detection_distance ({self.detection_distance}) must exceed "
                f"d_min ({self.d_min})"
            )
        unit_gain(f"{self.name} gain", self.gain, allow_zero=False)

    def inequalities(self, step: IKStep) -> Inequalities:
        """One row ``-nᵀ (J_2 - J_1) dq <= gain (d - d_min)``, or none when far apart."""
        model, data = step.arm.model, step.data
        g1, g2 = self.geom_ids(model)
        fromto = np.empty(6)
        d = mujoco.mj_geomDistance(model, data, g1, g2, self.detection_distance, fromto)
        if d >= self.detection_distance:
            return Inequalities(np.zeros((0, step.arm.n)), np.zeros(0), ())
        p1, p2 = fromto[:3], fromto[3:]
        normal = p2 - p1
        normal /= max(np.linalg.norm(normal), 1e-300)
        jac1, jac2 = np.zeros((3, model.nv)), np.zeros((3, model.nv))
        mujoco.mj_jac(model, data, jac1, None, p1, int(model.geom_bodyid[g1]))
        mujoco.mj_jac(model, data, jac2, None, p2, int(model.geom_bodyid[g2]))
        row = normal @ (jac2 - jac1)[:, step.arm.dof_adr]
        row = -row if d >= 0 else row  # fromto flips when the geoms penetrate
        h = self.gain * (d - self.d_min) if d > self.d_min else 0.0
        return Inequalities(row[None, :], np.array([h]), (self.name,))


def limit_rows(limits: Sequence, step: IKStep) -> Inequalities:
    """All limits' rows stacked in order (mink's ``_compute_qp_inequalities``)."""
    parts = [limit.inequalities(step) for limit in limits]
    n = step.arm.n
    G = np.vstack([np.zeros((0, n))] + [p.G for p in parts])
    h = np.concatenate([np.zeros(0)] + [p.h for p in parts])
    names = tuple(name for p in parts for name in p.names)
    return Inequalities(G, h, names)
