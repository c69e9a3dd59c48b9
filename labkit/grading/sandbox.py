"""The sandbox a graded kernel runs in, when the machine has one: bubblewrap (``bwrap``).

Inside it the whole filesystem is read-only except the submission's own
temporary work folder; ``/tmp`` is empty, the folders passed as ``hide``
(the submissions, the gradebook's folder) are replaced by empty ones, there
is no network (its own network namespace, no interfaces but loopback), and
the kernel cannot see or signal other processes (its own PID namespace). The
sandbox dies with the grader (``--die-with-parent``).

Without bubblewrap the kernel runs as the grader's user with the work folder
as its current directory; ``docs/grading.md`` says what that does not protect.
"""

from __future__ import annotations

import functools
import shutil
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path

from labkit.grading.registry import GradingError


@functools.lru_cache(maxsize=1)
def available() -> str | None:
    """The path of a ``bwrap`` that works here (it can start a process), else ``None``."""
    exe = shutil.which("bwrap")
    if exe is None:
        return None
    try:
        probe = subprocess.run(
            [*_args(exe, Path("/"), ()), "true"], capture_output=True, timeout=30, check=False
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return exe if probe.returncode == 0 else None


def _hideable(folder: Path) -> bool:
    """A folder that may be hidden: not under /tmp (hidden anyway), holding no import path."""
    folder = folder.resolve()
    if not folder.is_dir() or folder.is_relative_to("/tmp"):
        return False
    needed = [Path(p or ".").resolve() for p in sys.path] + [Path(sys.prefix).resolve()]
    return not any(p.is_relative_to(folder) for p in needed)


def _import_roots() -> list[Path]:
    """What the kernel runs from: the interpreter's environment, the import path, labkit.

    The environment is ``sys.prefix`` as it is spelled (a virtual environment's
    ``bin/python`` is a link, and its ``pyvenv.cfg`` sits beside ``bin``), so a
    venv under /tmp still starts inside the sandbox.
    """
    import labkit

    roots = {Path(p).resolve() for p in sys.path if p and Path(p).is_dir()}
    roots.add(Path(labkit.__file__).resolve().parents[1])
    roots.update(Path(p).absolute() for p in (sys.prefix, sys.exec_prefix))
    return sorted(roots)


def _args(exe: str, work: Path, hide: Sequence[Path]) -> list[str]:
    args = [exe, "--unshare-all", "--die-with-parent"]
    # ipykernel polls its parent's pid, which reads as 1 in the new PID namespace: say so.
    args += ["--setenv", "JPY_PARENT_PID", "1"]
    args += ["--ro-bind", "/", "/", "--dev", "/dev", "--proc", "/proc", "--tmpfs", "/tmp"]
    # The empty /tmp must still hold what the kernel runs (a venv or checkout under /tmp).
    for path in _import_roots():
        if path.is_relative_to("/tmp"):
            args += ["--ro-bind", str(path), str(path)]
    for folder in hide:
        if _hideable(Path(folder)):
            args += ["--tmpfs", str(Path(folder).resolve())]
    if work != Path("/"):
        args += ["--bind", str(work), str(work), "--chdir", str(work)]
    return args


def wrapper(work: Path, want: bool | None, hide: Sequence[Path] = ()) -> list[str]:
    """The command prefix that runs a kernel in the sandbox, or ``[]`` without one.

    Parameters
    ----------
    work
        The submission's work folder (the only writable place).
    want
        ``True``: a sandbox is required; ``False``: none; ``None``: when available.
    hide
        Folders the kernel must not see (replaced by empty ones).

    Raises
    ------
    GradingError
        When ``want`` is True and no working bubblewrap is installed.
    """
    if want is False:
        return []
    exe = available()
    if exe is None:
        if want:
            raise GradingError(
                "no working bubblewrap sandbox (`bwrap`): install it (Debian: apt-get install "
                "bubblewrap) or grade with --no-sandbox"
            )
        return []
    return _args(exe, Path(work).resolve(), hide)
