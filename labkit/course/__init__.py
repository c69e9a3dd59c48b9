"""The course: the notebooks' first cell and the ``labkit course`` command.

Every course notebook starts with the same one-line cell::

    from labkit.course import setup; setup()

which turns on inline matplotlib figures, prints whether fast mode is on and
the versions that matter, and seeds NumPy's global generator so the
experiments repeat.

``labkit course`` opens JupyterLab on the student's copy of the course: the
section notebooks, the exercises and the worked solutions, side by side as in
the repository (``notebooks/``, ``exercises/``, ``solutions/``), so the index's
links to an exercise open it. It never serves the shipped files (a checkout's
git-tracked notebooks, or a wheel's ``labkit/_notebooks`` ...) in place: it
copies them into the student's folder (``--dir``; default
``./labkit-course``, or the current directory when it is a copy already, or
``~/labkit-course``), prints where, and on later runs updates the copy with
the checksums ``python -m labkit.grading generate`` uses: a notebook the
student has not changed gets the new version, one they changed (edited, ran,
saved) is kept as it is. The server binds
127.0.0.1 unless ``--host`` or ``LABKIT_HOST`` asks for another address, and
takes a free port unless ``--port`` names one.

The course comes in two editions, always named explicitly (``--edition``):

* ``self-study``: the section notebooks, the exercises and the worked
  solutions (a self-learner checks their work against them);
* ``class``: the section notebooks and the exercises only. No worked
  solution is copied, and a folder that already holds ``solutions/`` is
  refused, so nothing in the student's folder reads as an answer. The
  instructor releases the solutions when they choose by updating the same
  folder to the ``self-study`` edition (:func:`release_solutions`;
  ``labkit course --edition self-study --dir ...``, or the hub's
  ``LABKIT_HUB_EDITION=self-study``). A released folder is never turned back
  into a class one.
"""

from __future__ import annotations

import argparse
import os
import secrets
import signal
import socket
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

from labkit.course.copying import CourseCopy, copy_notebooks, writable
from labkit.errors import InvalidInputError, LabkitError
from labkit.network import bind_host

#: The student's course folder when the current directory cannot hold one.
DEFAULT_COURSE_DIR = Path("~/labkit-course")

#: The file that marks a folder as a student's copy of the course.
COPY_MARKER = ".labkit-course"

#: The notebook JupyterLab opens first.
INDEX_NOTEBOOK = "00_index.ipynb"

#: The course's folders, in a checkout and in a student's copy alike.
COURSE_FOLDERS = ("notebooks", "exercises", "solutions")

#: The editions of the course, and the folders each copies.
EDITIONS: dict[str, tuple[str, ...]] = {
    "self-study": COURSE_FOLDERS,
    "class": ("notebooks", "exercises"),
}

_DEFAULT_HOST = "127.0.0.1"

#: The installed ``labkit`` package folder (a wheel's course ships inside it).
_PACKAGE = Path(__file__).resolve().parent.parent

#: A Jupyter configuration folder ``labkit course`` adds to ``JUPYTER_CONFIG_PATH``.
#: Its ``labconfig/page_config.json`` turns off JupyterLab's announcements plugin,
#: whose "Would you like to get notified about official Jupyter news?" would sit
#: on every page of the course (and whose news feed needs the internet).
JUPYTER_CONFIG = Path(__file__).resolve().parent / "jupyter_config"


class SetupInfo(dict):
    """What :func:`setup` found; a dict that a notebook cell does not echo.

    ``from labkit.course import setup; setup()`` ends its cell with the call,
    and IPython would print a returned dict under the banner.
    """

    def _ipython_display_(self) -> None:
        """Show nothing: the banner already said it."""


def setup(*, seed: int | None = 0, quiet: bool = False) -> SetupInfo:
    """Prepare a course notebook: inline figures, fast-mode banner, versions, seed.

    Parameters
    ----------
    seed
        Seed for ``numpy.random`` (the legacy global generator) so the
        notebook's experiments repeat; ``None`` leaves it alone. labkit's own
        functions take explicit seeds.
    quiet
        Do not print the banner.

    Returns
    -------
    SetupInfo
        A dict of ``fast`` (bool), and the ``labkit``, ``mujoco``, ``numpy``
        and ``python`` versions (a notebook cell does not echo it).
    """
    import mujoco
    import numpy as np

    from labkit import __version__
    from labkit.fast import fast_mode
    from labkit.i18n import t
    from labkit.i18n.fonts import use_cjk_font

    _inline_figures()
    use_cjk_font()  # a Chinese notebook's figures: a font with the glyphs, or English labels
    if seed is not None:
        np.random.seed(seed)  # noqa: NPY002 - seeds students' np.random.* calls
    info = SetupInfo(
        fast=fast_mode(),
        labkit=__version__,
        mujoco=mujoco.__version__,
        numpy=np.__version__,
        python=sys.version.split()[0],
    )
    if not quiet:
        mode = t(
            "FAST mode (LABKIT_FAST=1): short runs and small sweeps"
            if info["fast"]
            else "full mode: full-length runs and sweeps (set LABKIT_FAST=1 for short ones)"
        )
        print(
            f"labkit {info['labkit']} | mujoco {info['mujoco']} | numpy {info['numpy']} | "
            f"python {info['python']}\n{mode}"
        )
    return info


def _inline_figures() -> None:
    """Select inline matplotlib figures in IPython, the Agg backend elsewhere."""
    try:
        from IPython import get_ipython
    except ImportError:  # plain Python: no kernel to talk to
        get_ipython = None  # type: ignore[assignment]
    shell = get_ipython() if get_ipython is not None else None
    if shell is not None and getattr(shell, "kernel", None) is not None:
        shell.run_line_magic("matplotlib", "inline")
    else:
        import matplotlib

        matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plt.rcParams.update({"figure.figsize": (7.0, 3.6), "figure.dpi": 100, "axes.grid": True})


# --------------------------------------------------------------------------- notebooks


def source_notebooks_dir() -> Path:
    """Return the folder the course notebooks ship in.

    An editable install (a repository checkout) has them in the repository's
    ``notebooks/``; a wheel carries them as ``labkit/_notebooks``.

    Raises
    ------
    LabkitError
        When neither folder exists.
    """
    here = _PACKAGE
    for candidate in (here.parent / "notebooks", here / "_notebooks"):
        if (candidate / INDEX_NOTEBOOK).is_file():
            return candidate
    raise LabkitError(
        f"the course notebooks are missing (looked in {here.parent / 'notebooks'} and "
        f"{here / '_notebooks'}); reinstall labkit with `pip install .`"
    )


def shipped_course() -> dict[str, Path]:
    """Where each of :data:`COURSE_FOLDERS` ships: the checkout's folders, or the wheel's.

    Raises
    ------
    LabkitError
        When the notebooks are missing (see :func:`source_notebooks_dir`).
    """
    notebooks = source_notebooks_dir()
    if notebooks.name == "notebooks":  # a checkout: its siblings
        return {name: notebooks.parent / name for name in COURSE_FOLDERS}
    # the student's wheel ships the class edition; the worked solutions ship with the
    # instructor's part (labkit-instructor), when it is installed
    shipped = {name: _PACKAGE / f"_{name}" for name in EDITIONS["class"]}
    shipped["solutions"] = _instructor_solutions()
    return shipped


def _instructor_solutions() -> Path:
    """Where an installed instructor's part keeps the worked solutions (may not exist)."""
    import importlib.util

    spec = importlib.util.find_spec("labkit_instructor")
    if spec is None or not spec.origin:
        return _PACKAGE / "_solutions"  # not there: copy_course says what to install
    return Path(spec.origin).parent / "_solutions"


def check_edition(edition: object) -> str:
    """``edition`` if it is one of :data:`EDITIONS`.

    Raises
    ------
    InvalidInputError
        For anything else, naming the editions.
    """
    if edition not in EDITIONS:
        raise InvalidInputError(
            f"unknown course edition {edition!r}: use 'self-study' (worked solutions beside the "
            f"exercises) or 'class' (exercises only; the instructor releases the solutions later)"
        )
    return str(edition)


def copy_edition(target: Path) -> str | None:
    """The edition the course folder ``target`` was last copied as (``None``: not a copy)."""
    marker = Path(target) / COPY_MARKER
    if not marker.is_file():
        return None
    for line in marker.read_text(encoding="utf-8").splitlines():
        if line.startswith("edition: "):
            return line.removeprefix("edition: ").strip()
    # copies made before editions existed held the solutions
    return "self-study"


def copy_course(
    target: Path, source: dict[str, Path] | None = None, *, edition: str = "self-study"
) -> CourseCopy:
    """Copy or update edition ``edition`` of the course in ``target`` (see :func:`copy_notebooks`).

    Parameters
    ----------
    target
        The student's course folder.
    source
        Where each folder ships (default :func:`shipped_course`); a folder
        given that does not exist is skipped.
    edition
        ``"self-study"`` or ``"class"`` (:data:`EDITIONS`); ``labkit course``
        and the hub recipe always name it, the default keeps a caller of
        this function before editions on today's self-study copy.

    Returns
    -------
    CourseCopy
        What was written (true when anything was) and what was kept.

    Raises
    ------
    InvalidInputError
        For an unknown edition.
    LabkitError
        For the class edition into a folder that holds solutions (a
        self-study copy, or released ones): a student's class folder must hold
        no answers, and released solutions are not taken back. For the
        self-study edition from an install without the worked solutions (the
        student's wheel without the instructor's part).
    """
    edition = check_edition(edition)
    target = Path(target)
    if edition == "class" and (
        copy_edition(target) == "self-study" or (target / "solutions").exists()
    ):
        raise LabkitError(
            f"{target} holds the worked solutions (a self-study copy, or solutions already "
            f"released): the class edition goes into a folder without them, e.g. a new --dir"
        )
    shipped = source is None  # what this install ships (a given source may lack a folder)
    source = shipped_course() if source is None else source
    solutions = source.get("solutions")
    if shipped and edition == "self-study" and (solutions is None or not solutions.is_dir()):
        raise LabkitError(
            "the worked solutions are not installed (the student's package ships the class "
            "edition only): use a checkout of the course, install the instructor's part "
            "(python -m pip install labkit-instructor), or --edition class"
        )
    done = CourseCopy()
    for name, folder in source.items():
        if name in EDITIONS[edition] and folder.is_dir():
            copy_notebooks(folder, target / name, done)
    target.mkdir(parents=True, exist_ok=True)
    (target / COPY_MARKER).write_text(
        f"A copy of the labkit course, made and updated by `labkit course`.\nedition: {edition}\n",
        encoding="utf-8",
    )
    return done


def release_solutions(target: Path, source: dict[str, Path] | None = None) -> CourseCopy:
    """Release the worked solutions into a class copy: update it to the self-study edition.

    The student's own work is kept as :func:`copy_course` keeps it.

    Raises
    ------
    LabkitError
        When ``target`` is not a copy of the course.
    """
    if copy_edition(target) is None:
        raise LabkitError(
            f"{target} is not a copy of the course (no {COPY_MARKER}): "
            f"release the solutions into the folder `labkit course` made"
        )
    return copy_course(target, source, edition="self-study")


def default_course_dir(source: dict[str, Path] | None = None) -> Path:
    """The student's course folder when ``--dir`` is not given.

    The current directory when it is a copy already (it holds
    :data:`COPY_MARKER`); else ``labkit-course`` in the current directory, when
    that is writable and not inside the shipped course (a checkout); else
    :data:`DEFAULT_COURSE_DIR` in the home folder.
    """
    source = shipped_course() if source is None else source
    here = Path.cwd().resolve()
    if (here / COPY_MARKER).is_file():
        return here
    shipped_root = source["notebooks"].parent.resolve()
    if writable(here) and not here.is_relative_to(shipped_root):
        return here / DEFAULT_COURSE_DIR.name
    return DEFAULT_COURSE_DIR.expanduser().resolve()


def course_dir(
    requested: str | os.PathLike[str] | None,
    source: dict[str, Path] | None = None,
    *,
    edition: str | None = "self-study",
) -> Path:
    """Copy or update the course in the student's folder; return that folder.

    JupyterLab never serves the shipped files in place: a checkout's notebooks
    are tracked by git (autosave would write outputs into them), a wheel's are
    the installed package.

    Parameters
    ----------
    requested
        ``--dir``, or ``None`` for :func:`default_course_dir`.
    source
        Where the course folders ship (default :func:`shipped_course`).
    edition
        ``"self-study"`` or ``"class"`` (see :func:`copy_course`); ``None``: the
        edition the existing copy was made with (``labkit course`` without
        ``--edition``), and an error for a new folder.

    Returns
    -------
    Path
        The folder to serve (absolute); it holds ``notebooks/`` and
        ``exercises/``, and ``solutions/`` in the self-study edition.

    Raises
    ------
    LabkitError
        When the folder is the shipped course itself, or inside one of its folders.
    """
    source = shipped_course() if source is None else source
    if requested is None:
        target = default_course_dir(source)
    else:
        target = Path(requested).expanduser().resolve()
    for folder in source.values():
        folder = folder.resolve()
        if target == folder.parent or target.is_relative_to(folder):
            raise LabkitError(
                f"--dir {target} is the course labkit ships ({folder.parent}); "
                "a student's copy goes elsewhere, e.g. --dir ~/labkit-course"
            )
    if edition is None:
        edition = copy_edition(target)
        if edition is None:
            raise LabkitError(
                f"{target} is a new course folder: name its edition, --edition self-study "
                f"(worked solutions beside the exercises) or --edition class (exercises only)"
            )
    done = copy_course(target, source, edition=edition)
    print(done.summary(target))
    return target


# --------------------------------------------------------------------------- server


def resolve_host(host: str | None) -> str:
    """Return the address to bind: ``host``, else ``LABKIT_HOST``, else 127.0.0.1."""
    return bind_host(host)


def free_port(host: str = _DEFAULT_HOST) -> int:
    """Return a TCP port that is free on ``host`` right now."""
    bind = "" if host in ("0.0.0.0", "::") else host
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(family, socket.SOCK_STREAM) as sock:
        sock.bind((bind, 0))
        return int(sock.getsockname()[1])


@dataclass
class CoursePlan:
    """What ``labkit course`` is about to run."""

    root: Path
    host: str
    port: int
    token: str
    open_browser: bool
    argv: list[str] = field(default_factory=list)
    #: The notebook the browser opens, relative to :attr:`root`
    #: (``notebooks/zh/00_index.ipynb`` for the Chinese edition).
    index: str = f"notebooks/{INDEX_NOTEBOOK}"

    @property
    def url(self) -> str:
        """The address to click: the index notebook, token included."""
        shown = "127.0.0.1" if self.host in ("0.0.0.0", "::", "") else self.host
        if ":" in shown:
            shown = f"[{shown}]"
        return f"http://{shown}:{self.port}/lab/tree/{self.index}?token={self.token}"


def plan_course(args: argparse.Namespace) -> CoursePlan:
    """Turn the parsed ``labkit course`` arguments into a :class:`CoursePlan`.

    Copies the course if needed (see :func:`course_dir`) but starts nothing.
    """
    root = course_dir(getattr(args, "dir", None), edition=getattr(args, "edition", "self-study"))
    host = resolve_host(getattr(args, "host", None))
    port = getattr(args, "port", None)
    if port is None:
        port = free_port(host)
    elif not 0 < int(port) < 65536:
        raise LabkitError(f"--port must be between 1 and 65535, got {port}")
    index = edition_index(root, getattr(args, "lang", None))
    token = secrets.token_urlsafe(24)
    open_browser = not getattr(args, "no_browser", False)
    argv = [
        sys.executable,
        "-m",
        "jupyterlab",
        f"--ServerApp.ip={host}",
        f"--ServerApp.port={int(port)}",
        "--ServerApp.port_retries=0",
        f"--ServerApp.root_dir={root}",
        f"--IdentityProvider.token={token}",
        f"--ServerApp.open_browser={open_browser}",
        f"--LabApp.default_url=/lab/tree/{index}",
    ]
    if hasattr(os, "geteuid") and os.geteuid() == 0:
        argv.append("--allow-root")  # containers often run as root
    return CoursePlan(root, host, int(port), token, open_browser, argv, index)


def edition_index(root: Path, lang: str | None) -> str:
    """The index notebook of edition ``lang`` under ``root``, as a URL path.

    English (or ``None``) is ``notebooks/00_index.ipynb``; Chinese is
    ``notebooks/zh/00_index.ipynb``. The server is not told the language: a notebook
    speaks the language of its folder, so English notebooks opened from the
    same server stay English.

    Raises
    ------
    InvalidInputError
        For a language other than ``en`` or ``zh``.
    LabkitError
        When the Chinese edition is not in ``root``.
    """
    from labkit.i18n import EDITION_DIR, LANGUAGES

    code = (lang or "en").strip().lower()
    if code not in LANGUAGES:
        raise InvalidInputError(
            f"--lang: unknown language {lang!r}; use one of {', '.join(LANGUAGES)}"
        )
    if code == "en":
        return f"notebooks/{INDEX_NOTEBOOK}"
    index = f"notebooks/{EDITION_DIR[code]}/{INDEX_NOTEBOOK}"
    if not (root / index).is_file():
        raise LabkitError(
            f"the Chinese edition is missing: no {index} in {root} (this copy of the course "
            f"ships no zh/ notebooks); open the English one with `labkit course`"
        )
    return index


def course_env(host: str, base: dict[str, str] | None = None) -> dict[str, str]:
    """The environment JupyterLab runs in: ``LABKIT_HOST`` and :data:`JUPYTER_CONFIG` added."""
    env = dict(os.environ if base is None else base)
    env.setdefault("LABKIT_HOST", host)
    paths = [p for p in env.get("JUPYTER_CONFIG_PATH", "").split(os.pathsep) if p]
    env["JUPYTER_CONFIG_PATH"] = os.pathsep.join([str(JUPYTER_CONFIG), *paths])
    return env


def course_main(args: argparse.Namespace) -> int:
    """Run ``labkit course``: serve the notebooks with JupyterLab until Ctrl-C.

    Parameters
    ----------
    args
        Parsed arguments with ``host``, ``port``, ``no_browser``, ``dir``, ``lang``
        and ``edition``
        (see :func:`labkit.cli.build_parser`).

    Returns
    -------
    int
        JupyterLab's exit code (0 after Ctrl-C).
    """
    try:
        import jupyterlab  # noqa: F401
    except ImportError as exc:
        raise LabkitError(
            "JupyterLab is not installed; run `python -m pip install jupyterlab`"
        ) from exc
    plan = plan_course(args)
    env = course_env(plan.host)
    print(f"labkit course: serving {plan.root}")
    print(f"labkit course: open {plan.url}")
    if plan.host not in ("127.0.0.1", "localhost", "::1"):
        print(f"labkit course: note: listening on {plan.host}, not only on this machine")
    proc = subprocess.Popen(plan.argv, cwd=plan.root, env=env)
    previous = signal.getsignal(signal.SIGTERM)

    def _forward_term(signum, frame):  # a terminated `labkit course` stops its server too
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, _forward_term)
    try:
        return proc.wait()
    except KeyboardInterrupt:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        return 0
    finally:
        signal.signal(signal.SIGTERM, previous)
