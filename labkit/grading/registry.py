"""The grader's registry: exercises, their probes, checks and written questions.

An exercise lives in two parts (``docs/grading.md``, "Two parts"):

* the **public part** ``labkit.grading.checks.exNN`` (the student's package)
  builds one :class:`Exercise` and registers its probes, its checks (names,
  points, docs and each check's *public comparison*) and its written
  questions; its public inputs and the worked solution's results on them are
  stored beside it in ``exNN.json`` (:data:`PUBLIC_FILE`, written by
  ``python -m labkit.grading generate``);
* the **hidden part** ``labkit_instructor.checks.exNN`` (the instructor's
  distribution) adds to that same object what only the grader may know: the
  drawers of hidden inputs (:meth:`Exercise.draw`), the judges and their
  references (:meth:`Exercise.judge`) and the rubrics (:meth:`Exercise.rubric`).
  :func:`get_exercise` imports it when it is installed and importable (never
  in a graded kernel: the sandbox does not show it).

An exercise not yet split keeps both parts in one module (``draw=`` on
:meth:`Exercise.probe`, the judge under :meth:`Exercise.check`, the rubric in
:meth:`Exercise.written`). The parts are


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
import importlib.util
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
#: The public inputs and expected results of exercise ``exNN``, beside its public module.
PUBLIC_FILE = "{ex}.json"
#: The package of the instructor's distribution (``instructor/`` in the repository).
HIDDEN_PACKAGE = "labkit_instructor.checks"
#: How to install the instructor's part, for error messages.
INSTALL_INSTRUCTOR = (
    "install the instructor's part: python -m pip install -e ./instructor (from a labkit checkout)"
)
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


@dataclass(eq=False)
class Probe:
    """Code run in the student's kernel: ``func(student, **inputs) -> plain data``.

    Attributes
    ----------
    name
        ``exNN.probe_name``.
    func
        Called with a :class:`labkit.grading.probe.Student` and the inputs.
    draw
        ``draw(rng) -> dict`` of JSON-able inputs; ``None``: no inputs (or, for
        a split exercise, none yet: the hidden part sets it).
    public
        The self-check's inputs; by default ``draw`` on the public seed (a
        split exercise: the stored public inputs).
    timeout
        Seconds the probe may run in the kernel.
    split
        The public part declares the probe without inputs: its hidden inputs
        come from the instructor's part, its public ones from ``exNN.json``.
    """

    name: str
    func: ProbeFunc
    draw: Callable[[np.random.Generator], Inputs] | None = None
    public: Inputs | None = None
    timeout: float = DEFAULT_PROBE_TIMEOUT
    split: bool = False

    def inputs(self, seed: int | None) -> Inputs:
        """The inputs for ``seed`` (``None``: the public ones), JSON round-tripped.

        Raises
        ------
        GradingError
            For hidden inputs of a split probe when the instructor's part is
            not installed, or public ones not generated yet.
        """
        if seed is None and self.public is not None:
            raw = self.public
        elif self.split and seed is None and self.draw is None:
            raw = stored(self.name)["inputs"]
        elif self.draw is None:
            if self.split:
                raise GradingError(
                    f"the hidden inputs of {self.name} are drawn by the instructor's part; "
                    + INSTALL_INSTRUCTOR
                )
            raw = {}
        else:
            raw = self.draw(np.random.default_rng(PUBLIC_SEED if seed is None else seed))
        return json.loads(json.dumps(to_plain(raw)))

    def drawn_public(self) -> Inputs:
        """The public inputs as the hidden part draws them (``generate`` stores these)."""
        if self.public is not None:
            raw = self.public
        elif self.draw is None:
            raw = {}
        else:
            raw = self.draw(np.random.default_rng(PUBLIC_SEED))
        return json.loads(json.dumps(to_plain(raw)))


#: A check's public comparison when its right answers are not unique and the self-check
#: cannot tell them from the worked solution's: the grader alone judges it.
GRADER_ONLY = "judged by the grader only"

#: ``compare(j, expected) -> None | float``: a public comparison of ``j.output`` (the
#: student's, on the public inputs) with ``expected`` (the worked solution's).
Compare = Callable[..., float | None]


@dataclass(eq=False)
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
        ``None`` until the instructor's part of a split exercise sets it.
    doc
        One line saying what it checks.
    compare
        The self-check's public comparison with the worked solution's results
        on the public inputs (a split exercise), or :data:`GRADER_ONLY`; ``None``
        for an exercise not split yet (its self-check runs the judge).
    """

    name: str
    points: float
    probe: Probe
    judge: Callable[..., float | None] | None
    doc: str
    compare: Compare | str | None = None


@dataclass(eq=False)
class Written:
    """A written ("explain why") question: collected for manual marking, never scored.

    Attributes
    ----------
    name
        ``exNN.qN``.
    question
        The question as the student reads it.
    rubric
        What a good answer says, for the instructor (empty until the
        instructor's part of a split exercise sets it).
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
    split
        The exercise is in two parts: this public one declares its probes
        without inputs and its checks without judges, each with its public
        comparison; the instructor's part (``labkit_instructor.checks.exNN``)
        adds the drawers, judges and rubrics.

    Examples
    --------
    The public part (``labkit/grading/checks/ex42.py``):

    >>> EX = Exercise("ex42", "a toy", split=True)  # doctest: +SKIP
    >>> @EX.probe()  # doctest: +SKIP
    ... def square_at(student, x):
    ...     return student.call("square", x)
    >>> EX.check("square", 1, square_at, "square(x) is x squared",
    ...          compare=lambda j, want: j.close("square(x)", j.output, want))  # doctest: +SKIP

    The hidden part (``instructor/labkit_instructor/checks/ex42.py``):

    >>> @EX.draw(square_at)  # doctest: +SKIP
    ... def draw_x(rng):
    ...     return {"x": rng.normal()}
    >>> @EX.judge("square")  # doctest: +SKIP
    ... def square(j):
    ...     j.close("square(x)", j.output, j.inputs["x"] ** 2)
    """

    id: str
    title: str
    split: bool = False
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
            ``draw(rng) -> dict`` of JSON-able inputs (hidden when grading);
            never in a split exercise's public part (its hidden part uses
            :meth:`draw`).
        public
            The self-check's inputs (default: ``draw`` on the public seed).
        timeout
            Seconds it may run in the student's kernel.
        """
        if self.split and (draw is not None or public is not None):
            raise GradingError(
                f"{self.id} is split: its public part declares probes without inputs "
                "(the hidden part draws them with @EX.draw(probe); generate stores the public ones)"
            )

        def deco(func: ProbeFunc) -> Probe:
            name = self._name(func.__name__, "probe")
            if not timeout > 0:
                raise GradingError(f"probe {name}: timeout must be > 0 s, got {timeout!r}")
            made = Probe(name, func, draw, public, float(timeout), split=self.split)
            self.probes[name] = made
            return made

        return deco

    def check(
        self,
        part: str,
        points: float,
        probe: Probe,
        doc: str | None = None,
        *,
        compare: Compare | str | None = None,
    ) -> Callable[[Callable[..., float | None]], Callable[..., float | None]]:
        """Register the check ``exNN.part`` worth ``points``.

        In a split exercise's public part, a call: ``EX.check(part, points,
        probe, doc, compare=...)`` registers the check with its public
        comparison (``compare(j, expected)``, or :data:`GRADER_ONLY`); the
        hidden part gives it its judge with :meth:`judge`. Otherwise a
        decorator: register ``judge(j)`` as the check.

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
        compare
            The self-check's comparison with the worked solution's results on
            the public inputs (split exercises only, and required there).
        """
        name = self._name(part, "check")
        if name in self.checks:
            raise GradingError(f"check {name} is registered twice")
        if not (isinstance(points, int | float) and points > 0):
            raise GradingError(f"check {name}: points must be > 0, got {points!r}")
        if not isinstance(probe, Probe) or self.probes.get(probe.name) is not probe:
            raise GradingError(f"check {name}: probe= must be a probe of {self.id}")
        if self.split:
            if not doc or compare is None:
                raise GradingError(
                    f"check {name}: a split exercise's public part gives each check its doc and "
                    "its public comparison (compare=..., or compare=GRADER_ONLY)"
                )
            if not (callable(compare) or compare == GRADER_ONLY):
                raise GradingError(f"check {name}: compare= must be a function or GRADER_ONLY")
            made = Check(name, float(points), probe, None, doc, compare)
            self.checks[name] = made

            def refuse(judge: Callable[..., float | None]) -> Callable[..., float | None]:
                raise GradingError(
                    f"check {name}: a split exercise's judge goes in its hidden part, "
                    f"@EX.judge({part!r})"
                )

            return refuse
        if compare is not None:
            raise GradingError(f"check {name}: compare= is for split exercises (split=True)")

        def deco(judge: Callable[..., float | None]) -> Callable[..., float | None]:
            line = doc or (judge.__doc__ or name).strip().splitlines()[0]
            self.checks[name] = Check(name, float(points), probe, judge, line)
            return judge

        return deco

    def written(self, part: str, question: str, rubric: str = "") -> Written:
        """Register a written question ``exNN.part`` (manual marking, never scored).

        A split exercise's public part gives no rubric: its hidden part adds it
        with :meth:`rubric`.
        """
        name = self._name(part, "question")
        if self.split and rubric:
            raise GradingError(f"{name}: the rubric goes in the hidden part, EX.rubric({part!r})")
        made = Written(name, question.strip(), rubric.strip())
        self.questions[name] = made
        return made

    # ------------------------------------------------------------ the hidden part

    def draw(
        self, probe: Probe, *, public: Inputs | None = None
    ) -> Callable[[Callable[[np.random.Generator], Inputs]], Callable]:
        """Decorator (hidden part): ``draw(rng) -> dict``, the hidden inputs of ``probe``.

        ``public`` gives the self-check's inputs when they are not the public
        seed's draw. ``generate`` stores those in ``exNN.json``.
        """
        if self.probes.get(getattr(probe, "name", None)) is not probe:
            raise GradingError(f"{self.id}: @EX.draw(probe) needs a probe of {self.id}")

        def deco(func: Callable[[np.random.Generator], Inputs]) -> Callable:
            probe.draw = func
            probe.public = public
            return func

        return deco

    def judge(self, part: str) -> Callable[[Callable[..., float | None]], Callable]:
        """Decorator (hidden part): ``judge(j)``, the grader's judge of check ``exNN.part``."""
        name = self._name(part, "check")
        if name not in self.checks:
            raise GradingError(f"{name}: no such check in {self.id}'s public part")

        def deco(func: Callable[..., float | None]) -> Callable[..., float | None]:
            self.checks[name].judge = func
            return func

        return deco

    def rubric(self, part: str, text: str) -> None:
        """(Hidden part) What a good answer to ``exNN.part`` says, for the instructor."""
        name = self._name(part, "question")
        if name not in self.questions:
            raise GradingError(f"{name}: no such written question in {self.id}'s public part")
        self.questions[name].rubric = text.strip()

    @property
    def hidden_loaded(self) -> bool:
        """Every check has its judge (the hidden part is loaded, or was never separate)."""
        return all(c.judge is not None for c in self.checks.values())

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


def instructor_installed() -> bool:
    """Whether the instructor's part (``labkit_instructor``) can be imported here."""
    try:
        return importlib.util.find_spec(HIDDEN_PACKAGE) is not None
    except ImportError:  # labkit_instructor itself is missing
        return False


def get_exercise(exercise: str, hidden: bool = True) -> Exercise:
    """The registered exercise ``exNN`` (its checks modules imported on demand).

    Parameters
    ----------
    exercise
        ``exNN``.
    hidden
        Also import the exercise's hidden part (drawers, judges, rubrics) when
        the instructor's part is installed; the student's side (probes,
        self-checks) passes False, so it never loads it.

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
    found = _EXERCISES[ex]
    if hidden and found.split and not found.hidden_loaded and instructor_installed():
        importlib.import_module(f"{HIDDEN_PACKAGE}.{ex}")
    return found


def hidden_exercise(exercise: str) -> Exercise:
    """The exercise with its hidden part, for grading; refuses clearly when it is not installed.

    Raises
    ------
    GradingError
        When the exercise is split and the instructor's part is missing.
    UnknownNameError
        When labkit has no checks for ``exercise``.
    """
    found = get_exercise(exercise)
    if not found.hidden_loaded:
        raise GradingError(
            f"grading {found.id} needs its hidden checks (drawers, judges), which are not in "
            f"the student's package; {INSTALL_INSTRUCTOR}"
        )
    return found


def public_file(exercise: str) -> Path:
    """``labkit/grading/checks/exNN.json``: the exercise's public inputs and expected results."""
    return Path(__file__).resolve().parent / "checks" / PUBLIC_FILE.format(ex=exercise)


_STORED: dict[Path, tuple[int, dict]] = {}


def stored(probe: str) -> dict[str, Any]:
    """``{"inputs": ..., "expected": ...}`` of probe ``exNN.name``, as ``generate`` stored them.

    Raises
    ------
    GradingError
        When the exercise's public file is missing or does not hold the probe.
    """
    ex = probe.split(".", 1)[0]
    path = public_file(ex)
    try:
        stamp = path.stat().st_mtime_ns
    except FileNotFoundError:
        raise GradingError(
            f"{path.name} is missing: the self-check of {ex} needs its public inputs and "
            "expected results; run `python -m labkit.grading generate`"
        ) from None
    if _STORED.get(path, (None,))[0] != stamp:
        _STORED[path] = (stamp, json.loads(path.read_text(encoding="utf-8")))
    probes = _STORED[path][1].get("probes", {})
    if probe not in probes:
        raise GradingError(
            f"{path.name} holds no public results of {probe}; run `python -m labkit.grading "
            "generate`"
        )
    return probes[probe]


def exercises() -> list[str]:
    """Exercise ids with a checks module, sorted."""
    return [e for e in exercise_modules() if get_exercise(e).checks]


def checks_for(exercise: str) -> list[Check]:
    """The checks of one exercise, in registration order."""
    return list(get_exercise(exercise).checks.values())


def get_check(name: str, hidden: bool = True) -> Check:
    """The check ``exNN.what`` (``hidden``: as in :func:`get_exercise`).

    Raises
    ------
    UnknownNameError
        For a malformed, unknown or misspelt name.
    """
    if not isinstance(name, str) or "." not in name:
        raise UnknownNameError(f"check names look like 'ex05.linearize', got {name!r}")
    ex = get_exercise(name.split(".", 1)[0], hidden)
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
