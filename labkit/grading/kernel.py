"""Running a notebook in a real Jupyter kernel (nbclient), shared by generation and grading."""

from __future__ import annotations

import os
from pathlib import Path

import nbformat

from labkit.grading.registry import GradingError

#: Kernel used for every run: the grader's own environment, which has labkit.
KERNEL_NAME = "python3"


def kernel_env(fast: bool | None) -> dict[str, str]:
    """The kernel's environment: this process's, ``LABKIT_FAST`` set when ``fast`` is given."""
    env = dict(os.environ)
    if fast is not None:
        env["LABKIT_FAST"] = "1" if fast else "0"
    env.setdefault("MPLBACKEND", "Agg")  # figures are not needed, only the namespace
    return env


def execute(
    nb: nbformat.NotebookNode, cwd: Path, timeout: float, fast: bool | None = None
) -> tuple[nbformat.NotebookNode, str | None]:
    """Execute ``nb`` in place in a fresh kernel, running on after cells that raise.

    A cell that runs past ``timeout`` seconds is interrupted and recorded as
    an error (``CellTimeoutError``); the next cells still run.

    Returns
    -------
    nb, fatal
        The executed notebook and ``None``, or a one-line reason when the
        kernel died or could not start (the outputs so far are kept).
    """
    from nbclient import NotebookClient
    from nbclient.exceptions import DeadKernelError

    client = NotebookClient(
        nb,
        timeout=int(timeout),
        kernel_name=KERNEL_NAME,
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
    try:
        client.execute(env=kernel_env(fast))
    except DeadKernelError as exc:
        return nb, f"the kernel died ({str(exc).strip() or 'DeadKernelError'})"
    except RuntimeError as exc:  # e.g. the kernel did not start
        return nb, f"the kernel failed ({exc})"
    except Exception as exc:  # pragma: no cover - nbclient internals
        if type(exc).__name__ in ("NoSuchKernel",):
            raise GradingError(f"no Jupyter kernel {KERNEL_NAME!r}: install ipykernel") from exc
        return nb, f"{type(exc).__name__}: {exc}"
    return nb, None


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
