"""The grader: run each submission in its own kernel, probe it, judge it here.

For one submission the grader

1. parses it (a file that is not a notebook gets a status, not an exception);
2. finds the check cells and answer cells by the cell ids generation wrote
   into the handed-out exercise (never by their text), drops the check cells
   (reporting any that were edited or removed) and keeps every other cell;
3. appends one cell per probe of the exercise, with inputs drawn now from a
   seed of this submission;
4. copies the notebook into a fresh temporary folder and executes it there in
   a fresh kernel (per-cell timeout, a hard wall-clock limit on the kernel's
   process group, a sandbox when :mod:`labkit.grading.sandbox` finds one);
5. reads each probe's JSON output and judges it in this process against
   references computed here; points and maxima come from the registry only.

:func:`grade` does this for a whole class in parallel (one worker per core by
default); any failure of one submission becomes its status.
"""

from __future__ import annotations

import concurrent.futures as cf
import copy
import hashlib
import json
import multiprocessing
import os
import secrets
import shutil
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import nbformat

from labkit.errors import UnknownNameError
from labkit.grading import sandbox
from labkit.grading.generate import parse_notebook
from labkit.grading.handout import Handout, find_handout
from labkit.grading.judge import CheckResult, judge
from labkit.grading.kernel import cell_error, execute, stream_text
from labkit.grading.registry import (
    Exercise,
    GradingError,
    Probe,
    exercise_id_from_path,
    get_exercise,
)
from labkit.grading.selfcheck import GRADING_ENV

#: Default per-cell timeout of a graded notebook, seconds.
DEFAULT_CELL_TIMEOUT = 120.0
#: Default hard wall-clock limit per submission, seconds.
DEFAULT_TIME_LIMIT = 600.0

GRADED = "graded"
EDITED = "check cells edited"
TIMED_OUT = "timed out"
DIED = "kernel died"
NOT_A_NOTEBOOK = "not a notebook"
CORRUPT = "corrupt"
UNKNOWN = "unknown exercise"
#: Statuses whose points are meaningful (the notebook ran to its probes).
SCORED = (GRADED, EDITED)


@dataclass
class NotebookGrade:
    """The grade of one submission.

    Attributes
    ----------
    path
        The submitted file.
    exercise
        Its exercise id (``""`` when it could not be told).
    status
        One of ``graded``, ``check cells edited``, ``timed out``,
        ``kernel died``, ``not a notebook``, ``corrupt``, ``unknown exercise``.
    results
        One :class:`CheckResult` per registered check (all 0 when it did not run).
    answers
        Written answers by question name (``exNN.qN``), for manual marking.
    notes
        What else the instructor should know: edited or removed check cells,
        cells that raised, why the run stopped.
    seed
        The seed its hidden inputs were drawn from (to re-grade it the same way).
    seconds
        Wall time of grading it.
    name
        Its name within the batch (its path below the folder graded).
    """

    path: Path
    exercise: str
    status: str
    results: list[CheckResult] = field(default_factory=list)
    answers: dict[str, str] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    seed: int = 0
    seconds: float = 0.0
    name: str = ""

    @property
    def points(self) -> float:
        """Points earned (from the grader's registry)."""
        return round(sum(r.points for r in self.results), 6)

    @property
    def max_points(self) -> float:
        """Points available (from the grader's registry)."""
        return round(sum(r.max_points for r in self.results), 6)


def _seed(*parts: object) -> int:
    digest = hashlib.sha256(":".join(map(str, parts)).encode()).hexdigest()
    return int(digest[:15], 16)


_PROBE_CELL = """\
import labkit.grading.probe as _labkit_probe
_labkit_probe.report({ex!r}, {probe!r}, {inputs!r}, {token!r}, globals())"""


def probes_of(exercise: Exercise) -> list[Probe]:
    """The probes the exercise's checks use, in order, each once."""
    found: dict[str, Probe] = {}
    for chk in exercise.checks.values():
        found.setdefault(chk.probe.name, chk.probe)
    return list(found.values())


def grading_notebook(
    nb: nbformat.NotebookNode, handout: Handout, probes: list[tuple[Probe, dict]], token: str
) -> tuple[nbformat.NotebookNode, dict[str, int], list[str], dict[str, str]]:
    """The notebook the grader runs: the submission minus its check cells, plus probe cells.

    Returns
    -------
    run, probe_cells, notes, answers
        The notebook to execute, the index of each probe's cell in it, notes
        on edited or removed check/answer cells, and the written answers.
    """
    run = copy.deepcopy(nb)
    kept, notes, answers = [], [], {}
    seen = set()
    for i, cell in enumerate(run.cells):
        cid = cell.get("id")
        if cid in handout.checks:
            seen.add(cid)
            if cell.source != handout.checks[cid]:
                notes.append(f"check cell {cid} (cell {i}) was edited; the grader ignores it")
            continue
        if cid in handout.answers:
            answers[handout.answers[cid]] = cell.source.strip()
        if cell.cell_type == "code":
            cell.outputs = []
            cell.execution_count = None
        kept.append(cell)
    for cid in handout.checks:
        if cid not in seen:
            notes.append(f"check cell {cid} was removed; the grader runs its own checks anyway")
    for cid, name in handout.answers.items():
        if name not in answers:
            answers[name] = ""
            notes.append(f"the answer cell of {name} ({cid}) is missing")
    run.cells = kept
    probe_cells = {}
    for probe, inputs in probes:
        src = _PROBE_CELL.format(
            ex=handout.exercise, probe=probe.name, inputs=json.dumps(inputs), token=token
        )
        cell = nbformat.v4.new_code_cell(src)
        cell["id"] = f"labkit-probe-{len(probe_cells)}"
        probe_cells[probe.name] = len(run.cells)
        run.cells.append(cell)
    return run, probe_cells, notes, answers


def _probe_result(cell: nbformat.NotebookNode, token: str) -> dict:
    """The probe's JSON result from its cell's output (untrusted data), or an error."""
    for line in reversed(stream_text(cell).splitlines()):
        if line.startswith(token):
            try:
                data = json.loads(line[len(token) :])
            except ValueError:
                break
            return data if isinstance(data, dict) else {"error": "the probe gave no result"}
    err = cell_error(cell)
    return {"error": f"{err[0]}: {err[1]}" if err else "the probe gave no result"}


@dataclass(frozen=True)
class Options:
    """How to grade: limits, sandbox, seed.

    Attributes
    ----------
    cell_timeout
        Per-cell seconds (interrupts the cell).
    time_limit
        Hard wall-clock seconds per submission (kills the kernel's process group).
    fast
        ``LABKIT_FAST`` for the kernels (``None``: inherited).
    sandbox
        ``True``: require one; ``False``: never; ``None``: use it when available.
    seed
        The batch seed the submissions' seeds derive from.
    hide
        Folders the sandboxed kernel must not see (submissions, gradebook).
    """

    cell_timeout: float = DEFAULT_CELL_TIMEOUT
    time_limit: float = DEFAULT_TIME_LIMIT
    fast: bool | None = None
    sandbox: bool | None = None
    seed: int = 0
    hide: tuple[str, ...] = ()


def grade_submission(
    path: Path,
    data: bytes | None,
    exercise: str | None,
    handout: Handout | None,
    options: Options,
    name: str | None = None,
) -> NotebookGrade:
    """Grade one submission (its bytes read beforehand); never raises for a bad submission.

    Parameters
    ----------
    path
        Where it was submitted (for reports only; the kernel never sees it).
    data
        Its bytes; ``None`` when it was not a readable ``.ipynb`` file.
    exercise
        Its exercise id.
    handout
        The grader's copy of the exercise's marked cells.
    options
        Limits, sandbox and the batch seed.
    name
        Its name within the batch (the per-submission seed derives from it).
    """
    start = time.perf_counter()
    seed = _seed(options.seed, name or path.name)
    grade = NotebookGrade(Path(path), exercise or "", NOT_A_NOTEBOOK, seed=seed)
    ex = get_exercise(exercise) if exercise else None
    if ex is not None:
        grade.results = [
            CheckResult(c.name, 0.0, c.points, "fail", "not run") for c in ex.checks.values()
        ]
    if data is None:
        grade.notes.append("not a readable .ipynb file")
        return grade
    try:
        nb = parse_notebook(data, str(path))
    except GradingError as exc:
        grade.status, grade.notes = CORRUPT, [str(exc)]
        return grade
    if ex is None or handout is None:
        grade.status = UNKNOWN
        grade.notes.append("cannot tell the exercise: name the file exNN_... or pass --exercise")
        return grade
    token = f"@@labkit-probe-{secrets.token_hex(8)}@@"
    probes = [(p, p.inputs(_seed(seed, p.name))) for p in probes_of(ex)]
    run, probe_cells, notes, grade.answers = grading_notebook(nb, handout, probes, token)
    grade.notes += notes
    work = Path(tempfile.mkdtemp(prefix="labkit-grade-"))
    try:
        (work / "submission.ipynb").write_bytes(data)
        wrapper = sandbox.wrapper(work, options.sandbox, [Path(h) for h in options.hide])
        done = execute(
            run,
            work,
            options.cell_timeout,
            options.fast,
            limit=options.time_limit,
            env={GRADING_ENV: "1", "HOME": str(work), "IPYTHONDIR": str(work / ".ipython")},
            wrapper=wrapper,
        )
    finally:
        shutil.rmtree(work, ignore_errors=True)
    n_student = len(run.cells) - len(probe_cells)
    for cell in done.nb.cells[:n_student]:
        err = cell_error(cell) if cell.cell_type == "code" else None
        if err:
            grade.notes.append(f"cell {cell.get('id')} raised {err[0]}: {err[1]}"[:300])
    results = {}
    for probe, inputs in probes:
        probed = _probe_result(done.nb.cells[probe_cells[probe.name]], token)
        if done.fatal and probed.get("error") == "the probe gave no result":
            probed = {"error": done.fatal}
        results[probe.name] = (inputs, probed)
    grade.results = [judge(c, *results[c.probe.name]) for c in ex.checks.values()]
    if done.timed_out:
        grade.status = TIMED_OUT
    elif done.fatal:
        grade.status = DIED
    else:
        grade.status = EDITED if any("check cell" in n for n in notes) else GRADED
    if done.fatal:
        grade.notes.append(done.fatal)
    grade.seconds = time.perf_counter() - start
    return grade


def find_notebooks(paths: list[str | Path]) -> list[Path]:
    """Submissions under ``paths``: files as given, folders searched for ``*.ipynb``.

    Raises
    ------
    GradingError
        For a path that does not exist or a folder without notebooks.
    """
    found: list[Path] = []
    for p in map(Path, paths):
        if p.is_dir():
            inside = sorted(
                q for q in p.rglob("*.ipynb") if ".ipynb_checkpoints" not in q.parts and q.is_file()
            )
            if not inside:
                raise GradingError(f"{p}: no notebooks (.ipynb) to grade in this folder")
            found += inside
        elif p.exists():
            found.append(p)
        else:
            raise GradingError(f"{p}: no such file or folder")
    return found


def _batch_names(paths: list[Path], roots: list[Path]) -> list[str]:
    """Each submission's unique name in the batch: its path below the folder given."""
    names: list[str] = []
    for path in paths:
        name = next(
            (
                path.relative_to(r).as_posix()
                for r in roots
                if r.is_dir() and path.is_relative_to(r)
            ),
            None,
        )
        if name is None:
            try:
                name = path.resolve().relative_to(Path.cwd().resolve()).as_posix()
            except ValueError:
                name = path.resolve().as_posix()
        base, n = name, 2
        while name in names:
            name, n = f"{base}#{n}", n + 1
        names.append(name)
    return names


def _read(path: Path) -> bytes | None:
    if path.suffix != ".ipynb" or not path.is_file():
        return None
    try:
        return path.read_bytes()
    except OSError:
        return None


def _grade_one(job: tuple) -> NotebookGrade:
    """One worker's task (module level so that worker processes can run it)."""
    path, data, exercise, handout, options, name = job
    start = time.perf_counter()
    try:
        g = grade_submission(path, data, exercise, handout, options, name)
    except Exception as exc:  # a grader bug must not stop the batch either
        g = NotebookGrade(path, exercise or "", DIED, notes=[f"grader error: {exc!r}"[:300]])
    g.seconds = time.perf_counter() - start
    g.name = name
    return g


def grade(
    paths: str | Path | list[str | Path],
    *,
    exercise: str | None = None,
    exercises_dir: str | Path | None = None,
    options: Options | None = None,
    workers: int | None = None,
    progress: bool | None = None,
) -> list[NotebookGrade]:
    """Grade every submission under ``paths``; one bad submission is a status, never an error.

    Parameters
    ----------
    paths
        Notebooks and/or folders of submissions.
    exercise
        The exercise id of all of them; by default each file name's ``exNN``.
    exercises_dir
        Where the handed-out exercises are (default: the checkout's ``exercises/``).
    options
        Limits, sandbox and seed (default :class:`Options` with a random seed).
    workers
        Submissions graded at once (default: one per core; 1: in this process).
    progress
        Show a tqdm bar (default: on a terminal).

    Returns
    -------
    list of NotebookGrade
        In the order of the paths (folders sorted).

    Raises
    ------
    GradingError
        When ``paths`` name nothing at all, or no exercise can be found.
    """
    from tqdm.auto import tqdm

    if isinstance(paths, str | Path):
        paths = [paths]
    roots = [Path(p) for p in paths]
    notebooks = find_notebooks(list(paths))
    options = options or Options(seed=secrets.randbits(32))
    hide = {str(r.resolve()) for r in roots if r.is_dir()}
    hide |= {str(p.resolve().parent) for p in notebooks}
    options = Options(**{**options.__dict__, "hide": tuple(sorted(set(options.hide) | hide))})
    handouts: dict[str, Handout] = {}
    jobs = []
    for path, name in zip(notebooks, _batch_names(notebooks, roots), strict=True):
        # everything is read before any kernel runs
        try:
            ex = (exercise or exercise_id_from_path(path)).lower()
            get_exercise(ex)
        except (GradingError, UnknownNameError):
            ex = None
        if ex and ex not in handouts:
            handouts[ex] = find_handout(ex, exercises_dir)
        jobs.append((path, _read(path), ex, handouts.get(ex), options, name))
    workers = max(1, min(workers or os.cpu_count() or 1, len(jobs)))
    show = sys.stderr.isatty() if progress is None else progress
    bar = tqdm(total=len(jobs), desc="grading", unit="notebook", disable=not show)
    grades: list[NotebookGrade | None] = [None] * len(jobs)
    try:
        if workers == 1 or len(jobs) == 1:
            for i, job in enumerate(jobs):
                grades[i] = _grade_one(job)
                bar.update()
        else:
            ctx = multiprocessing.get_context("spawn")
            with cf.ProcessPoolExecutor(workers, mp_context=ctx) as pool:
                futures = {pool.submit(_grade_one, job): i for i, job in enumerate(jobs)}
                for fut in cf.as_completed(futures):
                    i = futures[fut]
                    try:
                        grades[i] = fut.result()
                    except Exception as exc:  # a worker process died
                        path, _, ex, *_ = jobs[i]
                        grades[i] = NotebookGrade(path, ex or "", DIED, notes=[repr(exc)[:300]])
                    bar.update()
    finally:
        bar.close()
    return [g for g in grades if g is not None]
