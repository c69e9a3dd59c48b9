"""Running a notebook in a real Jupyter kernel (nbclient), shared by generation and grading.

The kernel is started in its own process group (jupyter_client does this on
POSIX), optionally inside a sandbox (:mod:`labkit.grading.sandbox`), and a
watchdog kills that whole group at a hard wall-clock limit: a loop that
ignores signals costs at most the limit, once.
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import signal
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import nbformat

from labkit.grading.registry import GradingError

#: Kernel used for every run: the grader's own environment, which has labkit.
KERNEL_NAME = "python3"
#: Characters of output kept per cell; past it only lines starting with ``keep`` are kept.
MAX_CELL_OUTPUT = 1_000_000


@dataclass
class Execution:
    """The outcome of running a notebook.

    Attributes
    ----------
    nb
        The notebook with the outputs so far.
    fatal
        ``None``, or why the run stopped early (kernel died, timed out).
    timed_out
        True when the hard wall-clock limit killed the kernel.
    seconds
        Wall time of the run.
    """

    nb: nbformat.NotebookNode
    fatal: str | None
    timed_out: bool
    seconds: float


def kernel_env(fast: bool | None, extra: dict[str, str] | None = None) -> dict[str, str]:
    """The kernel's environment: this process's, ``LABKIT_FAST`` set when ``fast`` is given."""
    env = dict(os.environ)
    if fast is not None:
        env["LABKIT_FAST"] = "1" if fast else "0"
    env.setdefault("MPLBACKEND", "Agg")  # figures are not needed, only the namespace
    env.update(extra or {})
    return env


def _kill_group(km) -> None:
    """SIGKILL the kernel's whole process group (the kernel and anything it started)."""
    pgid = getattr(getattr(km, "provisioner", None), "pgid", None)
    try:
        if pgid:
            os.killpg(pgid, signal.SIGKILL)
        elif km.has_kernel:
            km.provisioner.process.kill()
    except (ProcessLookupError, PermissionError, AttributeError):
        pass  # already gone
    process = getattr(getattr(km, "provisioner", None), "process", None)
    with contextlib.suppress(Exception):  # reap it, so no zombie is left per submission
        process.wait(timeout=5)


def execute(
    nb: nbformat.NotebookNode,
    cwd: Path,
    timeout: float,
    fast: bool | None = None,
    *,
    limit: float | None = None,
    env: dict[str, str] | None = None,
    wrapper: Sequence[str] = (),
    keep: str | None = None,
    owner: int | None = None,
) -> Execution:
    """Execute ``nb`` in place in a fresh kernel, running on after cells that raise.

    Parameters
    ----------
    nb
        The notebook (its outputs are replaced).
    cwd
        The kernel's working directory.
    timeout
        Per-cell seconds: a cell past it is interrupted (``CellTimeoutError``)
        and the next cells still run.
    fast
        ``LABKIT_FAST`` for the kernel (``None``: inherited).
    limit
        Hard wall-clock seconds for the whole run; past it the kernel's
        process group is killed.
    env
        Extra environment variables for the kernel.
    wrapper
        A command prefix for the kernel (the sandbox); the kernel then talks
        over Unix sockets in ``cwd`` instead of TCP.
    keep
        Past :data:`MAX_CELL_OUTPUT` characters of a cell's output, only its
        errors and the stream lines that start with ``keep`` (the grader's
        probe token) are kept, so a flood of output cannot fill the
        grader's memory.
    owner
        The user id the sandboxed kernel runs as (a root grader's): it is
        given the connection file.
    """
    from jupyter_client.manager import AsyncKernelManager

    class _Manager(AsyncKernelManager):
        def format_kernel_cmd(self, extra_arguments=None):
            if owner is not None:  # written by now, readable by its writer only
                os.chown(self.connection_file, owner, owner)
            return [*wrapper, *super().format_kernel_cmd(extra_arguments)]

    km = _Manager(kernel_name=KERNEL_NAME)
    if wrapper:
        km.transport = "ipc"
        km.ip = str(Path(cwd) / ".kernel")
        km.connection_file = str(Path(cwd) / ".kernel.json")
        # A SIGINT to the process group would reach bubblewrap and end the sandbox: ask the
        # kernel to interrupt itself instead.
        km.kernel_spec.interrupt_mode = "message"
    start = time.perf_counter()
    fatal, expired = asyncio.run(_execute(nb, km, cwd, timeout, kernel_env(fast, env), limit, keep))
    if expired:
        fatal = f"timed out after {limit:g} s"
    return Execution(nb, fatal, expired, time.perf_counter() - start)


def _capped_client():
    """nbclient's client, keeping at most :data:`MAX_CELL_OUTPUT` characters a cell."""
    from nbclient import NotebookClient

    class CappedClient(NotebookClient):
        keep: str | None = None
        sizes: dict[int, int]

        def output(self, outs, msg, display_id, cell_index):
            content = msg.get("content", {})
            size = len(str(content.get("text", ""))) + len(str(content.get("data", "")))
            self.sizes = getattr(self, "sizes", {})
            self.sizes[cell_index] = self.sizes.get(cell_index, 0) + size
            if self.sizes[cell_index] <= MAX_CELL_OUTPUT or msg["msg_type"] == "error":
                return super().output(outs, msg, display_id, cell_index)
            text = content.get("text", "") if msg["msg_type"] == "stream" else ""
            wanted = [ln for ln in text.splitlines(True) if self.keep and ln.startswith(self.keep)]
            if not wanted:
                return None
            msg = {**msg, "content": {**content, "text": "".join(wanted)}}
            return super().output(outs, msg, display_id, cell_index)

    return CappedClient


async def _execute(
    nb, km, cwd: Path, timeout: float, env: dict, limit: float | None, keep: str | None = None
):
    """Run the notebook; past ``limit`` kill the kernel's group and cancel. -> (fatal, expired)."""
    from nbclient.exceptions import DeadKernelError

    client = _capped_client()(
        nb,
        km=km,
        timeout=int(timeout),
        extra_arguments=["--IPKernelApp.log_level=ERROR"],  # no transport warnings per run
        allow_errors=True,
        interrupt_on_timeout=True,
        error_on_timeout={
            "ename": "CellTimeoutError",
            "evalue": f"the cell ran past {timeout:g} s and was interrupted",
            "traceback": [],
        },
        resources={"metadata": {"path": str(cwd)}},
    )
    client.keep = keep
    task = asyncio.ensure_future(client.async_execute(env=env))
    done, _ = await asyncio.wait({task}, timeout=limit)
    expired = not done
    if expired:
        _kill_group(km)
        task.cancel()
        await asyncio.wait({task}, timeout=10.0)
    fatal = None
    try:
        if task.done() and not task.cancelled():
            task.result()
    except DeadKernelError as exc:
        fatal = f"the kernel died ({str(exc).strip() or 'DeadKernelError'})"
    except Exception as exc:
        if type(exc).__name__ == "NoSuchKernel":
            raise GradingError(f"no Jupyter kernel {KERNEL_NAME!r}: install ipykernel") from exc
        fatal = f"the kernel failed ({type(exc).__name__}: {str(exc).strip()[:200]})"
    finally:
        _kill_group(km)  # nothing the kernel started outlives the run
    return fatal, expired


def cell_error(cell: nbformat.NotebookNode) -> tuple[str, str] | None:
    """``(ename, evalue)`` of a code cell's error output, or ``None``."""
    for out in cell.get("outputs", []):
        if out.get("output_type") == "error":
            return str(out.get("ename", "")), str(out.get("evalue", ""))
    return None


def stream_text(cell: nbformat.NotebookNode, name: str = "stdout") -> str:
    """The text a cell wrote to one stream."""
    return "".join(
        out.get("text", "")
        for out in cell.get("outputs", [])
        if out.get("output_type") == "stream" and out.get("name") == name
    )
