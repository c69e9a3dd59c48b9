"""Checks of exercise 15: diagnose a hidden fault from its evidence (S2.13) (6 points).

The student walks the causal chains on a mystery of :mod:`labkit.faults`
(the fault and the scenario drawn from a seed) and writes the walk down as a
function ``diagnose(lab, result) -> str``. The grader draws mysteries the
student has not seen, runs each once in the student's kernel and asks
``diagnose`` for one name each: one answer per mystery, so every point is a
first-try diagnosis. While ``diagnose`` runs, the routes that look the answer
up instead of finding it (``lab.check``, ``faults.mystery``, building a lab
with a named fault) raise.

| check | points | what |
|---|---|---|
| ``ex15.diagnose`` | 4 | ``diagnose`` names each drawn mystery's fault (a share per name) |
| ``ex15.first_try`` | 2 | the notebook's own mystery: ``lab.check`` right on attempt 1 \
(half on attempt 2) |

Written: ``ex15.q1``, the evidence that decided it, stage by stage (marked by hand).

(Unsplit: this exercise predates the student/instructor split of the checks; its
drawers, judges and rubric are kept apart so that it converts mechanically.)
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

import numpy as np

from labkit.grading.judge import Judge
from labkit.grading.probe import Student
from labkit.grading.registry import Exercise

EX = Exercise("ex15", "Diagnose a hidden fault from its evidence")

#: How many mysteries the grader draws per submission (each costs a few seconds).
MYSTERIES = 4


@contextlib.contextmanager
def _no_lookup() -> Iterator[None]:
    """While the student's ``diagnose`` runs: no answer checks, no labs of a named fault."""
    from labkit import faults

    def refuse(*_args, **_kwargs):
        raise RuntimeError(
            "ex15: diagnose(lab, result) must decide from the evidence; lab.check, "
            "faults.mystery and labs of a named fault are not available while it is graded "
            "(lab.reference() is: the correct controller on the same scenario)"
        )

    saved = (faults.FaultLab.check, faults.mystery, faults.FaultLab.__init__)
    faults.FaultLab.check = refuse  # type: ignore[method-assign]
    faults.mystery = refuse  # type: ignore[assignment]
    faults.FaultLab.__init__ = refuse  # type: ignore[method-assign]
    try:
        yield
    finally:
        faults.FaultLab.check, faults.mystery, faults.FaultLab.__init__ = saved


def draw_mysteries(rng: np.random.Generator) -> dict:
    """Seeds of mysteries nobody has seen (the seeds the notebook suggests are below 1000)."""
    return {"seeds": [int(s) for s in rng.integers(10_000, 2**31 - 1, size=MYSTERIES)]}


#: The self-check's mysteries: four kinds of evidence (replay, contact, target, trace).
PUBLIC_SEEDS = {"seeds": [15, 31, 10, 4]}


@EX.probe(draw_mysteries, public=PUBLIC_SEEDS, timeout=300)
def diagnoses_of(student: Student, seeds: list) -> list:
    """``diagnose(lab, result)`` on each mystery (its answer, or the error it raised)."""
    from labkit import faults

    diagnose = student.function("diagnose")
    out = []
    for seed in seeds:
        lab = faults.mystery(int(seed))
        result = lab.run()
        try:
            with _no_lookup():
                answer = diagnose(lab, result)
        except Exception as exc:  # one mystery's error costs that mystery only
            answer = {"error": f"{type(exc).__name__}: {exc}"}
        finally:
            lab.stop()
        out.append(answer if isinstance(answer, str | dict) else repr(answer))
    return out


def _truth(seed: int) -> str:
    from labkit.faults import draw_mystery

    return draw_mystery(int(seed))[1]


@EX.check("diagnose", points=4, probe=diagnoses_of)
def diagnose_right(j: Judge) -> float | None:
    """diagnose(lab, result) names each drawn mystery's fault ('none' for none)."""
    from labkit.faults import names

    seeds = j.inputs["seeds"]
    answers = j.items(j.output, len(seeds), "the diagnoses")
    wrong = []
    for k, (seed, got) in enumerate(zip(seeds, answers, strict=True)):
        if isinstance(got, dict):
            wrong.append(f"mystery {k + 1}: diagnose raised {got.get('error')}")
        elif got not in ("none", *names()):
            wrong.append(f"mystery {k + 1}: {got!r} is not a fault name (faults.names() or 'none')")
        elif got != _truth(seed):
            wrong.append(f"mystery {k + 1}: {got!r} is not its fault")
    if not wrong:
        return None
    right = len(seeds) - len(wrong)
    if right == 0:
        j.fail("; ".join(wrong))
    return right / len(seeds)


@EX.probe(timeout=120)
def own_mystery(student: Student) -> dict:
    """The notebook's mystery: its seed, the guesses ``lab.check`` counted, the first right one."""
    lab = student.value("lab")
    return {
        "seed": int(student.value("SEED")),
        "attempts": int(getattr(lab, "attempts", 0)),
        "solved_at": getattr(lab, "solved_at", None),
        "lab_seed": int(getattr(lab, "seed", -1)),
    }


@EX.check("first_try", points=2, probe=own_mystery)
def first_try(j: Judge) -> float | None:
    """The notebook's own mystery was diagnosed with lab.check on the first attempt."""
    out = j.output
    if not isinstance(out, dict) or out.get("lab_seed") != out.get("seed"):
        j.fail("`lab` is not faults.mystery(SEED): keep the mystery cell as it is")
    solved = out.get("solved_at")
    if solved is None:
        j.fail(f"lab.check has not confirmed a diagnosis yet ({out.get('attempts')} attempts)")
    if solved == 1:
        return None
    if solved == 2:
        return 0.5
    j.fail(f"right only on attempt {solved}: guessing is not diagnosing")


EX.written(
    "q1",
    "Name, stage by stage along the chain you walked, the evidence that ruled each stage in or "
    "out for your mystery, and the one observation that decided it.",
    "Full marks: the walk is in the notebook's order (the record first: trace against forward "
    "kinematics and the control replay; then the actuators and the control rate; then chain 1 "
    "from the target to the integration; then the disturbance), each stage is settled by a "
    "named piece of evidence with its number (e.g. 'trace_lag = 0, replay exact; ctrl changes "
    "500 times a second; trace target = mocap target; Jacobian check median 0.03; "
    "feedforward/bias = 2.0 -> gravity_twice'), and the deciding observation is the first "
    "stage whose evidence is wrong, not a symptom (a large error, an oscillation) that several "
    "faults share. Half: the right fault with evidence for it but no walk that rules out the "
    "others. None: a metric pattern or a guess.",
)
