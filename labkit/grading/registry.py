"""The grader's registry: exercises, their probes, checks and written questions.

An exercise module ``labkit.grading.checks.exNN`` builds one :class:`Exercise`
and registers on it

* **probes** (:meth:`Exercise.probe`): code that runs in the student's kernel,
  calls the student's functions on inputs it is sent and returns plain data
  (numbers, strings, lists, dicts, arrays); each probe draws its inputs from a
  random generator (hidden inputs at grading time, a fixed public draw for the
  students' self-checks);
* **checks** (:meth:`Exercise.check`): a *judge* run in the grader's process on
  one probe's inputs and output, worth a number of points that only this
  registry knows;
* **written questions** (:meth:`Exercise.written`): "explain why" answers,
  collected for manual marking with the rubric, never scored.

Probes are shared: several checks may judge one probe's output, which the
grader computes once per submission.
"""

from __future__ import annotations

import importlib
import json
import pkgutil
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from labkit.errors import LabkitError, UnknownNameError

#: Seed of the public inputs every student sees in the self-checks.
PUBLIC_SEED = 20260
#: Seconds one probe may run in the student's kernel before it fails.
DEFAULT_PROBE_TIMEOUT = 120.0

_EXERCISE_RE = re.compile(r"(?<![A-Za-z0-9])ex(\d{2})(?![0-9])", re.IGNORECASE)
_ID_RE = re.compile(r"^ex\d{2}$")
_PART_RE = re.compile(r"^[a-z][a-z0-9_]*$")


class GradingError(LabkitError):
    """A notebook, exercise or check cannot be generated or graded (bad input)."""


class CheckFailed(AssertionError):
    """A judge found the student's work wrong; the message says what and by how much."""


Inputs = dict[str, Any]
ProbeFunc = Callable[..., Any]


@dataclass(frozen=True)
class Probe:
    """Code run in the student's kernel: ``func(student, **inputs) -> plain data``.

    Attributes
    ----------
    name
        ``exNN.probe_name``.
    func
        Called with a :class:`labkit.grading.probe.Student` and the inputs.
    draw
        ``draw(rng) -> dict`` of JSON-able inputs; ``None``: no inputs.
    public
        The self-check's inputs; by default ``draw`` on the public seed.
    timeout
        Seconds the probe may run in the kernel.
    """

    name: str
    func: ProbeFunc
    draw: Callable[[np.random.Generator], Inputs] | None = None
    public: Inputs | None = None
    timeout: float = DEFAULT_PROBE_TIMEOUT

    def inputs(self, seed: int | None) -> Inputs:
        """The inputs for ``seed`` (``None``: the public ones), JSON round-tripped."""
        if seed is None and self.public is not None:
            raw = self.public
        elif self.draw is None:
            raw = {}
        else:
            raw = self.draw(np.random.default_rng(PUBLIC_SEED if seed is None else seed))
        return json.loads(json.dumps(to_plain(raw)))


@dataclass(frozen=True)
class Check:
    """One graded check: a judge of a probe's output, worth ``points``.

    Attributes
    ----------
    name
        ``exNN.what``.
    points
        Points it is worth (> 0), known only to the grader.
    probe
        The probe whose inputs and output it judges.
    judge
        ``judge(j: Judge) -> None | float``: ``None`` is full points, a
        fraction in [0, 1] partial points; raise :class:`CheckFailed` to fail.
    doc
        One line saying what it checks.
    """

    name: str
    points: float
    probe: Probe
    judge: Callable[..., float | None]
    doc: str


@dataclass(frozen=True)
class Written:
    """A written ("explain why") question: collected for manual marking, never scored.

    Attributes
    ----------
    name
        ``exNN.qN``.
    question
        The question as the student reads it.
    rubric
        What a good answer says, for the instructor.
    """

    name: str
    question: str
    rubric: str


@dataclass
class Exercise:
    """The checks of one exercise notebook.

    Parameters
    ----------
    id
        ``exNN``.
    title
        One line for reports.

    Examples
    --------
    >>> EX = Exercise("ex42", "a toy")  # doctest: +SKIP
    >>> @EX.probe(draw=lambda rng: {"x": rng.normal()})  # doctest: +SKIP
    ... def square_at(student, x):
    ...     return student.call("square", x)
    >>> @EX.check("square", points=1, probe=square_at)  # doctest: +SKIP
    ... def square(j):
    ...     j.close("square(x)", j.output, j.inputs["x"] ** 2)
    """

    id: str
    title: str
    probes: dict[str, Probe] = field(default_factory=dict)
    checks: dict[str, Check] = field(default_factory=dict)
    questions: dict[str, Written] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not _ID_RE.match(self.id):
            raise GradingError(f"exercise id {self.id!r} must look like 'ex05'")
        if self.id in _EXERCISES and _EXERCISES[self.id] is not self:
            raise GradingError(f"exercise {self.id} is defined twice")
        _EXERCISES[self.id] = self

    def _name(self, part: str, kind: str) -> str:
        if not _PART_RE.match(part):
            raise GradingError(f"{kind} name {part!r} of {self.id}: use lower_case_words")
        return f"{self.id}.{part}"

    def probe(
        self,
        draw: Callable[[np.random.Generator], Inputs] | None = None,
        *,
        public: Inputs | None = None,
        timeout: float = DEFAULT_PROBE_TIMEOUT,
    ) -> Callable[[ProbeFunc], Probe]:
        """Decorator: register ``func(student, **inputs)`` as a probe (named after it).

        Parameters
        ----------
        draw
            ``draw(rng) -> dict`` of JSON-able inputs (hidden when grading).
        public
            The self-check's inputs (default: ``draw`` on the public seed).
        timeout
            Seconds it may run in the student's kernel.
        """

        def deco(func: ProbeFunc) -> Probe:
            name = self._name(func.__name__, "probe")
            if not timeout > 0:
                raise GradingError(f"probe {name}: timeout must be > 0 s, got {timeout!r}")
            made = Probe(name, func, draw, public, float(timeout))
            self.probes[name] = made
            return made

        return deco

    def check(
        self, part: str, points: float, probe: Probe, doc: str | None = None
    ) -> Callable[[Callable[..., float | None]], Callable[..., float | None]]:
        """Decorator: register ``judge(j)`` as the check ``exNN.part`` worth ``points``.

        Parameters
        ----------
        part
            The check's short name (``linearize`` gives ``ex05.linearize``).
        points
            Points (> 0).
        probe
            The probe (of this exercise) whose output the judge reads.
        doc
            One line for reports; default: the judge's docstring's first line.
        """
        name = self._name(part, "check")
        if name in self.checks:
            raise GradingError(f"check {name} is registered twice")
        if not (isinstance(points, int | float) and points > 0):
            raise GradingError(f"check {name}: points must be > 0, got {points!r}")
        if not isinstance(probe, Probe) or self.probes.get(probe.name) is not probe:
            raise GradingError(f"check {name}: probe= must be a probe of {self.id}")

        def deco(judge: Callable[..., float | None]) -> Callable[..., float | None]:
            line = doc or (judge.__doc__ or name).strip().splitlines()[0]
            self.checks[name] = Check(name, float(points), probe, judge, line)
            return judge

        return deco

    def written(self, part: str, question: str, rubric: str) -> Written:
        """Register a written question ``exNN.part`` (manual marking, never scored)."""
        name = self._name(part, "question")
        made = Written(name, question.strip(), rubric.strip())
        self.questions[name] = made
        return made

    @property
    def max_points(self) -> float:
        """The exercise's total points."""
        return float(sum(c.points for c in self.checks.values()))


_EXERCISES: dict[str, Exercise] = {}


def to_plain(value: Any, what: str = "the value") -> Any:
    """``value`` as JSON-able plain data (arrays become nested lists).

    Raises
    ------
    TypeError
        For anything that is not a number, string, bool, None, array, list,
        tuple or dict with string keys.
    """
    if value is None or isinstance(value, bool | str):
        return value
    if isinstance(value, int | float):
        return value
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        if value.dtype.kind not in "biuf":
            raise TypeError(f"{what} is an array of {value.dtype}, not numbers")
        return value.tolist()
    if isinstance(value, list | tuple):
        return [to_plain(v, what) for v in value]
    if isinstance(value, dict):
        if not all(isinstance(k, str) for k in value):
            raise TypeError(f"{what} is a dict with non-string keys")
        return {k: to_plain(v, what) for k, v in value.items()}
    raise TypeError(f"{what} is a {type(value).__name__}; return numbers, arrays or lists")


def exercise_modules() -> list[str]:
    """Exercise ids that have a checks module (``labkit.grading.checks.exNN``)."""
    from labkit.grading import checks

    return sorted(m.name for m in pkgutil.iter_modules(checks.__path__) if _ID_RE.match(m.name))


def get_exercise(exercise: str) -> Exercise:
    """The registered exercise ``exNN`` (its checks module imported on demand).

    Raises
    ------
    UnknownNameError
        When labkit has no checks for ``exercise``.
    """
    ex = str(exercise).lower()
    if ex not in _EXERCISES and ex in exercise_modules():
        importlib.import_module(f"labkit.grading.checks.{ex}")
    if ex not in _EXERCISES:
        known = ", ".join(exercise_modules()) or "none"
        raise UnknownNameError(f"labkit has no checks for exercise {exercise!r}; it has: {known}")
    return _EXERCISES[ex]


def exercises() -> list[str]:
    """Exercise ids with a checks module, sorted."""
    return [e for e in exercise_modules() if get_exercise(e).checks]


def get_check(name: str) -> Check:
    """The check ``exNN.what``.

    Raises
    ------
    UnknownNameError
        For a malformed, unknown or misspelt name.
    """
    if not isinstance(name, str) or "." not in name:
        raise UnknownNameError(f"check names look like 'ex05.linearize', got {name!r}")
    ex = get_exercise(name.split(".", 1)[0])
    if name not in ex.checks:
        raise UnknownNameError(f"unknown check {name!r}; {ex.id} has: {', '.join(ex.checks)}")
    return ex.checks[name]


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
