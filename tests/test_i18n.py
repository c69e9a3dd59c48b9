"""The Chinese edition's machinery: languages, the catalogue, twins, terms and fonts.

The twins of the real notebooks are checked at the end: every English notebook
has a Chinese twin with the same code cells, ids and order, translated from
the current English text with the glossary's terms.
"""

from __future__ import annotations

import ast
import json
import string
from pathlib import Path

import nbformat
import pytest

import labkit.i18n as i18n
from labkit.errors import InvalidInputError, LabkitError
from labkit.i18n import fonts, terms, twins

REPO = Path(__file__).resolve().parents[1]


# --------------------------------------------------------------------------- language


@pytest.fixture(autouse=True)
def _automatic_language(automatic_language):
    """Each test starts with the language chosen automatically (tests/conftest.py)."""


def test_language_comes_from_the_choice_then_the_variable_then_the_folder(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    assert i18n.language() == "en"
    (tmp_path / "zh").mkdir()
    monkeypatch.chdir(tmp_path / "zh")  # a kernel's cwd is its notebook's folder
    assert i18n.language() == "zh"
    monkeypatch.setenv("LABKIT_LANG", "en")
    assert i18n.language() == "en"
    i18n.set_language("zh")
    assert i18n.language() == "zh"


def test_jupyterlab_session_name_names_the_notebook(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("JPY_SESSION_NAME", str(tmp_path / "notebooks" / "zh" / "S2_01.ipynb"))
    assert i18n.language() == "zh"


def test_a_bad_language_is_a_clear_error_and_changes_nothing(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    i18n.set_language("zh")
    with pytest.raises(InvalidInputError, match="unknown language 'fr'.*en, zh"):
        i18n.set_language("fr")
    assert i18n.language() == "zh"
    i18n.set_language(None)
    monkeypatch.setenv("LABKIT_LANG", "klingon")
    with pytest.raises(InvalidInputError, match="LABKIT_LANG"):
        i18n.language()


def test_t_translates_then_fills_fields_and_falls_back_to_english() -> None:
    message = "FAST mode (LABKIT_FAST=1): short runs and small sweeps"
    assert i18n.t(message, lang="en") == message
    assert i18n.t(message, lang="zh") == i18n.catalogue("zh")[message]
    assert i18n.t("not in any catalogue {x}", lang="zh", x=3) == "not in any catalogue 3"


# --------------------------------------------------------------------------- catalogue


def _notebook_code(path: Path) -> list[tuple[str, str]]:
    """The code cells of an English notebook that parse as Python, with where each is."""
    cells = json.loads(path.read_text(encoding="utf-8"))["cells"]
    out = []
    for i, cell in enumerate(cells):
        src = "".join(cell["source"]) if cell["cell_type"] == "code" else ""
        if src and not any(line.lstrip().startswith(("%", "!")) for line in src.splitlines()):
            out.append((src, f"{path.relative_to(REPO)}[cell {i}]"))
    return out


def _literal_messages() -> dict[str, str]:
    """Every string literal labkit or a notebook's code passes to t() or tl(), with where.

    The notebooks' own figure labels and printed lines go through the catalogue
    too: the twins share their code, so the language decides what they print.
    """
    found: dict[str, str] = {}

    def strings(node: ast.AST) -> list[str]:
        if isinstance(node, ast.Constant) and isinstance(node.value, str):
            return [node.value]
        if isinstance(node, ast.IfExp):
            return strings(node.body) + strings(node.orelse)
        return []

    sources = [
        (path.read_text(encoding="utf-8"), str(path.relative_to(REPO)))
        for path in sorted((REPO / "labkit").rglob("*.py"))
    ]
    for folder in ("notebooks", "solutions"):
        for path in sorted((REPO / folder).glob("*.ipynb")):
            sources += _notebook_code(path)
    for source, where in sources:
        for node in ast.walk(ast.parse(source)):
            if (
                isinstance(node, ast.Call)
                and isinstance(node.func, ast.Name)
                and node.func.id in ("t", "tl")
                and node.args
            ):
                for text in strings(node.args[0]):
                    found[text] = f"{where}:{node.lineno}"
    return found


def test_every_message_labkit_translates_is_in_the_chinese_catalogue() -> None:
    messages = _literal_messages()
    assert messages, "no t() calls found: the scan is broken"
    missing = {m: where for m, where in messages.items() if m not in i18n.catalogue("zh")}
    assert not missing, f"add these to labkit/i18n/zh/*.json: {missing}"


def test_each_translation_keeps_the_fields_of_its_english_message() -> None:
    def fields(text: str) -> set[str]:
        return {name for _, name, _, _ in string.Formatter().parse(text) if name}

    for english, chinese in i18n.catalogue("zh").items():
        assert fields(chinese) == fields(english), english
        assert chinese.strip(), english


def test_two_catalogue_files_may_not_translate_one_message(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    fake = tmp_path / "__init__.py"
    (tmp_path / "zh").mkdir()
    for name in ("a", "b"):
        (tmp_path / "zh" / f"{name}.json").write_text(json.dumps({"Reset": name}))
    monkeypatch.setattr(i18n, "__file__", str(fake))
    i18n.catalogue.cache_clear()
    try:
        with pytest.raises(LabkitError, match="'Reset' is translated in another file"):
            i18n.catalogue("zh")
    finally:
        monkeypatch.undo()
        i18n.catalogue.cache_clear()


# --------------------------------------------------------------------------- twins


def _english(folder: Path, cells: list[nbformat.NotebookNode]) -> Path:
    nb = nbformat.v4.new_notebook()
    nb.cells = cells
    for i, cell in enumerate(nb.cells):
        cell["id"] = f"c{i}"
    path = folder / "lesson.ipynb"
    nbformat.write(nb, path)
    return path


@pytest.fixture
def lesson(tmp_path: Path) -> Path:
    return _english(
        tmp_path,
        [
            nbformat.v4.new_markdown_cell("# The planner\n\nA planner re-plans every step."),
            nbformat.v4.new_code_cell("x = 1  # a comment\nprint(x)"),
            nbformat.v4.new_markdown_cell("The damping term keeps steps small."),
        ],
    )


def _translate(twin: Path, texts: dict[str, str]) -> None:
    body = "\n".join(
        f"<!-- labkit-i18n cell={cid} new -->\n{text}\n" for cid, text in texts.items()
    )
    twins.import_text(twin, body)


GOOD = {"c0": "# 规划器\n\n规划器每一步都重新规划。", "c2": "阻尼项让步长保持很小。"}


def test_sync_copies_the_code_and_leaves_markdown_to_translate(lesson: Path) -> None:
    report = twins.sync(lesson)
    twin = twins.twin_path(lesson)
    assert report.created and report.new == ["c0", "c2"] and twin.is_file()
    zh = nbformat.read(twin, as_version=4)
    assert zh.cells[1].source == "x = 1  # a comment\nprint(x)"
    assert any("not translated" in p for p in twins.problems(twin))
    _translate(twin, GOOD)
    assert twins.problems(twin) == []


def test_an_english_edit_without_a_sync_fails_and_sync_names_the_stale_cell(
    lesson: Path,
) -> None:
    twins.sync(lesson)
    twin = twins.twin_path(lesson)
    _translate(twin, GOOD)
    en = nbformat.read(lesson, as_version=4)
    en.cells[2].source += " Too much damping slows tracking."
    nbformat.write(en, lesson)
    assert any("changed since the twin was synced" in p for p in twins.problems(twin))
    report = twins.sync(lesson)
    assert report.stale == ["c2"] and not report.new
    problems = twins.problems(twin)
    assert len(problems) == 1 and "(c2): not translated from the current English" in problems[0]
    assert "stale" in twins.export(twin, only_todo=True)
    _translate(twin, {"c2": "阻尼项让步长保持很小；阻尼太大则跟踪变慢。"})
    assert twins.problems(twin) == []


def test_a_twin_whose_code_ids_or_order_differ_fails(lesson: Path) -> None:
    twins.sync(lesson)
    twin = twins.twin_path(lesson)
    _translate(twin, GOOD)
    zh = nbformat.read(twin, as_version=4)
    zh.cells[1].source = "x = 1  # 注释\nprint(x)"  # a comment translated in the code: forbidden
    nbformat.write(zh, twin)
    assert any("code differs" in p for p in twins.problems(twin))
    zh.cells[1].source = "x = 1  # a comment\nprint(x)"
    zh.cells[0], zh.cells[2] = zh.cells[2], zh.cells[0]
    nbformat.write(zh, twin)
    assert any("order, ids or types differ" in p for p in twins.problems(twin))


def test_untranslated_text_wrong_terms_and_broken_links_fail(lesson: Path) -> None:
    twins.sync(lesson)
    twin = twins.twin_path(lesson)
    _translate(twin, {"c0": "# The planner\n\nA planner re-plans every step."})
    assert any("(c0): no Chinese in it" in p for p in twins.problems(twin))
    _translate(
        twin, {"c0": "# 求解方法\n\n它每一步都重新规划。", "c2": "阻尼项见 [这里](missing.ipynb)。"}
    )
    problems = twins.problems(twin)
    assert any("(c0): the English uses 'planner'; write 规划器" in p for p in problems)
    assert any("link missing.ipynb does not resolve" in p for p in problems)


def test_importing_an_unknown_cell_is_an_error_and_leaves_the_twin_alone(lesson: Path) -> None:
    twins.sync(lesson)
    twin = twins.twin_path(lesson)
    before = twin.read_bytes()
    with pytest.raises(LabkitError, match="no markdown cell with id 'c1'"):
        _translate(twin, {"c0": "好", "c1": "代码单元不能翻译"})
    assert twin.read_bytes() == before
    with pytest.raises(LabkitError, match="no '<!-- labkit-i18n"):
        twins.import_text(twin, "just text")


# --------------------------------------------------------------------------- terms


def test_the_glossary_gives_each_english_term_one_chinese_term() -> None:
    glossary = terms.load()
    assert len(glossary) > 100
    by_english: dict[str, set[str]] = {}
    for term in glossary:
        by_english.setdefault(term.english_core.lower(), set()).add(term.chinese)
    assert all(len(v) == 1 for v in by_english.values())


def test_a_glossary_row_with_two_renderings_is_refused(tmp_path: Path) -> None:
    bad = tmp_path / "glossary.md"
    bad.write_text(
        "| English | 中文 | Not used here | Meaning | Section |\n|---|---|---|---|---|\n"
        "| rollout | 前向仿真 / 展开 |  | m | S2.1 |\n",
        encoding="utf-8",
    )
    with pytest.raises(LabkitError, match="two Chinese renderings"):
        terms.load(bad)


def test_a_rendering_the_glossary_excludes_is_reported() -> None:
    glossary = terms.load()
    out = terms.cell_problems(
        "The receding horizon moves.", "滚动优化的窗口向前移动。", "cell", glossary
    )
    assert any("uses '滚动优化'" in p for p in out)
    assert (
        terms.cell_problems("The receding horizon moves.", "滚动时域向前移动。", "c", glossary)
        == []
    )


# --------------------------------------------------------------------------- fonts


def test_without_a_cjk_font_labels_fall_back_to_english_with_a_hint(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    i18n.set_language("zh")
    monkeypatch.setattr(fonts, "cjk_font", lambda: None)
    fonts._hint_once.cache_clear()
    assert fonts.label_language() == "en"
    assert fonts.use_cjk_font() is None
    assert "fonts-noto-cjk" in capsys.readouterr().err


def test_with_a_cjk_font_matplotlib_draws_chinese_glyphs() -> None:
    if fonts.cjk_font() is None:
        pytest.skip("no CJK font on this machine (CI installs fonts-noto-cjk)")
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import font_manager
    from matplotlib.ft2font import FT2Font

    i18n.set_language("zh")
    family = fonts.use_cjk_font()
    assert matplotlib.rcParams["font.sans-serif"][0] == family
    path = font_manager.findfont(font_manager.FontProperties(family=family))
    face = FT2Font(path)
    assert all(face.get_char_index(ord(ch)) for ch in "阻尼比恢复时间"), "tofu: glyphs missing"


# --------------------------------------------------------------------------- the real twins


@pytest.mark.parametrize(
    "english", twins.english_notebooks(REPO), ids=lambda p: f"{p.parent.name}/{p.name}"
)
def test_every_notebook_has_a_faithful_chinese_twin(english: Path) -> None:
    twin = twins.twin_path(english)
    assert twin.is_file(), f"no Chinese twin; run `labkit i18n sync {english.relative_to(REPO)}`"
    assert twins.problems(twin) == []
