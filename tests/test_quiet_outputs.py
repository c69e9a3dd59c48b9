"""No stray values under a course cell: a cell never ends in a call whose result means nothing.

``Session.set_mocap``, ``set_param``, ``push`` and ``call`` return the command's
sequence number (for code that waits on it); a notebook cell ending in one
would print it (``Out[4]: 2`` in S2.2). Read from the committed notebooks
with ``ast``: every course, solution and exercise notebook, both editions.
"""

from __future__ import annotations

import ast
from pathlib import Path

import nbformat
import pytest

REPO = Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted(
    p
    for folder in ("notebooks", "solutions", "exercises")
    for p in (REPO / folder).rglob("*.ipynb")
)
#: Session commands: they return a sequence number, not something to read.
COMMANDS = {"set_mocap", "set_param", "push", "call", "pause", "resume", "reset", "step"}


def _stray(source: str) -> str | None:
    try:
        tree = ast.parse(source)
    except SyntaxError:  # IPython magics: not ours to judge
        return None
    last = tree.body[-1] if tree.body else None
    if isinstance(last, ast.Expr) and isinstance(last.value, ast.Call):
        func = last.value.func
        if (
            isinstance(func, ast.Attribute)
            and func.attr in COMMANDS
            and "session" in ast.unparse(func)
        ):
            return ast.unparse(last)
    return None


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.relative_to(REPO).as_posix())
def test_no_cell_ends_in_a_session_command(path: Path) -> None:
    nb = nbformat.read(path, as_version=4)
    found = []
    for cell in nb.cells:
        if cell.cell_type == "code":
            # A trailing ";" is IPython's "show nothing": ast drops it, so look at the text.
            stray = _stray(cell.source)
            if (
                stray
                and not cell.source.split("#")[0].rstrip().endswith(";")
                and not any(
                    line.split("  #")[0].rstrip().endswith(";")
                    for line in cell.source.splitlines()[-1:]
                )
            ):
                found.append(stray)
    assert not found, f"{path.name}: cells that print a command number: {found}"


def test_the_check_finds_a_stray_value() -> None:
    assert _stray('lab.session.set_mocap("target", pos=[0, 0, 1])') is not None
    assert _stray('x = lab.session.set_mocap("target")') is None
