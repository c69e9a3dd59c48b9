"""What the public parts of the two arm-IK exercises share (ex03 and ex08).

A case is one start and one target (``q0``, ``target_pos``, ``target_quat``);
a probe hands it to the student's loop as arrays, and the self-check compares
the joint path it returns with the worked solution's, one path per case.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from labkit.grading.judge import Judge


def ik_args(case: dict, steps: int) -> tuple:
    """``(q0, target_pos, target_quat, steps)`` of one case, as arrays."""
    return (
        np.array(case["q0"]),
        np.array(case["target_pos"]),
        np.array(case["target_quat"]),
        steps,
    )


def paths(
    what: str, atol: float, rtol: float = 0.0, item: str = "case"
) -> Callable[[Judge, list], None]:
    """A public comparison of one joint path per case (``what`` names the function,
    ``item`` what a case is called in its messages)."""

    def compare(j: Judge, expected: list) -> None:
        outs = j.items(j.output, len(expected), "the probe")
        for k, (qs, want) in enumerate(zip(outs, expected, strict=True)):
            j.close(f"{what}'s path ({item} {k + 1})", qs, want, rtol=rtol, atol=atol)

    return compare
