"""The public inputs of a split exercise and the worked solution's results on them.

The students' self-checks compare their output on the public inputs with
the worked solution's; the student's package holds these results, never the
code that computes them. :func:`public_results` runs the worked solution
(``solutions/exNN_*.ipynb``, its check cells left out) in a fresh kernel in
fast mode, then each probe on the public inputs (the hidden drawers' draw on
:data:`labkit.grading.registry.PUBLIC_SEED`), as the grader runs probes;
:func:`write_public` stores them in ``labkit/grading/checks/exNN.json``.
``python -m labkit.grading generate`` calls it for every split exercise.
"""

from __future__ import annotations

import copy
import json
import secrets
import tempfile
from pathlib import Path
from typing import Any

import nbformat

from labkit.grading.generate import CHECK_TAG, COMMAND, read_notebook, tags
from labkit.grading.grader import _PROBE_CELL, _probe_result, probes_of
from labkit.grading.kernel import cell_error, execute
from labkit.grading.registry import (
    PUBLIC_SEED,
    GradingError,
    get_exercise,
    public_file,
)


def public_results(exercise: str, solution: Path, timeout: float = 300.0) -> dict[str, Any]:
    """``{"probes": {name: {"inputs": ..., "expected": ...}}}`` of the worked ``solution``.

    Raises
    ------
    GradingError
        When the exercise is not split, its hidden part is not loaded, or the
        worked solution fails a probe on the public inputs.
    """
    ex = get_exercise(exercise)
    if not ex.split:
        raise GradingError(f"{exercise} is not split: its self-checks run its judges")
    if not ex.hidden_loaded:
        raise GradingError(f"{exercise}: the hidden part is not loaded (labkit_instructor)")
    nb = copy.deepcopy(read_notebook(solution))
    nb.cells = [c for c in nb.cells if c.cell_type == "code" and CHECK_TAG not in tags(c)]
    token = f"@@labkit-public-{secrets.token_hex(8)}@@"
    probes = [(p, p.drawn_public()) for p in probes_of(ex)]
    first = len(nb.cells)
    for p, inputs in probes:
        source = _PROBE_CELL.format(ex=ex.id, probe=p.name, inputs=json.dumps(inputs), token=token)
        nb.cells.append(nbformat.v4.new_code_cell(source))
    with tempfile.TemporaryDirectory(prefix="labkit-public-") as cwd:
        done = execute(nb, Path(cwd), timeout, fast=True, keep=token)
    for cell in done.nb.cells[:first]:
        err = cell_error(cell)
        if err:
            raise GradingError(f"{solution.name}: cell {cell.get('id')} raised {err[0]}: {err[1]}")
    out: dict[str, Any] = {}
    for k, (p, inputs) in enumerate(probes):
        probed = _probe_result(done.nb.cells[first + k], token)
        if "output" not in probed:
            raise GradingError(
                f"{solution.name}: the worked solution fails probe {p.name} on the public "
                f"inputs: {probed.get('error')}"
            )
        out[p.name] = {"inputs": inputs, "expected": probed["output"]}
    return {
        "exercise": ex.id,
        "about": (
            f"The public inputs of {ex.id}'s self-checks and the worked solution's results on "
            f"them (seed {PUBLIC_SEED}). Written by `{COMMAND}`; do not edit."
        ),
        "probes": out,
    }


def public_text(results: dict[str, Any]) -> str:
    """The stored form of :func:`public_results` (stable JSON, one probe a block)."""
    return json.dumps(results, indent=1, sort_keys=True) + "\n"


def write_public(
    exercise: str, solution: Path, *, check: bool = False, timeout: float = 300.0
) -> Path | None:
    """Store ``exNN.json`` beside the public part; the path when it changed (or is stale).

    With ``check``, nothing is written: the path is returned when the stored
    file differs from what generation would write.
    """
    path = public_file(exercise)
    results = public_results(exercise, solution, timeout)
    old = json.loads(path.read_text(encoding="utf-8")) if path.is_file() else None
    if old is not None and _same(old, results):
        return None  # a rerun on another machine may differ in the last bits: kept
    text = public_text(results)
    if not check:
        path.write_text(text, encoding="utf-8")
    return path


def _same(a: Any, b: Any) -> bool:
    """Equal structure and text, numbers equal to within 1e-9 of their size."""
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, list):
        return isinstance(b, list) and len(a) == len(b) and all(map(_same, a, b))
    if isinstance(a, bool) or not isinstance(a, int | float):
        return a == b and type(a) is type(b)
    return (
        isinstance(b, int | float)
        and not isinstance(b, bool)
        and abs(a - b) <= 1e-9 * max(1.0, abs(a), abs(b))
    )
