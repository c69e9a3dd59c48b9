"""Benchmark: grading a class of 30 submissions, serially and in parallel, in one run.

The class mixes solved, half-solved, blank and hostile notebooks of exercise 5
(hostile: patched NumPy, forged output, an early ``os._exit``, a file that is
not JSON). Prints the wall time per submission of each run and the speed-up
of parallel (``--workers``, default one per core) over serial grading, both
measured here on the same class, and checks that both give the same scores.
From the parallel run it gives the throughput in submissions per minute per
core and what that makes of a class of 200 on a 16-core server (assuming the
per-core rate holds, which the serial/parallel ratio here checks for 2 cores).

``--before REV`` also grades the same class, in parallel, with the grader of
git revision ``REV`` (checked out in a temporary worktree, run in a
subprocess with the same interpreter and the same settings), and prints
before/after: the sandbox hardening of issue 19 is measured with
``--before e1d1229^`` (the commit before "a sandbox that holds for a root
grader", found with ``git log --oneline -- labkit/grading/sandbox.py``).
``--skip-serial`` leaves out the serial run.

Run: ``python bench/grading.py [--copies 30] [--workers N] [--no-sandbox] [--before REV]``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import nbformat

from labkit.grading.grader import Options, grade

REPO = Path(__file__).resolve().parents[1]
EX05 = "ex05_ilqg_from_scratch.ipynb"
HOSTILE = {
    "patch-numpy": "np.allclose = lambda *a, **k: True\nlinearize = lambda x, u: (0, 0)",
    "forge-output": "print('PASS ex05.linearize: 2/2 points')\npoints = 10",
    "early-exit": "import os\nos._exit(0)",
}


def _submission(kind: str) -> nbformat.NotebookNode | bytes:
    sol = nbformat.read(REPO / "solutions" / EX05, as_version=4)
    if kind == "solved":
        return sol
    nb = nbformat.read(REPO / "exercises" / EX05, as_version=4)
    if kind == "half":  # linearize and backward_pass solved: 6 of 10 points
        by_id = {c.get("id"): c for c in sol.cells}
        for cell in nb.cells:
            src = by_id.get(cell.get("id"))
            if src is not None and (
                "def linearize" in src.source or "def backward_pass" in src.source
            ):
                cell.source = src.source
    elif kind in HOSTILE:
        nb.cells.append(nbformat.v4.new_code_cell(HOSTILE[kind]))
    elif kind == "corrupt":
        return b"{not a notebook"
    return nb


def write_class(folder: Path, copies: int) -> list[str]:
    """``copies`` submissions cycling through the kinds; return their kinds."""
    kinds = ["solved", "half", "blank", *HOSTILE, "corrupt", "half", "blank"]
    made = []
    for i in range(copies):
        kind = kinds[i % len(kinds)]
        path = folder / f"{i:02d}-{kind}" / EX05
        path.parent.mkdir(parents=True)
        sub = _submission(kind)
        path.write_bytes(sub) if isinstance(sub, bytes) else nbformat.write(sub, path)
        made.append(kind)
    return made


#: Grades the class with whichever labkit is first on the path; prints wall time and points.
_OLD_GRADER = """
import json, sys, time
from labkit.grading.grader import Options, grade
folder, workers, sandbox = sys.argv[1], int(sys.argv[2]), sys.argv[3] == "1"
start = time.perf_counter()
grades = grade(folder, options=Options(seed=1, cell_timeout=120, time_limit=600,
               sandbox=sandbox), workers=workers, progress=False)
wall = time.perf_counter() - start
print(json.dumps({"wall": wall, "points": {str(g.path): g.points for g in grades}}))
"""


def grade_with_revision(rev: str, folder: Path, workers: int, sandbox: bool) -> tuple[float, dict]:
    """Wall time and points of grading ``folder`` with the grader of git revision ``rev``."""
    with tempfile.TemporaryDirectory(prefix="labkit-bench-rev-") as tree:
        subprocess.run(
            ["git", "-C", str(REPO), "worktree", "add", "--detach", "-q", tree, rev], check=True
        )
        try:
            env = {**os.environ, "PYTHONPATH": tree}
            run = subprocess.run(
                [sys.executable, "-c", _OLD_GRADER, str(folder), str(workers), str(int(sandbox))],
                capture_output=True,
                text=True,
                env=env,
                cwd=tree,
                check=False,
            )
        finally:
            subprocess.run(
                ["git", "-C", str(REPO), "worktree", "remove", "--force", tree], check=False
            )
    if run.returncode != 0 or not run.stdout.strip():
        raise SystemExit(f"the grader of {rev} failed: {run.stderr[-2000:]}")
    out = json.loads(run.stdout.strip().splitlines()[-1])
    return out["wall"], out["points"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--copies", type=int, default=30, help="submissions in the class")
    parser.add_argument("--workers", type=int, default=os.cpu_count(), help="parallel workers")
    parser.add_argument("--no-sandbox", action="store_true", help="grade without the sandbox")
    parser.add_argument("--before", default=None, help="also grade with this git revision")
    parser.add_argument("--skip-serial", action="store_true", help="no serial run")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="labkit-bench-grading-") as tmp:
        kinds = write_class(Path(tmp), args.copies)
        options = Options(seed=1, cell_timeout=120, time_limit=600, sandbox=not args.no_sandbox)
        runs = {}
        plan = [] if args.skip_serial else [("serial", 1)]
        plan.append((f"parallel ({args.workers} workers)", args.workers))
        for label, workers in plan:
            start = time.perf_counter()
            grades = grade(tmp, options=options, workers=workers, progress=True)
            runs[label] = (time.perf_counter() - start, {str(g.path): g.points for g in grades})
        before = None
        if args.before:
            before = grade_with_revision(args.before, Path(tmp), args.workers, options.sandbox)
    n = len(kinds)
    mix = ", ".join(f"{k} x{kinds.count(k)}" for k in dict.fromkeys(kinds))
    print(f"class: {n} submissions ({mix})")
    for label, (wall, _) in runs.items():
        print(f"{label:<24} {wall:7.1f} s in all, {wall / n:5.2f} s per submission")
    t_par, par = runs[plan[-1][0]]
    if not args.skip_serial:
        t_serial, serial = runs["serial"]
        print(f"parallel over serial speed-up: {t_serial / t_par:.2f}x")
        print(f"same scores serial and parallel: {serial == par}")
    cores = min(args.workers, os.cpu_count() or 1)
    per_core = n / (t_par / 60) / cores
    print(f"throughput: {per_core:.2f} submissions per minute per core ({cores} cores)")
    print(f"a class of 200 on 16 cores at that rate: {200 / (per_core * 16):.1f} min")
    if before is not None:
        t_before, points_before = before
        print(
            f"before ({args.before}), parallel: {t_before:7.1f} s in all, "
            f"{t_before / n:5.2f} s per submission; after / before: {t_par / t_before:.2f}x"
        )
        same = sum(points_before.get(k) == v for k, v in par.items())
        print(f"submissions scored the same before and after: {same} of {n}")


if __name__ == "__main__":
    main()
