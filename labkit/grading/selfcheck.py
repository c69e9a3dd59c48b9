"""Public self-checks: a student runs the graded checks on public inputs, in the notebook.

``self_check("ex05.linearize")`` runs the check's probe on the public inputs
in this kernel, then compares its output with the worked solution's on the
same inputs (stored with the exercise by ``generate``) through the check's
public comparison, and prints what passed or raises :class:`SelfCheckFailed`
saying what is wrong. Nothing of the grader's is needed or loaded: no hidden
inputs, judges or references (the student's package holds none). The grade
comes from the hidden checks on hidden inputs, judged in the grader's process
(``labkit grade``). (An exercise not split yet runs its judge here.)

The framework's own lines (passed, failed, skipped) speak the notebook's
language (:func:`labkit.i18n.language`: Chinese in ``exercises/zh/``), through
the catalogue ``labkit/i18n/zh/grading.json``, and so do the probe's own
messages (not implemented yet, a missing name, a time limit); the message a
check's judge writes stays English. Only what is printed is translated: the
results keep the English text the grader reads.

What a notebook shows is kept to what the student needs: a passing call
prints one line and its returned results are not echoed under it; a failing
call shows the student's own traceback (when their code raised; the
self-check's frames above it are left out) and then the one-line verdict,
through IPython's ``_render_traceback_`` hook.
"""

from __future__ import annotations

import json
import os
import re
import sys
import traceback
from collections.abc import Mapping
from pathlib import Path
from types import TracebackType
from typing import Any

import labkit
from labkit.errors import UnknownNameError
from labkit.grading import probe
from labkit.grading.judge import CheckResult, compare, judge
from labkit.grading.registry import GRADER_ONLY, Check, get_check, get_exercise, stored
from labkit.i18n import t

#: Set in the kernels the grader starts: self-checks do nothing there (they never score).
GRADING_ENV = "LABKIT_GRADING"


#: The probe's own messages (:mod:`labkit.grading.probe`) as patterns, and their catalogue keys.
PROBE_MESSAGES: tuple[tuple[re.Pattern[str], str], ...] = (
    (
        re.compile(r"not implemented yet \(NotImplementedError(?P<where>.*)\)", re.S),
        "not implemented yet (NotImplementedError{where})",
    ),
    (
        re.compile(
            r"the notebook defines no `(?P<name>[^`]*)`; run the cells above it "
            r"\(they must not raise\)"
        ),
        "the notebook defines no `{name}`; run the cells above it (they must not raise)",
    ),
    (
        re.compile(r"`(?P<name>[^`]*)` should be a function, it is a (?P<type>\S+)"),
        "`{name}` should be a function, it is a {type}",
    ),
    (
        re.compile(r"ran past its (?P<seconds>\S+) s limit \(an endless loop\?\)"),
        "ran past its {seconds} s limit (an endless loop?)",
    ),
)
_WHERE = re.compile(r" \(in (?P<func>.+), line (?P<line>\d+)\)")
WHERE_MESSAGE = " (in {func}, line {line})"


def translated(message: str) -> str:
    """A probe's own message in the notebook's language (any other message as it is)."""
    for pattern, key in PROBE_MESSAGES:
        found = pattern.fullmatch(message)
        if found:
            fields = found.groupdict()
            where = _WHERE.fullmatch(fields.get("where", ""))
            if where:
                fields["where"] = t(WHERE_MESSAGE, **where.groupdict())
            return t(key, **fields)
    return message


_LABKIT_DIR = Path(labkit.__file__).resolve().parent


def _in_labkit(tb: TracebackType) -> bool:
    return Path(tb.tb_frame.f_code.co_filename).resolve().is_relative_to(_LABKIT_DIR)


def student_frames(exc: BaseException) -> TracebackType | None:
    """The traceback of ``exc`` from the first frame outside labkit (the student's code) on.

    The frames above it are the self-check's own (``self_check``, the probe);
    what the student's code called, labkit included, stays.
    """
    tb = exc.__traceback__
    while tb is not None and _in_labkit(tb):
        tb = tb.tb_next
    return tb


def student_traceback(exc: BaseException) -> list[str]:
    """The lines of ``exc``'s traceback the student wrote, coloured as IPython shows errors."""
    tb = student_frames(exc)
    try:
        from IPython import get_ipython
    except ImportError:  # plain Python
        get_ipython = None  # type: ignore[assignment]
    shell = get_ipython() if get_ipython is not None else None
    if shell is not None:
        # tb_offset=0: IPython otherwise drops the first frame (its own, in a cell's traceback)
        return list(shell.InteractiveTB.structured_traceback(type(exc), exc, tb, tb_offset=0))
    return "".join(traceback.format_exception(type(exc), exc, tb)).rstrip("\n").splitlines()


class SelfCheckFailed(AssertionError):
    """A self-check did not pass; the message says what is wrong.

    Parameters
    ----------
    message
        The verdict: one line per check that did not pass.
    raised
        What the student's code raised while it was checked (its traceback is
        shown above the verdict in a notebook).
    """

    def __init__(self, message: str, raised: tuple[BaseException, ...] = ()):
        super().__init__(message)
        self.raised = tuple(raised)

    def __reduce__(self) -> tuple[Any, ...]:
        return (type(self), (str(self),))  # the student's exceptions stay in this process

    def _render_traceback_(self) -> list[str]:
        """What IPython shows for this error: the student's traceback, then the verdict."""
        lines: list[str] = []
        for exc in self.raised:
            lines += [*student_traceback(exc), ""]
        return [*lines, *str(self).splitlines()]


class SelfCheckResults(list):
    """The results of one :func:`self_check` call; a notebook cell does not echo them.

    The call already printed its one line; IPython would print the list under it.
    """

    def _ipython_display_(self) -> None:
        """Show nothing: the printed line already said it."""


def _run(
    checks: list[Check], namespace: Mapping[str, Any], raised: list[BaseException]
) -> list[CheckResult]:
    cache: dict[str, Any] = {}
    results = []
    for chk in checks:
        inputs = chk.probe.inputs(None)
        if chk.probe.name not in cache:
            raw = probe.run(chk.probe, namespace, inputs, raised)
            cache[chk.probe.name] = json.loads(json.dumps(raw))  # as the grader would see it
        if chk.compare is None:  # not split yet: the judge is in the public module
            results.append(judge(chk, inputs, cache[chk.probe.name], public=True))
        else:
            expected = stored(chk.probe.name)["expected"]
            results.append(compare(chk, inputs, cache[chk.probe.name], expected))
    return results


def _failed_line(r: CheckResult) -> str:
    """``FAIL ex05.linearize: why`` (``PARTIAL``, ``ERROR``), in the notebook's language."""
    message = translated(r.message)
    if r.status == "partial":
        return t("PARTIAL {name}: {message}", name=r.name, message=message)
    if r.status == "error":
        return t("ERROR {name}: {message}", name=r.name, message=message)
    return t("FAIL {name}: {message}", name=r.name, message=message)


def self_check(*names: str, namespace: Mapping[str, Any] | None = None) -> SelfCheckResults:
    """Run public self-checks (``"ex05.linearize"``, or ``"ex05"`` for all) and print the result.

    Checks named in one call that share a probe run the student's code once.
    When all pass, one line names them and their points.

    Parameters
    ----------
    names
        Checks (``"ex05.linearize"``) and/or exercises (``"ex05"``).
    namespace
        The notebook's variables; default: the caller's globals.

    Returns
    -------
    SelfCheckResults
        A list of :class:`CheckResult`, one per check run (empty in a grading
        kernel, where self-checks are skipped); a notebook does not echo it.

    Raises
    ------
    SelfCheckFailed
        When a check does not pass, with what is wrong.
    UnknownNameError
        For an unknown exercise or check.
    """
    checks: list[Check] = []
    for name in names:
        found = (
            [get_check(name, hidden=False)]
            if "." in name
            else list(get_exercise(name, hidden=False).checks.values())
        )
        checks += [c for c in found if c not in checks]
    if not checks:
        raise UnknownNameError(
            t("self_check needs a check name, e.g. self_check('ex05.linearize')")
        )
    if os.environ.get(GRADING_ENV) == "1":
        print(t("self-checks are skipped while grading (the grader runs its own checks)"))
        return SelfCheckResults()
    ns = sys._getframe(1).f_globals if namespace is None else namespace
    raised: list[BaseException] = []
    results = SelfCheckResults(_run(checks, ns, raised))
    failed = [r for r in results if r.status != "pass"]
    if failed:
        lines = [_failed_line(r) for r in failed]
        raise SelfCheckFailed("\n".join(lines), tuple(raised))
    msg = "PASS {name} on the public inputs ({points:g} points when graded)"
    names_ = ", ".join(r.name for r in results)
    print(t(msg, name=names_, points=sum(r.max_points for r in results)))
    only = [r.name for r in results if r.message == GRADER_ONLY]
    if only:
        note = "{name}: your code ran on the public inputs; its right answers are not unique, "
        note += "so the grader alone judges it"
        print(t(note, name=", ".join(only)))
    return results
