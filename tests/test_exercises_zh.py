"""The Chinese exercises: same code, ids and hidden checks as the English ones.

``exercises/zh/X`` is generated from ``solutions/zh/X`` (the twin of
``solutions/X``) by ``python -m labkit.grading generate``. These tests check
that each Chinese exercise has exactly the English exercise's code cells, ids,
order and tags, that it is what generation gives now, that the grader scores a
Chinese hand-in with the same checks (the zh exercise 0, the zh solution full
points), and that the self-check's own lines speak Chinese in a zh notebook.
(That the English exercises, and with them the zh ones, are regenerated
unchanged is checked by ``tests/test_grading.py``, which runs generation.)
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import nbformat
import numpy as np
import pytest

import labkit.i18n as i18n
from labkit.grading import GradingError, SelfCheckFailed, get_exercise, self_check
from labkit.grading import probe as probing
from labkit.grading.generate import (
    HEADER_ID,
    RAISES_TAG,
    read_notebook,
    role,
    tags,
    translated_exercise,
    untouched,
    with_checksum,
)
from labkit.grading.grader import Options, grade, grading_notebook, probes_of
from labkit.grading.handout import Handout, find_handout
from labkit.grading.judge import judge
from labkit.grading.registry import exercise_id_from_path

REPO = Path(__file__).resolve().parents[1]
SOLUTIONS = REPO / "solutions"
EXERCISES = REPO / "exercises"
ENGLISH = sorted(EXERCISES.glob("ex[0-9][0-9]_*.ipynb"))
EX05 = "ex05_ilqg_from_scratch.ipynb"
_CJK = re.compile(r"[\u3400-\u9fff]")


@pytest.fixture(autouse=True)
def _automatic_language(automatic_language):
    """Each test starts with the language chosen automatically (tests/conftest.py)."""


def _shape(nb: nbformat.NotebookNode) -> list[tuple]:
    """Each cell's type, id, tags and generation role, and its source if it is code."""
    return [
        (c.cell_type, c.get("id"), tags(c), role(c), c.source if c.cell_type == "code" else None)
        for c in nb.cells
    ]


def test_every_exercise_and_solution_has_a_chinese_edition() -> None:
    assert len(ENGLISH) == 14
    names = [p.name for p in ENGLISH]
    assert sorted(p.name for p in (EXERCISES / "zh").glob("*.ipynb")) == names
    assert sorted(p.name for p in (SOLUTIONS / "zh").glob("*.ipynb")) == names


@pytest.mark.parametrize("english", ENGLISH, ids=lambda p: p.stem)
def test_chinese_exercise_has_the_english_code_ids_order_and_checks(english: Path) -> None:
    zh_path = EXERCISES / "zh" / english.name
    en, zh = nbformat.read(english, as_version=4), nbformat.read(zh_path, as_version=4)
    assert _shape(zh) == _shape(en)
    ex = exercise_id_from_path(english)
    assert Handout.from_notebook(zh, ex) == Handout.from_notebook(en, ex)
    assert any(RAISES_TAG in tags(c) for c in zh.cells)  # the stubs raise, in both editions
    header = zh.cells[0]
    assert header["id"] == HEADER_ID and _CJK.search(header.source)
    assert f"solutions/zh/{english.name}" in header.source
    assert zh.metadata["labkit"]["exercise"] == ex
    assert zh.metadata["labkit"]["generated_from"] == f"solutions/zh/{english.name}"
    assert untouched(zh_path)
    # the markdown is the translation: the English prose is not there
    prose = [c for c in zh.cells[1:] if c.cell_type == "markdown" and role(c) != "answer"]
    assert all(_CJK.search(c.source) for c in prose if re.search("[A-Za-z]{4,}", c.source))


@pytest.mark.parametrize("english", ENGLISH, ids=lambda p: p.stem)
def test_chinese_exercise_is_what_generation_gives_now(english: Path) -> None:
    """Generation of the zh edition is the committed English exercise plus the zh text."""
    twin = SOLUTIONS / "zh" / english.name
    nb = translated_exercise(twin, read_notebook(SOLUTIONS / english.name), read_notebook(english))
    committed = (EXERCISES / "zh" / english.name).read_text(encoding="utf-8")
    assert with_checksum(nb, english.name) == committed, (
        "exercises/zh is stale: run `python -m labkit.grading generate`"
    )


def test_a_chinese_solution_out_of_step_with_the_english_is_refused(tmp_path: Path) -> None:
    sol = read_notebook(SOLUTIONS / EX05)
    twin = read_notebook(SOLUTIONS / "zh" / EX05)
    code = next(c for c in twin.cells if c.cell_type == "code")
    code.source += "\nx = 1"
    path = tmp_path / "solutions" / "zh" / EX05
    path.parent.mkdir(parents=True)
    nbformat.write(twin, path)
    with pytest.raises(GradingError, match="i18n sync"):
        translated_exercise(path, sol, read_notebook(EXERCISES / EX05))


def test_the_grader_takes_a_chinese_hand_in_as_the_english_handout() -> None:
    """No check cell looks edited and the answers are found, against either handout."""
    zh = read_notebook(EXERCISES / "zh" / EX05)
    ex = get_exercise("ex05")
    probes = [(p, p.inputs(3)) for p in probes_of(ex)]
    for handout in (find_handout("ex05"), find_handout("ex05", EXERCISES / "zh")):
        run, cells, notes, answers = grading_notebook(zh, handout, probes, "@@tok@@")
        assert notes == []
        assert set(answers) == set(ex.questions)
        assert all(a == "*你的答案：*" for a in answers.values())
        assert list(cells) == [p.name for p, _ in probes]


def _namespace(path: Path) -> dict:
    """Run a notebook's code in-process (not its self-checks, plots or prints)."""
    import contextlib
    import io

    ns: dict = {}
    with contextlib.redirect_stdout(io.StringIO()):
        for cell in read_notebook(path).cells:
            if cell.cell_type != "code" or role(cell) or "labkit-check" in tags(cell):
                continue
            if "plt." in cell.source:
                continue
            exec(compile(cell.source, str(path), "exec"), ns)
    return ns


def test_the_chinese_solution_scores_full_on_hidden_inputs_in_process() -> None:
    ns = _namespace(SOLUTIONS / "zh" / EX05)
    ex = get_exercise("ex05")
    total = 0.0
    for p in probes_of(ex):
        inputs = p.inputs(11)
        probed = json.loads(json.dumps(probing.run(p, ns, inputs)))
        for c in ex.checks.values():
            if c.probe is p:
                r = judge(c, inputs, probed)
                assert r.status == "pass", r.line()
                total += r.points
    assert total == sum(c.points for c in ex.checks.values())


def test_grading_the_chinese_exercise_and_solution_in_real_kernels(tmp_path: Path) -> None:
    subs = tmp_path / "subs"
    for who, path in (("li", SOLUTIONS / "zh" / EX05), ("wang", EXERCISES / "zh" / EX05)):
        (subs / who).mkdir(parents=True)
        (subs / who / EX05).write_bytes(path.read_bytes())
    grades = grade(subs, options=Options(seed=5, time_limit=300), workers=2, progress=False)
    by = {g.name.split("/")[0]: g for g in grades}
    points = sum(c.points for c in get_exercise("ex05").checks.values())
    assert by["li"].status == "graded", by["li"].notes
    assert by["li"].points == points, [r.line() for r in by["li"].results]
    assert by["wang"].status == "graded" and by["wang"].points == 0
    assert by["wang"].max_points == points
    assert [r.name for r in by["wang"].results] == list(get_exercise("ex05").checks)
    assert all("not implemented" in r.message for r in by["wang"].results)
    assert by["li"].answers["ex05.q1"] and _CJK.search(by["li"].answers["ex05.q1"])


def _linearize_ns() -> dict:
    from labkit.mpc.analytic import CartPoleAnalytic

    dyn = CartPoleAnalytic()
    return {"linearize": lambda x, u: dyn.derivatives(np.asarray(x), np.asarray(u))}


def test_self_check_lines_speak_chinese_in_a_zh_folder(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys
) -> None:
    (tmp_path / "zh").mkdir()
    monkeypatch.chdir(tmp_path / "zh")  # a kernel started in exercises/zh
    self_check("ex05.linearize", namespace=_linearize_ns())
    out = capsys.readouterr().out
    assert out.startswith("通过 ex05.linearize") and "评分时 2 分" in out, out
    with pytest.raises(
        SelfCheckFailed, match=r"^出错 ex05\.linearize：笔记本中没有定义 `linearize`"
    ):
        self_check("ex05.linearize", namespace={})

    def stub(x, u):
        raise NotImplementedError("ex05: write this part")

    with pytest.raises(SelfCheckFailed, match=r"^未通过 ex05\.linearize：尚未实现.*位于 stub 第"):
        self_check("ex05.linearize", namespace={"linearize": stub})
    monkeypatch.chdir(tmp_path)  # and English elsewhere
    self_check("ex05.linearize", namespace=_linearize_ns())
    assert capsys.readouterr().out.startswith("PASS ex05.linearize on the public inputs")


def test_the_probe_messages_the_self_check_translates_are_the_ones_probes_give() -> None:
    """Each of the probe's own messages matches its pattern and has a Chinese translation."""
    from labkit.grading.selfcheck import PROBE_MESSAGES, WHERE_MESSAGE, translated

    catalogue = i18n.catalogue("zh")
    assert all(key in catalogue for _, key in PROBE_MESSAGES) and WHERE_MESSAGE in catalogue
    p = get_exercise("ex05").checks["ex05.linearize"].probe
    inputs = p.inputs(None)

    def stub(x, u):
        raise NotImplementedError

    given = [
        probing.run(p, ns, inputs)["error"] for ns in ({}, {"linearize": 3}, {"linearize": stub})
    ]
    i18n.set_language("zh")
    for message in given:
        assert _CJK.search(translated(message)), message
    i18n.set_language("en")
    assert [translated(m) for m in given] == given  # English is the text itself
    assert translated("A is transposed") == "A is transposed"  # a judge's message stays
