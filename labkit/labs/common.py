"""Pieces the arm labs share: controller policies, tool-error quantities, the side push."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import replace
from typing import Any

import mujoco
import numpy as np

from labkit.labs.spec import PlotSpec
from labkit.params import Param, ParamSet
from labkit.params.declared import sliders
from labkit.robot import Arm, orientation_error

TOOL = "attachment_site"

#: The Panda scene's obstacle sphere is for the obstacle exercises (S2.11's
#: elbow, S2.12's collision rows); no lab uses it, so no lab draws it.
PANDA_HIDDEN = ("obstacle",)


def panda_legend() -> list[str]:
    """What the Panda labs' scene shows besides the arm (label language, read now)."""
    from labkit.i18n.fonts import tl

    return [tl("translucent red cube: the target pose the tool follows")]


def side_push(body: str, magnitude: float = 40.0, duration: float = 0.1) -> dict[str, Any]:
    """The arm labs' Push button: ``magnitude`` N sideways (+y) on ``body``."""
    return {
        "body": body,
        "magnitude": magnitude,
        "direction": (0.0, 1.0, 0.0),
        "duration": duration,
    }


def tip_push(
    model: mujoco.MjModel, delta_v: float = 1.0, duration: float = 0.1
) -> dict[str, Any] | None:
    """A Push along world x on the tip of the model's deepest moving chain.

    The tip is the deepest body that moves (no mocap, not welded to the
    world), taken together with the bodies welded to it (the Panda's hand is
    welded to ``link7``). The force gives the tip's subtree about
    ``delta_v`` m/s: impulse ``F duration = subtree mass * delta_v``, so the
    push is as telling on a 0.1 kg pole as on an arm. ``None`` when nothing
    moves.
    """
    moving = [
        b
        for b in range(1, model.nbody)
        if model.body_weldid[b] != 0 and model.body_mocapid[b] == -1
    ]
    if not moving:
        return None

    def depth(b: int) -> int:
        n = 0
        while b:
            b, n = int(model.body_parentid[b]), n + 1
        return n

    tip = int(model.body_weldid[max(moving, key=lambda b: (depth(b), -b))])
    mass = float(model.body_subtreemass[tip])
    return {
        "body": model.body(tip).name,
        "magnitude": mass * delta_v / duration,
        "direction": (1.0, 0.0, 0.0),
        "duration": duration,
    }


def quantity_reader(*names: str) -> Callable[[Any], list[float] | None]:
    """Read ``names`` from a snapshot's quantities (``None`` until they exist)."""

    def read(snap: Any) -> list[float] | None:
        q = snap.quantities
        if not q or names[0] not in q:
            return None
        return [float(q[n]) for n in names]

    return read


class FromParams:
    """An object rebuilt from a parameter set's values, only after they change.

    The :class:`ParamSet` reports every change (an observer sets a flag), so
    the per-step cost of :meth:`get` is one attribute read.
    """

    def __init__(self, params: ParamSet, make: Callable[[dict[str, Any]], Any]) -> None:
        self.params, self.make = params, make
        self._stale = True
        self._value: Any = None
        params.observe(self._invalidate)

    def _invalidate(self, name: str, value: Any) -> None:
        self._stale = True

    def get(self) -> Any:
        """The object built from the current values (rebuilt after a change)."""
        if self._stale:
            # Clear first, then read: a change that lands in between sets the
            # flag again, so it is never lost.
            self._stale = False
            self._value = self.make(self.params.as_dict())
        return self._value


def law_params(preset: Any, names: Sequence[str], *extra: Param) -> tuple[ParamSet, FromParams]:
    """A lab's parameters whose law part comes from the law's own declaration.

    ``names`` are fields of the ``*Params`` dataclass ``preset``; their
    sliders are made from its declaration (:func:`labkit.params.declared.sliders`:
    same names, ranges and docs, ``preset``'s values as defaults) and their
    values reach the law unchanged, as ``replace(preset, **values)``. ``extra``
    are the lab's own parameters (a target wave, the push force), which the
    law never sees.

    Returns
    -------
    params, law
        The :class:`ParamSet` the session and GUI use, and the law's
        parameters rebuilt after each change (``law.get()``).
    """
    names = tuple(names)
    params = ParamSet([*sliders(preset, names), *extra])
    law = FromParams(params, lambda v: replace(preset, **{n: v[n] for n in names}))
    return params, law


class ToolError:
    """Per-step quantities: tool position / orientation error against a mocap target.

    Controller policies add their own entries to :attr:`values` (a torque
    norm, a task force); the session logs and publishes all of them.
    """

    def __init__(self, arm: Arm, mocap: int, **extra: float) -> None:
        self.arm, self.mocap = arm, mocap
        self.values: dict[str, float] = {"pos_err_mm": 0.0, "ori_err_deg": 0.0, **extra}
        self._quat = np.empty(4)

    def __call__(self, m: mujoco.MjModel, d: mujoco.MjData) -> dict[str, float]:
        sid = self.arm.site_id
        dp = d.mocap_pos[self.mocap] - d.site_xpos[sid]
        self.values["pos_err_mm"] = 1e3 * math.sqrt(float(dp @ dp))
        mujoco.mju_mat2Quat(self._quat, d.site_xmat[sid])
        eo = orientation_error(self._quat, d.mocap_quat[self.mocap])
        self.values["ori_err_deg"] = math.degrees(math.sqrt(float(eo @ eo)))
        return dict(self.values)


ERROR_PLOT = PlotSpec(
    "tracking error", ["pos [mm]", "ori [deg]"], quantity_reader("pos_err_mm", "ori_err_deg")
)
