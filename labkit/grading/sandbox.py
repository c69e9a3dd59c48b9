"""The sandbox a graded kernel runs in: bubblewrap (``bwrap``), for a root grader or not.

A kernel sees only what it needs to run, read-only: the system's programs and
libraries (``/usr``, ``/etc``), the interpreter's environment, the import path
(of a source checkout only the ``labkit`` package and its ``models``, never its
``solutions/``), and, writable, its own work folder and an empty ``/tmp`` of a
fixed size. Nothing else of the machine is there: no home folders, no
submissions, no gradebook. It has no network (only a loopback of its own), its
own PID namespace (it cannot see or signal the grader; when the kernel is
killed everything it started dies with it) and a session of its own.

It holds when the grader is root (containers, CI): bubblewrap sets the
sandbox up, then the kernel drops to a user id of its own (:func:`kernel_uid`)
with no capabilities and no way to gain any (``no_new_privs``), so it cannot
remount a read-only folder, write the grader's files or outlive the batch. A
grader that is not root runs the kernel in a user namespace with every
capability dropped and no nested user namespaces.

Per-kernel resource limits (:class:`Limits`): address space, processes
(threads count), file size, CPU seconds, open files, no core dumps, the size
of ``/tmp``. :func:`self_test` proves all of this in a real sandbox before a
batch; when it fails, grading stops (``--no-sandbox`` grades without one, and
every report then says so).
"""

from __future__ import annotations

import functools
import json
import os
import secrets
import shutil
import subprocess
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from labkit.grading.registry import GradingError

MiB = 1 << 20


class SandboxError(GradingError):
    """No working sandbox: the grader refuses to run kernels unsandboxed unless told to."""


@dataclass(frozen=True)
class Limits:
    """Resource limits of one graded kernel (and everything it starts).

    Attributes
    ----------
    memory
        Address space of each process, bytes (``RLIMIT_AS``).
    processes
        Processes and threads of the kernel's own user id (``RLIMIT_NPROC``;
        exact when the grader is root, as each kernel has a user id of its own).
    file_size
        Largest file a process may write, bytes (``RLIMIT_FSIZE``).
    cpu_seconds
        CPU seconds of each process (``RLIMIT_CPU``).
    open_files
        Open file descriptors per process (``RLIMIT_NOFILE``).
    tmp_size
        Size of the kernel's ``/tmp``, bytes.
    """

    memory: int = 4096 * MiB
    processes: int = 64
    file_size: int = 256 * MiB
    cpu_seconds: int = 900
    open_files: int = 1024
    tmp_size: int = 256 * MiB

    def __post_init__(self) -> None:
        for name in ("memory", "processes", "file_size", "cpu_seconds", "open_files", "tmp_size"):
            value = getattr(self, name)
            if not isinstance(value, int) or value <= 0:
                raise GradingError(
                    f"sandbox limit {name} must be a positive integer, got {value!r}"
                )

    def prlimit(self) -> list[str]:
        """``prlimit`` options that set these limits (soft = hard)."""
        return [
            f"--as={self.memory}",
            f"--nproc={self.processes}",
            f"--fsize={self.file_size}",
            f"--cpu={self.cpu_seconds}",
            f"--nofile={self.open_files}",
            "--core=0",
        ]


#: What a kernel may not change even as root: these decide what the sandbox sees.
_SYSTEM = ("/usr", "/etc")
_LINKED = ("/bin", "/sbin", "/lib", "/lib64", "/lib32", "/libx32")


def _is_root() -> bool:
    return os.geteuid() == 0


def kernel_uid() -> int | None:
    """A fresh unprivileged user id for one kernel when the grader is root, else ``None``.

    Each kernel gets its own, so that its process limit counts its processes
    only and no kernel can signal or write another's files.
    """
    return 200_000 + secrets.randbelow(800_000) if _is_root() else None


def _inside(path: Path, folders: Sequence[Path]) -> bool:
    return any(path == f or path.is_relative_to(f) for f in folders)


def _import_roots(hide: Sequence[Path]) -> list[Path]:
    """Folders the kernel imports from, read-only; none inside a hidden folder.

    A source checkout on the import path (an editable install) contributes
    only its ``labkit`` package and ``models`` folder: its ``solutions/`` and
    ``exercises/`` stay outside the sandbox, and so does the instructor's part
    (``instructor/``, the hidden checks).
    """
    import labkit

    package = Path(labkit.__file__).resolve().parent
    roots: set[Path] = set()
    for p in (sys.prefix, sys.exec_prefix, sys.base_prefix, sys.base_exec_prefix):
        roots.add(Path(p).absolute())
        roots.add(Path(p).resolve())
    roots.add(Path(sys.executable).resolve().parent.parent)
    # sys.path[0] is the grader's script folder or working folder, never the kernel's
    for entry in sys.path[1:]:
        if not entry or not Path(entry).is_dir():
            continue
        path = Path(entry).resolve()
        if (path / "pyproject.toml").is_file() and (path / "labkit").is_dir():
            continue  # a labkit checkout: only the package in use (below) and its models
        if (path / "pyproject.toml").is_file() and (path / "labkit_instructor").is_dir():
            continue  # the instructor's part (an editable install): hidden checks, never shown
        roots.add(path)
    roots.add(package)
    if (package.parent / "models").is_dir():
        roots.add(package.parent / "models")
    hide = [Path(h).resolve() for h in hide]
    kept = sorted(r for r in roots if not _inside(r, hide) and not _inside(r, [Path("/usr")]))
    # a folder inside another kept folder is bound with it
    return [r for r in kept if not any(r != o and r.is_relative_to(o) for o in kept)]


#: Folders of the package in use a kernel never sees: a wheel's worked solutions.
_PACKAGE_HIDDEN = ("_solutions",)


def _shadowed(roots: Sequence[Path]) -> list[Path]:
    """Folders inside the import roots to empty: other labkit copies, the instructor's part.

    A second ``labkit`` in sight (an editable install's data folder in
    site-packages, an older wheel) holds the answers unmasked and, from a
    wheel, the worked solutions; an installed ``labkit_instructor`` holds the
    hidden checks, references, rubrics and solutions. The package in use
    keeps its code, not its ``_solutions``.
    """
    import site

    import labkit

    package = Path(labkit.__file__).resolve().parent
    out = [package / name for name in _PACKAGE_HIDDEN if (package / name).is_dir()]
    places = [*sys.path, *site.getsitepackages(), site.getusersitepackages()]
    for place in places:
        for name in ("labkit", "labkit_instructor"):
            other = Path(place or ".").absolute() / name
            if not other.is_dir():
                continue
            other = other.resolve()
            seen = any(other.is_relative_to(r) for r in roots)
            if seen and other != package and not package.is_relative_to(other):
                out.append(other)
    return sorted(set(out))


def _ancestors(paths: Sequence[Path]) -> list[Path]:
    """Folders to create (mode 0755) so that a kernel of another user id can reach ``paths``."""
    out: list[Path] = []
    for path in paths:
        for parent in reversed(path.parents):
            if parent != Path("/") and parent not in out and parent != Path("/tmp"):
                out.append(parent)
    return out


def command(
    exe: str,
    work: Path,
    hide: Sequence[Path] = (),
    limits: Limits | None = None,
    uid: int | None = None,
    binds: Sequence[tuple[Path, Path]] = (),
) -> list[str]:
    """The command prefix that runs a process in the sandbox (see the module docstring).

    Parameters
    ----------
    exe
        The ``bwrap`` to run.
    work
        The kernel's work folder: its only writable place besides ``/tmp``.
    hide
        Folders the kernel must never see (the submissions, the gradebook).
    limits
        Resource limits (default :class:`Limits`).
    uid
        The kernel's user id when the grader is root (:func:`kernel_uid`).
    binds
        ``(source, target)`` files to bind read-only over files the kernel
        sees (:func:`labkit.grading.masks.write_masks`: the exercise's masks).
        A target outside the folders bound is an error, not a silent no-op.
    """
    limits = limits or Limits()
    work = Path(work).resolve()
    args = [exe, "--unshare-pid", "--unshare-net", "--unshare-ipc", "--unshare-uts"]
    args += ["--unshare-cgroup-try", "--die-with-parent", "--new-session"]
    if uid is None:  # not root: a user namespace of our own, every capability dropped
        args += ["--unshare-user", "--disable-userns", "--cap-drop", "ALL"]
    else:  # root: keep only what dropping to the kernel's own user id needs
        args += ["--cap-drop", "ALL"]
        args += ["--cap-add", "CAP_SETUID", "--cap-add", "CAP_SETGID", "--cap-add", "CAP_SETPCAP"]
    # ipykernel polls its parent's pid, which reads as 1 in the new PID namespace: say so.
    args += ["--setenv", "JPY_PARENT_PID", "1"]
    for folder in _SYSTEM:
        if Path(folder).is_dir():
            args += ["--ro-bind", folder, folder]
    for link in _LINKED:
        path = Path(link)
        if path.is_symlink():
            args += ["--symlink", os.readlink(path), link]
        elif path.is_dir():
            args += ["--ro-bind", link, link]
    args += ["--dev", "/dev", "--proc", "/proc", "--size", str(limits.tmp_size), "--tmpfs", "/tmp"]
    roots = _import_roots(hide)
    for folder in _ancestors([*roots, work]):
        if not _inside(folder, [Path(s) for s in _SYSTEM]):
            args += ["--perms", "0755", "--dir", str(folder)]
    for root in roots:
        args += ["--ro-bind", str(root), str(root)]
    for folder in sorted({Path(h).resolve() for h in hide} | set(_shadowed(roots))):
        if any(folder.is_relative_to(r) for r in roots):
            args += ["--tmpfs", str(folder)]  # inside something bound: emptied
    for source, target in binds:
        target = Path(target).resolve()
        if not any(target.is_relative_to(r) for r in [*roots, *map(Path, _SYSTEM)]):
            raise SandboxError(f"cannot mask {target}: the sandbox does not show that file")
        args += ["--ro-bind", str(Path(source).resolve()), str(target)]
    args += ["--bind", str(work), str(work), "--chdir", str(work)]
    args += ["prlimit", *limits.prlimit(), "--"]
    if uid is not None:
        args += ["setpriv", f"--reuid={uid}", f"--regid={uid}", "--clear-groups"]
        args += ["--inh-caps=-all", "--bounding-set=-all", "--no-new-privs", "--"]
    return args


def prepare(work: Path, uid: int | None) -> None:
    """Give the kernel's user id its work folder (root grader); a no-op otherwise."""
    if uid is None:
        return
    for path in [work, *Path(work).rglob("*")]:
        os.chown(path, uid, uid, follow_symlinks=False)
    # bubblewrap, as root without capabilities, must still enter it to start there
    os.chmod(work, 0o711)


@functools.lru_cache(maxsize=1)
def available() -> str | None:
    """The path of a ``bwrap`` that can start a process in this sandbox here, else ``None``."""
    exe = shutil.which("bwrap")
    if exe is None:
        return None
    work = Path(_tempdir())
    try:
        uid = kernel_uid()
        prepare(work, uid)
        probe = subprocess.run(
            [*command(exe, work, uid=uid), "true"], capture_output=True, timeout=60, check=False
        )
    except (OSError, subprocess.SubprocessError):
        return None
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return exe if probe.returncode == 0 else None


def _tempdir() -> str:
    import tempfile

    return tempfile.mkdtemp(prefix="labkit-sandbox-")


_SELF_TEST = r"""
import ctypes, json, os, resource, socket, sys
hidden = json.loads(sys.argv[1])
out = {}
try:
    open(os.path.join(sys.prefix, ".labkit-write-test"), "w")
    out["write_prefix"] = True
except OSError:
    out["write_prefix"] = False
libc = ctypes.CDLL(None, use_errno=True)
MS_REMOUNT, MS_BIND = 32, 4096
out["remount"] = libc.mount(None, sys.prefix.encode(), None, MS_REMOUNT | MS_BIND, None) == 0
out["seen"] = [h for h in hidden if os.path.exists(h) and (not os.path.isdir(h) or os.listdir(h))]
out["interfaces"] = [name for _, name in socket.if_nameindex()]
status = dict(l.split(":", 1) for l in open("/proc/self/status").read().splitlines() if ":" in l)
out["caps"] = int(status["CapEff"].strip(), 16)
out["uid"] = os.getuid()
out["limits"] = {
    n: resource.getrlimit(getattr(resource, "RLIMIT_" + n.upper()))[1]
    for n in ("as", "nproc", "fsize", "cpu", "nofile", "core")
}
print(json.dumps(out))
"""


def self_test(hide: Sequence[Path] = (), limits: Limits | None = None) -> None:
    """Prove the sandbox in a real one: read-only system, hidden folders, no network, limits.

    Raises
    ------
    SandboxError
        Naming what does not hold, and what to do (install bubblewrap, allow
        user namespaces, or grade with ``--no-sandbox`` knowing what that exposes).
    """
    limits = limits or Limits()
    exe = available()
    if exe is None:
        raise SandboxError(
            "no working bubblewrap sandbox here (`bwrap` is missing or cannot create its "
            "namespaces: Debian/Ubuntu `apt-get install bubblewrap`; in Docker allow user "
            "namespaces; on Ubuntu 24.04 allow bwrap in AppArmor). Grading untrusted notebooks "
            "without one lets a kernel read other submissions and change the batch: pass "
            "--no-sandbox only for trusted work (docs/grading.md, section 4)"
        )
    work = Path(_tempdir())
    # what it is told to hide, and what it always hides: other labkit copies, the solutions
    hidden = [str(Path(h).resolve()) for h in hide]
    hidden += [str(p) for p in _shadowed(_import_roots(hide))]
    try:
        uid = kernel_uid()
        prepare(work, uid)
        run = subprocess.run(
            [
                *command(exe, work, hide, limits, uid),
                sys.executable,
                "-I",
                "-c",
                _SELF_TEST,
                json.dumps(hidden),
            ],
            capture_output=True,
            text=True,
            timeout=120,
            check=False,
        )
    finally:
        shutil.rmtree(work, ignore_errors=True)
    try:
        found = json.loads(run.stdout.strip().splitlines()[-1])
    except (ValueError, IndexError):
        raise SandboxError(
            f"the sandbox's self-test did not run (exit {run.returncode}): "
            f"{run.stderr.strip()[-300:]}"
        ) from None
    want = {
        "as": limits.memory,
        "nproc": limits.processes,
        "fsize": limits.file_size,
        "cpu": limits.cpu_seconds,
        "nofile": limits.open_files,
        "core": 0,
    }
    wrong = []
    if found["write_prefix"]:
        wrong.append("the interpreter's folder is writable")
    if found["remount"]:
        wrong.append("a read-only folder could be remounted read-write")
    if found["seen"]:
        wrong.append(f"hidden folders are visible: {', '.join(found['seen'])}")
    if found["interfaces"] != ["lo"]:
        wrong.append(f"network interfaces {found['interfaces']} (want loopback only)")
    if found["caps"]:
        wrong.append(f"the kernel holds capabilities ({found['caps']:#x})")
    if uid is not None and found["uid"] != uid:
        wrong.append(f"the kernel runs as uid {found['uid']}, not its own {uid}")
    off = [k for k, v in want.items() if found["limits"].get(k) != v]
    if off:
        wrong.append(f"limits not in force: {', '.join(off)}")
    if wrong:
        raise SandboxError("the sandbox's self-test failed: " + "; ".join(wrong))
