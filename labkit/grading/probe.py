"""The student's side of a check: run a probe in the notebook's kernel, return plain data.

A probe only calls the student's own functions on the inputs it is given.
What it returns travels to the grader as JSON text and is judged there; so
whatever a submission does to this module (patch it, fake its output) can
at most lose that submission's own points.
"""

from __future__ import annotations

import contextlib
import json
import signal
import threading
import traceback
from collections.abc import Callable, Iterator, Mapping
from typing import Any

from labkit.grading.registry import Probe, get_exercise, to_plain

#: Largest probe output accepted, characters of JSON.
MAX_OUTPUT_CHARS = 20_000_000


class ProbeError(Exception):
    """The student's code could not be probed; the message tells the student why."""


class Student:
    """The notebook's namespace, as a probe sees it.

    Parameters
    ----------
    namespace
        The notebook's ``globals()``.
    """

    def __init__(self, namespace: Mapping[str, Any]):
        self._ns = namespace

    def __contains__(self, name: str) -> bool:
        return name in self._ns

    def value(self, name: str) -> Any:
        """The notebook's variable ``name``; :class:`ProbeError` when it has none."""
        if name not in self._ns:
            raise ProbeError(
                f"the notebook defines no `{name}`; run the cells above it (they must not raise)"
            )
        return self._ns[name]

    def function(self, name: str) -> Callable[..., Any]:
        """The notebook's function ``name``; :class:`ProbeError` when missing or not callable."""
        f = self.value(name)
        if not callable(f):
            raise ProbeError(f"`{name}` should be a function, it is a {type(f).__name__}")
        return f

    def call(self, name: str, *args: Any, **kwargs: Any) -> Any:
        """Call the notebook's function ``name``."""
        return self.function(name)(*args, **kwargs)


class _ProbeTimeout(BaseException):
    """Raised by the alarm; a BaseException, so ``except Exception`` in student code lets it by."""


@contextlib.contextmanager
def _time_limit(seconds: float) -> Iterator[None]:
    """Interrupt after ``seconds`` (main thread on POSIX); the grader's hard limit backs it up."""
    usable = hasattr(signal, "setitimer") and threading.current_thread() is threading.main_thread()
    if not usable:
        yield
        return

    def on_alarm(signum, frame):
        raise _ProbeTimeout

    old = signal.signal(signal.SIGALRM, on_alarm)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


def _where(exc: BaseException) -> str:
    """`` (in func, line N)`` of the innermost frame, to point at the student's code."""
    tb = traceback.extract_tb(exc.__traceback__)
    return f" (in {tb[-1].name}, line {tb[-1].lineno})" if tb else ""


def _first_line(exc: BaseException) -> str:
    lines = str(exc).strip().splitlines()
    return lines[0][:300] if lines else ""


def run(
    probe: Probe,
    namespace: Mapping[str, Any],
    inputs: dict[str, Any],
    raised: list[BaseException] | None = None,
) -> dict[str, Any]:
    """Run ``probe`` on ``namespace``: ``{"output": data}`` or ``{"error": why}``.

    Never raises for anything the student's code does (exceptions, ``sys.exit``,
    non-plain return values, an endless loop within the probe's timeout).
    When the student's code raised (other than its stub's
    ``NotImplementedError``), the exception is appended to ``raised`` (if
    given), so a self-check can show the student their own traceback.
    """
    try:
        with _time_limit(probe.timeout):
            out = probe.func(Student(namespace), **inputs)
            return {"output": to_plain(out, "the value returned")}
    except _ProbeTimeout:
        return {"error": f"ran past its {probe.timeout:g} s limit (an endless loop?)"}
    except ProbeError as exc:
        return {"error": str(exc)}
    except NotImplementedError as exc:
        return {"error": f"not implemented yet (NotImplementedError{_where(exc)})"}
    except BaseException as exc:  # the student's code raised, exited or was interrupted
        if isinstance(exc, TypeError) and str(exc).startswith("the value returned"):
            return {"error": str(exc)}
        if raised is not None:
            raised.append(exc)
        return {"error": f"{type(exc).__name__}{_where(exc)}: {_first_line(exc)}"}


def report(
    exercise: str, probe: str, inputs_json: str, token: str, namespace: Mapping[str, Any]
) -> None:
    """The grader's probe cell: run one probe and print ``token`` + its JSON result.

    The grader reads only the last line of this cell's output that starts with
    ``token``, and treats it as untrusted data.
    """
    found = get_exercise(exercise, hidden=False).probes[probe]
    result = run(found, namespace, json.loads(inputs_json))
    try:
        text = json.dumps(result)
    except (TypeError, ValueError) as exc:
        text = json.dumps({"error": f"the output is not plain data ({exc})"})
    if len(text) > MAX_OUTPUT_CHARS:
        text = json.dumps({"error": f"the output is too large ({len(text)} characters of JSON)"})
    print(token + text, flush=True)
