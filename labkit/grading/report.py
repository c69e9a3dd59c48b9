"""The grader's in-kernel side: run one check and print its result for the grader to read."""

from __future__ import annotations

import json
from collections.abc import Mapping
from typing import Any

from labkit.grading.registry import CheckResult, get_check, run_check


def report(name: str, namespace: Mapping[str, Any], token: str) -> CheckResult:
    """Run check ``name`` on ``namespace`` and print ``token`` + its result as JSON (one line)."""
    try:
        result = run_check(get_check(name), namespace)
    except Exception as exc:  # a grader-side problem: still report, as an error
        result = CheckResult(name, 0.0, 0.0, "error", f"{type(exc).__name__}: {exc}")
    print(token + json.dumps(result.to_dict()), flush=True)
    return result
