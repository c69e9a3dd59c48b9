"""What the grader writes: the table it prints, the CSV gradebook, feedback pages, answers.

* :func:`format_table`: one line per submission (status, points, time).
* :func:`write_csv`: one row per submission; a status column; one column per
  check (points); per written question the answer and an empty column for
  the instructor's manual mark; the seed (to re-grade the same way) and notes.
* :func:`write_feedback`: one Markdown page per submission, in a folder next
  to the CSV: which checks passed, points, the message of each failed check,
  timing, the written answers, and notes.
* :func:`write_answers`: for the instructor, every question with its rubric
  and each student's answer, for manual marking.

Everything a submission wrote (its name, answers, messages quoting it) is
data: CSV cells that a spreadsheet would run as a formula are neutralised,
and Markdown quotes it in code blocks, so no answer can forge a heading, a
rubric or a classmate's section. Grades of kernels that ran without the
sandbox say so in the table, the CSV and the page.
"""

from __future__ import annotations

import csv
import hashlib
import re
import unicodedata
from pathlib import Path

from labkit.grading.grader import SCORED, NotebookGrade
from labkit.grading.registry import get_exercise


def _pts(x: float) -> str:
    return f"{x:g}"


def _label(g: NotebookGrade) -> str:
    """The submission's name, with control characters (a newline in a file name) made visible."""
    name = g.name or g.path.name
    return "".join(ch if unicodedata.category(ch)[0] != "C" else "\ufffd" for ch in name)


#: The first characters with which a spreadsheet (Excel, LibreOffice, Sheets) starts a formula.
_FORMULA_START = ("=", "+", "-", "@", "\t", "\r")
_NUMBER = re.compile(r"^[+-]?(\d+(\.\d*)?|\.\d+)([eE][+-]?\d+)?$")


def csv_cell(value: object) -> str:
    """A CSV cell no spreadsheet runs as a formula (a leading ``'`` where one would start)."""
    text = str(value)
    if text.startswith(_FORMULA_START) and not _NUMBER.match(text):
        return "'" + text
    return text


def quoted(text: str) -> str:
    """``text`` as a Markdown code block that nothing inside can close."""
    longest = max((len(m) for m in re.findall(r"`+|~+", text)), default=0)
    fence = "`" * max(3, longest + 1)
    return f"{fence}text\n{text}\n{fence}"


def _inline(text: str) -> str:
    """One line of submission text inside Markdown prose or a table cell, inert."""
    text = " ".join(str(text).split())
    return re.sub(r"([\\`*_{}\[\]()#+\-.!|<>~])", r"\\\1", text)


def format_table(grades: list[NotebookGrade]) -> str:
    """A plain-text summary: one line per submission, then the failed checks' messages."""
    width = max([len(_label(g)) for g in grades] + [10])
    lines = []
    if any(not g.sandboxed for g in grades):
        lines.append("NOT SANDBOXED: these kernels ran as the grader's user (--no-sandbox)")
    lines.append(f"{'submission':<{width}}  {'status':<18}  {'points':>9}  seconds")
    for g in grades:
        score = f"{_pts(g.points)}/{_pts(g.max_points)}" if g.results else "-"
        lines.append(f"{_label(g):<{width}}  {g.status:<18}  {score:>9}  {g.seconds:7.1f}")
    for g in grades:
        bad = [r for r in g.results if r.status != "pass" and g.status in SCORED]
        if bad or (g.status not in SCORED and g.notes):
            lines.append(f"\n{_label(g)}:")
            lines += [f"  {r.line()}" for r in bad]
            if g.status not in SCORED:
                lines += [f"  {n}" for n in g.notes]
    return "\n".join(lines) + "\n"


def _columns(grades: list[NotebookGrade]) -> tuple[list[str], list[str]]:
    checks: list[str] = []
    questions: list[str] = []
    for g in grades:
        checks += [r.name for r in g.results if r.name not in checks]
        if g.exercise:
            questions += [q for q in get_exercise(g.exercise).questions if q not in questions]
    return checks, questions


def write_csv(grades: list[NotebookGrade], path: str | Path) -> Path:
    """Write the gradebook CSV (see the module docstring); return its path."""
    checks, questions = _columns(grades)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(
            [
                "submission",
                "exercise",
                "status",
                "points",
                "max_points",
                *checks,
                *[c for q in questions for c in (f"{q} answer", f"{q} manual mark")],
                "seconds",
                "seed",
                "sandboxed",
                "notes",
            ]
        )
        for g in grades:
            by_name = {r.name: _pts(r.points) for r in g.results}
            row = [
                _label(g),
                g.exercise,
                g.status,
                _pts(g.points),
                _pts(g.max_points) if g.results else "",
                *[by_name.get(n, "") for n in checks],
                *[c for q in questions for c in (g.answers.get(q, ""), "")],
                f"{g.seconds:.1f}",
                g.seed,
                "yes" if g.sandboxed else "no (not sandboxed)",
                "; ".join(g.notes),
            ]
            w.writerow([csv_cell(c) for c in row])
    return path


def feedback_name(g: NotebookGrade) -> str:
    """The feedback page's file name: the batch path flattened (Unicode kept) + a short hash.

    The hash of the whole name keeps two submissions apart whose names
    flatten alike (``a/b.ipynb`` and ``a_b.ipynb``).
    """
    label = _label(g)
    stem = "".join(
        ch if ch.isalnum() or ch in "._-" else "_" for ch in label.removesuffix(".ipynb")
    )
    digest = hashlib.sha256(label.encode()).hexdigest()[:8]
    return f"{stem.strip('._')[:80] or 'submission'}-{digest}.md"


def feedback_page(g: NotebookGrade) -> str:
    """One submission's feedback as Markdown."""
    head = f"{_pts(g.points)}/{_pts(g.max_points)} points" if g.results else "not graded"
    lines = [f"# {_inline(_label(g))}", ""]
    lines += [f"**{g.exercise or 'unknown exercise'}: {head}** ({_inline(g.status)})"]
    lines += ["", f"Graded in {g.seconds:.1f} s (seed {g.seed}).", ""]
    if not g.sandboxed:
        lines += ["**Not sandboxed**: this kernel ran as the grader's user (--no-sandbox).", ""]
    if g.results:
        lines += ["| check | points | result | what is wrong |", "|---|---|---|---|"]
        for r in g.results:
            msg = _inline(r.message)
            lines.append(
                f"| `{r.name}` | {_pts(r.points)}/{_pts(r.max_points)} | {r.status} | {msg} |"
            )
        lines.append("")
    if g.answers:
        lines += ["## Written answers (marked by hand)", ""]
        questions = get_exercise(g.exercise).questions if g.exercise else {}
        for name, text in g.answers.items():
            q = questions.get(name)
            lines += [f"**{name}.** {q.question if q else ''}", ""]
            lines += [quoted(text) if text else "*(no answer)*", ""]
    if g.notes:
        lines += ["## Notes", "", *[f"- {_inline(n)}" for n in g.notes], ""]
    return "\n".join(lines)


def write_feedback(grades: list[NotebookGrade], folder: str | Path) -> list[Path]:
    """Write one feedback page per submission into ``folder``; return their paths."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    out = []
    for g in grades:
        page = folder / feedback_name(g)
        page.write_text(feedback_page(g), encoding="utf-8")
        out.append(page)
    return out


def write_answers(grades: list[NotebookGrade], path: str | Path) -> Path | None:
    """Write the instructor's marking page (question, rubric, every answer); ``None`` if none."""
    _, questions = _columns(grades)
    if not questions:
        return None
    lines = ["# Written answers for manual marking", ""]
    for name in questions:
        q = get_exercise(name.split(".")[0]).questions[name]
        lines += [f"## {name}: {q.question}", "", f"*Rubric.* {q.rubric}", ""]
        for g in grades:
            if name in g.answers:
                answer = g.answers[name]
                lines += [f"### {_inline(_label(g))}", ""]
                lines += [quoted(answer) if answer else "*(no answer)*", ""]
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines), encoding="utf-8")
    return path


def merge_csv(paths: list[str | Path], out: str | Path) -> int:
    """Join shard gradebooks (same exercise and seed) into one CSV; return its number of rows.

    Columns are the union in first-seen order; rows keep their shard's values.

    Raises
    ------
    GradingError
        For no input, a missing file, a file that is not a labkit gradebook,
        or a submission that appears in two of them (overlapping shards).
    """
    from labkit.grading.registry import GradingError

    if not paths:
        raise GradingError("nothing to merge: name the shard gradebooks (A.csv B.csv ...)")
    header: list[str] = []
    rows: list[dict[str, str]] = []
    seen: dict[str, str] = {}
    for path in map(Path, paths):
        if not path.is_file():
            raise GradingError(f"{path}: no such gradebook")
        with path.open(newline="", encoding="utf-8") as f:
            reader = csv.DictReader(f)
            if not reader.fieldnames or reader.fieldnames[:3] != [
                "submission",
                "exercise",
                "status",
            ]:
                raise GradingError(
                    f"{path}: not a labkit gradebook (its first column is not 'submission')"
                )
            header += [c for c in reader.fieldnames if c not in header]
            for row in reader:
                name = row["submission"]
                if name in seen:
                    raise GradingError(
                        f"{name} is in both {seen[name]} and {path}: the shards overlap "
                        f"(grade each with the same N and a different K)"
                    )
                seen[name] = str(path)
                rows.append(row)
    rows.sort(key=lambda r: r["submission"])
    # the bookkeeping columns stay last, as in one run's gradebook
    tail = [c for c in ("seconds", "seed", "sandboxed", "notes") if c in header]
    header = [c for c in header if c not in tail] + tail
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    with out.open("w", newline="", encoding="utf-8") as f:
        w = csv.DictWriter(f, fieldnames=header)
        w.writeheader()
        w.writerows(rows)  # cells were neutralised when each shard wrote them
    return len(rows)
