"""``labkit grade DIR --csv grades.csv`` and ``python -m labkit.grading COMMAND``."""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence
from pathlib import Path

from labkit.errors import LabkitError


def add_grade_arguments(parser: argparse.ArgumentParser) -> None:
    """The arguments of ``labkit grade``."""
    parser.add_argument(
        "path",
        nargs="+",
        help="submitted notebooks or folders of them; `labkit grade merge A.csv B.csv ... "
        "--csv ALL.csv` joins shard gradebooks",
    )
    parser.add_argument(
        "--csv", default=None, help="write the gradebook here, and feedback pages next to it"
    )
    parser.add_argument(
        "--exercise", default=None, help="exercise id of all of them (default: from file names)"
    )
    parser.add_argument(
        "--exercises", default=None, help="the handed-out exercises (default: exercises/)"
    )
    parser.add_argument(
        "--workers", type=int, default=None, help="submissions at once (default: one per core)"
    )
    parser.add_argument(
        "--timeout", type=float, default=None, help="per-cell seconds (default 120)"
    )
    parser.add_argument(
        "--time-limit",
        type=float,
        default=None,
        help="hard wall-clock seconds per submission (default 600)",
    )
    parser.add_argument("--seed", type=int, default=None, help="batch seed (default: random)")
    parser.add_argument(
        "--github-classroom",
        action="store_true",
        help="report the points as GitHub Classroom's autograding reporter reads them "
        "(the step output `result`, in $GITHUB_OUTPUT)",
    )
    parser.add_argument(
        "--roster",
        default=None,
        help="a CSV mapping submissions to LMS ids (columns submission, lms_id, ...): also "
        "write Canvas and Moodle import files next to --csv",
    )
    parser.add_argument(
        "--shard",
        default=None,
        metavar="K/N",
        help="grade the K-th of N deterministic parts of the batch (same --seed on every shard)",
    )
    box = parser.add_mutually_exclusive_group()
    box.add_argument(
        "--sandbox",
        action="store_true",
        help="require the bubblewrap sandbox (the default: grading stops without a working one)",
    )
    box.add_argument(
        "--no-sandbox",
        action="store_true",
        help="run kernels as your own user, unsandboxed: trusted work only (reports say so)",
    )
    parser.add_argument(
        "--fast", action="store_true", help="run the notebooks with LABKIT_FAST=1 (short runs)"
    )


def _positive(value: float | None, flag: str) -> None:
    if value is not None and not value > 0:
        raise LabkitError(f"{flag} must be > 0, got {value:g}")


def _shard(text: str | None) -> tuple[int, int] | None:
    if text is None:
        return None
    try:
        k, n = (int(x) for x in text.split("/"))
    except ValueError:
        raise LabkitError(f"--shard takes K/N, e.g. --shard 2/3; got {text!r}") from None
    if not 1 <= k <= n:
        raise LabkitError(f"--shard K/N needs 1 <= K <= N, got {text!r}")
    return k, n


def _lms_exports(grades, roster: str, csv_path: Path) -> None:
    """Canvas and Moodle import files from the roster; what did not match is listed."""
    from labkit.grading.lms import match, read_roster, write_canvas, write_moodle

    m = match(grades, read_roster(roster))
    canvas = write_canvas(m, csv_path.with_name(csv_path.stem + "-canvas.csv"))
    moodle = write_moodle(m, csv_path.with_name(csv_path.stem + "-moodle.csv"))
    print(f"LMS imports: {canvas} (Canvas), {moodle} (Moodle)")
    if m.unmatched:
        print(f"labkit: in no roster row: {', '.join(m.unmatched)}", file=sys.stderr)
    if m.missing:
        names = ", ".join(s.submission for s in m.missing)
        print(f"labkit: roster students without a graded hand-in: {names}", file=sys.stderr)


def merge_main(args: argparse.Namespace) -> int:
    """``labkit grade merge A.csv B.csv ... --csv ALL.csv``: one gradebook from shard gradebooks."""
    from labkit.grading.report import merge_csv

    if not args.csv:
        raise LabkitError("labkit grade merge needs --csv OUT.csv, the merged gradebook to write")
    rows = merge_csv(args.path[1:], args.csv)
    print(f"merged {len(args.path) - 1} gradebooks, {rows} submissions: {args.csv}")
    return 0


def grade_main(args: argparse.Namespace) -> int:
    """Grade, print the table, write CSV + feedback; 0 when every submission was scored, else 2."""
    import secrets
    import time

    if args.path[0] == "merge" and not Path("merge").exists():
        return merge_main(args)
    from labkit.grading.grader import (
        DEFAULT_CELL_TIMEOUT,
        DEFAULT_TIME_LIMIT,
        SCORED,
        Options,
        grade,
    )
    from labkit.grading.html import write_html
    from labkit.grading.report import format_table, write_answers, write_csv, write_feedback

    _positive(args.timeout, "--timeout")
    _positive(args.time_limit, "--time-limit")
    _positive(args.workers, "--workers")
    if args.github_classroom and not os.environ.get("GITHUB_OUTPUT"):
        raise LabkitError(
            "--github-classroom writes the step output in GitHub Actions: $GITHUB_OUTPUT is "
            "not set here (set it to a file to try it locally)"
        )
    if args.roster and not args.csv:
        raise LabkitError("--roster needs --csv: the LMS files are written next to the gradebook")
    options = Options(
        cell_timeout=args.timeout or DEFAULT_CELL_TIMEOUT,
        time_limit=args.time_limit or DEFAULT_TIME_LIMIT,
        fast=True if args.fast else None,
        sandbox=not args.no_sandbox,
        seed=args.seed if args.seed is not None else secrets.randbits(32),
    )
    start = time.perf_counter()
    grades = grade(
        args.path,
        exercise=args.exercise,
        exercises_dir=args.exercises,
        options=options,
        workers=args.workers,
        shard=_shard(args.shard),
    )
    wall = time.perf_counter() - start
    print(format_table(grades), end="")
    slowest = sorted(grades, key=lambda g: -g.seconds)[:3]
    print(
        f"\n{len(grades)} submissions in {wall:.0f} s (seed {options.seed}); slowest: "
        + ", ".join(f"{g.name or g.path.name} {g.seconds:.0f} s" for g in slowest)
    )
    if args.csv:
        csv_path = write_csv(grades, args.csv)
        folder = csv_path.with_name(csv_path.stem + "-feedback")
        write_feedback(grades, folder)
        index = write_html(grades, folder)
        answers = write_answers(grades, csv_path.with_name(csv_path.stem + "-answers.md"))
        print(f"gradebook: {csv_path}; feedback pages (HTML and Markdown): {folder}{os.sep}")
        print(f"the class at a glance: {index}")
        if args.roster:
            _lms_exports(grades, args.roster, csv_path)
        from labkit.grading.similarity import compare, write_report

        pairs = compare(grades, exercises_dir=args.exercises)
        similar = write_report(pairs, csv_path.with_name(csv_path.stem + "-similarity.csv"))
        print(f"code found elsewhere (half or more of a submission's, to read): {len(pairs)} "
              f"pairs in {similar}")  # fmt: skip
        if answers:
            print(f"written answers with rubric, to mark by hand: {answers}")
    if args.github_classroom:
        from labkit.grading.classroom import write_output

        print(f"GitHub Classroom result: {write_output(grades)}")
    bad = [g for g in grades if g.status not in SCORED]
    for g in bad:
        print(f"labkit: {g.name or g.path}: {g.status}", file=sys.stderr)
    return 2 if bad else 0


def generate_main(args: argparse.Namespace) -> int:
    """Regenerate exercises/ and exercises/zh/ (``--check``: exit 1 when either is stale)."""
    from labkit.grading.generate import generate

    done = generate(args.solutions, args.exercises, check=args.check, force=args.force)
    if args.check:
        if done.stale:
            names = ", ".join(str(p) for p in done.stale)
            print(f"out of date: {names}; run `python -m labkit.grading generate`", file=sys.stderr)
            return 1
        print("exercises are up to date")
        return 0
    for p in done.written + done.public:
        print(f"wrote {p}")
    for p in done.removed:
        print(f"removed {p} (its solution is gone)")
    for p, why in done.left_alone:
        print(f"left {p} alone: {why}", file=sys.stderr)
    if not (done.written or done.public or done.removed or done.left_alone):
        print("no change")
    return (
        1
        if any(
            p.name in {s.name for s in Path(args.solutions).glob("*.ipynb")}
            for p, _ in done.left_alone
        )
        else 0
    )


def export_main(args: argparse.Namespace) -> int:
    """Write an nbgrader course from the solutions."""
    from labkit.grading.nbgrader import export

    course = export(args.dir, args.solutions)
    print(f"nbgrader course: {course} (run `nbgrader generate_assignment` there)")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m labkit.grading {generate,grade,export-nbgrader} ...``."""
    parser = argparse.ArgumentParser(
        prog="python -m labkit.grading",
        description="Generate exercises, grade submissions, export to nbgrader.",
    )
    sub = parser.add_subparsers(dest="command", required=True)
    gen = sub.add_parser(
        "generate", help="write exercises/ from solutions/ (and exercises/zh/ from solutions/zh/)"
    )
    gen.add_argument("--solutions", default="solutions", help="master notebooks (solutions)")
    gen.add_argument("--exercises", default="exercises", help="where the exercises go")
    gen.add_argument("--check", action="store_true", help="write nothing; exit 1 when stale")
    gen.add_argument(
        "--force", action="store_true", help="overwrite exercises edited since generation"
    )
    add_grade_arguments(sub.add_parser("grade", help="grade submitted notebooks"))
    exp = sub.add_parser("export-nbgrader", help="write an nbgrader course from the solutions")
    exp.add_argument("dir", help="the course folder to write (source/<assignment>/ inside)")
    exp.add_argument("--solutions", default="solutions", help="master notebooks (solutions)")
    args = parser.parse_args(argv)
    run = {"generate": generate_main, "grade": grade_main, "export-nbgrader": export_main}
    try:
        return run[args.command](args)
    except LabkitError as exc:
        print(f"labkit: error: {exc}", file=sys.stderr)
        return 2
