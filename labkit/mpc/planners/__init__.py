"""Planners by name: ``make("ilqg", task, horizon=1.0)``.

| name | method |
|---|---|
| ``sampling`` | MJPC predictive sampling (greedy best of N, nominal included) |
| ``mppi`` | MPPI: exponentially weighted mean, temperature lambda |
| ``cem`` | cross-entropy method: elite mean and shrinking std |
| ``ilqg`` | iLQG: mjd_transitionFD, Gauss-Newton, Quu + mu I, parallel line search |
| ``gradient`` | first-order: adjoint gradient on spline knots, parallel line search |
"""

from __future__ import annotations

from typing import Any

from labkit.errors import UnknownNameError
from labkit.mpc.planners.base import Iteration, Planner, Stats
from labkit.mpc.planners.gradient import Gradient
from labkit.mpc.planners.ilqg import ILQG
from labkit.mpc.planners.sampling import MPPI, CrossEntropy, PredictiveSampling, SplinePlanner
from labkit.mpc.task import Task

PLANNERS: dict[str, type[Planner]] = {
    "sampling": PredictiveSampling,
    "mppi": MPPI,
    "cem": CrossEntropy,
    "ilqg": ILQG,
    "gradient": Gradient,
}


def names() -> list[str]:
    """Planner names, sorted."""
    return sorted(PLANNERS)


def make(name: str, task: Task, **settings: Any) -> Planner:
    """Create a planner by name for a task.

    Parameters
    ----------
    name
        One of :func:`names`.
    task
        A :class:`~labkit.mpc.task.Task`.
    **settings
        ``nthread``, ``seed``, ``dynamics`` and the planner's settings
        (``horizon``, ``n_samples``, ``exploration``, ``temperature`` ...).

    Raises
    ------
    UnknownNameError
        For an unknown planner or setting.
    """
    if name not in PLANNERS:
        raise UnknownNameError(f"unknown planner {name!r}; planners are: {', '.join(names())}")
    return PLANNERS[name](task, **settings)


__all__ = [
    "ILQG",
    "MPPI",
    "Gradient",
    "PLANNERS",
    "CrossEntropy",
    "Iteration",
    "Planner",
    "PredictiveSampling",
    "SplinePlanner",
    "Stats",
    "make",
    "names",
]
