"""The course's two editions: self-study (worked solutions) and class (exercises only).

A class folder must hold nothing a student's kernel could read as an answer:
no ``solutions/``, no solution markers, no rubric text. The instructor
releases the solutions by updating the same folder to the self-study edition;
the student's work survives it. ``labkit course`` and the hub recipe take the
edition explicitly.
"""

from __future__ import annotations

import json
import os
import re
import types
from pathlib import Path

import nbformat
import pytest
from traitlets.config import Config

from labkit import cli, course
from labkit.errors import InvalidInputError, LabkitError
from labkit.grading.registry import exercises, get_exercise

REPO = Path(__file__).resolve().parents[1]
RECIPE = REPO / "deploy" / "jupyterhub" / "jupyterhub_config.py"
EX09 = "ex09_loop_modes.ipynb"
#: A solution marker as generation reads it (not the prose that mentions one).
MARKER = re.compile(r"^\s*(#|<!--)\s*BEGIN SOLUTION", re.MULTILINE)


def _shipped() -> dict[str, Path]:
    return {name: REPO / name for name in course.COURSE_FOLDERS}


def _answers_in(folder: Path) -> list[str]:
    """Files under ``folder`` that hold a solution marker or a rubric's text."""
    rubrics = [
        q.rubric.strip()[:80]
        for ex in map(get_exercise, exercises())
        for q in ex.questions.values()
        if len(q.rubric.strip()) >= 40
    ]
    assert rubrics, "the registry has no rubrics to look for"
    found = []
    for path in folder.rglob("*"):
        if path.is_file():
            text = path.read_text(encoding="utf-8", errors="replace")
            if path.suffix == ".ipynb":  # the cells' own text, not JSON's escapes
                text = "\n".join("".join(c["source"]) for c in json.loads(text)["cells"])
            if MARKER.search(text) or any(r in text for r in rubrics):
                found.append(str(path.relative_to(folder)))
    return found


def test_the_class_edition_copies_exercises_and_no_answers(tmp_path: Path) -> None:
    mine = tmp_path / "alice"
    course.copy_course(mine, _shipped(), edition="class")
    assert not (mine / "solutions").exists()
    assert (mine / "exercises" / EX09).is_file()
    assert (mine / "notebooks" / course.INDEX_NOTEBOOK).is_file()
    assert course.copy_edition(mine) == "class"
    assert _answers_in(mine) == []
    # the self-study edition does hold them: the scan above can see an answer
    study = tmp_path / "self"
    course.copy_course(study, _shipped(), edition="self-study")
    assert (study / "solutions" / EX09).is_file()
    assert any(p.startswith("solutions/") for p in _answers_in(study))


def test_a_folder_with_solutions_is_never_made_a_class_copy(tmp_path: Path) -> None:
    study = tmp_path / "study"
    course.copy_course(study, _shipped(), edition="self-study")
    with pytest.raises(LabkitError, match="holds the worked solutions"):
        course.copy_course(study, _shipped(), edition="class")
    planted = tmp_path / "planted"
    (planted / "solutions").mkdir(parents=True)  # not a copy, but solutions beside it
    with pytest.raises(LabkitError, match="holds the worked solutions"):
        course.copy_course(planted, _shipped(), edition="class")
    with pytest.raises(InvalidInputError, match="self-study"):
        course.copy_course(tmp_path / "x", _shipped(), edition="solutions")


def test_releasing_the_solutions_keeps_the_students_work(tmp_path: Path) -> None:
    mine = tmp_path / "bob"
    course.copy_course(mine, _shipped(), edition="class")
    work = mine / "exercises" / EX09
    nb = nbformat.read(work, as_version=4)
    nb.cells.append(nbformat.v4.new_code_cell("my_answer = 42"))
    nbformat.write(nb, work)
    done = course.release_solutions(mine, _shipped())
    assert (mine / "solutions" / EX09).is_file()
    assert work in done.kept
    assert "my_answer = 42" in work.read_text(encoding="utf-8")
    assert course.copy_edition(mine) == "self-study"
    with pytest.raises(LabkitError, match="not a copy of the course"):
        course.release_solutions(tmp_path / "nobody", _shipped())


def test_labkit_course_takes_the_edition_explicitly(tmp_path: Path, capsys) -> None:
    parser = cli.build_parser()
    with pytest.raises(SystemExit):
        parser.parse_args(["course", "--edition", "answers"])
    assert "--edition" in capsys.readouterr().err
    new = ["course", "--no-browser", "--dir", str(tmp_path / "c")]
    with pytest.raises(LabkitError, match="name its edition"):  # a new folder: never guessed
        course.plan_course(parser.parse_args(new))
    assert not (tmp_path / "c" / "exercises").exists()
    plan = course.plan_course(parser.parse_args([*new, "--edition", "class"]))
    assert (plan.root / "exercises" / EX09).is_file()
    assert not (plan.root / "solutions").exists()
    # the copy keeps its edition: `labkit course --dir c` later serves it as a class copy
    again = course.plan_course(parser.parse_args(new))
    assert again.root == plan.root and not (plan.root / "solutions").exists()


def _load_recipe(monkeypatch, edition: str | None) -> Config:
    monkeypatch.setenv("LABKIT_HUB_SPAWNER", "local")
    if edition is None:
        monkeypatch.delenv("LABKIT_HUB_EDITION", raising=False)
    else:
        monkeypatch.setenv("LABKIT_HUB_EDITION", edition)
    cfg = Config()
    code = compile(RECIPE.read_text(encoding="utf-8"), str(RECIPE), "exec")
    exec(code, {"get_config": lambda: cfg, "__file__": str(RECIPE)})  # noqa: S102
    return cfg


def test_the_hub_recipe_refuses_to_guess_the_edition(monkeypatch) -> None:
    with pytest.raises(ValueError, match="LABKIT_HUB_EDITION"):
        _load_recipe(monkeypatch, None)
    with pytest.raises(ValueError, match="LABKIT_HUB_EDITION"):
        _load_recipe(monkeypatch, "everything")


def test_the_hub_gives_a_class_no_solutions_and_releases_them_later(
    tmp_path: Path, monkeypatch
) -> None:
    home = tmp_path / "home"
    spawner = types.SimpleNamespace(
        home_dir=str(home), user=types.SimpleNamespace(name="labkit-no-such-user")
    )
    monkeypatch.setattr(course, "shipped_course", _shipped)
    _load_recipe(monkeypatch, "class").Spawner.pre_spawn_hook(spawner)
    folder = home / "labkit-course"
    assert (folder / "exercises" / EX09).is_file()
    assert not (folder / "solutions").exists()
    _load_recipe(monkeypatch, "self-study").Spawner.pre_spawn_hook(spawner)
    assert (folder / "solutions" / EX09).is_file()
    assert os.environ["LABKIT_HUB_EDITION"] == "self-study"


def test_self_study_without_the_solutions_installed_says_what_to_install(
    tmp_path: Path, monkeypatch
) -> None:
    """The student's wheel ships the class edition: self-study needs solutions from elsewhere."""
    wheel_like = {**_shipped(), "solutions": tmp_path / "labkit_instructor" / "_solutions"}
    monkeypatch.setattr(course, "shipped_course", lambda: wheel_like)
    with pytest.raises(LabkitError, match="pip install labkit-instructor"):
        course.copy_course(tmp_path / "mine", edition="self-study")
    course.copy_course(tmp_path / "mine", edition="class")
    assert (tmp_path / "mine" / "exercises" / EX09).is_file()
