"""Public self-checks: a student runs the graded checks on public inputs, in the notebook.

``self_check("ex05.linearize")`` runs the check's probe on the public inputs
in this kernel, then its judge, and prints what passed or raises
:class:`SelfCheckFailed` saying what is wrong. The grade comes from the same
checks on hidden inputs, judged in the grader's process (``labkit grade``).
"""

from __future__ import annotations

import json
import os
import sys
from collections.abc import Mapping
from typing import Any

from labkit.errors import UnknownNameError
from labkit.grading import probe
from labkit.grading.judge import CheckResult, judge
from labkit.grading.registry import Check, get_check, get_exercise

#: Set in the kernels the grader starts: self-checks do nothing there (they never score).
GRADING_ENV = "LABKIT_GRADING"


class SelfCheckFailed(AssertionError):
    """A self-check did not pass; the message says what is wrong."""


def _run(checks: list[Check], namespace: Mapping[str, Any]) -> list[CheckResult]:
    cache: dict[str, Any] = {}
    results = []
    for chk in checks:
        inputs = chk.probe.inputs(None)
        if chk.probe.name not in cache:
            raw = probe.run(chk.probe, namespace, inputs)
            cache[chk.probe.name] = json.loads(json.dumps(raw))  # as the grader would see it
        results.append(judge(chk, inputs, cache[chk.probe.name], public=True))
    return results


def self_check(*names: str, namespace: Mapping[str, Any] | None = None) -> list[CheckResult]:
    """Run public self-checks (``"ex05.linearize"``, or ``"ex05"`` for all) and print the result.

    Checks named in one call that share a probe run the student's code once.

    Parameters
    ----------
    names
        Checks (``"ex05.linearize"``) and/or exercises (``"ex05"``).
    namespace
        The notebook's variables; default: the caller's globals.

    Returns
    -------
    list of CheckResult
        One per check run (empty in a grading kernel, where self-checks are skipped).

    Raises
    ------
    SelfCheckFailed
        When a check does not pass, with what is wrong.
    UnknownNameError
        For an unknown exercise or check.
    """
    checks: list[Check] = []
    for name in names:
        found = [get_check(name)] if "." in name else list(get_exercise(name).checks.values())
        checks += [c for c in found if c not in checks]
    if not checks:
        raise UnknownNameError("self_check needs a check name, e.g. self_check('ex05.linearize')")
    if os.environ.get(GRADING_ENV) == "1":
        print("self-checks are skipped while grading (the grader runs its own checks)")
        return []
    ns = sys._getframe(1).f_globals if namespace is None else namespace
    results = _run(checks, ns)
    for r in results:
        if r.status == "pass":
            print(f"PASS {r.name} on the public inputs ({r.max_points:g} points when graded)")
    failed = [r for r in results if r.status != "pass"]
    if failed:
        lines = [f"{r.status.upper()} {r.name}: {r.message}" for r in failed]
        raise SelfCheckFailed("\n".join(lines))
    return results
