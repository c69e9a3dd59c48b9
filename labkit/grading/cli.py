"""``labkit grade PATH... [--csv FILE]`` and ``python -m labkit.grading generate [--check]``."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from labkit.errors import LabkitError


def add_grade_arguments(parser: argparse.ArgumentParser) -> None:
    """The arguments of ``labkit grade``."""
    parser.add_argument("path", nargs="+", help="submitted notebooks or folders of them")
    parser.add_argument("--csv", default=None, help="write a gradebook (one row per notebook)")
    parser.add_argument(
        "--exercise", default=None, help="exercise id (default: from each file name, exNN_...)"
    )
    parser.add_argument(
        "--timeout", type=float, default=None, help="per-cell seconds (default 300; fast: 120)"
    )
    parser.add_argument(
        "--fast", action="store_true", help="run the notebooks with LABKIT_FAST=1 (short runs)"
    )


def grade_main(args: argparse.Namespace) -> int:
    """Grade, print the table, write the CSV; 0 when every notebook was graded, else 2."""
    from labkit.grading.grader import format_table, grade, write_csv

    if args.timeout is not None and not args.timeout > 0:
        raise LabkitError(f"--timeout must be > 0 seconds, got {args.timeout:g}")
    grades = grade(
        args.path, exercise=args.exercise, timeout=args.timeout, fast=True if args.fast else None
    )
    print(format_table(grades), end="")
    if args.csv:
        print(f"gradebook: {write_csv(grades, args.csv)}")
    bad = [g for g in grades if g.problem]
    for g in bad:
        print(f"labkit: error: {g.problem}", file=sys.stderr)
    return 2 if bad else 0


def generate_main(args: argparse.Namespace) -> int:
    """Regenerate exercises/ (or, with ``--check``, exit 1 when it is out of date)."""
    from labkit.grading.generate import generate

    changed = generate(args.solutions, args.exercises, check=args.check)
    if args.check:
        if changed:
            names = ", ".join(str(p) for p in changed)
            print(f"out of date: {names}; run `python -m labkit.grading generate`", file=sys.stderr)
            return 1
        print("exercises are up to date")
        return 0
    print("\n".join(f"wrote {p}" if p.exists() else f"removed {p}" for p in changed) or "no change")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m labkit.grading {generate,grade} ...``."""
    parser = argparse.ArgumentParser(
        prog="python -m labkit.grading", description="Generate exercises; grade submissions."
    )
    sub = parser.add_subparsers(dest="command", required=True)
    gen = sub.add_parser("generate", help="write exercises/ from solutions/")
    gen.add_argument("--solutions", default="solutions", help="master notebooks (solutions)")
    gen.add_argument("--exercises", default="exercises", help="where the exercises go")
    gen.add_argument("--check", action="store_true", help="write nothing; exit 1 when stale")
    add_grade_arguments(sub.add_parser("grade", help="grade submitted notebooks"))
    args = parser.parse_args(argv)
    try:
        return generate_main(args) if args.command == "generate" else grade_main(args)
    except LabkitError as exc:
        print(f"labkit: error: {exc}", file=sys.stderr)
        return 2
