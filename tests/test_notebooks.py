"""Static checks of the course notebooks and the ``labkit course`` machinery.

nbmake runs every notebook (``python -m pytest`` collects ``notebooks/``);
these tests check what running cannot: notebooks are committed without
outputs, are valid nbformat v4, stay thin (they import labkit instead of
defining controllers or planners), start with the shared set-up cell and are
all listed in the course map.
"""

from __future__ import annotations

import argparse
import ast
import os
import re
from pathlib import Path

import nbformat
import pytest

from labkit import course

REPO = Path(__file__).resolve().parents[1]
NOTEBOOKS = REPO / "notebooks"
#: Folders whose notebooks must be committed clean (outputs stripped, valid v4).
CLEAN_FOLDERS = ("notebooks", "exercises", "solutions")
#: The longest ``def`` a course notebook may hold, in lines (a tiny helper is fine).
MAX_DEF_LINES = 6


def _notebooks(folders=CLEAN_FOLDERS) -> list[Path]:
    found: list[Path] = []
    for folder in folders:
        root = REPO / folder
        if root.is_dir():
            found += [
                p for p in sorted(root.rglob("*.ipynb")) if ".ipynb_checkpoints" not in p.parts
            ]
    return found


ALL = _notebooks()
#: The English course notebooks (their Chinese twins in notebooks/zh/ are held to these
#: by tests/test_i18n.py: same code, translated text).
COURSE = [p for p in _notebooks(("notebooks",)) if p.parent == NOTEBOOKS]
SECTIONS = [p for p in COURSE if p.name.startswith("S2_")]


def _ids(paths: list[Path]) -> list[str]:
    return [str(p.relative_to(REPO)) for p in paths]


def _code(cell) -> str:
    """A code cell's source with IPython magics and shell lines commented out."""
    lines = []
    for line in cell.source.splitlines():
        stripped = line.lstrip()
        lines.append("# " + line if stripped.startswith(("%", "!")) else line)
    return "\n".join(lines)


def test_there_are_course_notebooks() -> None:
    assert (NOTEBOOKS / course.INDEX_NOTEBOOK).is_file()
    assert any(p.name.startswith("S2_") for p in COURSE)


@pytest.mark.parametrize("path", ALL, ids=_ids(ALL))
def test_valid_nbformat_v4(path: Path) -> None:
    nb = nbformat.read(path, as_version=nbformat.NO_CONVERT)
    assert nb.nbformat == 4, f"{path.name} is nbformat {nb.nbformat}, want 4"
    nbformat.validate(nb)


@pytest.mark.parametrize("path", ALL, ids=_ids(ALL))
def test_committed_without_outputs(path: Path) -> None:
    nb = nbformat.read(path, as_version=4)
    dirty = [
        i
        for i, cell in enumerate(nb.cells)
        if cell.cell_type == "code" and (cell.get("outputs") or cell.get("execution_count"))
    ]
    assert not dirty, (
        f"{path.relative_to(REPO)} has outputs or execution counts in cells {dirty}; strip them "
        f"with `jupyter nbconvert --clear-output --inplace {path.relative_to(REPO)}`"
    )


@pytest.mark.parametrize("path", COURSE, ids=_ids(COURSE))
def test_notebook_is_thin(path: Path) -> None:
    """Notebooks import labkit and never define controllers, planners or classes."""
    nb = nbformat.read(path, as_version=4)
    code = [_code(c) for c in nb.cells if c.cell_type == "code"]
    assert code, f"{path.name} has no code cell"
    imports_labkit = False
    for i, source in enumerate(code):
        tree = ast.parse(source, filename=f"{path.name}[code cell {i}]")
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and (node.module or "").split(".")[0] == "labkit":
                imports_labkit = True
            if isinstance(node, ast.Import) and any(
                a.name.split(".")[0] == "labkit" for a in node.names
            ):
                imports_labkit = True
            assert not isinstance(node, ast.ClassDef), (
                f"{path.name}: code cell {i} defines class {node.name}; put it in labkit"
            )
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                length = (node.end_lineno or node.lineno) - node.lineno + 1
                assert length <= MAX_DEF_LINES, (
                    f"{path.name}: code cell {i} defines {node.name}() in {length} lines; "
                    f"no code in a notebook duplicates code in labkit (move it there)"
                )
    assert imports_labkit, f"{path.name} does not import labkit"


@pytest.mark.parametrize("path", COURSE, ids=_ids(COURSE))
def test_first_cell_is_setup(path: Path) -> None:
    nb = nbformat.read(path, as_version=4)
    first = next(c for c in nb.cells if c.cell_type == "code")
    assert "from labkit.course import setup" in first.source and "setup(" in first.source, (
        f"{path.name}: the first code cell must be `from labkit.course import setup; setup()`"
    )


@pytest.mark.parametrize("path", SECTIONS, ids=_ids(SECTIONS))
def test_lesson_has_its_parts(path: Path) -> None:
    """Section notebooks read as lessons: goals, maths, pitfalls, self-check, glossary."""
    nb = nbformat.read(path, as_version=4)
    text = "\n".join(c.source for c in nb.cells if c.cell_type == "markdown").lower()
    for part in ("goals", "pitfall", "self-check", "glossary"):
        assert part in text, f"{path.name} has no '{part}' part"
    assert "$" in text, f"{path.name} has no mathematics"


def test_index_lists_every_notebook() -> None:
    index = nbformat.read(NOTEBOOKS / course.INDEX_NOTEBOOK, as_version=4)
    text = "\n".join(c.source for c in index.cells)
    linked = set(re.findall(r"\(([\w./-]+\.ipynb)\)", text))
    missing = [p.name for p in COURSE if p.name != course.INDEX_NOTEBOOK and p.name not in linked]
    assert not missing, f"00_index.ipynb does not link {missing}"
    for section in range(1, 14):
        assert f"S2.{section}" in text, f"00_index.ipynb does not mention S2.{section}"


def test_glossary_rows() -> None:
    text = (REPO / "docs" / "glossary.md").read_text(encoding="utf-8")
    rows = [line for line in text.splitlines() if line.startswith("|") and "---" not in line]
    assert len(rows) > 30
    for row in rows[1:]:
        cells = [c.strip() for c in row.strip("|").split("|")]
        assert len(cells) == 5, f"glossary row needs 5 columns: {row}"
        english, chinese, _not_used, meaning, section = cells
        assert english and chinese and meaning and section, f"glossary row has a gap: {row}"
        assert re.search(r"[\u4e00-\u9fff]", cells[1]) or cells[1] == "—", (
            f"glossary row lacks the Chinese term: {row}"
        )


# ------------------------------------------------------------------ labkit course


def test_setup_reports_mode_and_versions(capsys) -> None:
    info = course.setup()
    out = capsys.readouterr().out
    assert info["fast"] is True  # conftest sets LABKIT_FAST=1
    assert "FAST mode" in out and "mujoco" in out


def test_host_defaults_to_loopback(monkeypatch) -> None:
    monkeypatch.delenv("LABKIT_HOST", raising=False)
    assert course.resolve_host(None) == "127.0.0.1"
    monkeypatch.setenv("LABKIT_HOST", "0.0.0.0")
    assert course.resolve_host(None) == "0.0.0.0"
    assert course.resolve_host("192.0.2.1") == "192.0.2.1"


def test_free_port_is_bindable() -> None:
    import socket

    port = course.free_port("127.0.0.1")
    with socket.socket() as s:
        s.bind(("127.0.0.1", port))


def test_the_checkout_is_never_served_in_place(tmp_path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    root = course.course_dir(None)
    assert root == (tmp_path / "labkit-course").resolve() and root != REPO.resolve()
    # The index links ../exercises/ and ../solutions/: both are under the served root.
    assert all((root / name).is_dir() for name in course.COURSE_FOLDERS)


def _shipped(tmp_path: Path) -> dict[str, Path]:
    """A wheel's three folders (labkit/_notebooks ...), one file each."""
    folders = {name: tmp_path / f"_{name}" for name in course.COURSE_FOLDERS}
    for folder in folders.values():
        folder.mkdir()
    (folders["notebooks"] / course.INDEX_NOTEBOOK).write_text("{}")
    (folders["notebooks"] / "S2_01_x.ipynb").write_text("{}")
    (folders["notebooks"] / "conftest.py").write_text("")  # test set-up stays behind
    (folders["exercises"] / "ex01_x.ipynb").write_text("{}")
    (folders["solutions"] / "ex01_x.ipynb").write_text("{}")
    return folders


def test_a_shipped_course_is_copied_into_the_students_folder(tmp_path, monkeypatch) -> None:
    shipped = _shipped(tmp_path)
    monkeypatch.setattr(course, "DEFAULT_COURSE_DIR", tmp_path / "home" / "labkit-course")
    monkeypatch.chdir(tmp_path / "_notebooks")  # inside the shipped course: the home folder
    root = course.course_dir(None, shipped)
    assert root == (tmp_path / "home" / "labkit-course").resolve()
    assert (root / "notebooks" / "S2_01_x.ipynb").is_file()
    assert (root / "exercises" / "ex01_x.ipynb").is_file()
    assert (root / "solutions" / "ex01_x.ipynb").is_file()
    assert not (root / "notebooks" / "conftest.py").exists()
    # a student's edits survive a second run
    (root / "exercises" / "ex01_x.ipynb").write_text('{"edited": true}')
    course.course_dir(None, shipped)
    assert "edited" in (root / "exercises" / "ex01_x.ipynb").read_text()


def test_explicit_dir_gets_a_copy_of_all_three_folders(tmp_path) -> None:
    root = course.course_dir(tmp_path / "mine")
    for name in course.COURSE_FOLDERS:
        assert sorted(p.name for p in (root / name).glob("*.ipynb")) == sorted(
            p.name for p in (REPO / name).glob("*.ipynb")
        )
    assert (root / "notebooks" / "zh" / course.INDEX_NOTEBOOK).is_file()


def test_the_wheel_ships_what_the_course_copies() -> None:
    tomllib = pytest.importorskip("tomllib", reason="tomllib needs Python 3.11")
    config = tomllib.loads((REPO / "pyproject.toml").read_text(encoding="utf-8"))
    force = config["tool"]["hatch"]["build"]["targets"]["wheel"]["force-include"]
    # the student's wheel holds the class edition; the solutions ship with the instructor's part
    assert {force[name] for name in course.EDITIONS["class"]} == {
        f"labkit/_{name}" for name in course.EDITIONS["class"]
    }
    assert "solutions" not in force


def test_plan_binds_loopback_and_prints_a_clickable_url(tmp_path, monkeypatch) -> None:
    monkeypatch.delenv("LABKIT_HOST", raising=False)
    args = argparse.Namespace(host=None, port=None, no_browser=True, dir=str(tmp_path / "c"))
    plan = course.plan_course(args)
    assert plan.host == "127.0.0.1"
    assert "--ServerApp.ip=127.0.0.1" in plan.argv
    assert f"--ServerApp.port={plan.port}" in plan.argv
    assert "--ServerApp.open_browser=False" in plan.argv
    assert plan.url.startswith(
        f"http://127.0.0.1:{plan.port}/lab/tree/notebooks/00_index.ipynb?token="
    )
    assert os.path.isdir(plan.root)


def test_bad_port_is_a_clear_error(tmp_path) -> None:
    args = argparse.Namespace(host=None, port=70000, no_browser=True, dir=str(tmp_path))
    with pytest.raises(course.LabkitError, match="--port"):
        course.plan_course(args)
