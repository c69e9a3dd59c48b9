"""Grading as pytest: ``python -m pytest --labkit-grade SUBMISSIONS/``.

Each submitted notebook is a collector and each hidden check of its exercise
a test item, ``ex05_alice.ipynb::ex05.linearize``: it passes with full
points, and fails with the check's message otherwise. The points, maximum,
status and message are the item's ``user_properties``, so ``--junitxml``
gives a per-check report any CI dashboard reads, ``-k linearize`` re-grades
one check, and ``-n auto --dist loadgroup`` (pytest-xdist) grades in
parallel, one submission per worker. At the end the same gradebook CSV,
feedback pages and answers page as ``labkit grade`` are written.

Underneath it is the same grader (:func:`labkit.grading.grader.grade_submission`):
the probes run in the student's kernel in the sandbox, the judges here, with
the per-submission seed of ``labkit grade --seed`` (so both give the same
scores). A submission is graded once, when its first check runs.

While grading, nothing in the submissions folder is imported: ``conftest.py``
files are not loaded, only ``*.ipynb`` files are collected, and folders are
plain folders (no ``__init__.py`` import).

nbmake keeps its own job (checking that the course's notebooks run); run on
a folder of hand-ins, it passes every one, blank or solved, so this plugin
then prints a one-line pointer to ``--labkit-grade``.
"""

from __future__ import annotations

import json
import secrets
from pathlib import Path
from typing import Any

import pytest

_KEY = pytest.StashKey[dict]()


def pytest_addoption(parser: pytest.Parser) -> None:
    group = parser.getgroup("labkit-grade", "grading labkit exercise notebooks")
    group.addoption(
        "--labkit-grade",
        action="store_true",
        help="grade the exercise notebooks under the given folders (each check a test)",
    )
    group.addoption("--labkit-seed", type=int, default=None, help="batch seed (default: random)")
    group.addoption(
        "--labkit-csv",
        default="grades.csv",
        help="gradebook to write at the end, with feedback pages next to it (default grades.csv)",
    )
    group.addoption("--labkit-exercise", default=None, help="exercise id of every submission")
    group.addoption("--labkit-exercises", default=None, help="the handed-out exercises folder")
    group.addoption(
        "--labkit-time-limit", type=float, default=None, help="hard seconds per submission"
    )
    group.addoption(
        "--labkit-no-sandbox",
        action="store_true",
        help="run kernels unsandboxed (trusted work only; reports say so)",
    )


@pytest.hookimpl(tryfirst=True)
def pytest_load_initial_conftests(
    early_config: pytest.Config, parser: pytest.Parser, args: list[str]
) -> None:
    """Grading never imports a ``conftest.py`` from (or above) the submissions."""
    if "--labkit-grade" in args:
        early_config.known_args_namespace.noconftest = True


def pytest_configure(config: pytest.Config) -> None:
    if not config.getoption("labkit_grade"):
        return
    from labkit.grading.grader import DEFAULT_TIME_LIMIT, Options

    seed = config.getoption("labkit_seed")
    seed = secrets.randbits(32) if seed is None else seed
    roots = [Path(a.split("::")[0]) for a in config.args]
    inifile = config.inipath
    if inifile is not None and any(
        inifile.resolve().is_relative_to(r.resolve()) for r in roots if r.is_dir()
    ):
        raise pytest.UsageError(
            f"{inifile} lies inside the submissions: a hand-in must not configure its own "
            f"grading; move it out, or pass -c with the instructor's configuration"
        )
    config.option.nbmake = False  # the notebooks are hand-ins here, not tests to execute
    _REPORTS.clear()
    config.stash[_KEY] = {
        "options": Options(
            seed=seed,
            sandbox=not config.getoption("labkit_no_sandbox"),
            time_limit=config.getoption("labkit_time_limit") or DEFAULT_TIME_LIMIT,
        ),
        "roots": roots,
        "reports": [],
        "handouts": {},
        "checked": False,
    }


def pytest_report_header(config: pytest.Config) -> list[str] | None:
    state = config.stash.get(_KEY, None)
    if state is None:
        return None
    o = state["options"]
    box = "sandboxed" if o.sandbox else "NOT SANDBOXED"
    return [f"labkit grading: seed {o.seed}, {box}, re-grade the same way with --labkit-seed"]


def pytest_collect_directory(path: Path, parent: pytest.Collector) -> pytest.Collector | None:
    """A plain folder: no ``__init__.py`` of a hand-in is imported as a package."""
    if _KEY in parent.config.stash:
        return pytest.Dir.from_parent(parent, path=path)
    return None


def pytest_ignore_collect(collection_path: Path, config: pytest.Config) -> bool | None:
    if _KEY not in config.stash or collection_path.is_dir():
        return None
    return collection_path.suffix != ".ipynb" or ".ipynb_checkpoints" in collection_path.parts


def pytest_collect_file(file_path: Path, parent: pytest.Collector) -> pytest.Collector | None:
    if _KEY in parent.config.stash and file_path.suffix == ".ipynb":
        return Submission.from_parent(parent, path=file_path)
    return None


class CheckFailure(Exception):
    """A check that did not give full points (its message is the whole report)."""


class Submission(pytest.File):
    """One submitted notebook: its checks are the items; it is graded once."""

    def _state(self) -> dict:
        return self.config.stash[_KEY]

    def _name(self) -> str:
        for root in self._state()["roots"]:
            if root.is_dir() and self.path.is_relative_to(root.absolute()):
                return self.path.relative_to(root.absolute()).as_posix()
        return self.path.name

    def collect(self):
        from labkit.grading import grader
        from labkit.grading.registry import get_exercise

        data, refused = grader._read(self.path)
        self.data, self.refused = data, refused
        self.exercise, self.exercise_note = grader._exercise_of(
            self.path, data, self.config.getoption("labkit_exercise")
        )
        self.batch_name = self._name()
        self._grade = None
        if self.exercise is None:
            yield CheckItem.from_parent(self, name="exercise", check=None)
            return
        for name in get_exercise(self.exercise).checks:
            item = CheckItem.from_parent(self, name=name, check=name)
            item.add_marker(pytest.mark.xdist_group(self.batch_name))
            yield item

    def grade(self):
        """The grader's verdict on this submission (graded on first use)."""
        if self._grade is None:
            from labkit.grading import grader, sandbox
            from labkit.grading.handout import find_handout

            state = self._state()
            options = state["options"]
            hide = grader.hidden_folders(state["roots"], [self.path])
            options = grader.Options(**{**options.__dict__, "hide": tuple(sorted(hide))})
            if options.sandbox and not state["checked"]:
                sandbox.self_test([Path(h) for h in options.hide], options.limits)
                state["checked"] = True
            handouts = state["handouts"]
            if self.exercise not in handouts:
                handouts[self.exercise] = find_handout(
                    self.exercise, self.config.getoption("labkit_exercises")
                )
            self._grade = grader._grade_one(
                (
                    self.path,
                    self.data,
                    self.exercise,
                    handouts[self.exercise],
                    options,
                    self.batch_name,
                    self.refused,
                    self.exercise_note,
                )
            )
        return self._grade


class CheckItem(pytest.Item):
    """One hidden check of one submission."""

    def __init__(self, *, check: str | None, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.check = check

    def runtest(self) -> None:
        sub: Submission = self.parent  # type: ignore[assignment]
        if self.check is None:
            raise CheckFailure("cannot tell the exercise: hand in the exercise notebook")
        g = sub.grade()
        (r,) = [r for r in g.results if r.name == self.check]
        self.user_properties += [
            ("submission", g.name),
            ("exercise", g.exercise),
            ("check", r.name),
            ("points", r.points),
            ("max_points", r.max_points),
            ("status", r.status),
            ("message", r.message),
            ("submission_status", g.status),
            ("seed", g.seed),
            ("sandboxed", g.sandboxed),
            ("answers", json.dumps(g.answers)),
            ("notes", json.dumps(g.notes)),
            ("seconds", g.seconds),
        ]
        if r.points < r.max_points:
            why = r.message or r.status
            if g.status not in ("graded", "check cells edited"):
                why = f"{g.status}: {why}"
            raise CheckFailure(f"{r.points:g}/{r.max_points:g} points: {why}")

    def repr_failure(
        self, excinfo: pytest.ExceptionInfo[BaseException], style: str | None = None
    ) -> str:
        if isinstance(excinfo.value, CheckFailure):
            return str(excinfo.value)
        return super().repr_failure(excinfo, style)

    def reportinfo(self):
        return self.path, None, f"{self.parent.name}::{self.name}"


def pytest_runtest_logreport(report: pytest.TestReport) -> None:
    """Keep each check's verdict (on the controller too, under xdist)."""
    if report.when == "call" and any(k == "check" for k, _ in report.user_properties):
        _REPORTS.append(dict(report.user_properties))


_REPORTS: list[dict] = []


def pytest_sessionfinish(session: pytest.Session) -> None:
    """Write the gradebook from every check's verdict (on the controller under xdist)."""
    config = session.config
    if _KEY not in config.stash or hasattr(config, "workerinput") or not _REPORTS:
        return
    from labkit.grading.grader import NotebookGrade
    from labkit.grading.html import write_html
    from labkit.grading.judge import CheckResult
    from labkit.grading.report import write_answers, write_csv, write_feedback

    grades: dict[str, NotebookGrade] = {}
    for p in _REPORTS:
        g = grades.get(p["submission"])
        if g is None:
            g = NotebookGrade(
                Path(p["submission"]),
                p["exercise"],
                p["submission_status"],
                answers=json.loads(p["answers"]),
                notes=json.loads(p["notes"]),
                seed=p["seed"],
                seconds=p["seconds"],
                name=p["submission"],
                sandboxed=p["sandboxed"],
            )
            grades[p["submission"]] = g
        g.results.append(
            CheckResult(p["check"], p["points"], p["max_points"], p["status"], p["message"])
        )
    ordered = [grades[k] for k in sorted(grades)]
    csv_path = write_csv(ordered, config.getoption("labkit_csv"))
    write_feedback(ordered, csv_path.with_name(csv_path.stem + "-feedback"))
    write_html(ordered, csv_path.with_name(csv_path.stem + "-feedback"))
    write_answers(ordered, csv_path.with_name(csv_path.stem + "-answers.md"))
    config._labkit_gradebook = csv_path  # for the summary line


def pytest_terminal_summary(
    terminalreporter: pytest.TerminalReporter, exitstatus: int, config: pytest.Config
) -> None:
    path = getattr(config, "_labkit_gradebook", None)
    if path is not None:
        terminalreporter.write_line(f"labkit: gradebook {path}, feedback pages beside it")
    if getattr(config.option, "nbmake", False) and _hand_ins_seen(terminalreporter):
        terminalreporter.write_line(
            "labkit: these notebooks are exercise hand-ins; nbmake only checks that they run "
            "(a blank one passes). Grade them with: python -m pytest --labkit-grade DIR"
        )


def _hand_ins_seen(terminalreporter) -> bool:
    """Whether nbmake ran notebooks that are labkit handouts outside the course's own folders."""
    from labkit.grading.handout import default_exercises_dir

    try:
        course = default_exercises_dir().resolve().parent
    except Exception:  # no course folder here: every handout is a hand-in
        course = Path("/nonexistent")
    for reports in terminalreporter.stats.values():
        for rep in reports:
            path = Path(str(getattr(rep, "fspath", "") or ""))
            if path.suffix != ".ipynb" or path.resolve().is_relative_to(course):
                continue
            try:
                meta = json.loads(path.read_text(encoding="utf-8")).get("metadata", {})
            except (OSError, ValueError):
                continue
            if isinstance(meta.get("labkit"), dict) and "exercise" in meta["labkit"]:
                return True
    return False
