"""The grader's side of a check: judge a probe's output against references computed here.

A judge is ``judge(j: Judge) -> None | float``. It reads ``j.inputs`` (what
the probe was sent) and ``j.output`` (what came back, untrusted JSON data),
computes its own references and fails with a message the student can act on
(``j.fail``, or the helpers :meth:`Judge.array`, :meth:`Judge.close`,
:meth:`Judge.items`, which say *what* is wrong: shape, sign, transposition,
a scale factor, off by how much). Its messages never print a reference
value.

A split exercise's self-check does not run the judge (the student's package
holds none): :func:`compare` runs the check's public comparison, which
compares the student's output on the public inputs with the worked
solution's (stored by ``generate``) through the same helpers, and
:meth:`Judge.same` for whole structures. An exercise not split yet runs its
judge in the self-check too.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from labkit.grading.registry import GRADER_ONLY, INSTALL_INSTRUCTOR, Check, CheckFailed


@dataclass
class CheckResult:
    """The outcome of one check on one submission.

    Attributes
    ----------
    name
        ``exNN.what``.
    points, max_points
        Points earned and available (from the grader's registry).
    status
        ``"pass"``, ``"partial"``, ``"fail"`` (wrong work) or ``"error"``
        (the student's code raised, or its output could not be judged).
    message
        What is wrong; empty on a pass.
    seconds
        Time the judge took.
    """

    name: str
    points: float
    max_points: float
    status: str
    message: str = ""
    seconds: float = 0.0

    def line(self) -> str:
        """``PASS ex05.gains: 2/2 points`` / ``FAIL ...: 0/2 points - why``."""
        text = f"{self.status.upper()} {self.name}: {self.points:g}/{self.max_points:g} points"
        return f"{text} - {self.message}" if self.message else text


@dataclass
class Judge:
    """What a judge gets: the probe's inputs and output, and helpers to compare them.

    Attributes
    ----------
    inputs
        The inputs the probe was sent (JSON data: lists, not arrays).
    output
        What the probe returned (JSON data; untrusted).
    public
        True in a self-check (public inputs), False when grading.
    """

    inputs: dict[str, Any]
    output: Any
    public: bool = False

    def fail(self, message: str) -> None:
        """Fail the check with ``message``."""
        raise CheckFailed(message)

    def items(self, value: Any, n: int, what: str) -> list[Any]:
        """``value`` as a list of exactly ``n`` items (a returned tuple), else fail."""
        if not isinstance(value, list) or len(value) != n:
            got = f"{len(value)} values" if isinstance(value, list) else type(value).__name__
            raise CheckFailed(f"{what} should return {n} values, it returned {got}")
        return value

    def array(self, value: Any, what: str, shape: tuple[int, ...] | None = None) -> np.ndarray:
        """``value`` as a finite float array of ``shape`` (``-1``: any length), else fail."""
        try:
            arr = np.asarray(value, dtype=float)
        except (TypeError, ValueError):
            raise CheckFailed(f"{what} should be numbers (an array), got something else") from None
        if shape is not None:
            ok = arr.ndim == len(shape) and all(
                s in (-1, a) for s, a in zip(shape, arr.shape, strict=True)
            )
            if not ok:
                want = "(" + ", ".join("any" if s == -1 else str(s) for s in shape) + ")"
                hint = ""
                if arr.ndim == 2 and len(shape) == 2 and arr.shape == tuple(shape)[::-1]:
                    hint = " (transposed?)"
                raise CheckFailed(f"{what} should have shape {want}, it has {arr.shape}{hint}")
        if not np.all(np.isfinite(arr)):
            raise CheckFailed(f"{what} holds NaN or infinite values")
        return arr

    def close(
        self, what: str, got: Any, want: Any, rtol: float = 1e-6, atol: float = 1e-9
    ) -> np.ndarray:
        """Fail unless ``got`` equals the reference ``want`` within tolerance; say how it differs.

        The message names the kind of error (transposed, sign, a constant
        factor) and where (the index); on hidden inputs it holds no number
        from which the reference could be worked out, on public inputs it
        also says by how much. Returns ``got`` as an array of ``want``'s shape.
        """
        want = np.asarray(want, dtype=float)
        got = self.array(got, what, want.shape)
        if np.allclose(got, want, rtol=rtol, atol=atol):
            return got
        tol = dict(rtol=rtol, atol=atol)
        scale = float(np.max(np.abs(want))) if want.size else 0.0
        if want.ndim == 2 and want.shape[0] == want.shape[1] and np.allclose(got, want.T, **tol):
            raise CheckFailed(f"{what} is transposed")
        if scale > atol and np.allclose(got, -want, **tol):
            raise CheckFailed(f"{what} has the wrong sign")
        denom = float(np.vdot(want, want))
        if want.size > 1 and denom > 0:  # a scalar is always some factor of another
            factor = float(np.vdot(got, want)) / denom
            if abs(factor) > 1e-9 and np.allclose(got, factor * want, **tol):
                by = f" ({factor:.4g} times)" if self.public else ""
                raise CheckFailed(f"{what} is the right value times a constant factor{by}")
        err = np.abs(got - want)
        where = np.unravel_index(int(np.argmax(err)), err.shape) if err.ndim else ()
        at = f" at index {tuple(int(i) for i in where)}" if where else ""
        if self.public:
            rel = f" ({float(err.max()) / scale:.2g} of its size)" if scale > 0 else ""
            raise CheckFailed(f"{what} is off by up to {float(err.max()):.3g}{rel}{at}")
        size = (
            "slightly (within a percent of its size)"
            if float(err.max()) < 0.01 * scale
            else "clearly"
        )
        raise CheckFailed(f"{what} is wrong{at}: off the reference {size}")

    def same(self, what: str, got: Any, want: Any, rtol: float = 1e-6, atol: float = 1e-9) -> None:
        """Fail unless ``got`` has ``want``'s structure and values (dicts, lists, numbers, text).

        Numbers and rectangular lists of numbers are compared by
        :meth:`close` (so the message says transposed, sign, factor, where);
        dicts key by key and other lists item by item, each named in the
        message (``costs['iLQG'][2]``).
        """
        if isinstance(want, dict):
            if not isinstance(got, dict):
                raise CheckFailed(f"{what} should be a dict, it is a {type(got).__name__}")
            missing = [k for k in want if k not in got]
            if missing:
                raise CheckFailed(f"{what} has no {', '.join(map(repr, missing))}")
            for key, value in want.items():
                self.same(f"{what}[{key!r}]", got[key], value, rtol, atol)
            return
        if isinstance(want, str | bool) or want is None:
            if got != want or type(got) is not type(want):
                raise CheckFailed(f"{what} should be {want!r}, it is {got!r}")
            return
        if isinstance(want, list) and not _numeric(want):
            if not isinstance(got, list) or len(got) != len(want):
                n = f"{len(got)} items" if isinstance(got, list) else type(got).__name__
                raise CheckFailed(f"{what} should be {len(want)} items, it is {n}")
            for i, (g, w) in enumerate(zip(got, want, strict=True)):
                self.same(f"{what}[{i}]", g, w, rtol, atol)
            return
        self.close(what, got, want, rtol, atol)


def each(what: str, rtol: float = 1e-6, atol: float = 1e-9) -> Callable[[Judge, Any], None]:
    """A public comparison (``compare=``) of a list of numbers or arrays, one per input.

    Item ``i`` is compared by :meth:`Judge.close` and named ``"{what} {i}"``
    (``each("roughness of sequence")`` says "roughness of sequence 2 is ...").
    """

    def compare(j: Judge, expected: list[Any]) -> None:
        outs = j.items(j.output, len(expected), f"the {what} values")
        for i, (got, want) in enumerate(zip(outs, expected, strict=True)):
            j.close(f"{what} {i}", got, want, rtol=rtol, atol=atol)

    return compare


def whole(
    what: str = "the result", rtol: float = 1e-6, atol: float = 1e-9
) -> Callable[[Judge, Any], None]:
    """A public comparison (``compare=``) of the whole output by :meth:`Judge.same`."""

    def compare(j: Judge, expected: Any) -> None:
        j.same(what, j.output, expected, rtol=rtol, atol=atol)

    return compare


def _numeric(value: Any) -> bool:
    """A number or a rectangular (nested) list of numbers."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        return False
    return arr.dtype == float and not any(isinstance(v, bool) for v in np.ravel(value))


def judge(check: Check, inputs: dict[str, Any], probed: Any, public: bool = False) -> CheckResult:
    """Judge one probe result (``{"output": ...}`` or ``{"error": ...}``) for ``check``.

    Points come from ``check`` only. Never raises: a judge that chokes on
    malformed output gives 0 points with the reason.
    """
    start = time.perf_counter()
    points, status, message = 0.0, "fail", ""
    if not isinstance(probed, dict) or not ("output" in probed or "error" in probed):
        status, message = "error", "the probe gave no result"
    elif "error" in probed:
        text = str(probed["error"])[:500]
        status = "fail" if text.startswith("not implemented") else "error"
        message = text
    elif check.judge is None:
        status = "error"
        message = f"the judge of {check.name} is in the instructor's part; {INSTALL_INSTRUCTOR}"
    else:
        try:
            with np.errstate(all="ignore"):
                fraction = check.judge(Judge(inputs, probed["output"], public))
            fraction = 1.0 if fraction is None else float(fraction)
            if not 0.0 <= fraction <= 1.0:
                raise ValueError(f"judge of {check.name} returned {fraction}, want 0..1")
            points = round(check.points * fraction, 6)
            status = "pass" if fraction == 1.0 else ("partial" if fraction > 0 else "fail")
            message = "" if status == "pass" else check.doc
        except CheckFailed as exc:
            message = str(exc).strip() or check.doc
        except Exception as exc:  # malformed output the judge did not foresee
            status = "error"
            message = f"the output could not be judged ({type(exc).__name__}: {exc})"[:500]
    return CheckResult(
        check.name, points, check.points, status, message, time.perf_counter() - start
    )


def compare(check: Check, inputs: dict[str, Any], probed: Any, expected: Any) -> CheckResult:
    """The self-check of a split exercise: ``check.compare`` on the public inputs.

    ``expected`` is the worked solution's output on the same inputs (stored
    by ``generate``). A check whose comparison is :data:`GRADER_ONLY`
    passes when the code ran, with a message that says the grader alone
    judges it. Points shown are the check's; nothing here grades.
    """
    start = time.perf_counter()

    def result(points: float, status: str, message: str = "") -> CheckResult:
        seconds = time.perf_counter() - start
        return CheckResult(check.name, points, check.points, status, message, seconds)

    if not isinstance(probed, dict) or not ("output" in probed or "error" in probed):
        return result(0.0, "error", "the probe gave no result")
    if "error" in probed:
        text = str(probed["error"])[:500]
        return result(0.0, "fail" if text.startswith("not implemented") else "error", text)
    if check.compare == GRADER_ONLY:
        return result(check.points, "pass", GRADER_ONLY)
    try:
        with np.errstate(all="ignore"):
            fraction = check.compare(Judge(inputs, probed["output"], public=True), expected)
        fraction = 1.0 if fraction is None else float(fraction)
    except CheckFailed as exc:
        return result(0.0, "fail", str(exc).strip() or check.doc)
    except Exception as exc:  # output the comparison did not foresee
        return result(
            0.0, "error", f"the output could not be compared ({type(exc).__name__}: {exc})"[:500]
        )
    points = round(check.points * min(max(fraction, 0.0), 1.0), 6)
    status = "pass" if fraction >= 1.0 else ("partial" if fraction > 0 else "fail")
    return result(points, status, "" if status == "pass" else check.doc)
