"""What the acceptance items share: the runs and modes, the failure, the testbed's probes."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NoReturn

import numpy as np

from labkit.errors import LabkitError

#: The chapter's three runs.
RUNS = ("viewer_pd", "impedance_push", "mink_ik")
#: What the log's ``mode`` column holds for each controller mode.
MODES = {"joint_pd": 0, "impedance": 1, "ik": 2}
#: Each run's mode.
RUN_MODE = {"viewer_pd": "joint_pd", "impedance_push": "impedance", "mink_ik": "ik"}
#: Each item's number and name, in the chapter's order.
TITLES: dict[str, tuple[int, str]] = {
    "pause": (1, "pause / single step / reset"),
    "stiffness": (2, "stiffness keys [ and ], logged"),
    "drag": (3, "mocap drag moves the end effector"),
    "rates": (4, "control and render rates independent"),
    "push": (5, "push key: a short pulse, its window logged"),
    "log": (6, "log holds time/qpos/qvel/ctrl/target/mode"),
    "replay": (7, "state replay reproduces the run"),
}


class AcceptanceFailure(LabkitError, AssertionError):
    """An acceptance item does not hold; the message names the item and what failed."""


class Verdict:
    """The judgement of one item: :meth:`fail` raises with the item's number and name."""

    def __init__(self, key: str) -> None:
        self.key = key
        self.number, self.title = TITLES[key]

    def fail(self, what: str) -> NoReturn:
        """Raise the item's failure: ``"acceptance item N (title): what"``."""
        raise AcceptanceFailure(f"acceptance item {self.number} ({self.title}): {what}")


def as_array(v: Any) -> np.ndarray:
    """JSON data (lists) as a float array."""
    return np.asarray(v, dtype=float)


def guarded(measure: Callable[..., dict]) -> Callable[..., dict]:
    """A measurement that reports the testbed's exception as data (the judge names the item).

    ``NotImplementedError`` (an exercise's unwritten part) passes through, so the
    grader says "not implemented yet".
    """

    def run(pkg: Any, params: dict) -> dict:
        try:
            return measure(pkg, **params)
        except NotImplementedError:
            raise
        except Exception as exc:  # the student's code: any exception is a finding
            return {"error": f"{type(exc).__name__}: {exc}"}

    run.__name__ = measure.__name__
    run.__doc__ = measure.__doc__
    return run


def tool_position(tb: Any, data: Any) -> np.ndarray:
    """The testbed's tool site's world position in ``data`` (a copy)."""
    return np.array(data.site(tb.tool).xpos)
