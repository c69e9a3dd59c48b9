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

Submissions are data: a symbolic link, a file too large, a notebook of too
many cells or an answer too long gets a status or a note, never a say in what
the grader reads, hides or runs. The exercise comes from the notebook's own
metadata (generation wrote it); a file name that disagrees is noted.
"""

from __future__ import annotations

import concurrent.futures as cf
import copy
import hashlib
import json
import multiprocessing
import os
import re
import secrets
import shutil
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import nbformat

from labkit.errors import UnknownNameError
from labkit.grading import masks, sandbox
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
    hidden_exercise,
)
from labkit.grading.sandbox import Limits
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
REFUSED = "refused"
#: Statuses whose points are meaningful (the notebook ran to its probes).
SCORED = (GRADED, EDITED)

#: What one submission may be: larger ones are refused before anything runs.
MAX_NOTEBOOK_BYTES = 20 * 2**20
MAX_CELLS = 2000
#: Characters of a written answer kept (the rest is cut, with a note).
MAX_ANSWER_CHARS = 20_000
#: Notes kept per submission, and characters per note.
MAX_NOTES, MAX_NOTE_CHARS = 40, 300
#: Nesting of a probe's JSON reply the grader reads.
MAX_REPLY_DEPTH = 64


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
    sandboxed
        Whether its kernel ran in the sandbox (reports say so when not).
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
    sandboxed: bool = True

    def note(self, text: str) -> None:
        """Add a note, within :data:`MAX_NOTES` notes of :data:`MAX_NOTE_CHARS` each."""
        if len(self.notes) < MAX_NOTES:
            self.notes.append(str(text)[:MAX_NOTE_CHARS])
        elif len(self.notes) == MAX_NOTES:
            self.notes.append("more notes were left out")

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
    from labkit.grading.probe import MAX_OUTPUT_CHARS

    for line in reversed(stream_text(cell).splitlines()):
        if line.startswith(token):
            text = line[len(token) :]
            if len(text) > MAX_OUTPUT_CHARS + 100:
                return {"error": "the probe's reply is too large"}
            if _depth(text) > MAX_REPLY_DEPTH:
                return {"error": "the probe's reply is nested too deeply"}
            try:
                data = json.loads(text)
            except (ValueError, RecursionError):
                break
            return data if isinstance(data, dict) else {"error": "the probe gave no result"}
    err = cell_error(cell)
    return {"error": f"{err[0]}: {err[1]}" if err else "the probe gave no result"}


def _depth(text: str) -> int:
    """The deepest nesting of brackets in JSON text (strings skipped), without parsing it."""
    depth = deepest = 0
    in_string = escaped = False
    for ch in text:
        if in_string:
            if escaped:
                escaped = False
            elif ch == "\\":
                escaped = True
            elif ch == '"':
                in_string = False
        elif ch == '"':
            in_string = True
        elif ch in "[{":
            depth += 1
            deepest = max(deepest, depth)
        elif ch in "]}":
            depth -= 1
    return deepest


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
        ``True`` (the default): every kernel runs in the sandbox, which must
        pass its self-test first; ``False``: no sandbox (trusted work only;
        every report says "not sandboxed").
    seed
        The batch seed the submissions' seeds derive from.
    hide
        Folders the sandboxed kernel must not see (submissions, gradebook).
    limits
        Each kernel's resource limits in the sandbox.
    """

    cell_timeout: float = DEFAULT_CELL_TIMEOUT
    time_limit: float = DEFAULT_TIME_LIMIT
    fast: bool | None = None
    sandbox: bool = True
    seed: int = 0
    hide: tuple[str, ...] = ()
    limits: Limits = field(default_factory=Limits)


def notebook_exercise(nb: nbformat.NotebookNode) -> str | None:
    """The exercise id generation wrote into a handed-out notebook's metadata, if any."""
    meta = nb.get("metadata", {}).get("labkit", {})
    ex = meta.get("exercise") if isinstance(meta, dict) else None
    return ex.lower() if isinstance(ex, str) and _EXERCISE_ID.fullmatch(ex.lower()) else None


_EXERCISE_ID = re.compile(r"ex\d{2}")
#: What only the worked solution holds (generation removes it from the exercise).
_SOLUTION_MARK = "BEGIN SOLUTION"


#: Words in a row an answer must share with its rubric to be noted as a copy of it.
RUBRIC_RUN = 12


def repeats_rubric(answer: str, rubric: str, run: int = RUBRIC_RUN) -> bool:
    """Whether ``answer`` holds ``run`` consecutive words of ``rubric`` (case and punctuation
    aside): a copy of the marking notes, not an answer of the student's own."""
    rub, ans = _words(rubric), _words(answer)
    if len(rub) < run:
        return bool(rub) and " ".join(rub) in " ".join(ans)
    grams = {tuple(rub[i : i + run]) for i in range(len(rub) - run + 1)}
    return any(tuple(ans[i : i + run]) in grams for i in range(len(ans) - run + 1))


def _words(text: str) -> list[str]:
    return re.findall(r"\w+", text.lower())


def _kernel_env(seed_env: dict[str, str], hide: tuple[str, ...]) -> dict[str, str]:
    """The kernel's extra environment: one thread per library, no path into hidden folders."""
    env = dict(seed_env)
    # The grader runs one kernel per core: a kernel's own thread pools would only fight them.
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        env[var] = "1"
    hidden = [Path(h) for h in hide]
    kept = [
        p
        for p in os.environ.get("PYTHONPATH", "").split(os.pathsep)
        if p and not any(Path(p).resolve().is_relative_to(h) for h in hidden)
    ]
    env["PYTHONPATH"] = os.pathsep.join(kept)
    return env


def grade_submission(
    path: Path,
    data: bytes | None,
    exercise: str | None,
    handout: Handout | None,
    options: Options,
    name: str | None = None,
    refused: str | None = None,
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
    refused
        Why the batch refused it before reading it (a symbolic link, too large).
    """
    start = time.perf_counter()
    seed = _seed(options.seed, name or path.name)
    grade = NotebookGrade(
        Path(path), exercise or "", NOT_A_NOTEBOOK, seed=seed, sandboxed=options.sandbox
    )
    ex = get_exercise(exercise) if exercise else None
    if ex is not None:
        grade.results = [
            CheckResult(c.name, 0.0, c.points, "fail", "not run") for c in ex.checks.values()
        ]
    if refused is not None:
        grade.status = REFUSED
        grade.note(refused)
        return grade
    if data is None:
        grade.note("not a readable .ipynb file")
        return grade
    try:
        nb = parse_notebook(data, str(path))
    except GradingError as exc:
        grade.status = CORRUPT
        grade.note(str(exc))
        return grade
    if ex is None or handout is None:
        grade.status = UNKNOWN
        grade.note("cannot tell the exercise: hand in the exercise notebook or pass --exercise")
        return grade
    token = f"@@labkit-probe-{secrets.token_hex(8)}@@"
    probes = [(p, p.inputs(_seed(seed, p.name))) for p in probes_of(ex)]
    run, probe_cells, notes, answers = grading_notebook(nb, handout, probes, token)
    for note in notes:
        grade.note(note)
    if any(_SOLUTION_MARK in c.source for c in nb.cells):
        grade.note(
            "the hand-in still holds the worked solution's markers (BEGIN SOLUTION): "
            "compare it with the solution before marking"
        )
    code = [c.source for c in nb.cells if c.get("cell_type") == "code"]
    for note in masks.noted_imports(code, ex.id):
        grade.note(note)
    for question, text in answers.items():
        if len(text) > MAX_ANSWER_CHARS:
            grade.note(f"the answer to {question} was cut to {MAX_ANSWER_CHARS} characters")
            text = text[:MAX_ANSWER_CHARS]
        grade.answers[question] = text
        written = ex.questions.get(question)
        if written is not None and repeats_rubric(text, written.rubric):
            grade.note(
                f"the answer to {question} repeats its rubric word for word: it is the "
                f"instructor's text, not the student's (mark it knowing that)"
            )
    work = Path(tempfile.mkdtemp(prefix="labkit-grade-"))
    # the masked copies live outside the kernel's writable work folder
    masked = Path(tempfile.mkdtemp(prefix="labkit-masks-"))
    try:
        (work / "submission.ipynb").write_bytes(data)
        wrapper: list[str] = []
        uid = None
        if options.sandbox:
            uid = sandbox.kernel_uid()
            sandbox.prepare(work, uid)
            exe = sandbox.available()
            if exe is None:
                raise sandbox.SandboxError("the sandbox stopped working during the batch")
            hide = [Path(h) for h in options.hide]
            masked.chmod(0o755)
            binds = masks.write_masks(ex.id, masked)
            wrapper = sandbox.command(exe, work, hide, options.limits, uid, binds)
        extra = {GRADING_ENV: "1", "HOME": str(work), "IPYTHONDIR": str(work / ".ipython")}
        done = execute(
            run,
            work,
            options.cell_timeout,
            options.fast,
            limit=options.time_limit,
            env=_kernel_env(extra, options.hide),
            wrapper=wrapper,
            keep=token,
            owner=uid,
        )
    finally:
        shutil.rmtree(work, ignore_errors=True)
        shutil.rmtree(masked, ignore_errors=True)
    n_student = len(run.cells) - len(probe_cells)
    for cell in done.nb.cells[:n_student]:
        err = cell_error(cell) if cell.cell_type == "code" else None
        if err and err[0] == "_LabkitMaskedError":
            grade.note(
                f"cell {cell.get('id')} used labkit code this exercise masks in grading "
                f"({err[1]}); it runs outside grading"
            )
        elif err:
            grade.note(f"cell {cell.get('id')} raised {err[0]}: {err[1]}")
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
        grade.note(done.fatal)
    grade.seconds = time.perf_counter() - start
    return grade


def _submission_files(folder: Path) -> list[Path]:
    """Every ``*.ipynb`` entry below ``folder``, links included, never followed."""
    found = []
    for top, dirs, files in os.walk(folder, followlinks=False):
        dirs[:] = sorted(d for d in dirs if d != ".ipynb_checkpoints")
        here = Path(top)
        found += [here / f for f in sorted(files) if f.endswith(".ipynb")]
        # a linked folder is an entry too: it is refused, not searched
        found += [here / d for d in dirs if (here / d).is_symlink() and d.endswith(".ipynb")]
    return found


def find_notebooks(paths: list[str | Path]) -> list[Path]:
    """Submissions under ``paths``: files as given, folders searched for ``*.ipynb``.

    Symbolic links are listed (and refused when read), never followed.

    Raises
    ------
    GradingError
        For a path that does not exist or a folder without notebooks.
    """
    found: list[Path] = []
    for p in map(Path, paths):
        if p.is_dir() and not p.is_symlink():
            inside = _submission_files(p)
            if not inside:
                raise GradingError(f"{p}: no notebooks (.ipynb) to grade in this folder")
            found += inside
        elif p.exists() or p.is_symlink():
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
                name = path.absolute().relative_to(Path.cwd().absolute()).as_posix()
            except ValueError:
                name = path.absolute().as_posix()
        base, n = name, 2
        while name in names:
            name, n = f"{base}#{n}", n + 1
        names.append(name)
    return names


def _read(path: Path) -> tuple[bytes | None, str | None]:
    """A submission's bytes, or why it is refused; links are never read."""
    if any(p.is_symlink() for p in (path, *path.parents)):
        return None, "a symbolic link, not a file: hand in the notebook itself"
    if path.suffix != ".ipynb" or not path.is_file():
        return None, None
    try:
        size = path.stat().st_size
        if size > MAX_NOTEBOOK_BYTES:
            return None, (
                f"{size / 2**20:.0f} MiB, over the {MAX_NOTEBOOK_BYTES // 2**20} MiB a "
                f"submission may be: clear its outputs and hand it in again"
            )
        data = path.read_bytes()
    except OSError:
        return None, None
    try:
        cells = json.loads(data).get("cells", [])
    except (ValueError, RecursionError, AttributeError, UnicodeDecodeError):
        return data, None  # parsing says what is wrong with it
    if isinstance(cells, list) and len(cells) > MAX_CELLS:
        return None, f"{len(cells)} cells, over the {MAX_CELLS} a submission may have"
    return data, None


def _exercise_of(path: Path, data: bytes | None, given: str | None) -> tuple[str | None, str]:
    """The submission's exercise (the option, else its metadata, else its file name), and a note."""
    if given:
        return given.lower(), ""
    from_meta = None
    if data is not None:
        try:
            from_meta = notebook_exercise(nbformat.reads(data.decode("utf-8"), as_version=4))
        except Exception:
            from_meta = None  # a corrupt notebook: parsing it later says so
    try:
        from_name = exercise_id_from_path(path)
    except GradingError:
        from_name = None
    if from_meta and from_name and from_meta != from_name:
        return from_meta, (
            f"the file name says {from_name}, the notebook is the {from_meta} handout: "
            f"graded as {from_meta}"
        )
    return from_meta or from_name, ""


def _grade_one(job: tuple) -> NotebookGrade:
    """One worker's task (module level so that worker processes can run it)."""
    path, data, exercise, handout, options, name, refused, note = job
    start = time.perf_counter()
    try:
        g = grade_submission(path, data, exercise, handout, options, name, refused)
    except Exception as exc:  # a grader bug must not stop the batch either
        g = NotebookGrade(path, exercise or "", DIED, notes=[f"grader error: {exc!r}"[:300]])
    if note:
        g.note(note)
    g.seconds = time.perf_counter() - start
    g.name = name
    return g


def _died(job: tuple, why: str) -> NotebookGrade:
    path, _, ex, *_ = job
    g = NotebookGrade(path, ex or "", DIED, name=job[5], sandboxed=job[4].sandbox)
    g.note(why)
    return g


def _pool_grade(jobs: dict[int, tuple], workers: int, done) -> dict[int, tuple]:
    """Grade ``jobs`` in one fresh pool; return the jobs a dead worker left ungraded."""
    ctx = multiprocessing.get_context("spawn")
    left: dict[int, tuple] = {}
    with cf.ProcessPoolExecutor(workers, mp_context=ctx) as pool:
        futures = {pool.submit(_grade_one, job): i for i, job in jobs.items()}
        for fut in cf.as_completed(futures):
            i = futures[fut]
            try:
                done(i, fut.result())
            except cf.process.BrokenProcessPool:
                left[i] = jobs[i]
            except Exception as exc:
                done(i, _died(jobs[i], repr(exc)))
    return left


def grade(
    paths: str | Path | list[str | Path],
    *,
    exercise: str | None = None,
    exercises_dir: str | Path | None = None,
    options: Options | None = None,
    workers: int | None = None,
    progress: bool | None = None,
    shard: tuple[int, int] | None = None,
) -> list[NotebookGrade]:
    """Grade every submission under ``paths``; one bad submission is a status, never an error.

    Parameters
    ----------
    paths
        Notebooks and/or folders of submissions.
    exercise
        The exercise id of all of them; by default each notebook's own
        (generation wrote it into the metadata), else its file name's ``exNN``.
    exercises_dir
        Where the handed-out exercises are (default: the checkout's ``exercises/``).
    options
        Limits, sandbox and seed (default :class:`Options` with a random seed).
    workers
        Submissions graded at once (default: one per core; 1: in this process).
    progress
        Show a tqdm bar with the submissions done, running and left, and a
        line per submission as it finishes (default: on a terminal).
    shard
        ``(k, n)``: grade only the k-th of n deterministic parts of the batch
        (:func:`in_shard`), for a class spread over several machines; each
        submission keeps the seed it has in the whole batch.

    Returns
    -------
    list of NotebookGrade
        In the order of the paths (folders sorted).

    Raises
    ------
    GradingError
        When ``paths`` name nothing at all, or no exercise can be found, or
        a folder to hide holds the grader's own Python or labkit.
    SandboxError
        When the sandbox is required (the default) and its self-test fails.
    """
    from tqdm.auto import tqdm

    if isinstance(paths, str | Path):
        paths = [paths]
    roots = [Path(p) for p in paths]
    notebooks = find_notebooks(list(paths))
    options = options or Options(seed=secrets.randbits(32))
    hide = hidden_folders(roots, notebooks) | set(options.hide)
    _refuse_hiding_the_grader(hide)
    options = Options(**{**options.__dict__, "hide": tuple(sorted(hide))})
    if options.sandbox:
        sandbox.self_test([Path(h) for h in options.hide], options.limits)
    handouts: dict[str, Handout] = {}
    jobs = []
    for path, name in zip(notebooks, _batch_names(notebooks, roots), strict=True):
        if shard is not None and not in_shard(name, *shard):
            continue
        # everything is read before any kernel runs
        data, refused = _read(path)
        ex, note = _exercise_of(path, data, exercise)
        try:
            if ex:
                hidden_exercise(ex)  # a missing instructor's part stops the batch, clearly
        except UnknownNameError:
            ex = None
        if ex and ex not in handouts:
            handouts[ex] = find_handout(ex, exercises_dir)
        jobs.append((path, data, ex, handouts.get(ex), options, name, refused, note))
    workers = max(1, min(workers or os.cpu_count() or 1, len(jobs)))
    show = sys.stderr.isatty() if progress is None else progress
    bar = tqdm(total=len(jobs), desc="grading", unit="notebook", disable=not show)
    grades: list[NotebookGrade | None] = [None] * len(jobs)

    def done(i: int, g: NotebookGrade) -> None:
        grades[i] = g
        bar.update()
        left = bar.total - bar.n
        bar.set_postfix(running=min(workers, left), left=max(0, left - workers), refresh=False)
        if show:
            bar.write(status_line(g), file=sys.stderr)

    try:
        if workers == 1 or len(jobs) == 1:
            for i, job in enumerate(jobs):
                done(i, _grade_one(job))
        else:
            left = _pool_grade(dict(enumerate(jobs)), workers, done)
            if left:  # a worker died: re-grade the rest in a fresh pool, then one by one
                left = _pool_grade(left, workers, done)
            for i, job in left.items():
                again = _pool_grade({i: job}, 1, done)
                for j in again:
                    done(j, _died(jobs[j], "its grading process was killed (twice, alone)"))
    finally:
        bar.close()
    return [g for g in grades if g is not None]


def in_shard(name: str, k: int, n: int) -> bool:
    """Whether the submission ``name`` belongs to shard ``k`` of ``n`` (1-based).

    Decided by a hash of the name alone, so every machine that grades the
    same batch agrees, whatever order it lists the files in.

    Raises
    ------
    GradingError
        Unless ``1 <= k <= n``.
    """
    if not (isinstance(k, int) and isinstance(n, int) and 1 <= k <= n):
        raise GradingError(f"a shard is K/N with 1 <= K <= N, got {k}/{n}")
    return int(hashlib.sha256(name.encode()).hexdigest(), 16) % n == k - 1


def status_line(g: NotebookGrade) -> str:
    """One line for a finished submission: name, status, points, time."""
    score = f"{g.points:g}/{g.max_points:g}" if g.results else "-"
    return f"{g.name or g.path.name}: {g.status}, {score} points, {g.seconds:.0f} s"


def hidden_folders(roots: list[Path], notebooks: list[Path]) -> set[str]:
    """The folders no kernel may see: those given, and those holding the files given.

    Computed from the paths as given, never from where a link points (a link
    to the standard library must not hide the standard library).
    """
    hide = {str(r.absolute().resolve()) for r in roots if r.is_dir() and not r.is_symlink()}
    hide |= {str(p.absolute().parent.resolve()) for p in notebooks}
    return hide


def _refuse_hiding_the_grader(hide: set[str]) -> None:
    """A folder to hide may not hold the interpreter or labkit: every kernel would die."""
    import labkit

    needed = [Path(sys.prefix).resolve(), Path(labkit.__file__).resolve().parent]
    for folder in map(Path, hide):
        for path in needed:
            if path.is_relative_to(folder):
                raise GradingError(
                    f"the submissions folder {folder} holds the grader's own {path}: "
                    f"put the submissions in a folder of their own and grade that"
                )
