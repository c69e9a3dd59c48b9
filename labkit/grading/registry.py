"""Hidden checks: registration, the namespace they read, and running them.

A check is a function of the executed notebook's namespace, registered with
its points under a dotted name ``exNN.what``::

    @register("ex05.linearize", points=2)
    def linearize(ns: Namespace) -> None:
        A, B = ns.function("linearize")(x, u)
        assert ..., "A is not df/dx"

It passes by returning ``None`` (full points) or a fraction in ``[0, 1]``
(partial points), and fails by raising :class:`CheckFailed` (or a plain
``AssertionError``) with a message the student can act on. Checks live in
``labkit.grading.checks.exNN`` and compare the student's work with
independent references (labkit's own planners, closed forms); notebooks only
*call* them, so the grader can re-apply the same code whatever a submission's
check cells say.
"""

from __future__ import annotations

import contextlib
import importlib
import pkgutil
import re
import signal
import threading
import time
import traceback
from collections.abc import Callable, Iterator, Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from labkit.errors import LabkitError, UnknownNameError

#: Seconds one check may run before it fails (student code can loop forever).
DEFAULT_CHECK_TIMEOUT = 120.0

_EXERCISE_RE = re.compile(r"(?<![A-Za-z0-9])ex(\d{2})(?![0-9])", re.IGNORECASE)
_NAME_RE = re.compile(r"^ex\d{2}\.[A-Za-z0-9_.-]+$")


class GradingError(LabkitError):
    """A notebook, exercise or check cannot be generated or graded (bad input)."""


class CheckFailed(AssertionError):
    """A check found the student's work wrong; the message says what and why."""


class CheckTimeout(CheckFailed):
    """A check (or the student code it called) ran past its time limit."""


@dataclass(frozen=True)
class Check:
    """One registered check.

    Attributes
    ----------
    name
        ``exNN.what``, unique.
    points
        Points it is worth (> 0).
    func
        ``func(ns) -> None | float``; see the module docstring.
    doc
        One line saying what it checks (the first docstring line by default).
    timeout
        Seconds before it fails with :class:`CheckTimeout`.
    """

    name: str
    points: float
    func: Callable[[Namespace], float | None]
    doc: str
    timeout: float = DEFAULT_CHECK_TIMEOUT

    @property
    def exercise(self) -> str:
        """The exercise id, ``exNN``."""
        return self.name.split(".", 1)[0]


@dataclass
class CheckResult:
    """The outcome of one check on one notebook.

    ``status`` is ``"pass"`` (full points), ``"partial"``, ``"fail"`` (the
    work is wrong, missing or not implemented) or ``"error"`` (student code
    raised something other than an assertion, or the check could not run).
    """

    name: str
    points: float
    max_points: float
    status: str
    message: str = ""
    seconds: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict."""
        return asdict(self)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> CheckResult:
        """Inverse of :meth:`to_dict`."""
        return cls(**{k: data[k] for k in cls.__dataclass_fields__ if k in data})

    def line(self) -> str:
        """One human-readable line, e.g. for a notebook's check cell."""
        mark = {"pass": "PASS", "partial": "PARTIAL"}.get(self.status, "FAIL")
        text = f"{mark} {self.name}: {_fmt(self.points)}/{_fmt(self.max_points)} points"
        return f"{text} - {self.message}" if self.message else text


def _fmt(x: float) -> str:
    return f"{x:g}"


_REGISTRY: dict[str, dict[str, Check]] = {}


def register(
    name: str, points: float, doc: str | None = None, timeout: float = DEFAULT_CHECK_TIMEOUT
) -> Callable[[Callable[[Namespace], float | None]], Callable[[Namespace], float | None]]:
    """Decorator: register ``func`` as the check ``name`` worth ``points``.

    Parameters
    ----------
    name
        ``exNN.what``.
    points
        Points (> 0).
    doc
        One line for reports; defaults to the first line of the docstring.
    timeout
        Seconds the check may run.

    Raises
    ------
    GradingError
        For a malformed name, non-positive points or a duplicate name.
    """
    if not _NAME_RE.match(name):
        raise GradingError(f"check name {name!r} must look like 'ex05.what'")
    if not points > 0:
        raise GradingError(f"check {name!r}: points must be > 0, got {points!r}")

    def deco(func: Callable[[Namespace], float | None]) -> Callable[[Namespace], float | None]:
        ex = name.split(".", 1)[0]
        table = _REGISTRY.setdefault(ex, {})
        if name in table and table[name].func.__qualname__ != func.__qualname__:
            raise GradingError(f"check {name!r} is registered twice")
        line = doc or (func.__doc__ or name).strip().splitlines()[0]
        table[name] = Check(name, float(points), func, line, float(timeout))
        return func

    return deco


def exercise_modules() -> list[str]:
    """Exercise ids that have a checks module (``labkit.grading.checks.exNN``)."""
    from labkit.grading import checks

    return sorted(
        m.name for m in pkgutil.iter_modules(checks.__path__) if re.fullmatch(r"ex\d{2}", m.name)
    )


def exercises() -> list[str]:
    """Exercise ids with registered checks, sorted."""
    for ex in exercise_modules():
        checks_for(ex)
    return sorted(ex for ex, table in _REGISTRY.items() if table)


def checks_for(exercise: str) -> list[Check]:
    """The checks of one exercise, in registration order.

    Raises
    ------
    UnknownNameError
        When labkit has no checks for ``exercise``.
    """
    ex = exercise.lower()
    if ex not in _REGISTRY:
        if ex in exercise_modules():
            importlib.import_module(f"labkit.grading.checks.{ex}")
    if not _REGISTRY.get(ex):
        known = ", ".join(exercise_modules()) or "none"
        raise UnknownNameError(f"labkit has no checks for exercise {exercise!r}; it has: {known}")
    return list(_REGISTRY[ex].values())


def get_check(name: str) -> Check:
    """The check called ``name`` (``exNN.what``).

    Raises
    ------
    UnknownNameError
        For an unknown exercise or check name.
    """
    if not isinstance(name, str) or not _NAME_RE.match(name):
        raise UnknownNameError(f"check names look like 'ex05.linearize', got {name!r}")
    table = {c.name: c for c in checks_for(name.split(".", 1)[0])}
    if name not in table:
        raise UnknownNameError(f"unknown check {name!r}; checks are: {', '.join(table)}")
    return table[name]


def exercise_id_from_path(path: str | Path) -> str:
    """The exercise id ``exNN`` in a notebook's file name (``ex05_ilqg.ipynb`` -> ``ex05``).

    Raises
    ------
    GradingError
        When the file name names no exercise.
    """
    name = Path(path).name
    found = _EXERCISE_RE.search(Path(name).stem)
    if not found:
        raise GradingError(
            f"cannot tell the exercise from the file name {name!r}: name it like "
            f"'ex05_ilqg_from_scratch.ipynb' (exNN first) or pass --exercise"
        )
    return f"ex{found.group(1)}"


class Namespace:
    """Read-only access to a notebook's variables with check-friendly errors.

    Parameters
    ----------
    mapping
        The notebook's ``globals()``.
    """

    def __init__(self, mapping: Mapping[str, Any]):
        self._ns = mapping

    def __contains__(self, name: str) -> bool:
        return name in self._ns

    def value(self, name: str) -> Any:
        """The variable ``name``; :class:`CheckFailed` when the notebook lacks it."""
        if name not in self._ns:
            raise CheckFailed(
                f"the notebook defines no `{name}`; run the cells above (they must not raise)"
            )
        return self._ns[name]

    def get(self, name: str, default: Any = None) -> Any:
        """The variable ``name``, or ``default`` when the notebook lacks it."""
        return self._ns.get(name, default)

    def function(self, name: str) -> Callable[..., Any]:
        """The function ``name``; :class:`CheckFailed` when missing or not callable."""
        f = self.value(name)
        if not callable(f):
            raise CheckFailed(f"`{name}` should be a function, it is a {type(f).__name__}")
        return f

    def array(self, name: str, shape: tuple[int, ...] | None = None) -> np.ndarray:
        """``name`` as a float array, of ``shape`` when given (``-1`` matches any length)."""
        return as_array(self.value(name), name, shape)


def as_array(value: Any, what: str, shape: tuple[int, ...] | None = None) -> np.ndarray:
    """``value`` as a finite float array of ``shape``; :class:`CheckFailed` otherwise."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise CheckFailed(f"{what} should be a numeric array ({exc})") from None
    if shape is not None:
        ok = arr.ndim == len(shape) and all(
            s in (-1, a) for s, a in zip(shape, arr.shape, strict=True)
        )
        if not ok:
            want = "(" + ", ".join("any" if s == -1 else str(s) for s in shape) + ")"
            raise CheckFailed(f"{what} should have shape {want}, it has {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise CheckFailed(f"{what} holds NaN or infinite values")
    return arr


@contextlib.contextmanager
def _time_limit(seconds: float, name: str) -> Iterator[None]:
    """Raise :class:`CheckTimeout` after ``seconds`` (main thread on POSIX; else no limit)."""
    usable = (
        hasattr(signal, "setitimer")
        and threading.current_thread() is threading.main_thread()
        and seconds > 0
    )
    if not usable:
        yield
        return

    def on_alarm(signum, frame):
        raise CheckTimeout(f"ran past its {seconds:g} s limit (an endless loop?)")

    old = signal.signal(signal.SIGALRM, on_alarm)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


def _short(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return text[0] if text else ""


def _where(exc: BaseException) -> str:
    """`` (in func, line N)`` of the innermost frame, to point at the student's code."""
    tb = traceback.extract_tb(exc.__traceback__)
    if not tb:
        return ""
    frame = tb[-1]
    return f" (in {frame.name}, line {frame.lineno})"


def run_check(check: Check, namespace: Mapping[str, Any]) -> CheckResult:
    """Run one check on a namespace; never raises for a wrong or broken submission."""
    ns = Namespace(namespace)
    start = time.perf_counter()
    points, status, message = 0.0, "fail", ""
    try:
        with _time_limit(check.timeout, check.name), np.errstate(all="ignore"):
            fraction = check.func(ns)
        fraction = 1.0 if fraction is None else float(fraction)
        if not 0.0 <= fraction <= 1.0:
            raise GradingError(f"check {check.name} returned {fraction}, want 0..1")
        points = round(check.points * fraction, 6)
        status = "pass" if fraction == 1.0 else ("partial" if fraction > 0 else "fail")
        message = "" if status == "pass" else check.doc
    except AssertionError as exc:  # CheckFailed and plain asserts
        message = _short(exc) or f"{check.doc}: an assertion failed{_where(exc)}"
    except NotImplementedError as exc:
        message = f"not implemented yet (NotImplementedError{_where(exc)}: {_short(exc)})"
    except GradingError:
        raise
    except Exception as exc:  # the student's code raised
        status = "error"
        message = f"{type(exc).__name__}{_where(exc)}: {_short(exc)}"
    return CheckResult(
        check.name, points, check.points, status, message, time.perf_counter() - start
    )


def run_checks(exercise: str, namespace: Mapping[str, Any]) -> list[CheckResult]:
    """Run every check of ``exercise`` on ``namespace`` (the grader's entry point)."""
    return [run_check(c, namespace) for c in checks_for(exercise)]


def check(name: str, namespace: Mapping[str, Any]) -> CheckResult:
    """Run one check from a notebook's check cell and print the outcome.

    ``from labkit.grading import check; check("ex05.linearize", namespace=globals())``

    Raises
    ------
    CheckFailed
        When the check does not give full points, so that a failing check
        cell shows as an error (and a solution notebook fails under nbmake).
    UnknownNameError
        For an unknown check name.
    """
    result = run_check(get_check(name), namespace)
    if result.status != "pass":
        raise CheckFailed(result.line())
    print(result.line())
    return result
