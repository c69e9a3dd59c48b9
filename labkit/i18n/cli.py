"""``labkit i18n``: keep the Chinese twins in step with the English notebooks."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from labkit.i18n import twins

_ROOT = Path(__file__).resolve().parents[2]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the ``sync``, ``export``, ``import`` and ``check`` subcommands to ``parser``."""
    sub = parser.add_subparsers(dest="i18n_command", required=True)
    s = sub.add_parser("sync", help="create or update the twins of English notebooks")
    s.add_argument("english", nargs="*", help="English notebooks (default: all)")
    e = sub.add_parser("export", help="the twin's markdown cells as one file to translate")
    e.add_argument("twin", help="a notebook under a zh/ folder")
    e.add_argument("-o", "--out", default=None, help="write here (default: standard output)")
    e.add_argument("--todo", action="store_true", help="only new and stale cells")
    i = sub.add_parser("import", help="put a translated export file back into its twin")
    i.add_argument("twin", help="a notebook under a zh/ folder")
    i.add_argument("text", help="the translated export file")
    c = sub.add_parser("check", help="list what makes the twins differ from the English")
    c.add_argument("twin", nargs="*", help="twins to check (default: all)")


def i18n_main(args: argparse.Namespace) -> int:
    """Run one ``labkit i18n`` subcommand; 1 when ``check`` or ``sync`` finds work left."""
    if args.i18n_command == "sync":
        paths = [Path(p) for p in args.english] or twins.english_notebooks(_ROOT)
        reports = [twins.sync(p) for p in paths]
        for report in reports:
            print(report)
        return int(any(r.new or r.stale for r in reports))
    if args.i18n_command == "export":
        text = twins.export(Path(args.twin), only_todo=args.todo)
        if args.out:
            Path(args.out).write_text(text, encoding="utf-8")
        else:
            sys.stdout.write(text)
        return 0
    if args.i18n_command == "import":
        done = twins.import_text(Path(args.twin), Path(args.text).read_text(encoding="utf-8"))
        print(f"{args.twin}: {len(done)} cell(s) imported")
        return 0
    paths = [Path(p) for p in args.twin] or [
        twins.twin_path(p) for p in twins.english_notebooks(_ROOT)
    ]
    found = []
    for path in paths:
        found += (
            [f"{path}: no twin yet; run `labkit i18n sync`"]
            if not path.exists()
            else (twins.problems(path))
        )
    for line in found:
        print(line)
    print(f"{len(paths)} twin(s) checked, {len(found)} problem(s)")
    return int(bool(found))
