"""The ``labkit`` command.

``labkit lab NAME`` opens one interactive lab in the browser (no Jupyter),
``labkit course`` opens JupyterLab on the course notebooks, ``labkit replay``
and ``labkit report`` turn an episode log into a replay or a report,
``labkit book`` builds the static edition, ``labkit i18n`` keeps the Chinese
notebooks in step with the English ones, and ``labkit grade`` grades
submitted exercise notebooks. Each
subcommand lives in the module that owns its concept; this file only parses
arguments. ``--host`` defaults to ``LABKIT_HOST``, else 127.0.0.1.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from labkit import __version__
from labkit.errors import LabkitError

_HOST_HELP = "address to bind (default: LABKIT_HOST, else 127.0.0.1)"


def _add_lang(parser: argparse.ArgumentParser, what: str) -> None:
    """``--lang {en,zh}``: argparse itself refuses any other value, naming the choices."""
    from labkit.i18n import LANGUAGES

    parser.add_argument("--lang", choices=LANGUAGES, default=None, help=what)


def build_parser() -> argparse.ArgumentParser:
    """Return the argument parser of the ``labkit`` command."""
    parser = argparse.ArgumentParser(
        prog="labkit", description="S02 MuJoCo interactive control: the course and its labs."
    )
    parser.add_argument("--version", action="version", version=f"labkit {__version__}")
    sub = parser.add_subparsers(dest="command")

    lab = sub.add_parser("lab", help="open an interactive lab in the browser")
    lab.add_argument("name", nargs="?", help="the lab to open (see --list)")
    lab.add_argument("--list", action="store_true", help="name every lab and exit")
    lab.add_argument("--headless", action="store_true", help="run without a server and exit")
    lab.add_argument(
        "--duration",
        type=float,
        default=None,
        help="exit after this many sim seconds (default: 5 headless, Ctrl-C when serving)",
    )
    lab.add_argument("--log", default=None, help="write the episode log (.npz) here")
    lab.add_argument("--seed", type=int, default=0, help="random seed")
    lab.add_argument("--host", default=None, help=_HOST_HELP)
    lab.add_argument("--port", type=int, default=None, help="port (default: a free one)")
    lab.add_argument("--task", default=None, help="MPC lab: the task name")
    lab.add_argument("--planner", default=None, help="MPC lab: the planner name")
    lab.add_argument("--native", action="store_true", help="MuJoCo's own desktop viewer")
    lab.add_argument(
        "--control-dt",
        type=float,
        default=None,
        help="control period in sim seconds (default: the lab's own; >= the physics step)",
    )
    _add_lang(
        lab,
        "language of the lab's labels (zh: Chinese, where a CJK font exists; "
        "default: LABKIT_LANG, else en)",
    )

    course = sub.add_parser("course", help="open JupyterLab on the course notebooks")
    course.add_argument("--host", default=None, help=_HOST_HELP)
    course.add_argument("--port", type=int, default=None, help="port (default: a free one)")
    course.add_argument("--no-browser", action="store_true", help="do not open a browser tab")
    course.add_argument(
        "--dir",
        default=None,
        help="your course folder: the course is copied there and updated, your changes kept "
        "(default: ./labkit-course, the current folder if it is a copy, or ~/labkit-course)",
    )
    _add_lang(course, "the edition to open (zh: 中文版, notebooks/zh/00_index.ipynb; default: en)")
    course.add_argument(
        "--edition",
        default=None,
        choices=["self-study", "class"],
        help="self-study: worked solutions beside the exercises; class: exercises only "
        "(the instructor releases the solutions later with --edition self-study). Required "
        "for a new course folder; an existing copy keeps the edition it was made with",
    )

    replay = sub.add_parser("replay", help="replay an episode log")
    replay.add_argument("log", help="the episode log (.npz)")
    replay.add_argument("--control", action="store_true", help="re-simulate from the controls")
    replay.add_argument("--headless", action="store_true", help="no viewer, print the check")
    replay.add_argument(
        "--allow-model-mismatch", action="store_true", help="replay on a changed model anyway"
    )
    replay.add_argument("--host", default=None, help=_HOST_HELP)
    replay.add_argument("--port", type=int, default=None, help="port (default: a free one)")

    report = sub.add_parser("report", help="metrics table and figure of an episode log")
    report.add_argument("log", help="the episode log (.npz)")
    report.add_argument("--out", default=None, help="figure path (default: LOG with .png)")

    book = sub.add_parser("book", help="build the static edition (a website) of the course")
    book.add_argument("dir", help="the folder the notebooks were captured in (--labkit-book)")
    book.add_argument(
        "--capture", action="store_true", help="execute the notebooks first (under pytest)"
    )

    i18n = sub.add_parser("i18n", help="keep the Chinese notebooks in step with the English")
    from labkit.i18n.cli import add_arguments as add_i18n_arguments

    add_i18n_arguments(i18n)

    grade = sub.add_parser("grade", help="grade submitted exercise notebooks")
    from labkit.grading.cli import add_grade_arguments

    add_grade_arguments(grade)

    return parser


def _replay_in_viewer(args: argparse.Namespace) -> int:
    """``labkit replay LOG`` with a viewer: hand the log to ``labkit.viewer.replay_log``."""
    from labkit.log.format import load_log

    log = load_log(args.log)
    allow = bool(getattr(args, "allow_model_mismatch", False))
    try:
        import labkit.viewer as viewer
    except ImportError as exc:
        print(
            f"labkit replay: the viewer is not available ({exc}); use --headless to check the "
            f"log without a viewer"
        )
        return 1
    fn = getattr(viewer, "replay_log", None)
    if fn is None:
        print(
            "labkit replay: labkit.viewer has no replay_log(), so there is nothing to show "
            "the replay in; use --headless to check the log"
        )
        return 1
    return int(
        fn(log, control=args.control, host=args.host, port=args.port, allow_mismatch=allow) or 0
    )


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``labkit`` command; return its exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        if args.command == "lab":
            from labkit.labs import lab_main

            return lab_main(args)
        if args.command == "course":
            from labkit.course import course_main

            return course_main(args)
        if args.command == "replay":
            if args.headless:
                from labkit.log.cli import replay_main

                return replay_main(args)
            return _replay_in_viewer(args)
        if args.command == "report":
            from labkit.log.cli import report_main

            return report_main(args)
        if args.command == "book":
            from labkit.book import book_main

            return book_main(args)
        if args.command == "i18n":
            from labkit.i18n.cli import i18n_main

            return i18n_main(args)
        if args.command == "grade":
            from labkit.grading.cli import grade_main, need_instructor

            need_instructor("labkit grade")
            return grade_main(args)
    except LabkitError as exc:
        print(f"labkit: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    parser.print_help()
    return 0


if __name__ == "__main__":
    sys.exit(main())
