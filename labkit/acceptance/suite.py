"""The suite: the seven items, their public parameters, and three ways to run them."""

from __future__ import annotations

import importlib
import os
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from labkit.acceptance import judge, measure
from labkit.acceptance.base import TITLES, AcceptanceFailure
from labkit.i18n import t


@dataclass(frozen=True)
class Item:
    """One acceptance item: its number and name, how it is measured and judged."""

    number: int
    key: str
    title: str
    measure: Callable[..., dict]
    judge: Callable[[dict, dict], None]


#: Each item's measurement and judgement, by the item's key in :data:`TITLES`.
_STEPS: dict[str, tuple[Callable[..., dict], Callable[[dict, dict], None]]] = {
    "pause": (measure.measure_pause, judge.judge_pause),
    "stiffness": (measure.measure_stiffness, judge.judge_stiffness),
    "drag": (measure.measure_drag, judge.judge_drag),
    "rates": (measure.measure_rates, judge.judge_rates),
    "push": (measure.measure_push, judge.judge_push),
    "log": (measure.measure_log, judge.judge_log),
    "replay": (measure.measure_replay, judge.judge_replay),
}
ITEMS: dict[str, Item] = {
    key: Item(n, key, title, *_STEPS[key]) for key, (n, title) in TITLES.items()
}

#: The suite's public parameters (the grader draws hidden ones of the same kinds).
PUBLIC: dict[str, dict] = {
    "pause": {"steps": 5},
    "stiffness": {"stiffness": 300.0, "ups": 2, "downs": 1, "offset": [0.0, 0.05, 0.0]},
    "drag": {"offset": [0.0, 0.08, -0.04], "seconds": 1.0},
    "rates": {"control_dt": 0.004, "render_dt": [1 / 30, 1 / 60]},
    "push": {"push_force": 40.0, "push_duration": 0.15, "at": 0.1},
    "log": {"offset": [0.0, 0.05, -0.03]},
    "replay": {"offset": [0.0, 0.06, -0.03], "push_force": 40.0, "every": 5},
}


def check_item(pkg: Any, key: str, params: dict | None = None) -> None:
    """Measure and judge one item on ``pkg`` (raises :class:`AcceptanceFailure`)."""
    item = ITEMS[key]
    params = PUBLIC[key] if params is None else params
    item.judge(item.measure(pkg, params), params)


def run_suite(pkg: Any) -> dict[str, str | None]:
    """Every item on its public parameters; print a line per item, return ``{key: failure}``."""
    results: dict[str, str | None] = {}
    for key, item in ITEMS.items():
        try:
            check_item(pkg, key)
            results[key] = None
        except AcceptanceFailure as exc:
            results[key] = str(exc)
        except NotImplementedError as exc:  # an exercise's unwritten part
            results[key] = f"not implemented yet ({exc})"
        line = t(
            "ok   {number}. {title}" if results[key] is None else "FAIL {number}. {title}",
            number=item.number,
            title=t(item.title),
        )
        print(line + ("" if results[key] is None else f"\n     {results[key]}"))
    held = sum(v is None for v in results.values())
    print(t("{held} of {total} acceptance items hold", held=held, total=len(ITEMS)))
    return results


def pytest_suite(package: str = "interactive_control_lab", cwd: str | None = None) -> int:
    """Run this file under pytest in a fresh interpreter on ``package``; print the summary.

    ``package`` must be importable from ``cwd`` (default: the current folder,
    where a notebook's ``%%writefile`` cells put it). Returns pytest's exit
    code (0: every item holds).
    """
    import subprocess
    import sys

    where = cwd or os.getcwd()
    cmd = [sys.executable, "-m", "pytest", __file__, "-q", "-p", "no:cacheprovider"]
    cmd += ["--noconftest", "-o", "addopts=", "--rootdir", where, "-W", "ignore", "--tb=line"]
    env = {**os.environ, "LABKIT_TESTBED": package}
    done = subprocess.run(cmd, cwd=where, env=env, capture_output=True, text=True, check=False)
    lines = [ln for ln in done.stdout.splitlines() if ln.strip()]
    failed = [ln.split("AcceptanceFailure: ", 1)[-1] for ln in lines if "AcceptanceFailure" in ln]
    failed += [ln for ln in lines if ln.startswith(("FAILED", "ERROR"))]
    print("\n".join(dict.fromkeys(failed + lines[-1:])))
    return done.returncode


def _package() -> Any:
    return importlib.import_module(os.environ.get("LABKIT_TESTBED", "interactive_control_lab"))


def _pytest_items() -> list:  # pragma: no cover - collected only under pytest
    import pytest

    return [pytest.param(k, id=f"{it.number}-{k}") for k, it in ITEMS.items()]


try:  # the pytest form: `python -m pytest path/to/labkit/acceptance/suite.py`
    import pytest as _pytest

    @_pytest.mark.parametrize("key", _pytest_items())
    def test_acceptance(key: str) -> None:
        """One acceptance item on the package ``LABKIT_TESTBED`` names."""
        check_item(_package(), key)

except ImportError:  # pragma: no cover - pytest is a test dependency
    pass
